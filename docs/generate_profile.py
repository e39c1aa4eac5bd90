"""Draw docs/img/budget-profile.png, the budget profile of the documentation, with ``ccsbench profile``.

    python docs/generate_profile.py [--db budget-profile.sqlite]

Runs exactly

    ccsbench secret --db STORE --set SECRET      # only for a new store: the published secret below
    ccsbench profile --solver pomcpow-sir --scenarios paper-v1 --budgets 100,1000 --db STORE --workers 1 \\
        --out DIR

(20 episodes: the paper's POMCPOW with the SIR belief at 100 and 1000 tree queries per decision on the 10
realizations of paper-v1), then copies DIR/profile.png to docs/img/budget-profile.png and prints the
Markdown table. The store's secret is fixed (:data:`SECRET`), so a rerun on a new store plays the same
episodes; on an existing store the profile is only reported (its episodes are stored).
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import tempfile
from pathlib import Path

from leaderboard.cli import main as ccsbench

IMG = Path(__file__).resolve().parent / "img"
#: The store's published seed secret: SHA-256 of a fixed phrase.
SECRET = hashlib.sha256(b"ccsbench docs budget profile").hexdigest()
PROFILE = ["--solver", "pomcpow-sir", "--scenarios", "paper-v1", "--budgets", "100,1000", "--workers", "1"]


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--db", type=Path, default=Path("budget-profile.sqlite"), help="the results store")
    args = parser.parse_args(argv)
    if not args.db.exists() and ccsbench(["secret", "--db", str(args.db), "--set", SECRET]) != 0:
        raise SystemExit(f"cannot create {args.db}")
    with tempfile.TemporaryDirectory() as out:
        if ccsbench(["profile", *PROFILE, "--db", str(args.db), "--out", out, "--plain"]) != 0:
            raise SystemExit("ccsbench profile failed")
        target = IMG / "budget-profile.png"
        shutil.copyfile(Path(out) / "profile.png", target)
    return target


if __name__ == "__main__":
    print(main())
