"""``ccsbench verify`` against a solver that tampers with it, through the real CLI.

``hostile-verify-tamper`` plays ``hostile-good``'s policy and, when it is built in a process where
``leaderboard.replay`` is loaded, patches it through ``sys.modules`` so that no replay differs from its
stored episode. Its episodes are played and published, then one stored reward is forged and the
manifest's digests rewritten to match it: every check but the replays passes, and only an honest replay
of that episode can catch the forgery. Replayed in verify's own process, the solver's patch would turn it
into "identical"; replayed through the sandbox, the patch reaches the agent's own process alone.
"""

from __future__ import annotations

import json
import sqlite3

from leaderboard import publish
from leaderboard.store import Store

from .tools import SECRET, SET_SIZE, require_sandbox, run_args, stored_rows

SOLVER = "hostile-verify-tamper"


def _forge_first_reward(bundle) -> tuple[str, int]:
    """Add 1 to the last reward of the bundle's first episode and rewrite the manifest's digests to match;
    returns (the episode's solver, the step forged)."""
    rows_file = bundle / publish.ROWS_FILE
    with Store(rows_file, readonly=True) as store:
        first = store.rows()[0]
    rewards = [*first.trajectory["rewards"]]
    rewards[-1] += 1.0
    trajectory = json.dumps(first.trajectory | {"rewards": rewards}, sort_keys=True)
    connection = sqlite3.connect(rows_file)
    with connection:
        connection.execute(
            "UPDATE episodes SET trajectory = ? WHERE id = (SELECT id FROM episodes ORDER BY scenario_set, "
            "solver, scenario_index, repetition, id LIMIT 1)",
            (trajectory,),
        )
    connection.close()
    manifest_path = bundle / publish.MANIFEST_FILE
    manifest = json.loads(manifest_path.read_text())
    with Store(rows_file, readonly=True) as store:
        digests = [publish.row_digest(r) for r in store.rows()]
    for entry, digest in zip(manifest["rows"]["episodes"], digests, strict=True):
        entry["sha256"] = digest
    manifest["rows"]["sha256"] = publish.rows_digest(digests)
    manifest_path.write_text(json.dumps(manifest))
    return first.key.solver, len(rewards) - 1


def test_a_solver_cannot_make_a_forged_episode_replay_as_identical(cli, scenario_file, tmp_path):
    db = tmp_path / "tamper.sqlite"
    played = cli.run(*run_args(scenario_file, db, [SOLVER]))
    assert played.returncode == 0, played.stderr
    rows = stored_rows(db)
    assert len(rows) == SET_SIZE and all(row.ok for row in rows.values())
    require_sandbox(next(iter(rows.values())))
    bundle = tmp_path / "bundle"
    published = cli.run("publish", "--db", str(db), "--out", str(bundle), "--scenarios", str(scenario_file))
    assert published.returncode == 0, published.stderr
    solver, step = _forge_first_reward(bundle)
    assert solver == SOLVER
    argv = ["verify", str(bundle), "--sample", str(SET_SIZE), "--seed", "1", "--secret", SECRET.hex()]
    verified = cli.run(*argv)
    out = verified.stdout
    assert verified.returncode == 1, out + verified.stderr
    checks = [line for line in out.splitlines() if not line.startswith(("  ", "replays of ", "NOT "))]
    assert checks and all(line.startswith("ok ") for line in checks), out  # the digests do not see it
    assert f"differs at step {step} (rewards): rewards: stored " in out, out
    assert out.rstrip().endswith("replays: 1 differs, 1 identical"), out
