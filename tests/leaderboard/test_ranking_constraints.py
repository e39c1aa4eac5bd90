"""Ranking on a constrained variant: over-budget solvers ranked after the others, their figures, the
reports' constraint columns and the Pareto plot."""

from __future__ import annotations

import csv
import io
import json
import math

import pytest

from ccsbench_core.ccs import CCSConfig
from ccsbench_core.codec import to_jsonable
from leaderboard.ranking import COLUMNS, CONSTRAINT_COLUMNS, rank
from leaderboard.records import EpisodeKey, EpisodeRow
from leaderboard.report import plots, text

B = 400


def _row(solver: str, scenario: int, ret: float, cost: float, preset: str = "cpomdp-icaps23") -> EpisodeRow:
    config = CCSConfig.preset(preset)
    exceeded = cost > config.constraint_budget if preset != "ccpomdp-ijcai24" else cost > 0
    metrics = {
        "return": ret, "discounted_return": ret, "observations": 0.0, "observe_actions": 0.0,
        "leaked": float(cost > 0), "trap_efficiency": 0.5, "trapped": 0.1, "exited": cost, "steps": 10.0,
        "discounted_cost": cost, "constraint_exceeded": float(exceeded),
    }  # fmt: skip
    return EpisodeRow(
        key=EpisodeKey(solver, f"{preset}-dev-v1", "sethash", scenario, 0),
        solver_name=solver,
        solver_version="1.0",
        distribution=f"ccsbench-{solver}",
        parameters={},
        budget={},
        ccsbench_version="0.2.0",
        pomdp_config=to_jsonable(config.to_dict()),
        config_hash="config",
        seed={"environment": f"{scenario:064x}", "agent": "0" * 32},
        metrics=metrics,
        trajectory={},
        fault=None,
        fault_detail="",
        machine={},
        started_at="2024-01-01T00:00:00+00:00",
        finished_at="2024-01-01T00:00:00+00:00",
        wall_seconds=1.0,
        scenario={"lobe": 0.1, "center": 0.2, "elev": 0.2, "porosity": 1.0, "seed": scenario},
    )


def _rows():
    # "greedy" earns more but leaks 1e-3 in 15 of 20 episodes; "careful" never leaks; "mild" leaks once
    greedy = [_row("greedy", s, 5.0 + 0.1 * s, 1e-3 if s < 15 else 0.0) for s in range(20)]
    careful = [_row("careful", s, 2.0 + 0.1 * s, 0.0) for s in range(20)]
    mild = [_row("mild", s, 1.0 + 0.1 * s, 1e-3 if s == 0 else 0.0) for s in range(20)]
    return greedy + careful + mild


def test_over_budget_solvers_rank_after_the_others():
    ranking = rank(_rows(), n_bootstrap=B)
    assert ranking.constrained and "<= 0" in ranking.constraint_description
    assert [e.solver for e in ranking.entries] == ["careful", "mild", "greedy"]
    greedy = ranking.entry("greedy")
    assert greedy.over_budget and greedy.rank == 3 and not greedy.tied
    c = greedy.constraint
    assert c is not None and (c.exceeded, c.episodes) == (15, 20)
    # mean 15e-4/20 = 7.5e-4, se = sample std / sqrt(20) of fifteen 1e-3 and five 0: clearly above 0
    assert c.cost_mean == pytest.approx(7.5e-4)
    assert c.cost_se == pytest.approx(math.sqrt(15 * 5 / 20 / 19) * 1e-3 / math.sqrt(20))
    # one leak in 20 with cost mean 5e-5 and se 5e-5: not significantly above 0 (z = 1.96)
    assert not ranking.entry("mild").over_budget
    assert not ranking.entry("careful").over_budget and ranking.entry("careful").constraint.exceeded == 0


def test_unconstrained_rankings_have_no_constraint_columns():
    rows = [_row("a", s, 1.0, 0.0, "paper") for s in range(3)]
    for row in rows:
        assert "cost_model" not in row.pomdp_config
    ranking = rank(rows, n_bootstrap=B)
    assert not ranking.constrained and ranking.columns == COLUMNS
    assert ranking.entries[0].constraint is None and set(ranking.entries[0].to_row()) == set(COLUMNS)
    assert "constraint" not in ranking.to_dict()


def test_reports_carry_the_constraint_columns():
    ranking = rank(_rows(), n_bootstrap=B)
    table = list(csv.reader(io.StringIO(text.to_csv(ranking))))
    assert tuple(table[0]) == COLUMNS + CONSTRAINT_COLUMNS
    greedy = dict(zip(table[0], table[3], strict=True))
    assert (
        greedy["solver"] == "greedy"
        and greedy["over_budget"] == "true"
        and greedy["exceeded_episodes"] == "15"
    )
    document = json.loads(text.to_json(ranking))
    assert document["columns"][-len(CONSTRAINT_COLUMNS) :] == list(CONSTRAINT_COLUMNS)
    markdown = text.to_markdown(ranking)
    assert "`greedy` ✗" in markdown and "15/20" in markdown and "Constraint:" in markdown


def test_chance_constraint_uses_the_wilson_interval():
    # 4 failures in 20 (Wilson lower bound 0.081 > 0.05): over budget; 1 in 20: within
    rows = [_row("risky", s, 3.0, 1.0 if s < 4 else 0.0, "ccpomdp-ijcai24") for s in range(20)]
    rows += [_row("safe", s, 1.0, 1.0 if s < 1 else 0.0, "ccpomdp-ijcai24") for s in range(20)]
    ranking = rank(rows, n_bootstrap=B)
    assert [e.solver for e in ranking.entries] == ["safe", "risky"]
    risky = ranking.entry("risky").constraint
    assert risky.kind == "chance" and risky.over_budget and risky.exceeded_ci[0] > 0.05


def test_pareto_front_and_plot():
    assert plots.pareto_front([(0.0, 1.0), (0.5, 3.0), (0.5, 2.0), (0.9, 2.5), (0.1, 0.5)]) == [0, 1]
    image = plots.return_vs_violation(rank(_rows(), n_bootstrap=B))
    assert image.png.startswith(b"\x89PNG") and "greedy: over budget 0.75" in image.alt


def test_safety_frontier_plot_of_an_unconstrained_ranking():
    """On the paper's (unconstrained) POMDP the report draws return against leak fraction instead: every
    solver string a point, the alt text carrying the figures the ranking computed independently."""
    rows = [_row("greedy[eps=0.1]", s, 5.0, 1e-3 if s < 5 else 0.0, "paper") for s in range(20)]
    rows += [_row("greedy[eps=0.01]", s, 3.0, 0.0, "paper") for s in range(20)]
    ranking = rank(rows, n_bootstrap=B)
    assert not ranking.constrained
    image = plots.safety_frontier(ranking)
    assert image.png.startswith(b"\x89PNG")
    assert "greedy[eps=0.1]: leak fraction 0.250, return 5.00" in image.alt
    assert "greedy[eps=0.01]: leak fraction 0.000, return 3.00" in image.alt
    assert plots.solver_family("greedy[eps=0.1]") == plots.solver_family("greedy") == "greedy"
