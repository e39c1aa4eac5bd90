"""Results as tables (``ccsbench export``, ``load_episodes``) agree with the leaderboard's own ranking, and
``ccsbench leaderboard --out`` writes what its name says."""

from __future__ import annotations

import csv
import json
import math
import statistics
from collections import defaultdict
from pathlib import Path

import pytest

from ccsbench_core.ccs import CCSConfig, config_hash
from ccsbench_core.scenarios import resolve
from leaderboard import export
from leaderboard.cli import main
from leaderboard.ranking import rank
from leaderboard.records import EpisodeKey, EpisodeRow
from leaderboard.store import Store

pandas = pytest.importorskip("pandas", reason="the data extra (pandas, pyarrow) is not installed")

PAPER = resolve("paper-v1")
PAPER_CONFIG = config_hash(CCSConfig.preset(PAPER.config_name))


def make_row(
    solver, scenario, ret, *, repetition=0, fault=None, config=PAPER_CONFIG, **metrics
) -> EpisodeRow:
    """A stored row of paper-v1 with the given return; an infrastructure fault has no metrics, a broken
    plugin neither (it played nothing), a solver fault keeps the metrics of the steps it played."""
    values = {
        "return": ret,
        "discounted_return": 0.9 * ret,
        "leaked": 0.0,
        "trap_efficiency": 0.25 + 0.1 * scenario,
        "observations": float(scenario),
        "observe_actions": 1.0,
        "steps": 4.0,
        "mean_decision_seconds": 0.01,
    } | metrics
    empty = fault in ("worker-lost", "environment-error", "plugin-broken")
    return EpisodeRow(
        key=EpisodeKey(solver, PAPER.id, PAPER.hash, scenario, repetition),
        solver_name=solver.split("[")[0],
        solver_version="1.0",
        distribution="ccsbench-baselines",
        parameters={"p_observe": 0.5} if solver == "random" else {"drill_location": "centre"},
        budget={"tree_queries": 100},
        ccsbench_version="0.2.0",
        pomdp_config={},
        config_hash=config,
        seed={"environment": f"{scenario:064x}", "agent": f"{repetition:032x}"},
        metrics={} if empty else values,
        trajectory={},
        fault=fault,
        fault_detail="boom" if fault else "",
        machine={},
        started_at="2026-01-01T00:00:00+00:00",
        finished_at=f"2026-01-01T00:00:{scenario:02d}+00:00",
        wall_seconds=1.0,
        scenario=PAPER.realizations[scenario].to_dict(),
    )


@pytest.fixture
def faulty_store(tmp_path) -> Path:
    """Two solvers over five scenarios with every kind of row the store keeps: completed episodes, an
    extra repetition, solver faults (scored), an infrastructure fault and a broken plugin (placeholders),
    and rows of another POMDP config (excluded from the ranking)."""
    rows = [make_row("random", s, r) for s, r in enumerate((1.0, -2.0, 3.0, 0.5, 4.0))]
    rows += [make_row("random", 0, 5.0, repetition=1, leaked=1.0)]  # scenario 0 has two repetitions
    rows += [make_row("fixed-schedule", s, r) for s, r in enumerate((2.0, 2.5, -1.0))]
    rows += [make_row("fixed-schedule", 3, -7.0, fault="crash", leaked=1.0)]  # scored
    rows += [make_row("fixed-schedule", 4, 0.0, fault="worker-lost")]  # not scored
    rows += [make_row("random", 1, 0.0, repetition=1, fault="plugin-broken")]  # scored, no metrics
    rows += [make_row("random", s, 100.0, config="another-config") for s in range(5)]
    db = tmp_path / "results.sqlite"
    with Store(db) as store:
        for row in rows:
            assert store.add(row)
    return db


def _per_scenario_mean(frame, solver):
    """Mean over scenarios of the mean return of each scenario's scored repetitions (pandas)."""
    mine = frame[(frame.solver == solver) & frame.scored]
    return mine.groupby("scenario_index")["return"].mean().mean()


def test_frame_means_equal_the_leaderboard(faulty_store):
    with Store(faulty_store, readonly=True) as store:
        ranking = rank(store.rows(PAPER.id), PAPER.id, scenario_set_hash=PAPER.hash, n_bootstrap=200)
    frame = export.load_episodes(faulty_store, PAPER.id)
    assert len(frame) == 17
    group = frame[
        (frame.scenario_set_hash == ranking.scenario_set_hash) & (frame.config_hash == PAPER_CONFIG)
    ]
    assert ranking.config_hash == PAPER_CONFIG and len(group) == 12
    for entry in ranking.entries:
        mine = group[group.solver == entry.solver]
        scored = mine[mine.scored]
        assert entry.episodes == len(mine) and entry.scored == len(scored)
        assert entry.completed == int(mine.completed.sum())
        assert entry.return_mean == pytest.approx(_per_scenario_mean(group, entry.solver))
        assert entry.trap_efficiency_mean == pytest.approx(scored.trap_efficiency.mean())
        assert entry.observations_mean == pytest.approx(scored.observations.mean())
        assert entry.leak_fraction == pytest.approx(scored.leaked.mean())
        assert entry.return_std == pytest.approx(scored["return"].std(ddof=1))


def test_scored_column_follows_the_fault_semantics(faulty_store):
    frame = export.load_episodes(faulty_store).set_index(
        ["solver", "config_hash", "scenario_index", "repetition"]
    )
    crash = frame.loc[("fixed-schedule", PAPER_CONFIG, 3, 0)]
    assert crash.fault == "crash" and crash.scored and not crash.completed and crash["return"] == -7.0
    lost = frame.loc[("fixed-schedule", PAPER_CONFIG, 4, 0)]
    assert lost.fault == "worker-lost" and not lost.scored and math.isnan(lost["return"])
    broken = frame.loc[("random", PAPER_CONFIG, 1, 1)]
    assert broken.fault == "plugin-broken" and broken.scored and math.isnan(broken["return"])
    done = frame.loc[("random", PAPER_CONFIG, 2, 0)]
    assert done.completed and done.scored and pandas.isna(done.fault)
    assert done.realization_lobe == PAPER.realizations[2].lobe
    assert done.param_p_observe == 0.5 and pandas.isna(done.param_drill_location)
    assert done.budget_tree_queries == 100 and done.seed_environment == f"{2:064x}"


def test_csv_and_parquet_files_hold_the_frame_and_never_the_secret(faulty_store, tmp_path):
    pytest.importorskip("pyarrow")
    with Store(faulty_store, readonly=True) as store:
        secret = store.secret.hex()
    csv_path, parquet_path = tmp_path / "episodes.csv", tmp_path / "episodes.parquet"
    assert main(["export", "--db", str(faulty_store), "--out", str(csv_path)]) == 0
    assert main(["export", "--db", str(faulty_store), "--out", str(parquet_path)]) == 0
    frame = export.load_episodes(faulty_store)
    with csv_path.open(newline="") as handle:
        table = list(csv.DictReader(handle))
    assert len(table) == len(frame) and list(table[0]) == list(frame.columns)
    returns = [float(r["return"]) for r in table if r["return"]]
    assert returns == pytest.approx(frame["return"].dropna().tolist())
    assert [r["scored"] for r in table] == [str(v) for v in frame.scored]
    parquet = pandas.read_parquet(parquet_path)
    pandas.testing.assert_frame_equal(parquet, frame, check_dtype=False)
    for path in (csv_path, parquet_path):
        assert secret.encode() not in path.read_bytes()


def test_a_column_of_mixed_kinds_becomes_text():
    rows = [make_row("random", 0, 1.0), make_row("fixed-schedule", 0, 2.0)]
    rows[0] = EpisodeRow(**{**rows[0].__dict__, "parameters": {"x": 3}})
    rows[1] = EpisodeRow(**{**rows[1].__dict__, "parameters": {"x": "smc"}})
    assert [r["param_x"] for r in export.episode_records(rows)] == ["3", "smc"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--db", "missing.sqlite"], "--db: missing.sqlite does not exist"),
        (["--scenarios", "dev-v1"], "--scenarios: no stored episodes of scenario set 'dev-v1'"),
        (["--format", "csv", "--out", "x.parquet"], "--out: expected a file name ending in .csv"),
        (["--out", "nowhere/x.csv"], "does not exist"),
    ],
)
def test_export_refuses_bad_input(faulty_store, tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    argv = ["export", *argv] if "--db" in argv else ["export", "--db", str(faulty_store), *argv]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("*.csv")) and not list(tmp_path.glob("*.parquet"))


# ---------------------------------------------------------------------------------------------------------
# a real run: the exported tables against the leaderboard command and the episodes' own rewards


@pytest.fixture(scope="module")
def played_store(tmp_path_factory) -> tuple[Path, Path]:
    """random and fixed-schedule played for real on three paper-v1 realizations (a private set file)."""
    root = tmp_path_factory.mktemp("played")
    data = PAPER.to_dict() | {"id": "mini-v1", "realizations": [r.to_dict() for r in PAPER.realizations[:3]]}
    data.pop("hash", None)
    scenarios = root / "mini-v1.json"
    scenarios.write_text(json.dumps(data))
    db = root / "played.sqlite"
    argv = ["run", "--solver", "random", "--solver", "fixed-schedule", "--scenarios", str(scenarios)]
    assert main([*argv, "--db", str(db), "--repetitions", "2", "--quiet", "--workers", "1"]) == 0
    return db, scenarios


def test_exported_episodes_match_the_leaderboard_command(played_store, tmp_path, capsys):
    db, scenarios = played_store
    out = tmp_path / "episodes.csv"
    assert main(["export", "--db", str(db), "--out", str(out), "--scenarios", "mini-v1"]) == 0
    capsys.readouterr()
    argv = [
        "leaderboard",
        "--solvers",
        "random,fixed-schedule",
        "--scenarios",
        str(scenarios),
        "--db",
        str(db),
    ]
    assert main([*argv, "--no-run", "--format", "json"]) == 0
    entries = {e["solver"]: e for e in json.loads(capsys.readouterr().out)["entries"]}
    with out.open(newline="") as handle:
        table = [r for r in csv.DictReader(handle) if r["scored"] == "True"]
    by_scenario = defaultdict(list)
    for row in table:
        by_scenario[row["solver"], row["scenario_index"]].append(float(row["return"]))
    for solver, entry in entries.items():
        means = [statistics.fmean(v) for (s, _), v in sorted(by_scenario.items()) if s == solver]
        assert len(means) == 3 and entry["scored"] == 6
        assert entry["return_mean"] == pytest.approx(statistics.fmean(means))
        leaks = [float(r["leaked"]) for r in table if r["solver"] == solver]
        assert entry["leak_fraction"] == pytest.approx(statistics.fmean(leaks))


def test_step_rows_add_up_to_their_episodes(played_store):
    db, _ = played_store
    episodes = export.load_episodes(db)
    steps = export.load_steps(db)
    totals = steps.groupby(list(export.KEY_COLUMNS)).agg(
        steps_played=("step", "size"), reward=("reward", "sum")
    )
    joined = episodes.set_index(list(export.KEY_COLUMNS)).join(totals)
    assert len(joined) == 12
    assert (joined.steps == joined.steps_played).all()
    assert joined["return"].tolist() == pytest.approx(joined.reward.tolist())
    assert set(steps.action_type) >= {"Drill", "Inject", "Stop"}
    last = steps.sort_values("step").groupby(list(export.KEY_COLUMNS)).last()
    assert last.state_trapped.tolist() == pytest.approx(joined.loc[last.index].trapped.tolist())


# ---------------------------------------------------------------------------------------------------------
# ccsbench leaderboard --out


def _leaderboard(store, *extra):
    db, scenarios = store
    argv = [
        "leaderboard",
        "--solvers",
        "random,fixed-schedule",
        "--db",
        str(db),
        "--scenarios",
        str(scenarios),
    ]
    return main([*argv, "--no-run", *extra])


def test_out_with_a_report_suffix_writes_that_one_file(played_store, tmp_path, capsys):
    html, md = tmp_path / "report.html", tmp_path / "report.md"
    assert _leaderboard(played_store, "--format", "html", "--out", str(html)) == 0
    assert _leaderboard(played_store, "--out", str(md)) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and f"wrote {html}" in captured.err
    assert html.is_file() and html.read_text().startswith("<!DOCTYPE html>")
    assert md.read_text().startswith("# ccsbench leaderboard: mini-v1")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html", "report.md"]


def test_out_naming_a_directory_writes_every_format(played_store, tmp_path, capsys):
    assert _leaderboard(played_store, "--format", "md", "--out", str(tmp_path / "report")) == 0
    assert capsys.readouterr().out.startswith("# ccsbench leaderboard")
    names = ["figures", "leaderboard.csv", "leaderboard.html", "leaderboard.json", "leaderboard.md"]
    assert sorted(p.name for p in (tmp_path / "report").iterdir()) == names
    figures = sorted(p.name for p in (tmp_path / "report" / "figures").iterdir())
    assert "return-distribution.svg" in figures and "return-distribution.pdf" in figures
    assert 'href="figures/return-distribution.svg"' in (tmp_path / "report" / "leaderboard.html").read_text()


@pytest.mark.parametrize(
    ("out", "extra", "message"),
    [
        ("report.html", ["--format", "md"], "names the 'html' format but --format is 'md'"),
        ("report.pdf", [], "expected a directory or a file name ending in .md, .json, .csv, .html, .txt"),
    ],
)
def test_out_contradictions_are_refused(played_store, tmp_path, capsys, out, extra, message):
    assert _leaderboard(played_store, "--out", str(tmp_path / out), *extra) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / out).exists()
