"""``ccsbench merge``: the episodes of several results stores in one, checked as a run checks its store.

``ccsbench merge --into TARGET SOURCE...`` copies every episode of the sources into TARGET (created with
the sources' secret and seed scheme when it does not exist). Refused, naming what differs, before anything
is written:

* a source with another secret or seed scheme than the target's (its episodes have other noise: they
  would rank as if they had the same);
* an episode stored on both sides, or in two sources, as two different episodes (other seeds, or other
  actions, observations or rewards: :func:`leaderboard.replay.first_difference` names the step); the same
  episode with other timings is the same episode, and the target's row is kept;
* episodes of one solver string played by another solver version, other parameters or another budget
  (:func:`leaderboard.runner.provenance_conflict`, the check ``ccsbench run`` makes on its store).

Every row goes in through :meth:`leaderboard.store.Store.add_all`, in one transaction: a merge that fails
leaves the target as it was, and a merge done twice adds nothing the second time. A placeholder
(``plugin-broken``, an infrastructure fault) never replaces a played episode, and a played episode
replaces the target's placeholder, as in a run. The sources' selection trails (``ccsbench tune``: which
numbers are in-sample) and a revealed secret's record carry over to the target.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from leaderboard.records import REPLACEABLE_FAULTS, EpisodeRow
from leaderboard.replay import first_difference
from leaderboard.runner import Provenance, describe_provenance, provenance, provenance_conflict
from leaderboard.store import Store

__all__ = ["MergeCount", "add_arguments", "main", "merge"]

#: (solver string, scenario set hash, config hash, scenario index, repetition): one episode.
_Key = tuple[str, str, str, int, int]


@dataclass(frozen=True)
class MergeCount:
    """What a merge did with the rows of one source."""

    source: str
    rows: int
    added: int
    already_stored: int


def _key(row: EpisodeRow) -> _Key:
    k = row.key
    return (k.solver, k.scenario_set_hash, row.config_hash, k.scenario_index, k.repetition)


def _placeholder(row: EpisodeRow) -> bool:
    return row.fault in REPLACEABLE_FAULTS


def _same_episode(a: EpisodeRow, b: EpisodeRow) -> str | None:
    """None when ``a`` and ``b`` are one episode (provenance, seeds, steps and fault alike), else what
    differs."""
    if _provenance(a) != _provenance(b):
        return f"played by {describe_provenance(_provenance(a))} and by {describe_provenance(_provenance(b))}"
    if a.seed != b.seed:
        return f"other seeds ({a.seed} and {b.seed})"
    difference = first_difference(a.trajectory, b.trajectory)
    if difference is not None:
        return difference.describe()
    if a.fault != b.fault:
        return f"ended in {a.fault!r} and in {b.fault!r}"
    return None


def _describe(key: _Key, set_id: str) -> str:
    return f"{key[0]!r} on {set_id} #{key[3]} rep {key[4]}"


def _check_secret(target: Store, source: Store) -> None:
    if source.secret != target.secret:
        raise ValueError(
            f"SOURCE: {source.path} has another secret than {target.path}: its episodes have other noise and "
            "cannot be ranked with the target's (merge stores of one secret: ccsbench secret --set)"
        )
    if source.seed_scheme != target.seed_scheme:
        raise ValueError(
            f"SOURCE: {source.path} has the seed scheme {source.seed_scheme}, {target.path} "
            f"{target.seed_scheme}: their agents were seeded otherwise"
        )


def _plan(
    stored: Sequence[EpisodeRow], target: str, sources: Mapping[str, Sequence[EpisodeRow]]
) -> tuple[list[EpisodeRow], list[MergeCount]]:
    """The rows of ``sources`` to add to a target that holds ``stored``, and the counts of each source;
    ValueError on a conflict (module docstring)."""
    held: dict[_Key, tuple[EpisodeRow, str]] = {_key(r): (r, target) for r in stored}
    played: dict[tuple[str, str, str], dict[str, set[Provenance]]] = {}
    for row, _ in held.values():
        if not _placeholder(row):
            _played_by(played, row).setdefault(row.key.solver, set()).add(_provenance(row))
    adding: dict[_Key, EpisodeRow] = {}
    counts = []
    for name, rows in sources.items():
        added = 0
        for row in rows:
            key = _key(row)
            there, where = held.get(key, (None, ""))
            if there is not None and not _placeholder(there):
                if not _placeholder(row) and (difference := _same_episode(there, row)) is not None:
                    raise ValueError(
                        f"SOURCE: {name} and {where} hold different episodes "
                        f"{_describe(key, row.key.scenario_set)}: {difference}"
                    )
                continue
            if there is not None and _placeholder(row):  # a placeholder replaces nothing
                continue
            if not _placeholder(row):
                _check_provenance(played, row, name)
            held[key], adding[key] = (row, name), row
            added += 1
        counts.append(MergeCount(name, len(rows), added, len(rows) - added))
    return list(adding.values()), counts


def _played_by(
    played: dict[tuple[str, str, str], dict[str, set[Provenance]]], row: EpisodeRow
) -> dict[str, set[Provenance]]:
    return played.setdefault((row.key.scenario_set, row.key.scenario_set_hash, row.config_hash), {})


def _provenance(row: EpisodeRow) -> Provenance:
    return provenance(row.solver_version, row.parameters, row.budget)


def _check_provenance(
    played: dict[tuple[str, str, str], dict[str, set[Provenance]]], row: EpisodeRow, source: str
) -> None:
    stored = _played_by(played, row).setdefault(row.key.solver, set())
    current = _provenance(row)
    conflict = provenance_conflict(stored, current)
    if conflict is not None:
        raise ValueError(
            f"SOURCE: {source} holds {row.key.scenario_set} episodes of {row.key.solver!r} played by "
            f"{describe_provenance(current)}; the merge already has episodes of it played by "
            f"{describe_provenance(conflict)}. One name must mean one configuration: merge into another "
            "--into"
        )
    stored.add(current)


def merge(into: str | Path, sources: Sequence[str | Path]) -> tuple[list[MergeCount], int]:
    """Copy the episodes of ``sources`` into the store ``into`` (module docstring); returns the counts of
    each source and the target's number of episodes after the merge. ValueError on bad input or a
    conflict, with the target left as it was."""
    if not sources:
        raise ValueError("SOURCE: expected at least one results store to merge")
    paths = [Path(s) for s in sources]
    for path in paths:
        if not path.is_file():
            raise ValueError(f"SOURCE: {path} does not exist")
        if path.resolve() == Path(into).resolve():
            raise ValueError(f"SOURCE: {path} is the target itself (--into)")
    if len({p.resolve() for p in paths}) != len(paths):
        raise ValueError("SOURCE: the same store is given twice")
    opened = [Store(path, readonly=True) for path in paths]
    try:
        first = opened[0]
        for other in opened[1:]:
            _check_secret(first, other)
        rows = {str(store.path): store.rows() for store in opened}
        revealed = sorted(filter(None, (store.secret_revealed_at for store in opened)))
        if not Path(into).exists():  # every check before the new target is created
            _plan((), str(into), rows)
            with Store(into) as target:
                target.import_secret(first.secret, origin=first.secret_origin, seed_scheme=first.seed_scheme)
        with Store(into) as target:
            _check_secret(target, first)
            adding, counts = _plan(target.rows(), str(target.path), rows)
            if adding:
                target.check_space(len(adding))
                target.add_all(adding)
                target.record_isolation(_isolation_levels(adding))
            if revealed:
                target.record_revealed(revealed[0])
            for store in opened:  # the sources' selection trails (ccsbench tune) say what is in-sample
                for trail in store.selections():
                    if trail not in target.selections():
                        target.record_selection(trail)
            total = target.count()
    finally:
        for store in opened:
            store.close()
    return counts, total


def _isolation_levels(rows: Sequence[EpisodeRow]) -> dict[str, int]:
    levels: dict[str, int] = {}
    for row in rows:
        level = str(row.machine.get("agent_isolation", ""))
        if level:
            levels[level] = levels.get(level, 0) + 1
    return levels


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``ccsbench merge``."""
    parser.add_argument(
        "--into", type=Path, required=True, metavar="TARGET",
        help="the store that receives the episodes (created with the sources' secret if it does not exist)",
    )  # fmt: skip
    parser.add_argument("sources", nargs="+", type=Path, metavar="SOURCE", help="results stores to copy from")


def main(args: argparse.Namespace) -> int:
    """``ccsbench merge``."""
    counts, total = merge(args.into, args.sources)
    for count in counts:
        print(
            f"{count.source}: {count.rows} episode(s): {count.added} added, "
            f"{count.already_stored} already stored"
        )
    added = sum(c.added for c in counts)
    print(f"merged {added} new episode(s) into {args.into} ({total} in all)", file=sys.stderr)
    return 0
