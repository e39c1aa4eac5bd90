"""JSON forms of actions, observations and agent info: one encoder and one decoder for every boundary
(the agent protocol, stored trajectories, reports).

:func:`to_jsonable` encodes; :func:`decode_dataclass` turns ``{"type": name, field: value, ...}`` back into
one of a given set of dataclass types, accepting only numbers (and lists of numbers) as field values, so
that nothing a hostile agent sends can become anything but a plain action. The CCS POMDP's actions and
observations are decoded by :mod:`ccsbench_core.ccs.codec`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np

__all__ = ["decode_dataclass", "to_jsonable"]


def to_jsonable(obj: Any) -> Any:
    """A JSON-serialisable copy of ``obj``.

    None, bool, int and str as-is; floats as-is when finite, else the strings ``"NaN"``,
    ``"Infinity"``, ``"-Infinity"`` (strict JSON has no non-finite numbers); numpy scalars and
    arrays as Python numbers and lists; tuples, lists and sets as lists (sets sorted by repr);
    mappings as dicts with string keys; a dataclass instance as ``{"type": class name, field: value,
    ...}``, a NamedTuple likewise; an enum member as ``{"type": class name, "name": member name}``.
    Anything else is a TypeError naming its type.
    """
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, enum.Enum):
        return {"type": type(obj).__name__, "name": obj.name}
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return _json_float(obj)
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        return [to_jsonable(x) for x in obj.tolist()]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out: dict[str, Any] = {"type": type(obj).__name__}
        for f in dataclasses.fields(obj):
            out[f.name] = to_jsonable(getattr(obj, f.name))
        return out
    if isinstance(obj, Mapping):
        return {_json_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):  # a NamedTuple keeps its field names
        return {"type": type(obj).__name__} | {
            name: to_jsonable(value) for name, value in zip(obj._fields, obj, strict=True)
        }
    if isinstance(obj, tuple | list):
        return [to_jsonable(x) for x in obj]
    if isinstance(obj, set | frozenset):
        return sorted((to_jsonable(x) for x in obj), key=repr)
    raise TypeError(f"cannot convert {type(obj).__name__} to JSON: {obj!r}")


def _json_float(x: float) -> float | str:
    if math.isfinite(x):
        return float(x)
    if math.isnan(x):
        return "NaN"
    return "Infinity" if x > 0 else "-Infinity"


def _json_key(key: Any) -> str:
    if isinstance(key, str):
        return key
    if isinstance(key, bool | int | float | np.generic):
        return str(to_jsonable(key))
    raise TypeError(f"cannot use {type(key).__name__} as a JSON key: {key!r}")


def decode_dataclass(data: Any, types: tuple[type, ...]) -> Hashable:
    """The object the JSON ``data`` stands for: ``{"type": name, field: value, ...}`` of one of ``types``
    (dataclasses), with numbers and lists of numbers as values; ValueError otherwise. Without ``types``
    the JSON value itself (lists as tuples; objects refused)."""
    if not types:
        return _frozen(data)
    if not isinstance(data, dict) or not isinstance(data.get("type"), str):
        raise ValueError(f"expected an action object {{'type': ..., ...}}, got {data!r:.200}")
    classes = {cls.__name__: cls for cls in types}
    cls = classes.get(data["type"])
    if cls is None:
        raise ValueError(f"unknown action type {data['type']!r:.100} (expected one of {', '.join(classes)})")
    names = {f.name for f in dataclasses.fields(cls)}
    if set(data) - {"type"} != names:
        raise ValueError(f"{cls.__name__}: expected the fields {sorted(names)}, got {sorted(data)[:20]}")
    values = {name: _number_tree(data[name], f"{cls.__name__}.{name}") for name in names}
    try:
        return cls(**values)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{cls.__name__}: {error}") from None


def _number_tree(value: Any, where: str) -> Any:
    if isinstance(value, list):
        return tuple(_number_tree(v, where) for v in value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: expected a number or a list of numbers, got {value!r:.100}")
    return value


def _frozen(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, dict):
        raise ValueError("expected a hashable action, got an object")
    return value
