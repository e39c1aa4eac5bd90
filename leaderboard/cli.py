"""``ccsbench run`` and ``ccsbench leaderboard``.

``ccsbench run --solver NAME[params] --scenarios SET`` evaluates solvers and stores every episode;
``ccsbench leaderboard`` first runs whatever is missing for the selected solvers (default: every installed
solver on ``paper-v1``), then ranks them and prints or writes the report. Both skip episodes already in the
database, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from ccsbench_core.plugins import Registry, discover
from leaderboard import runner
from leaderboard.records import EpisodeRow
from leaderboard.scenarios import ScenarioSet, resolve
from leaderboard.store import DEFAULT_DB, Store

FORMATS = ("table", "md", "html", "json", "csv")


def _add_run_options(parser: argparse.ArgumentParser, default_scenarios: str | None) -> None:
    parser.add_argument(
        "--scenarios",
        default=default_scenarios,
        required=default_scenarios is None,
        help="registered scenario set id (paper-v1, dev-v1) or a path to a scenario-set .json file",
    )
    parser.add_argument("--repetitions", type=int, default=1, help="episodes per solver and scenario")
    parser.add_argument(
        "--db", type=Path, default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="environment workers (default: one per core)"
    )
    parser.add_argument("--executor", choices=("local", "dask"), default="local", help="where episodes run")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address (default: a LocalCluster)")
    parser.add_argument(
        "--deadline",
        type=float,
        default=runner.DEFAULT_DEADLINE_SECONDS,
        help="per-decision deadline in seconds; a slower agent is killed and the episode recorded as a fault",
    )
    parser.add_argument(
        "--memory-mb",
        type=int,
        default=runner.DEFAULT_MEMORY_MB,
        help="address-space cap of each agent process",
    )
    parser.add_argument(
        "--tree-queries", type=int, default=None, help="planning budget: tree queries per decision"
    )
    parser.add_argument(
        "--cpu-seconds", type=float, default=None, help="planning budget: CPU seconds per decision"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def configure_run(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--solver",
        action="append",
        required=True,
        metavar="NAME[params]",
        help="solver with optional parameter overrides, e.g. 'pomcpow-sir[tree_queries=1000]' (repeatable)",
    )
    _add_run_options(parser, default_scenarios=None)


def configure_leaderboard(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--solvers",
        default="all",
        help="'all' installed solvers (default) or a comma-separated list of solver strings",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="write every report format into this directory"
    )
    parser.add_argument("--format", choices=FORMATS, default="table", help="report printed to stdout")
    parser.add_argument("--no-run", action="store_true", help="rank what is stored, run nothing")
    _add_run_options(parser, default_scenarios="paper-v1")


def _options(args: argparse.Namespace) -> runner.RunOptions:
    from ccsbench_core.agent import Budget

    budget = Budget(tree_queries=args.tree_queries, cpu_seconds=args.cpu_seconds)
    return runner.RunOptions(
        repetitions=args.repetitions,
        budget={k: v for k, v in vars(budget).items() if v is not None},
        deadline_seconds=args.deadline,
        memory_mb=args.memory_mb,
        workers=args.workers,
        executor=args.executor,
        scheduler=args.scheduler,
        hidden_paths=(str(Path(args.scenarios).resolve()),) if args.scenarios.endswith(".json") else (),
    )


def _split_solvers(text: str) -> list[str]:
    """Split 'a,b[x=1,y=2],c' at the commas outside brackets."""
    parts, depth, current = [], 0, ""
    for char in text:
        depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "," and depth == 0:
            parts.append(current.strip())
            current = ""
        else:
            current += char
    parts.append(current.strip())
    if any(not p for p in parts):
        raise ValueError(f"--solvers: empty solver name in {text!r}")
    return parts


def _report_broken(registry: Registry) -> None:
    for broken in registry.broken:
        print(
            f"warning: plugin {broken.describe() if hasattr(broken, 'describe') else broken}", file=sys.stderr
        )


def evaluate(
    scenario_set: ScenarioSet,
    solvers: Sequence[runner.SolverRun],
    options: runner.RunOptions,
    store: Store,
    quiet: bool,
) -> int:
    """Run the missing episodes with a progress bar; returns how many were stored."""
    tasks = runner.plan(scenario_set, solvers, options, store)
    if not tasks:
        if not quiet:
            print(
                f"all {len(solvers)} solver(s) x {len(scenario_set)} scenario(s) already stored",
                file=sys.stderr,
            )
        return 0
    if quiet:
        return runner.execute(tasks, options, store)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    columns = (TextColumn("{task.description:<40}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True)) as progress:
        overall = progress.add_task(f"{scenario_set.id}: all episodes", total=len(tasks))
        per_solver = {
            s.text: progress.add_task(s.text, total=sum(t.key.solver == s.text for t in tasks))
            for s in solvers
        }

        def advance(row: EpisodeRow) -> None:
            progress.advance(overall)
            progress.advance(per_solver[row.key.solver])

        return runner.execute(tasks, options, store, on_row=advance)


def run_run(args: argparse.Namespace) -> int:
    """``ccsbench run``."""
    options = _options(args)
    scenario_set = resolve(args.scenarios)
    registry = discover()
    solvers = runner.resolve_solvers(args.solver, registry)
    with Store(args.db) as store:
        stored = evaluate(scenario_set, solvers, options, store, args.quiet)
        total = store.count()
    print(f"stored {stored} new episode(s) in {args.db} ({total} in all)")
    return 0


def run_leaderboard(args: argparse.Namespace) -> int:
    """``ccsbench leaderboard``."""
    from leaderboard import ranking, report

    options = _options(args)
    scenario_set = resolve(args.scenarios)
    registry = discover()
    _report_broken(registry)
    if args.solvers == "all":  # a plugin that fails to load stays visible: its episodes become faults
        texts = sorted(registry.solvers) + sorted({b.name for b in registry.broken} - set(registry.solvers))
    else:
        texts = _split_solvers(args.solvers)
    solvers = runner.resolve_solvers(texts, registry)
    with Store(args.db, readonly=args.no_run) as store:
        if not args.no_run:
            evaluate(scenario_set, solvers, options, store, args.quiet)
        rows = [r for r in store.rows(scenario_set.id) if r.key.solver in {s.text for s in solvers}]
    if not rows:
        raise ValueError(f"--db: no stored episodes of {scenario_set.id} for the selected solvers")
    result = ranking.rank(rows, scenario_set=scenario_set.id, scenario_set_hash=scenario_set.hash)
    if args.out is not None:
        written = report.write_all(result, rows, args.out)
        print(f"wrote {', '.join(str(p) for p in written)}", file=sys.stderr)
    if args.format == "table":
        report.print_table(result)
    else:
        print(report.render(result, rows, args.format))
    return 0
