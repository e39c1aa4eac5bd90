"""Which numbers of a ranked set are in-sample: the selection trails of ``ccsbench tune``
(:mod:`leaderboard.tune`) read back as sentences for the report's provenance."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["selection_notes"]


def selection_notes(selections: Sequence[dict[str, Any]], scenario_set_hash: str) -> tuple[str, ...]:
    """What the store's selection trails say about the set of content hash ``scenario_set_hash``: which
    solver was selected on it (its numbers there are in-sample) or played it held out."""
    notes = []
    for trail in selections:
        names = ", ".join(f"`{c['solver']}`" for c in trail["candidates"])
        if trail["dev"]["hash"] == scenario_set_hash:
            notes.append(
                f"In-sample: `{trail['selected']}` was selected on this set among {names} "
                f"(`ccsbench tune`, {trail['selected_at']}); its numbers here chose it. Its held-out "
                f"result is on `{trail['final']['id']}`."
            )
        if trail["final"]["hash"] == scenario_set_hash:
            notes.append(
                f"Held out: `{trail['selected']}` was selected on `{trail['dev']['id']}` among {names} "
                f"(`ccsbench tune`, {trail['selected_at']}) and then played this set once."
            )
    return tuple(notes)
