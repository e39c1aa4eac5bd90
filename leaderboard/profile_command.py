"""``ccsbench profile``: a solver's quality as a function of its planning budget.

``ccsbench profile --solver NAME[params] --scenarios SET --budgets 100,300,1000`` plays the solver once
per budget on the scenario set, each budget as its own leaderboard entry ``NAME[params]@tree_queries=B``
(or ``@cpu_seconds=S`` with ``--budget-kind cpu-seconds``; ``leaderboard.runner.split_budget_label``), so
the store keeps every budget's episodes apart with the budget in their provenance, a rerun resumes, and
``ccsbench leaderboard --solvers 'NAME@tree_queries=100,NAME@tree_queries=1000'`` ranks the budgets
against each other or against any other solver. It then prints the profile
(:mod:`leaderboard.ranking.budget_statistics`) and with ``--out DIR`` writes it as Markdown, CSV, JSON, a PNG
plot and an HTML page.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ccsbench_core.ccs import config_hash
from ccsbench_core.scenarios import resolve
from leaderboard import runner
from leaderboard.catalog import sandboxed_registry
from leaderboard.commands import _checked_scenarios, add_agent_limits, evaluate
from leaderboard.sitehooks import check_site_hooks
from leaderboard.store import DEFAULT_DB, Store

__all__ = ["BUDGET_KINDS", "add_arguments", "entry_labels", "main", "parse_budgets"]

#: ``--budget-kind`` -> the budget limit it varies.
BUDGET_KINDS = {"tree-queries": "tree_queries", "cpu-seconds": "cpu_seconds"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``ccsbench profile``."""
    parser.add_argument(
        "--solver",
        required=True,
        metavar="NAME[params]",
        help="the solver string to profile, e.g. 'pomcpow-sir' or 'pomcpow-sir[c=10]' (no budget label)",
    )
    parser.add_argument(
        "--scenarios",
        required=True,
        help="registered scenario set id (paper-v1, dev-v1), a private scenario-set .json file, or "
        "prior:N[@preset]",
    )
    parser.add_argument(
        "--budgets",
        required=True,
        help="comma-separated budgets per decision, e.g. 100,300,1000,3000,10000 (integers for tree queries, "
        "seconds for CPU)",
    )
    parser.add_argument(
        "--budget-kind",
        choices=tuple(BUDGET_KINDS),
        default="tree-queries",
        help="what the budgets bound: tree queries per decision (default) or CPU seconds per decision (the "
        "solver's own tree-query setting still ends a search: raise it in --solver for the CPU to bind)",
    )
    parser.add_argument(
        "--db", type=Path, default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="environment workers (default: one per core)"
    )
    parser.add_argument("--repetitions", type=int, default=1, help="episodes per budget and scenario")
    add_agent_limits(parser)
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="write profile.md, profile.csv, profile.json, profile.png and profile.html into DIR",
    )
    parser.add_argument("--no-run", action="store_true", help="report what is stored, run nothing")
    parser.add_argument(
        "--plain", action="store_true", help="print the table as Markdown instead of with rich"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_budgets(text: str, kind: str) -> list[int | float]:
    """The budgets of ``--budgets`` in increasing order: integers >= 1 for ``tree_queries``, finite numbers
    > 0 for ``cpu_seconds``; duplicates and anything else are a ValueError."""
    if kind not in BUDGET_KINDS.values():
        raise ValueError(f"kind: expected one of {', '.join(BUDGET_KINDS.values())}, got {kind!r}")
    budgets: list[int | float] = []
    for item in (part.strip() for part in text.split(",")):
        try:
            value: int | float = int(item) if kind == "tree_queries" else float(item)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0 and (kind == "cpu_seconds" or value >= 1)):
            accepted = "integers >= 1" if kind == "tree_queries" else "finite numbers of seconds > 0"
            raise ValueError(f"--budgets: expected comma-separated {accepted}, got {item!r} in {text!r}")
        budgets.append(value)
    if len(set(budgets)) != len(budgets):
        raise ValueError(f"--budgets: a budget is given twice in {text!r}")
    return sorted(budgets)


def entry_labels(solver: str, kind: str, budgets: list[int | float]) -> dict[int | float, str]:
    """Budget -> the solver string of its leaderboard entry, ``solver@kind=budget`` (canonical)."""
    _, label = runner.split_budget_label(solver)
    if label is not None:
        raise ValueError(f"--solver: {solver!r} carries a budget label; give the budgets with --budgets")
    return {budget: f"{solver}{runner.format_budget_label({kind: budget})}" for budget in budgets}


def _options(args: argparse.Namespace) -> runner.RunOptions:
    return runner.RunOptions(
        repetitions=args.repetitions,
        deadline_seconds=args.deadline,
        memory_mb=args.memory_mb,
        setup_cpu_seconds=args.setup_cpu_seconds,
        workers=args.workers,
        hidden_paths=(str(Path(args.scenarios).resolve()),) if args.scenarios.endswith(".json") else (),
    )


def main(args: argparse.Namespace) -> int:
    """``ccsbench profile``."""
    from leaderboard.ranking.budget_statistics import budget_profile
    from leaderboard.report import budget_reports as report

    kind = BUDGET_KINDS[args.budget_kind]
    budgets = parse_budgets(args.budgets, kind)
    options = _options(args)
    checked = _checked_scenarios(args.scenarios)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out: expected a directory, got the file {args.out}")
    labels = entry_labels(args.solver, kind, budgets)
    registry = sandboxed_registry(sandbox=options.sandbox)
    solvers = runner.resolve_solvers(list(labels.values()), registry)
    check_site_hooks(solvers, registry.site_hooks, args.allow_site_hooks)
    # the canonical entry names (the solver string's overrides sorted, as the store keys them)
    labels = {budget: solver.text for budget, solver in zip(budgets, solvers, strict=True)}
    with Store(args.db, readonly=args.no_run) as store:
        scenario_set = checked or resolve(args.scenarios, secret=store.secret)
        if not args.no_run:
            evaluate(scenario_set, solvers, options, store, args.quiet)
        rows = store.rows(scenario_set.id)
    profile = budget_profile(
        rows,
        runner.split_budget_label(solvers[0].text)[0],
        kind,
        labels,
        scenario_set_hash=scenario_set.hash,
        config_hash=config_hash(scenario_set.config),
    )
    if args.plain:
        print(report.to_markdown(profile))
    else:
        report.print_table(profile)
    if args.out is not None:
        written = report.write_all(profile, args.out)
        print(f"wrote {', '.join(str(p) for p in written)}", file=sys.stderr)
    return 0
