"""The ``ccsbench`` command lines that reproduce a ranked table, built from what its store records.

Each stored row records its solver string (with its parameter overrides and any budget label), the
planning budget it was played with, its scenario set (id and content hash), the POMDP configuration hash,
its repetition, the versions of ccsbench and of the solver, and seeds derived from the store's secret
with the store's seed scheme. :func:`rerun_commands` turns them into a shell script:

* the store: a public set whose committed table was made with a published secret (``paper-v1``) reuses
  its default store, which every new copy creates with that secret; any other store's episodes are
  reproduced by importing its secret into a new store (``ccsbench secret --set HEX --seed-scheme S``),
  the secret itself never written into the report (``ccsbench secret --db STORE`` reveals it, and the store
  records that it was revealed);
* the runs: one ``ccsbench leaderboard`` when every solver was played with one budget and as many
  repetitions, else a ``ccsbench run`` per group of solvers that share them and a ``ccsbench leaderboard
  --no-run`` that ranks them together;
* the fault penalty of the ranking, and comments with the versions and hashes the rows record.

The agents' limits (``--deadline``, ``--memory-mb``, ``--setup-cpu-seconds``) are not recorded with the
rows: the commands use the defaults, and say so.
"""

from __future__ import annotations

import re
import shlex
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from leaderboard.ranking import Ranking
from leaderboard.records import EpisodeRow

if TYPE_CHECKING:
    from leaderboard.store import Store

__all__ = ["RERUN_DB", "StoreFacts", "rerun_commands", "scenarios_argument", "store_facts"]

#: The new store the commands play into when the original store's secret must be imported.
RERUN_DB = "rerun.sqlite"
_PRIOR_ID = re.compile(r"^prior-(.+)-n([0-9]+)-v1$")
_BUDGET_OPTIONS = {"tree_queries": "--tree-queries", "cpu_seconds": "--cpu-seconds"}


@dataclass(frozen=True)
class StoreFacts:
    """What the results store records beyond its rows: its file (as the commands name it), how its secret
    came about (``generated``, ``imported`` or ``published``) and its seed scheme (None: not known)."""

    path: str
    secret_origin: str = "generated"
    seed_scheme: str | None = None


def scenarios_argument(scenario_set: str) -> tuple[str, str | None]:
    """The ``--scenarios`` value that names ``scenario_set`` again, with a note when it cannot be exact: a
    registered set by its id, a secret draw ``prior-<preset>-n<N>-v1`` as ``prior:N[@preset]``, a private
    file set by a placeholder path."""
    from ccsbench_core.scenarios import registered

    if scenario_set in registered():
        return scenario_set, None
    match = _PRIOR_ID.match(scenario_set)
    if match is not None:
        preset, n = match.groups()
        return (f"prior:{n}" if preset == "paper" else f"prior:{n}@{preset}"), None
    return f"{scenario_set}.json", f"the private scenario file of {scenario_set}: give its path"


def _published_default(scenarios: str, facts: StoreFacts) -> bool:
    """True when a new default store of ``scenarios`` has the same secret as the ranked store."""
    from leaderboard.published import published_secret

    return facts.secret_origin == "published" and published_secret(scenarios) is not None


def _run_budget(solver: str, rows: Sequence[EpisodeRow]) -> tuple[tuple[str, Any], ...]:
    """The run's budget options of ``solver`` (none when its string carries a budget label: the label
    sets it), the most frequent among its rows."""
    from leaderboard.runner import split_budget_label

    if split_budget_label(solver)[1]:
        return ()
    counts = Counter(tuple(sorted(r.budget.items())) for r in rows if r.budget is not None)
    budget = counts.most_common(1)[0][0] if counts else ()
    return tuple((limit, value) for limit, value in budget if limit in _BUDGET_OPTIONS and value is not None)


def _budget_flags(budget: Iterable[tuple[str, Any]]) -> list[str]:
    """The options of a run budget; a count stays an integer (``--tree-queries 1000000``, never 1e+06)."""
    return [
        f"{_BUDGET_OPTIONS[limit]} {value if isinstance(value, int) else f'{value:g}'}"
        for limit, value in budget
    ]


def _groups(ranking: Ranking, rows: Sequence[EpisodeRow]) -> dict[tuple[Any, int], list[str]]:
    """Solver strings (in rank order) by their (run budget, repetitions)."""
    by_solver: dict[str, list[EpisodeRow]] = {}
    for row in rows:
        by_solver.setdefault(row.key.solver, []).append(row)
    groups: dict[tuple[Any, int], list[str]] = {}
    for entry in ranking.entries:
        played = by_solver.get(entry.solver, [])
        repetitions = 1 + max((r.key.repetition for r in played), default=0)
        groups.setdefault((_run_budget(entry.solver, played), repetitions), []).append(entry.solver)
    return groups


def _provenance(ranking: Ranking, rows: Sequence[EpisodeRow]) -> list[str]:
    versions = sorted({r.ccsbench_version for r in rows})
    solvers = sorted({(r.solver_name, r.solver_version, r.distribution) for r in rows})
    return [
        f"# scenario set {ranking.scenario_set} (content hash {ranking.scenario_set_hash[:12]}), POMDP "
        f"config hash {ranking.config_hash[:12]}: {ranking.n_rows} episodes",
        f"# played with ccsbench {', '.join(versions) or 'unknown'}; solvers "
        + ", ".join(f"{name} {version} ({dist})" for name, version, dist in solvers),
        "# --deadline, --memory-mb and --setup-cpu-seconds are not recorded with the rows: the commands use "
        "the defaults (give the original run's values if they differed)",
    ]


def _secret_lines(facts: StoreFacts) -> list[str]:
    scheme = facts.seed_scheme
    return [
        f"# the seeds derive from the secret of {facts.path} (this prints it, and the store records that it "
        "was revealed)",
        f"SECRET=$(ccsbench secret --db {shlex.quote(facts.path)})",
        f'ccsbench secret --db {RERUN_DB} --set "$SECRET"'
        + (f" --seed-scheme {scheme}" if scheme else "  --seed-scheme SCHEME  # the scheme it printed"),
    ]


def _command(words: Iterable[str]) -> str:
    return " ".join(words)


def rerun_commands(
    ranking: Ranking,
    rows: Iterable[EpisodeRow],
    facts: StoreFacts | None = None,
    out: str = "leaderboard.html",
) -> list[str]:
    """The shell lines that play the ranked table's episodes again and write its report to ``out``.

    ``rows``: the stored rows (those of the ranked group are used); ``facts``: what the store records
    beyond them (default: a store named ``ccsbench-results.sqlite`` whose secret origin the ranking's
    ``secret_status`` names, of unknown seed scheme)."""
    rows = [r for r in rows if ranking.selects(r)]
    if facts is None:
        origin = ranking.secret_status.split(",", 1)[0] or "generated"
        facts = StoreFacts("ccsbench-results.sqlite", secret_origin=origin)
    scenarios, note = scenarios_argument(ranking.scenario_set)
    lines = _provenance(ranking, rows)
    if note:
        lines.append(f"# --scenarios: {note}")
    db: list[str] = []
    if _published_default(scenarios, facts):
        lines.append(
            f"# a new default store of {scenarios} is created with its published secret: the same episodes"
        )
    else:
        lines += _secret_lines(facts)
        db = ["--db", RERUN_DB]
    penalty = [f"--fault-penalty {ranking.fault_penalty:g}"] if ranking.fault_penalty else []
    groups = _groups(ranking, rows)
    every = shlex.quote(",".join(e.solver for e in ranking.entries))
    base = ["--scenarios", shlex.quote(scenarios), *db]
    if len(groups) == 1:
        ((budget, repetitions),) = groups
        flags = [f"--repetitions {repetitions}"] if repetitions > 1 else []
        leaderboard = ["ccsbench leaderboard", *base, "--solvers", every, *flags, *_budget_flags(budget)]
        return [*lines, _command([*leaderboard, *penalty, "--out", shlex.quote(out)])]
    for (budget, repetitions), solvers in groups.items():
        run = ["ccsbench run", *base, *(f"--solver {shlex.quote(s)}" for s in solvers)]
        run += [f"--repetitions {repetitions}"] if repetitions > 1 else []
        lines.append(_command([*run, *_budget_flags(budget)]))
    ranked = ["ccsbench leaderboard", *base, "--solvers", every, "--no-run", *penalty]
    return [*lines, _command([*ranked, "--out", shlex.quote(out)])]


def store_facts(path: str | Path, store: Store) -> StoreFacts:
    """The :class:`StoreFacts` of an open :class:`~leaderboard.store.Store` named ``path`` on the command
    line."""
    return StoreFacts(str(path), secret_origin=store.secret_origin, seed_scheme=store.seed_scheme)
