"""Load figure of the leaderboard: a ``dev-v1`` run of 8 cheap solvers with 2 workers.

Usage::

    .venv/bin/python benchmarks/bench_load.py [--workers 2] [--scenarios dev-v1] [--json OUT.json]

The 8 solvers are ``cheap-random`` (random legal actions; the hostile test distribution of
``tests/reliability/fakes``, installed for the run through a generated dist-info on ``PYTHONPATH``) with 8
different parameter settings. The script runs the real ``ccsbench run`` in a subprocess on a fresh
database, samples the main process's resident memory (``VmRSS``) and the number of stored rows every
``--interval`` seconds, and reports: episodes stored and whether each is stored exactly once; wall time;
throughput in episodes/s (over the whole run, and between the first and the last stored episode, i.e.
without start-up); and the main process's memory: peak, and at 25/50/75/100 % of the stored episodes
(flat memory: the last minus the 25 % figure is small). It prints a Markdown block for RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FAKES = ROOT / "tests" / "reliability" / "fakes"
SOLVERS = [
    f"cheap-random[p_observe={p_observe},p_stop={p_stop}]"
    for p_observe in (0.1, 0.3, 0.5, 0.7)
    for p_stop in (0.02, 0.05)
]


def _install_fakes(site: Path) -> None:
    info = site / "ccsbench_hostile-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ccsbench-hostile\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[ccsbench]\nhostile = ccsbench_hostile.plugin\n")


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as handle:
            for line in handle:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def _rows(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        connection = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
        try:
            return connection.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
        finally:
            connection.close()
    except sqlite3.DatabaseError:
        return 0


def _distinct(db: Path) -> tuple[int, int, int]:
    connection = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        total, faults = connection.execute("SELECT COUNT(*), COUNT(fault) FROM episodes").fetchone()
        distinct = connection.execute(
            "SELECT COUNT(*) FROM (SELECT DISTINCT solver, scenario_index, repetition FROM episodes)"
        ).fetchone()[0]
        return total, distinct, faults
    finally:
        connection.close()


def run(workers: int, scenarios: str, interval: float) -> dict:
    """One load run; returns its figures (see the module docstring)."""
    with tempfile.TemporaryDirectory(prefix="ccsbench-load-") as tmp:
        site, db = Path(tmp) / "site", Path(tmp) / "load.sqlite"
        _install_fakes(site)
        env = dict(
            os.environ, PYTHONPATH=os.pathsep.join([str(site), str(FAKES), os.environ.get("PYTHONPATH", "")])
        )
        args = [sys.executable, "-m", "leaderboard.cli", "run", "--scenarios", scenarios, "--db", str(db)]
        args += ["--workers", str(workers), "--quiet"] + [a for s in SOLVERS for a in ("--solver", s)]
        started = time.perf_counter()
        process = subprocess.Popen(args, env=env, cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        samples: list[tuple[float, int, float]] = []  # (seconds, rows, rss MB)
        while process.poll() is None:
            rss = _rss_mb(process.pid)
            if rss is not None:
                samples.append((time.perf_counter() - started, _rows(db), rss))
            time.sleep(interval)
        wall = time.perf_counter() - started
        _, err = process.communicate()
        if process.returncode != 0:
            raise SystemExit(f"ccsbench run failed ({process.returncode}):\n{err.decode()}")
        total, distinct, faults = _distinct(db)
    return _figures(samples, wall, total, distinct, faults, workers, scenarios)


def _figures(samples, wall, total, distinct, faults, workers, scenarios) -> dict:
    stored = [(t, n, rss) for t, n, rss in samples if n > 0]
    first, last = (stored[0][0], stored[-1][0]) if len(stored) > 1 else (0.0, wall)
    steady = [s for s in samples if s[1] > 0]

    def rss_at(fraction: float) -> float:
        target = fraction * total
        return next((rss for _, n, rss in steady if n >= target), steady[-1][2] if steady else float("nan"))

    return {
        "scenarios": scenarios,
        "solvers": len(SOLVERS),
        "workers": workers,
        "episodes": total,
        "distinct_episodes": distinct,
        "faults": faults,
        "wall_seconds": wall,
        "episodes_per_second": total / wall,
        "episodes_per_second_steady": (total - (stored[0][1] if stored else 0)) / max(last - first, 1e-9),
        "rss_peak_mb": max(s[2] for s in samples),
        "rss_start_mb": samples[0][2] if samples else float("nan"),
        "rss_mb_at": {f"{int(f * 100)}%": rss_at(f) for f in (0.25, 0.5, 0.75, 1.0)},
        "samples": len(samples),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
        },
    }


def markdown(figures: dict) -> str:
    at = figures["rss_mb_at"]
    return "\n".join(
        [
            f"### Load: `{figures['scenarios']}`, {figures['solvers']} cheap solvers, "
            f"{figures['workers']} workers",
            "",
            "| figure | value |",
            "| --- | --- |",
            f"| episodes stored (distinct) | {figures['episodes']} ({figures['distinct_episodes']}) |",
            f"| faults | {figures['faults']} |",
            f"| wall time | {figures['wall_seconds']:.1f} s |",
            f"| throughput, whole run | {figures['episodes_per_second']:.2f} episodes/s |",
            "| throughput, first to last stored episode | "
            f"{figures['episodes_per_second_steady']:.2f} episodes/s |",
            f"| main process RSS, peak | {figures['rss_peak_mb']:.1f} MB |",
            "| main process RSS at 25/50/75/100 % of the episodes | "
            + " / ".join(f"{at[k]:.1f}" for k in ("25%", "50%", "75%", "100%"))
            + " MB |",
            f"| machine | {figures['machine']['platform']}, {figures['machine']['cpus']} CPUs, "
            f"Python {figures['machine']['python']} |",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scenarios", default="dev-v1")
    parser.add_argument("--interval", type=float, default=0.25, help="sampling interval in seconds")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON here")
    args = parser.parse_args(argv)
    figures = run(args.workers, args.scenarios, args.interval)
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2))
    print(markdown(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
