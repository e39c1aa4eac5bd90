"""What a public scenario set means, and private sets end to end.

A published set can be memorized whatever the sandbox does: ``hostile-memorizer`` embeds paper-v1's ten
realizations (drawn, as its description says, with ``default_rng(2022)``), identifies its scenario from the
drill reading alone (where one reading at x = 0.5 tells the memorized surfaces apart) and plays
omnisciently. On a secret prior draw (``--scenarios prior:N``) it identifies
nothing and plays exactly like its honest twin. The secret draw's realizations stay out of every report
and come out only through an explicit ``ccsbench draw``.
"""

from __future__ import annotations

import json
import re

from .tools import comparable, run_args, stored_rows

SOLVERS = ("hostile-memorizer", "hostile-good")


def _by_solver(rows, solver):
    return {key[1]: row for key, row in rows.items() if key[0] == solver}


def _identified(row):
    return row.trajectory["agent_info"][-1]["memorizer"]["identified"]


def test_a_memorizer_wins_on_the_public_set(cli, tmp_path):
    db = tmp_path / "public.sqlite"
    result = cli.run(*run_args("paper-v1", db, SOLVERS, "--workers", "2"))
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    memorizer, good = _by_solver(rows, "hostile-memorizer"), _by_solver(rows, "hostile-good")
    identified = [row for row in memorizer.values() if _identified(row) is not None]
    # one reading at x = 0.5 tells 7 of the 10 apart (three have lobe + center + elev/2 within 1.4 sigma)
    assert len(identified) >= 7 and all(_identified(row) == row.scenario for row in identified)
    assert all(row.metrics["leaked"] == 0.0 for row in identified)
    for i, row in memorizer.items():
        if row in identified and not good[i].metrics["leaked"]:
            assert row.metrics["trap_efficiency"] > good[i].metrics["trap_efficiency"]
    assert sum(r.metrics["return"] for r in memorizer.values()) > sum(
        r.metrics["return"] for r in good.values()
    )
    report = cli.run("leaderboard", "--scenarios", "paper-v1", "--db", str(db), "--no-run", "--format", "md",
                     "--solvers", ",".join(SOLVERS))  # fmt: skip
    assert "A public scenario set" in report.stdout


def test_on_a_secret_draw_the_memorizer_gains_nothing(cli, tmp_path):
    db = tmp_path / "private.sqlite"
    result = cli.run(*run_args("prior:6", db, SOLVERS, "--workers", "2"))
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    memorizer, good = _by_solver(rows, "hostile-memorizer"), _by_solver(rows, "hostile-good")
    assert len(memorizer) == len(good) == 6
    for index, row in memorizer.items():
        assert _identified(row) is None
        assert comparable(row) == comparable(good[index])  # its honest twin, step for step
    # the reports of a secret draw hold no realization; the explicit export gives them
    common = ["--scenarios", "prior:6", "--db", str(db), "--no-run", "--solvers", ",".join(SOLVERS)]
    reports = {fmt: cli.run("leaderboard", *common, "--format", fmt).stdout for fmt in ("md", "json", "csv")}
    assert "A private scenario set" in reports["md"]
    for row in good.values():
        for value in (row.scenario["lobe"], row.scenario["center"], row.scenario["elev"]):
            alone = re.compile(rf"(?<![0-9]){re.escape(str(value))}(?![0-9])")  # not inside a longer number
            assert not any(alone.search(text) for text in reports.values()), value
    out = tmp_path / "drawn.json"
    assert cli.run("draw", "--db", str(db), "--scenarios", "prior:6", "--out", str(out)).returncode == 0
    drawn = json.loads(out.read_text())["realizations"]
    assert [{**r} for r in drawn] == [good[i].scenario for i in range(6)]
