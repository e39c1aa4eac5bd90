"""``ccsbench run`` and ``ccsbench leaderboard``.

``ccsbench run --solver NAME[params] --scenarios SET`` evaluates solvers and stores every episode;
``ccsbench leaderboard`` first runs whatever is missing for the selected solvers (default: every installed
solver on ``paper-v1``), then ranks them and prints or writes the report (``--out report.html``: that one
file, in the format its suffix names; ``--out DIR``: every format in DIR). Both skip episodes already in
the database, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.ccs.policies import omniscient_returns
from ccsbench_core.episode import parse_secret
from ccsbench_core.plugins import Registry
from ccsbench_core.scenarios import ScenarioSet, resolve
from leaderboard import published, runner
from leaderboard.catalog import sandboxed_registry
from leaderboard.records import EpisodeRow
from leaderboard.sitehooks import check_site_hooks
from leaderboard.store import DEFAULT_DB, Store, store_files

if TYPE_CHECKING:
    from leaderboard.ranking import Ranking
    from leaderboard.report.rerun import StoreFacts

__all__ = [
    "FORMATS",
    "add_agent_limits",
    "configure_draw",
    "configure_leaderboard",
    "configure_run",
    "configure_secret",
    "evaluate",
    "rank_scenario_set",
    "run_draw",
    "run_leaderboard",
    "run_run",
    "run_secret",
]

FORMATS = ("table", "md", "html", "json", "csv")


def add_agent_limits(parser: argparse.ArgumentParser) -> None:
    """``--deadline`` and ``--memory-mb``: the limits every agent process of a run is held to."""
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
        help="memory cap of each agent: of its whole process tree (shared memory and memfd included) where "
        "control groups are available, else the address space of each of its processes",
    )
    parser.add_argument(
        "--allow-site-hooks",
        action="store_true",
        help="run solvers whose distribution installs .pth files or sitecustomize modules (their code runs "
        "at every Python start, outside the sandbox); refused by default",
    )
    parser.add_argument(
        "--setup-cpu-seconds",
        type=float,
        default=runner.SETUP_CPU_SECONDS,
        help="CPU seconds an agent's construction (plugin import and factory) may use, measured over its "
        f"process tree (default {runner.SETUP_CPU_SECONDS:g}); past it the episode is the fault cpu-budget",
    )


def _add_run_options(parser: argparse.ArgumentParser, default_scenarios: str | None) -> None:
    parser.add_argument(
        "--scenarios",
        default=default_scenarios,
        required=default_scenarios is None,
        help="registered scenario set id (paper-v1, dev-v1), a path to a private scenario-set .json file, or "
        "prior:N[@preset] (N realizations drawn from the preset's prior with the store's secret seed)",
    )
    _add_execution_options(parser)


def _add_execution_options(parser: argparse.ArgumentParser) -> None:
    """Repetitions, store, workers, agent limits and budget: the options of every command that plays."""
    parser.add_argument("--repetitions", type=int, default=1, help="episodes per solver and scenario")
    parser.add_argument(
        "--db",
        type=Path,
        default=None,
        help=f"results database (default: {DEFAULT_DB}; for a public set with a committed table, such as "
        "paper-v1, its own ccsbench-<set>.sqlite, created with the committed table's published secret so "
        "that the run reproduces that table)",
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="environment workers (default: one per core)"
    )
    parser.add_argument("--executor", choices=("local", "dask"), default="local", help="where episodes run")
    parser.add_argument(
        "--scheduler", default=None, help="Dask scheduler address (default: a local scheduler and workers)"
    )
    add_agent_limits(parser)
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
        help="solver with optional parameter overrides, e.g. 'pomcpow-sir[tree_queries=1000]' (repeatable; "
        "values separated by | sweep: 'chance-constrained[eps=0.005|0.01]' is two solvers); "
        "a budget label gives it a budget of its own: 'pomcpow-sir@tree_queries=300' or '...@cpu_seconds=2'",
    )
    _add_run_options(parser, default_scenarios=None)


def configure_leaderboard(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--solvers",
        default="all",
        help="'all' installed solvers (default) or a comma-separated list of solver strings (values "
        "separated by | sweep: 'chance-constrained[eps=0.005|0.01]'), each with an "
        "optional budget label ('pomcpow-sir@tree_queries=300', as ccsbench profile stores its budgets)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="FILE|DIR",
        help="a file name ending in .md, .json, .csv, .html or .txt (the table) writes that one report, in "
        "the format its suffix names, instead of printing it; a directory (any other name) gets every "
        "format (leaderboard.md, .json, .csv, .html) and --format is still printed",
    )
    parser.add_argument(
        "--format",
        choices=FORMATS,
        default=None,
        help="report format (default: table, or the one --out's suffix names)",
    )
    parser.add_argument(
        "--figures",
        type=Path,
        default=None,
        metavar="DIR",
        help="write every figure of the HTML report as NAME.svg and NAME.pdf into DIR, linked from the page "
        "(with --out DIR: DIR/figures, always); needs an HTML report",
    )
    parser.add_argument("--no-run", action="store_true", help="rank what is stored, run nothing")
    parser.add_argument(
        "--check",
        type=Path,
        default=None,
        metavar="FILE.md",
        help="compare the ranked table with a committed Markdown report (timings aside) and exit with "
        "status 1, printing the differences, when they differ",
    )
    parser.add_argument(
        "--fault-penalty",
        type=float,
        default=0.0,
        help="subtracted from the return of every episode a solver fault ended (default 0: a fault scores as "
        "stopping at that point)",
    )
    _add_run_options(parser, default_scenarios="paper-v1")


def _options(args: argparse.Namespace) -> runner.RunOptions:
    from ccsbench_core.agent import Budget

    budget = Budget(tree_queries=args.tree_queries, cpu_seconds=args.cpu_seconds)
    return runner.RunOptions(
        repetitions=args.repetitions,
        budget=budget.to_dict(),
        deadline_seconds=args.deadline,
        memory_mb=args.memory_mb,
        setup_cpu_seconds=args.setup_cpu_seconds,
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


def _report_left_out(left_out: dict[str, str], scenario_set: str) -> None:
    """One line naming the installed solvers a default run leaves out, and why."""
    if left_out:
        names = ", ".join(left_out)
        reasons = "; ".join(sorted(set(left_out.values())))
        print(
            f"left out of {scenario_set}: {names} ({reasons}; rank them on a constrained variant, "
            "e.g. --scenarios cpomdp-icaps23-dev-v1)",
            file=sys.stderr,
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

    # solver strings such as 'pomcpow-sir[c=10]' are text, not rich markup
    description = TextColumn("{task.description:<40}", markup=False)
    columns = (description, BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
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


def _hidden(args: argparse.Namespace) -> list[str]:
    """What the describing processes must not read either: the run's store files and scenario file."""
    paths = [
        str(p) for p in store_files(args.db if args.db is not None else published.default_db(args.scenarios))
    ]
    if args.scenarios.endswith(".json"):
        paths.append(str(Path(args.scenarios).resolve()))
    return paths


def _checked_scenarios(text: str) -> ScenarioSet | None:
    """The scenario set named by ``--scenarios``, or None for a secret draw (it needs the store's secret,
    so it is only checked here): bad input is refused before any database is created."""
    if text.startswith("prior:"):
        resolve(text, secret=bytes(32))
        return None
    return resolve(text)


def _store(args: argparse.Namespace, readonly: bool = False) -> Store:
    """The run's results store: ``--db``, or the scenario set's default store (a public set with a
    committed table gets its own, created with that table's published secret)."""
    if args.db is not None:
        return Store(args.db, readonly=readonly)
    path = published.default_db(args.scenarios)
    secret = published.published_secret(args.scenarios)
    new = not path.exists()
    store = Store(path, readonly=readonly)
    if new and secret is not None and not readonly:
        store.import_secret(secret, origin="published")
    return store


def run_run(args: argparse.Namespace) -> int:
    """``ccsbench run``."""
    options = _options(args)
    checked = _checked_scenarios(args.scenarios)
    registry = sandboxed_registry(sandbox=options.sandbox, hidden_paths=_hidden(args))
    solvers = runner.resolve_solvers(args.solver, registry)
    check_site_hooks(solvers, registry.site_hooks, args.allow_site_hooks)
    with _store(args) as store:
        scenario_set = checked or resolve(args.scenarios, secret=store.secret)
        solvers, _ = runner.playable(solvers, SpillpointPOMDP(scenario_set.config), leave_out=False)
        stored = evaluate(scenario_set, solvers, options, store, args.quiet)
        total = store.count()
        path = store.path
    print(f"stored {stored} new episode(s) in {path} ({total} in all)")
    return 0


def run_leaderboard(args: argparse.Namespace) -> int:
    """``ccsbench leaderboard``."""
    from leaderboard import report
    from leaderboard.report.rerun import store_facts

    options = _options(args)
    checked = _checked_scenarios(args.scenarios)
    if args.check is not None and not args.check.is_file():
        raise ValueError(f"--check: expected a Markdown report file, got {args.check} (no such file)")
    single = _single_report(args.out, args.format)  # bad --out is refused before anything runs
    _check_figures(args.figures, single, args.out, args.format)
    registry = sandboxed_registry(sandbox=options.sandbox, hidden_paths=_hidden(args))
    _report_broken(registry)
    every = args.solvers == "all"
    if every:  # a plugin that fails to load stays visible: its episodes become faults
        texts = sorted(registry.solvers) + sorted({b.name for b in registry.broken} - set(registry.solvers))
    else:
        texts = _split_solvers(args.solvers)
    solvers = runner.resolve_solvers(texts, registry)
    if not args.no_run:
        check_site_hooks(solvers, registry.site_hooks, args.allow_site_hooks)
    with _store(args, readonly=args.no_run) as store:
        scenario_set = checked or resolve(args.scenarios, secret=store.secret)
        solvers, left_out = runner.playable(solvers, SpillpointPOMDP(scenario_set.config), leave_out=every)
        _report_left_out(left_out, scenario_set.id)
        if not args.no_run:
            evaluate(scenario_set, solvers, options, store, args.quiet)
        rows = [r for r in store.rows(scenario_set.id) if r.key.solver in {s.text for s in solvers}]
        secret_status = store.secret_status
        selections = store.selections()
        facts = store_facts(args.db if args.db is not None else published.default_db(args.scenarios), store)
    if not rows:
        raise ValueError(f"--db: no stored episodes of {scenario_set.id} for the selected solvers")
    result = rank_scenario_set(scenario_set, rows, secret_status, args.fault_penalty, selections)
    if args.check is not None:
        differences = published.table_differences(report.render(result, rows, "md"), args.check.read_text())
        if differences:
            print("\n".join(differences), file=sys.stderr)
            print(f"the ranked table differs from {args.check} (timings aside)", file=sys.stderr)
            return 1
        print(f"the ranked table equals {args.check} (timings aside)", file=sys.stderr)
    if single is not None:
        if single == "html":
            written = report.write_html(result, rows, args.out, args.figures, store=facts)
        else:
            written = [report.write_one(result, rows, args.out, single)]
        print(f"wrote {_listing(written)}", file=sys.stderr)
        return 0
    if args.out is not None:
        written = report.write_all(result, rows, args.out, store=facts)
        print(f"wrote {_listing(written)}", file=sys.stderr)
    fmt = args.format or "table"
    if fmt == "table":
        report.print_table(result)
    elif fmt == "html" and args.out is None and args.figures is not None:
        print(_html_with_figures(result, rows, args.figures, facts), end="")
    else:
        print(report.render(result, rows, fmt, store=facts))
    return 0


def _listing(paths: Sequence[Path]) -> str:
    """The written paths, the figures counted by directory (a report writes a dozen of them)."""
    figures = [p for p in paths if p.suffix in (".svg", ".pdf")]
    listed = [str(p) for p in paths if p not in figures]
    if figures:
        listed.append(f"{len(figures)} figure files in {figures[0].parent}")
    return ", ".join(listed)


def _check_figures(figures: Path | None, single: str | None, out: Path | None, fmt: str | None) -> None:
    """``--figures`` needs an HTML report to belong to, and a directory to write into."""
    if figures is None:
        return
    html = single == "html" if single is not None else out is not None or fmt == "html"
    if not html:
        raise ValueError(
            f"--figures: the figures belong to the HTML report: give --format html, --out FILE.html or "
            f"--out DIR (got {'--out ' + str(out) if out is not None else '--format ' + str(fmt or 'table')})"
        )
    if figures.exists() and not figures.is_dir():
        raise ValueError(f"--figures: expected a directory, got the file {figures}")
    if out is not None and single is None:
        raise ValueError(f"--figures: --out {out} is a directory: its figures go to {out}/figures")


def _html_with_figures(result: Ranking, rows: Sequence[EpisodeRow], figures: Path, facts: StoreFacts) -> str:
    """The HTML report for stdout, its figures written into ``figures`` (linked relative to the current
    directory)."""
    from leaderboard.report import charts
    from leaderboard.report.figures import report_figures, write_figures
    from leaderboard.report.html import to_html

    sections = report_figures(result, rows, charts.available())
    page = to_html(result, rows, sections=sections, figures_href=str(figures), store=facts)
    written = write_figures(sections, figures)
    print(f"wrote {_listing(written) or 'no figures'}", file=sys.stderr)
    return page


def rank_scenario_set(
    scenario_set: ScenarioSet,
    rows: Sequence[EpisodeRow],
    secret_status: str,
    fault_penalty: float = 0.0,
    selections: Sequence[dict[str, Any]] = (),
) -> Ranking:
    """The leaderboard's ranking of the ``rows`` of ``scenario_set`` (its hash), with the omniscient
    return of each scenario as the ceiling and the notes of the store's selection trails
    (``selections``, :meth:`Store.selections`), as ``ccsbench leaderboard`` reports it."""
    from leaderboard import ranking
    from leaderboard.ranking.in_sample import selection_notes

    pomdp = SpillpointPOMDP(scenario_set.config)
    return ranking.rank(
        rows,
        bounds=omniscient_returns(pomdp, scenario_set.realizations),
        scenario_set=scenario_set.id,
        scenario_set_hash=scenario_set.hash,
        fault_penalty=fault_penalty,
        public_set=scenario_set.public,
        secret_status=secret_status,
        notes=selection_notes(selections, scenario_set.hash),
    )


def _single_report(out: Path | None, fmt: str | None) -> str | None:
    """The format of the one file ``--out`` names (None: no --out, or a directory of every format).

    A name with a report suffix (``report.FILE_SUFFIXES``) that is not an existing directory is one file;
    ``--format``, if given, must agree with its suffix. Any other name is a directory."""
    from leaderboard.report import FILE_SUFFIXES

    if out is None or out.is_dir() or not out.suffix:
        return None
    named = FILE_SUFFIXES.get(out.suffix.lower())
    if named is None:
        accepted = ", ".join(FILE_SUFFIXES)
        raise ValueError(f"--out: expected a directory or a file name ending in {accepted}, got {out}")
    if fmt is not None and fmt != named:
        raise ValueError(f"--out: {out} names the {named!r} format but --format is {fmt!r}")
    if not out.resolve().parent.is_dir():
        raise ValueError(f"--out: the directory {out.resolve().parent} does not exist")
    return named


def configure_secret(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", type=Path, default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})"
    )
    parser.add_argument(
        "--set",
        metavar="HEX",
        default=None,
        help="use this (published) secret for a new database, to reproduce a published store bit for bit",
    )
    parser.add_argument(
        "--seed-scheme",
        choices=("common", "per-solver"),
        default="common",
        help="with --set: the seed scheme of the published store (its meta 'seed_scheme'; default common, "
        "that of every store written before ccsbench recorded it, including the committed tables)",
    )


def run_secret(args: argparse.Namespace) -> int:
    """``ccsbench secret``: reveal a store's secret (the store records that), or import one into a new one."""
    if args.set is not None:
        secret = parse_secret(args.set)
        with Store(args.db) as store:
            store.import_secret(secret, seed_scheme=args.seed_scheme)
        print(
            f"{args.db}: secret imported; runs on it reproduce the store that published it", file=sys.stderr
        )
        return 0
    if not Path(args.db).exists():
        raise ValueError(f"--db: {args.db} does not exist")
    with Store(args.db) as store:
        print(store.reveal_secret())
        print(
            f"{args.db}: seed scheme {store.seed_scheme} (reproduce with --set HEX --seed-scheme "
            f"{store.seed_scheme})",
            file=sys.stderr,
        )
    print(
        f"{args.db}: secret revealed (the store records it): whoever knows it can compute the noise of every "
        "episode and the realizations of its prior draws; reports of this store say so from now on",
        file=sys.stderr,
    )
    return 0


def configure_draw(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--db", type=Path, default=DEFAULT_DB, help=f"results database (default {DEFAULT_DB})"
    )
    parser.add_argument("--scenarios", required=True, help="a secret draw, prior:N[@preset]")
    parser.add_argument("--out", type=Path, required=True, help="the scenario-set JSON file to write")


def run_draw(args: argparse.Namespace) -> int:
    """``ccsbench draw``: export the realizations of a store's secret draw (reveals them)."""
    import json

    if not args.scenarios.startswith("prior:"):
        raise ValueError(f"--scenarios: expected a secret draw prior:N[@preset], got {args.scenarios!r}")
    if not Path(args.db).exists():
        raise ValueError(f"--db: {args.db} does not exist")
    with Store(args.db, readonly=True) as store:
        scenario_set = resolve(args.scenarios, secret=store.secret)
    args.out.write_text(json.dumps(scenario_set.to_dict(), indent=1) + "\n")
    print(f"wrote {len(scenario_set)} realizations of {scenario_set.id} to {args.out}", file=sys.stderr)
    return 0
