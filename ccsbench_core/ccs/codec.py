"""JSON codec of the CCS POMDP's actions and observations (the inverse of ``codec.to_jsonable``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ccsbench_core.ccs.config import Action, CCSObservation, Drill, Inject, Observe, Stop
from ccsbench_core.codec import decode_dataclass

__all__ = ["ACTION_TYPES", "decode_action", "decode_observation"]

#: The action types of the CCS POMDP, as the agent protocol accepts them.
ACTION_TYPES: tuple[type, ...] = (Drill, Inject, Observe, Stop)


def decode_action(data: Any) -> Action:
    """The CCS action of its JSON form ``{"type": "Inject", "rate": 0.07}``; ValueError otherwise."""
    return decode_dataclass(data, ACTION_TYPES)  # type: ignore[return-value]


def decode_observation(data: Any) -> CCSObservation:
    """The CCS observation of its JSON form (as a stored trajectory keeps it); ValueError otherwise."""
    if not isinstance(data, Mapping):
        raise ValueError(f"trajectory: expected an observation object, got {data!r:.200}")
    height = data.get("drill_height")
    return CCSObservation(
        bool(data.get("leak_left", False)),
        bool(data.get("leak_right", False)),
        None if height is None else float(height),
        tuple((float(a), float(b)) for a, b in data.get("sensors", ())),
    )
