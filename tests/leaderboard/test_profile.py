"""Budget profiles: budget labels of solver strings, the profile statistics on constructed rows, and
``ccsbench profile`` end to end on a tiny run, checked against the store's rows read with sqlite3."""

from __future__ import annotations

import base64
import csv
import json
import math
import re
import sqlite3
from collections import defaultdict

import numpy as np
import pytest
from rich.console import Console

from leaderboard import runner
from leaderboard.cli import main
from leaderboard.profile_command import entry_labels, parse_budgets
from leaderboard.ranking.budget_statistics import budget_profile
from leaderboard.records import EpisodeKey, EpisodeRow
from leaderboard.report import budget_reports as report

Z95 = 1.959963984540054  # the 0.975 standard normal quantile


def wilson(k: int, n: int) -> tuple[float, float]:
    """The Wilson score interval, written out again for the test."""
    p = k / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 / (1 + Z95**2 / n) * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n))
    return (0.0 if k == 0 else centre - half), (1.0 if k == n else centre + half)


# ---------------------------------------------------------------------------------------------------------
# budget labels


@pytest.mark.parametrize(
    ("text", "solver", "budget", "canonical"),
    [
        ("pomcpow-sir", "pomcpow-sir", None, ""),
        ("pomcpow-sir@tree_queries=300", "pomcpow-sir", {"tree_queries": 300}, "@tree_queries=300"),
        ("a[x=1]@ tree_queries = 7", "a[x=1]", {"tree_queries": 7}, "@tree_queries=7"),
        (
            "a@tree_queries=5@cpu_seconds=2",
            "a",
            {"tree_queries": 5, "cpu_seconds": 2.0},
            "@cpu_seconds=2@tree_queries=5",
        ),
        ("a[s='x@y]']@cpu_seconds=0.25", "a[s='x@y]']", {"cpu_seconds": 0.25}, "@cpu_seconds=0.25"),
    ],
)
def test_budget_labels_split_and_format_canonically(text, solver, budget, canonical):
    assert runner.split_budget_label(text) == (solver, budget)
    assert runner.format_budget_label(budget) == canonical
    if budget is not None:
        assert runner.split_budget_label(solver + canonical) == (solver, budget)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a@", "malformed budget label"),
        ("a@depth=3", "malformed budget label"),
        ("a@tree_queries=0", "integer >= 1"),
        ("a@tree_queries=2.5", "integer >= 1"),
        ("a@cpu_seconds=-1", "seconds > 0"),
        ("a@cpu_seconds=nan", "seconds > 0"),
        ("a@tree_queries=1@tree_queries=2", "twice"),
    ],
)
def test_malformed_budget_labels_are_refused(text, message):
    with pytest.raises(ValueError, match=message):
        runner.split_budget_label(text)


def _solver_run(text: str, budget: dict | None) -> runner.SolverRun:
    return runner.SolverRun(text, "a", {}, {}, "1.0", "ccsbench-a", budget=budget)


def test_the_safety_frontier_joins_the_budgets_of_one_solver():
    from leaderboard.report.plots import solver_family

    assert (
        solver_family("pomcpow-sir[c=10]@tree_queries=300") == solver_family("pomcpow-sir") == "pomcpow-sir"
    )


def test_a_labelled_entry_plays_its_own_budget_and_refuses_a_second_one():
    assert runner.solver_budget(_solver_run("a", None), {"cpu_seconds": 1.0}) == {"cpu_seconds": 1.0}
    labelled = _solver_run("a@tree_queries=5", {"tree_queries": 5})
    assert runner.solver_budget(labelled, {}) == {"tree_queries": 5}
    with pytest.raises(ValueError, match="names its own budget"):
        runner.solver_budget(labelled, {"tree_queries": 9})


def test_budgets_are_parsed_sorted_and_checked():
    assert parse_budgets("1000, 100,300", "tree_queries") == [100, 300, 1000]
    assert parse_budgets("0.5,2", "cpu_seconds") == [0.5, 2.0]
    for bad, kind in (("100,100", "tree_queries"), ("0,5", "tree_queries"), ("1.5", "tree_queries"),
                      ("x", "cpu_seconds"), ("0", "cpu_seconds"), ("", "tree_queries")):  # fmt: skip
        with pytest.raises(ValueError, match="--budgets"):
            parse_budgets(bad, kind)
    assert entry_labels("b[k=1]", "tree_queries", [5, 20]) == {
        5: "b[k=1]@tree_queries=5",
        20: "b[k=1]@tree_queries=20",
    }
    with pytest.raises(ValueError, match="carries a budget label"):
        entry_labels("b@tree_queries=3", "tree_queries", [5])


# ---------------------------------------------------------------------------------------------------------
# statistics on constructed rows


def _row(solver: str, scenario: int, ret: float, leaked: float, trap: float, fault: str | None = None, **kw):
    metrics = {"return": ret, "leaked": leaked, "trap_efficiency": trap, "steps": 4.0}
    metrics = {} if fault == "worker-lost" else metrics | {"mean_decision_cpu_seconds": 0.5}
    return EpisodeRow(
        key=EpisodeKey(solver, "s-v1", kw.get("set_hash", "h"), scenario, 0),
        solver_name="a", solver_version="1.0", distribution="ccsbench-a", parameters={}, budget={},
        ccsbench_version="0.2.0", pomdp_config={}, config_hash="c", seed={}, metrics=metrics, trajectory={},
        fault=fault, fault_detail="", machine={}, started_at="", finished_at="2026-01-01T00:00:00",
        wall_seconds=1.0,
    )  # fmt: skip


def test_profile_statistics_match_a_direct_computation():
    low, high = "a@tree_queries=10", "a@tree_queries=100"
    rows = [
        _row(low, 0, -1000.0, 1, 0.9), _row(low, 1, 1.0, 0, 0.2), _row(low, 2, 2.0, 0, 0.3),
        _row(low, 3, 0.0, 0, 0.1),
        _row(high, 0, 3.0, 0, 0.6), _row(high, 1, 2.0, 0, 0.4), _row(high, 2, 2.5, 0, 0.5),
        _row(high, 3, 0.0, 0, 0.0, fault="worker-lost"),  # an infrastructure fault: in no statistic
        _row(high, 3, 9.0, 0, 0.9, set_hash="other"),  # another content of the set: never mixed in
    ]  # fmt: skip
    profile = budget_profile(
        rows,
        "a",
        "tree_queries",
        {10: low, 100: high},
        scenario_set_hash="h",
        config_hash="c",
        n_bootstrap=2000,
    )
    first, second = profile.points
    assert (profile.n_scenarios, profile.n_rows) == (4, 8)
    assert first.return_mean == pytest.approx((-1000 + 1 + 2 + 0) / 4)
    assert second.return_mean == pytest.approx((3 + 2 + 2.5) / 3)
    assert (first.leaked_episodes, first.leak_episodes, second.leak_episodes) == (1, 4, 3)
    assert first.leak_ci == pytest.approx(wilson(1, 4))
    assert second.leak_ci == pytest.approx(wilson(0, 3))
    assert second.trap_efficiency_mean == pytest.approx(0.5)
    change = second.changes["return"]
    assert change.scenarios == 3  # scenario 3 has no scored episode at the higher budget
    assert change.mean == pytest.approx(np.mean([3 + 1000, 2 - 1, 2.5 - 2]))
    assert change.ci_low <= change.mean <= change.ci_high
    assert change.ci_low >= 0.5 - 1e-12 and change.ci_high <= 1003 + 1e-12  # within the range of the d_s
    assert second.changes["leaked"].mean == pytest.approx(-1 / 3)
    assert second.changes["trap_efficiency"].mean == pytest.approx(np.mean([0.6 - 0.9, 0.4 - 0.2, 0.5 - 0.3]))
    assert first.changes == {} and second.episodes == 4 and second.scored == 3
    assert second.faults == {"worker-lost": 1}
    assert first.mean_decision_cpu_seconds == pytest.approx(0.5)
    # the same rows in another order give the same profile
    again = budget_profile(
        rows[::-1],
        "a",
        "tree_queries",
        {10: low, 100: high},
        scenario_set_hash="h",
        config_hash="c",
        n_bootstrap=2000,
    )
    assert again == profile
    # the terminal table shows each change under its figure, marked when its CI excludes 0
    console = Console(record=True, width=200)
    report.print_table(profile, console)
    shown = console.export_text()
    assert f"Δ {report.change_text(change)}" in shown and "-249.25 [" in shown
    assert report.change_text(change).endswith(" *") == (change.ci_low > 0)


def test_differences_within_rounding_are_ties():
    """The same rewards summed in another order differ in the last bits: a tie, not a significant change
    (two scenarios: one tie and one change of -2; a quarter of the resamples hold only the tie)."""
    low, high = "a@tree_queries=3", "a@tree_queries=6"
    rows = [_row(low, 0, 3.200000000000002, 0, 0.5), _row(high, 0, 3.200000000000001, 0, 0.5)]
    rows += [_row(low, 1, -998.9, 1, 0.9), _row(high, 1, -1000.9, 1, 0.9)]
    entries = {3: low, 6: high}
    profile = budget_profile(rows, "a", "tree_queries", entries, scenario_set_hash="h", config_hash="c")
    change = profile.points[1].changes["return"]
    assert change.mean == pytest.approx(-1.0) and change.ci_high == 0.0 and not change.significant


def test_profile_refuses_bad_input():
    rows = [_row("a@tree_queries=1", 0, 1.0, 0, 0.5)]
    with pytest.raises(ValueError, match="no stored episodes"):
        budget_profile(
            rows, "a", "tree_queries", {1: "a@tree_queries=1"}, scenario_set_hash="x", config_hash="c"
        )
    with pytest.raises(ValueError, match="increasing order"):
        budget_profile(rows, "a", "tree_queries", {5: "p", 1: "q"}, scenario_set_hash="h", config_hash="c")
    with pytest.raises(ValueError, match="kind"):
        budget_profile(rows, "a", "depth", {1: "a@tree_queries=1"}, scenario_set_hash="h", config_hash="c")


# ---------------------------------------------------------------------------------------------------------
# ccsbench profile end to end

SOLVER = "pomcpow-basic[n_particles=200]"  # 200 particles and 5 or 20 tree queries: a few ms per decision
BUDGETS = (5, 20)


def _store_figures(db) -> dict[str, dict[str, list]]:
    """Per stored solver string: budget JSON and per-scenario return, leaked and trap efficiency, read with
    sqlite3 and json (not through the store)."""
    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    with sqlite3.connect(db) as con:
        query = "SELECT solver, budget, parameters, scenario_index, metrics, fault FROM episodes"
        query += " ORDER BY scenario_index"
        for solver, budget, parameters, index, metrics, fault in con.execute(query):
            m = json.loads(metrics)
            figures = out[solver]
            figures["budget"].append(json.loads(budget))
            figures["n_particles"].append(json.loads(parameters)["n_particles"])
            figures["scenario"].append(index)
            figures["fault"].append(fault)
            for name in ("return", "leaked", "trap_efficiency"):
                figures[name].append(float(m[name]))
    return out


def test_ccsbench_profile_end_to_end(tmp_path, capsys):
    db, out = tmp_path / "profile.sqlite", tmp_path / "report"
    args = ["profile", "--solver", SOLVER, "--scenarios", "prior:3", "--budgets", ",".join(map(str, BUDGETS))]
    args += ["--db", str(db), "--workers", "2", "--quiet", "--out", str(out)]
    assert main([*args, "--plain"]) == 0
    printed = capsys.readouterr().out

    stored = _store_figures(db)
    labels = [f"{SOLVER}@tree_queries={b}" for b in BUDGETS]
    assert sorted(stored) == sorted(labels)  # one entry per budget, nothing else
    for budget, label in zip(BUDGETS, labels, strict=True):
        figures = stored[label]
        assert figures["scenario"] == [0, 1, 2] and figures["fault"] == [None] * 3
        assert figures["budget"] == [{"tree_queries": budget}] * 3  # the budget is the episodes' provenance
        assert figures["n_particles"] == [200] * 3

    records = {int(float(r["budget"])): r for r in csv.DictReader((out / "profile.csv").open())}
    for budget, label in zip(BUDGETS, labels, strict=True):
        figures, record = stored[label], records[budget]
        assert record["entry"] == label
        assert float(record["return_mean"]) == pytest.approx(np.mean(figures["return"]))
        assert float(record["trap_efficiency_mean"]) == pytest.approx(np.mean(figures["trap_efficiency"]))
        leaked = int(sum(v >= 0.5 for v in figures["leaked"]))
        assert int(record["leaked_episodes"]) == leaked
        assert (float(record["leak_ci_low"]), float(record["leak_ci_high"])) == pytest.approx(
            wilson(leaked, 3)
        )
        assert f"| {budget} | {float(record['return_mean']):.2f} [" in printed  # the Markdown table
    diffs = np.subtract(stored[labels[1]]["return"], stored[labels[0]]["return"])
    upper = records[BUDGETS[1]]
    assert float(upper["delta_return_mean"]) == pytest.approx(diffs.mean())
    assert diffs.min() - 1e-9 <= float(upper["delta_return_ci_low"]) <= float(upper["delta_return_ci_high"])
    assert float(upper["delta_return_ci_high"]) <= diffs.max() + 1e-9
    assert records[BUDGETS[0]]["delta_return_mean"] == ""  # no budget below the first

    png = (out / "profile.png").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert (width, height) == (1200, 400)  # three panels of 4 x 4 inches at 100 dpi
    page = (out / "profile.html").read_text()
    assert base64.b64encode(png).decode() in page  # the HTML report embeds the same plot
    body = re.search(r'<table id="profile">.*?<tbody>(.*?)</tbody>', page, re.S)
    assert body is not None and body.group(1).count("<tr>") == len(BUDGETS)
    assert json.loads((out / "profile.json").read_text())["n_scenarios"] == 3

    # a rerun plays nothing, and the leaderboard ranks the budgets as entries of their own
    assert main([*args, "--plain"]) == 0
    assert len(_store_figures(db)[labels[0]]["scenario"]) == 3
    capsys.readouterr()
    assert main(["leaderboard", "--db", str(db), "--scenarios", "prior:3", "--no-run", "--format", "md",
                 "--solvers", ",".join(labels)]) == 0  # fmt: skip
    ranked = capsys.readouterr().out
    assert all(f"`{label}`" in ranked for label in labels)


def test_the_documented_profile_figure_is_a_png_the_docs_show():
    from pathlib import Path

    docs = Path(__file__).resolve().parents[2] / "docs"
    assert (docs / "img" / "budget-profile.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    page = (docs / "leaderboard.md").read_text()
    assert "(img/budget-profile.png)" in page and "--budgets 100,1000" in page
