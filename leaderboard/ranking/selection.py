"""Which rows are ranked together: one group of (scenario set id, content hash, POMDP config hash), the
others listed as exclusions with the reason (the docstring of :mod:`leaderboard.ranking`)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from datetime import UTC, datetime

from leaderboard.ranking.model import Exclusion
from leaderboard.records import EpisodeRow

__all__ = ["GroupKey", "latest", "select_group", "timestamp"]


def timestamp(text: str) -> datetime:
    """ISO timestamp as an aware datetime (naive means UTC); unparsable text sorts first."""
    try:
        stamp = datetime.fromisoformat(text)
    except (TypeError, ValueError):
        return datetime.min.replace(tzinfo=UTC)
    return stamp if stamp.tzinfo else stamp.replace(tzinfo=UTC)


GroupKey = tuple[str, str, str]  # (scenario set id, scenario set hash, config hash)


def _group_key(row: EpisodeRow) -> GroupKey:
    return row.key.scenario_set, row.key.scenario_set_hash, row.config_hash


def latest(rows: Sequence[EpisodeRow]) -> EpisodeRow:
    return max(rows, key=lambda r: timestamp(r.finished_at))


def select_group(
    rows: Sequence[EpisodeRow], scenario_set: str | None, scenario_set_hash: str | None
) -> tuple[GroupKey, list[EpisodeRow], list[Exclusion]]:
    """The group to rank, its rows, and one Exclusion per other group (see the module docstring)."""
    if not rows:
        raise ValueError("rows: expected at least one episode row")
    groups: dict[GroupKey, list[EpisodeRow]] = defaultdict(list)
    for row in rows:
        groups[_group_key(row)].append(row)
    if scenario_set is None:
        scenario_set = latest(rows).key.scenario_set
    candidates = [key for key in groups if key[0] == scenario_set]
    if not candidates:
        available = sorted({key[0] for key in groups})
        raise ValueError(f"scenario_set: no rows for {scenario_set!r}; rows exist for {available}")
    if scenario_set_hash is not None:
        stored = sorted({key[1] for key in candidates})
        candidates = [key for key in candidates if key[1] == scenario_set_hash]
        if not candidates:
            raise ValueError(
                f"scenario_set_hash: no rows of {scenario_set!r} with hash {scenario_set_hash!r}; "
                f"stored hashes: {stored}"
            )
    chosen = max(
        candidates,
        key=lambda key: (timestamp(latest(groups[key]).finished_at), len(groups[key]), key),
    )
    excluded = [_exclusion(key, groups[key], chosen) for key in sorted(groups) if key != chosen]
    return chosen, groups[chosen], excluded


def _exclusion(key: GroupKey, rows: list[EpisodeRow], chosen: GroupKey) -> Exclusion:
    name, set_hash, config_hash = key
    if name != chosen[0]:
        code, reason = "scenario-set", f"scenario set {name!r} is not the ranked set {chosen[0]!r}"
    else:
        codes, reasons = [], []
        if set_hash != chosen[1]:
            codes.append("scenario-set-hash")
            reasons.append(
                f"other content of scenario set {name!r} (hash {set_hash[:12]} ≠ ranked {chosen[1][:12]})"
            )
        if config_hash != chosen[2]:
            codes.append("config-hash")
            reasons.append(f"other POMDP config (hash {config_hash[:12]} ≠ ranked {chosen[2][:12]})")
        code = "+".join(codes)
        reason = "; ".join(reasons) + "; the ranked group holds the most recent episode"
    return Exclusion(
        scenario_set=name,
        scenario_set_hash=set_hash,
        config_hash=config_hash,
        rows=len(rows),
        solvers=len({r.key.solver for r in rows}),
        latest_finished_at=latest(rows).finished_at,
        reason_code=code,
        reason=reason,
    )
