"""``ccsbench tune``: select a solver configuration on a development set, then report it once on a set
that nobody has looked at.

    ccsbench tune --solver 'chance-constrained[eps=0.005|0.01|0.02]' --dev dev-v1 --final prior:200

1. Every candidate (the solver strings of the sweeps) plays the development set ``--dev`` (episodes
   already stored are reused).
2. The candidate ranked first there is selected (the leaderboard's order: mean return, a constrained
   variant's feasible solvers first). Its development numbers chose it, so they are in-sample.
3. The selected candidate alone plays the final set ``--final`` once: a secret draw (``prior:N``, drawn
   from the store's secret) or a private scenario file, which must hold no episode in the store yet (a set
   whose results have been seen is no longer held out).
4. The selection trail (every candidate with its development return and interval, the selection, both
   sets with their content hashes, the time) is kept in the results store (:meth:`Store.selections`);
   every report of either set says which numbers are in-sample
   (:func:`leaderboard.ranking.in_sample.selection_notes`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.scenarios import ScenarioSet, resolve
from leaderboard import runner
from leaderboard.catalog import sandboxed_registry
from leaderboard.commands import (
    _add_execution_options,
    _checked_scenarios,
    _hidden,
    _options,
    _report_broken,
    _store,
    evaluate,
    rank_scenario_set,
)
from leaderboard.ranking.in_sample import selection_notes
from leaderboard.ranking.model import Ranking
from leaderboard.records import EpisodeRow
from leaderboard.sitehooks import check_site_hooks
from leaderboard.store import Store

__all__ = ["configure_tune", "run_tune", "select"]


def configure_tune(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--solver",
        action="append",
        required=True,
        metavar="NAME[params]",
        help="a candidate solver string (repeatable; values separated by | sweep: "
        "'chance-constrained[eps=0.005|0.01]' is two candidates); at least two candidates in all",
    )
    parser.add_argument(
        "--dev",
        required=True,
        help="the development set the candidates are compared on (any --scenarios value)",
    )
    parser.add_argument(
        "--final",
        required=True,
        help="the held-out set the selected candidate plays once: prior:N[@preset] or a private .json file, "
        "with no episode in the store yet",
    )
    _add_execution_options(parser)


def select(ranking: Ranking, candidates: Sequence[str]) -> str:
    """The candidate ranked first among ``candidates`` (the ranking's entries are in rank order)."""
    for entry in ranking.entries:
        if entry.solver in candidates:
            return entry.solver
    raise ValueError("--solver: no candidate has a ranked episode on the development set")


def _trail(ranking: Ranking, chosen: str, dev: ScenarioSet, final: ScenarioSet) -> dict[str, Any]:
    return {
        "command": "ccsbench tune",
        "selected_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "dev": {"id": dev.id, "hash": dev.hash},
        "final": {"id": final.id, "hash": final.hash},
        "selected": chosen,
        "candidates": [
            {"solver": e.solver, "return_mean": e.return_mean, "return_ci": list(e.return_ci), "rank": e.rank}
            for e in ranking.entries
        ],
    }


def _rows(store: Store, scenario_set: ScenarioSet, solvers: set[str] | None = None) -> list[EpisodeRow]:
    """The stored rows of ``scenario_set`` (its content hash), of ``solvers`` only when given."""
    return [
        r
        for r in store.rows(scenario_set.id)
        if r.key.scenario_set_hash == scenario_set.hash and (solvers is None or r.key.solver in solvers)
    ]


def _check_final(final: ScenarioSet, dev: ScenarioSet, store: Store) -> None:
    if final.public:
        raise ValueError(
            f"--final: {final.id} is a public set (its realizations are published): expected prior:N or a "
            "private .json file"
        )
    if final.hash == dev.hash:
        raise ValueError(f"--final: the same set as --dev ({dev.id}): a held-out set is another one")
    seen = _rows(store, final)
    if seen:
        raise ValueError(
            f"--final: the store already holds {len(seen)} episode(s) of {final.id}: its results have been "
            "seen, so it is no longer held out (a secret draw prior:N of another N, or a new store, is fresh)"
        )


def run_tune(args: argparse.Namespace) -> int:
    """``ccsbench tune``."""
    from ccsbench_core.plugins import expand_sweep
    from leaderboard import report

    candidates = list(dict.fromkeys(text for given in args.solver for text in expand_sweep(given)))
    if len(candidates) < 2:
        raise ValueError(f"--solver: expected at least two candidates to select from, got {candidates}")
    for text in (args.dev, args.final):
        _checked_scenarios(text)  # refused before any store is made
    located = argparse.Namespace(db=args.db, scenarios=args.dev)
    hidden = _hidden(located) + [str(Path(args.final).resolve())] * args.final.endswith(".json")
    options = dataclasses.replace(
        _options(argparse.Namespace(**vars(args), scenarios=args.dev)), hidden_paths=tuple(hidden)
    )
    registry = sandboxed_registry(sandbox=options.sandbox, hidden_paths=hidden)
    _report_broken(registry)
    solvers = runner.resolve_solvers(candidates, registry)
    check_site_hooks(solvers, registry.site_hooks, args.allow_site_hooks)
    with _store(located) as store:
        dev = resolve(args.dev, secret=store.secret)
        final = resolve(args.final, secret=store.secret)
        _check_final(final, dev, store)
        solvers, _ = runner.playable(solvers, SpillpointPOMDP(dev.config), leave_out=False)
        evaluate(dev, solvers, options, store, args.quiet)
        development = rank_scenario_set(dev, _rows(store, dev, set(candidates)), store.secret_status)
        chosen = select(development, candidates)
        store.record_selection(_trail(development, chosen, dev, final))
        selections = store.selections()
        development = dataclasses.replace(development, notes=selection_notes(selections, dev.hash))
        evaluate(final, [s for s in solvers if s.text == chosen], options, store, args.quiet)
        held_out = rank_scenario_set(
            final, _rows(store, final, {chosen}), store.secret_status, selections=selections
        )
    print(f"development set {dev.id}: {len(candidates)} candidates, in-sample")
    report.print_table(development)
    print(f"selected {chosen}; held out on {final.id}, played once:")
    report.print_table(held_out)
    for note in held_out.notes:
        print(note)
    return 0
