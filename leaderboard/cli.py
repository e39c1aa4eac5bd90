"""The ``ccsbench`` command line: a small table of subcommands, each loaded only when it runs.

Adding a subcommand: append a :class:`Subcommand` to ``BUILTIN_SUBCOMMANDS`` (or call
:func:`register_subcommand` before :func:`main`). ``configure`` adds the subcommand's arguments to
its ``argparse`` parser and ``run(args) -> int`` executes it; both may be given as
``"module:function"`` strings, imported only when that subcommand is used, so ``ccsbench --help``
stays fast and one broken module cannot break the others. A ``ValueError`` raised by ``run`` is
bad input: its message is printed and the exit code is 2, like argparse's own errors.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ccsbench_core import __version__
from ccsbench_core.plugins import Registry, parse_solver
from ccsbench_core.tables import plain_table

__all__ = [
    "APP_DEPENDENCIES",
    "BUILTIN_SUBCOMMANDS",
    "EXIT_USAGE",
    "Configure",
    "Run",
    "Subcommand",
    "build_parser",
    "installed_solvers",
    "main",
    "register_subcommand",
    "solver_rows",
    "subcommands",
]

Configure = Callable[[argparse.ArgumentParser], None]
Run = Callable[[argparse.Namespace], int]

#: Exit status for bad command-line input (argparse's convention).
EXIT_USAGE = 2


@dataclass(frozen=True)
class Subcommand:
    """One ``ccsbench <name>`` subcommand; callables or lazy ``"module:function"`` references."""

    name: str
    help: str
    run: Run | str
    configure: Configure | str | None = None


def _load(ref: Callable[..., Any] | str) -> Callable[..., Any]:
    """The callable itself, or the object named by ``"module:function"``."""
    if callable(ref):
        return ref
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


_SUBCOMMANDS: dict[str, Subcommand] = {}


def register_subcommand(subcommand: Subcommand) -> None:
    """Add ``subcommand`` to the table; a name can be registered once."""
    if subcommand.name in _SUBCOMMANDS:
        raise ValueError(f"subcommand: {subcommand.name!r} is already registered")
    _SUBCOMMANDS[subcommand.name] = subcommand


def subcommands() -> dict[str, Subcommand]:
    """The registered subcommands by name."""
    return dict(_SUBCOMMANDS)


# ---------------------------------------------------------------------------------- solvers


def _configure_solvers(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "solver",
        nargs="?",
        help="show one solver's parameters, e.g. 'pomcpow-sir' or 'pomcpow-sir[tree_queries=1000]'",
    )
    fmt = parser.add_mutually_exclusive_group()
    fmt.add_argument("--plain", action="store_true", help="plain text even if rich is installed")
    fmt.add_argument("--json", action="store_true", help="machine-readable JSON")
    parser.add_argument("-v", "--verbose", action="store_true", help="show tracebacks of broken plugins")


def solver_rows(registry: Registry) -> list[dict[str, str]]:
    """One row per offered solver and per broken plugin: name, version, distribution, status."""
    duplicated = {d.name: d for d in registry.duplicates}
    hooks = getattr(registry, "site_hooks", {})
    rows = []
    for entry in registry.entries:
        dup = duplicated.get(entry.name)
        status = f"duplicate: {dup.describe()}" if dup else "ok"
        if entry.distribution in hooks:
            status += (
                f"; site hooks: {', '.join(hooks[entry.distribution])} (code run outside the sandbox, at "
                "every Python start or where that package is imported: run and leaderboard refuse it "
                "without --allow-site-hooks)"
            )
        rows.append(
            {
                "name": entry.qualified_name if dup else entry.name,
                "version": entry.spec.version,
                "distribution": _dist(entry.distribution, entry.distribution_version),
                "status": status,
            }
        )
    for broken in registry.broken:
        rows.append(
            {
                "name": broken.name,
                "version": "-",
                "distribution": _dist(broken.distribution, broken.distribution_version),
                "status": f"broken: {broken.error}",
            }
        )
    return rows


def _dist(name: str | None, version: str | None) -> str:
    if name is None:
        return "-"
    return f"{name} {version}" if version else name


def installed_solvers() -> Registry:
    """The installed solvers, described by each plugin from inside the agent sandbox (no plugin is
    imported in this process)."""
    from leaderboard.catalog import sandboxed_registry

    return sandboxed_registry()


def _run_solvers(args: argparse.Namespace) -> int:
    registry = installed_solvers()
    if args.solver:
        return _show_solver(registry, args)
    rows = solver_rows(registry)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    columns = ("name", "version", "distribution", "status")
    _print_table(columns, [[r[c] for c in columns] for r in rows], args.plain, "ccsbench solvers")
    if not rows:
        print("no solvers installed (plugins register in the entry-point group 'ccsbench')")
    if args.verbose:
        for broken in registry.broken:
            print(f"\n{broken.name} ({broken.value}):\n{broken.traceback}", end="")
    return 0


def _show_solver(registry: Registry, args: argparse.Namespace) -> int:
    """Details of one solver, with overrides of the solver string resolved (or rejected)."""
    name, overrides = parse_solver(args.solver)
    entry = registry.get(name)
    spec = entry.spec
    resolved = spec.resolve(overrides)
    if args.json:
        params = {
            n: {"type": p.kind.__name__, "default": p.default, "value": resolved[n], "doc": p.doc}
            for n, p in spec.parameters.items()
        }
        info = {"name": spec.name, "version": spec.version, "description": spec.description}
        info |= {"distribution": _dist(entry.distribution, entry.distribution_version)}
        print(json.dumps(info | {"parameters": params}, indent=2))
        return 0
    dist = _dist(entry.distribution, entry.distribution_version)
    print(f"{spec.name} {spec.version} ({dist}): {spec.description}")
    rows = [[n, p.kind.__name__, repr(resolved[n]), _accepted(p), p.doc] for n, p in spec.parameters.items()]
    columns = ("parameter", "type", "value", "accepted", "meaning")
    _print_table(columns, rows, args.plain, None)
    return 0


def _accepted(param: Any) -> str:
    if param.choices is not None:
        return "one of " + ", ".join(repr(c) for c in param.choices)
    if param.low is None and param.high is None:
        return "any"
    low = "-inf" if param.low is None else f"{param.low:g}"
    high = "inf" if param.high is None else f"{param.high:g}"
    return f"[{low}, {high}]"


def _print_table(
    columns: Sequence[str], rows: Sequence[Sequence[str]], plain: bool, title: str | None
) -> None:
    """A table with rich when it is installed (and not ``plain``), else fixed-width text."""
    if not plain:
        try:
            from rich.console import Console
            from rich.table import Table
        except ImportError:
            plain = True
    if plain:
        print(plain_table(columns, rows))
        return
    table = Table(title=title)
    for column in columns:
        table.add_column(column, overflow="fold")
    for row in rows:
        table.add_row(*row)
    Console().print(table)


# ------------------------------------------------------------------------------------- main

BUILTIN_SUBCOMMANDS: tuple[Subcommand, ...] = (
    Subcommand(
        "solvers",
        "list installed solver plugins (name, version, distribution, status)",
        run=_run_solvers,
        configure=_configure_solvers,
    ),
    Subcommand(
        "demo",
        "play one episode of a simple policy on a paper realization",
        run="leaderboard.demo:main",
        configure="leaderboard.demo:add_arguments",
    ),
    Subcommand(
        "run",
        "evaluate solvers on a scenario set and store every episode",
        run="leaderboard.commands:run_run",
        configure="leaderboard.commands:configure_run",
    ),
    Subcommand(
        "leaderboard",
        "run what is missing, then rank every installed solver (default: paper-v1)",
        run="leaderboard.commands:run_leaderboard",
        configure="leaderboard.commands:configure_leaderboard",
    ),
    Subcommand(
        "tune",
        "select a solver configuration on a development set, then play it once on a held-out secret draw",
        run="leaderboard.tune:run_tune",
        configure="leaderboard.tune:configure_tune",
    ),
    Subcommand(
        "profile",
        "play one solver at several planning budgets: return, leak and trap efficiency against budget",
        run="leaderboard.profile_command:main",
        configure="leaderboard.profile_command:add_arguments",
    ),
    Subcommand(
        "export",
        "write a results database as tables (CSV or Parquet): one row per episode, optionally per step",
        run="leaderboard.export:main",
        configure="leaderboard.export:add_arguments",
    ),
    Subcommand(
        "compare",
        "compare two solvers of a store, or one solver in two stores, episode by episode on common noise",
        run="leaderboard.compare:main",
        configure="leaderboard.compare:add_arguments",
    ),
    Subcommand(
        "publish",
        "write a store as a bundle to check: its rows, a manifest of digests and code, the leaderboard pages",
        run="leaderboard.publish:main",
        configure="leaderboard.publish:add_arguments",
    ),
    Subcommand(
        "verify",
        "check a published bundle: digests, installed code, tables, seeds, and replays of sampled episodes",
        run="leaderboard.verify:main",
        configure="leaderboard.verify:add_arguments",
    ),
    Subcommand(
        "merge",
        "copy the episodes of results stores with one secret into a target store (checked, one transaction)",
        run="leaderboard.merge:main",
        configure="leaderboard.merge:add_arguments",
    ),
    Subcommand(
        "inspect",
        "look inside one decision of a stored episode: its search tree, root actions, belief and reservoir",
        run="leaderboard.inspector:main",
        configure="leaderboard.inspector:add_arguments",
    ),
    Subcommand(
        "secret",
        "reveal a results database's seed secret, or import a published one into a new database",
        run="leaderboard.commands:run_secret",
        configure="leaderboard.commands:configure_secret",
    ),
    Subcommand(
        "draw",
        "export the realizations of a database's secret prior draw (prior:N[@preset]) as a scenario file",
        run="leaderboard.commands:run_draw",
        configure="leaderboard.commands:configure_draw",
    ),
    Subcommand(
        "render",
        "play one leaderboard episode in-process and draw it (PNG frames or a GIF, curves, beliefs)",
        run="leaderboard.render:main",
        configure="leaderboard.render:add_arguments",
    ),
    Subcommand(
        "new-solver",
        "write a pip-installable solver plugin skeleton (agent, entry point, conformance tests)",
        run="leaderboard.newsolver:main",
        configure="leaderboard.newsolver:add_arguments",
    ),
    Subcommand(
        "check-physics",
        "run the physics kit's hypothesis properties on the built-in spillpoint physics",
        run="ccsbench_core.physics_kit.cli:main",
        configure="ccsbench_core.physics_kit.cli:add_arguments",
    ),
)
for _sub in BUILTIN_SUBCOMMANDS:
    register_subcommand(_sub)


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the ``selected`` subcommand's arguments are configured (and imported)."""
    parser = argparse.ArgumentParser(
        prog="ccsbench",
        description="Benchmark for planning under uncertainty in geological CO2 storage.",
    )
    parser.add_argument("--version", action="version", version=f"ccsbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, command in _SUBCOMMANDS.items():
        child = sub.add_parser(name, help=command.help, description=command.help)
        if name == selected and command.configure is not None:
            _load(command.configure)(child)
    return parser


def _selected(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv``: its first token that does not start with '-'."""
    for token in argv:
        if not token.startswith("-"):
            return token if token in _SUBCOMMANDS else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ccsbench``; returns the exit status (2 for bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    selected = _selected(argv)
    try:
        parser = build_parser(selected)
    except ImportError as exc:
        return _unavailable(selected, exc)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits on --help (0) and on bad input (2)
        return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return int(_load(_SUBCOMMANDS[args.command].run)(args))
    except ValueError as exc:
        print(f"ccsbench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ImportError as exc:
        if getattr(exc, "name", None) not in APP_DEPENDENCIES:
            raise
        return _unavailable(args.command, exc)


#: What the application needs beyond the core (the 'app' extra).
APP_DEPENDENCIES = ("rich", "matplotlib")


def _unavailable(command: str | None, exc: ImportError) -> int:
    hint = " (the ccsbench application needs its extra: pip install 'ccsbench[app]')"
    missing = getattr(exc, "name", None) in APP_DEPENDENCIES
    print(f"ccsbench {command}: unavailable: {exc}{hint if missing else ''}", file=sys.stderr)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
