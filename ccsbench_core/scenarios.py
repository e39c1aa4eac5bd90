"""Versioned scenario sets: data, not code.

A scenario set is a JSON document::

    {"id": "paper-v1", "description": "...", "config": "paper",
     "realizations": [{"lobe": 0.11, "center": 0.24, "elev": 0.063, "porosity": 1.0, "seed": 0}, ...]}

``id`` ends with a version suffix (``-v<N>``); ``config`` names a ``CCSConfig`` preset; every realization
lies inside that preset's prior and carries an integer seed. The set's content hash (SHA-256 of its
canonical JSON) is stored with every result, so results of an edited set never mix with the original's.

Public and private sets. The registered sets (``ccsbench_core/data``) are public: their realizations are
published, so a solver can memorize them (the drill reading, σ = 0.001, identifies a paper-v1 scenario)
whatever the sandbox does; their tables rank solvers on known data. A set given as a file is private as
far as ccsbench is concerned (agents never see it); ``prior:N[@preset]`` is a fresh secret draw: N
realizations from the preset's prior with a seed derived from the results store's secret
(``ccsbench_core.episode.prior_draw_seed``), revealed only by an explicit export (``ccsbench draw``).

Seeds. The leaderboard seeds every episode from the store's secret (``ccsbench_core.episode``);
:meth:`ScenarioSet.public_seeds` gives the public streams of local tools (``ccsbench render``, the
Gymnasium env), which have no secret.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ccsbench_core.ccs import CCSConfig, config_hash
from ccsbench_core.episode import EpisodeSeeds, public_seeds

__all__ = [
    "ID_PATTERN",
    "MAX_PRIOR_DRAW",
    "PRIOR_DRAW",
    "REALIZATION_FIELDS",
    "Realization",
    "ScenarioSet",
    "content_hash",
    "generate",
    "load_file",
    "parse",
    "prior_draw",
    "registered",
    "resolve",
]

ID_PATTERN = re.compile(r"^[a-z0-9][a-z0-9._-]*-v[0-9]+$")
#: ``prior:N`` or ``prior:N@preset``: a secret draw of N realizations from the preset's prior.
PRIOR_DRAW = re.compile(r"^prior:([0-9]+)(?:@([A-Za-z0-9_-]+))?$")
#: Most realizations a secret draw may hold.
MAX_PRIOR_DRAW = 100_000
REALIZATION_FIELDS = ("lobe", "center", "elev", "porosity")
_PRIOR_FIELD = {
    "lobe": "prior_lobe",
    "center": "prior_center",
    "elev": "prior_elev",
    "porosity": "prior_porosity",
}


@dataclass(frozen=True)
class Realization:
    """One true reservoir: surface parameters, porosity and the scenario's seed."""

    lobe: float
    center: float
    elev: float
    porosity: float
    seed: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "lobe": self.lobe,
            "center": self.center,
            "elev": self.elev,
            "porosity": self.porosity,
            "seed": self.seed,
        }


@dataclass(frozen=True)
class ScenarioSet:
    """A validated scenario set and its content hash."""

    id: str
    description: str
    config_name: str
    realizations: tuple[Realization, ...]
    hash: str
    public: bool = False  # a registered set: its realizations are published

    @property
    def config(self) -> CCSConfig:
        return CCSConfig.preset(self.config_name)

    def __len__(self) -> int:
        return len(self.realizations)

    def public_seeds(self, index: int, repetition: int) -> EpisodeSeeds:
        """The public seeds of episode (index, repetition), for local tools (``ccsbench_core.episode``)."""
        if not 0 <= index < len(self.realizations):
            raise ValueError(f"index: expected 0 <= index < {len(self.realizations)}, got {index}")
        if repetition < 0:
            raise ValueError(f"repetition: expected an integer >= 0, got {repetition}")
        return public_seeds(self.hash, config_hash(self.config), index, repetition)

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "description": self.description,
            "config": self.config_name,
            "realizations": [r.to_dict() for r in self.realizations],
        }


def content_hash(document: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON form (sorted keys, no whitespace) of a scenario-set document."""
    canonical = json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def parse(document: Any, source: str = "scenario set") -> ScenarioSet:
    """Validate a scenario-set document; errors name the offending field and the accepted values."""
    if not isinstance(document, dict):
        raise ValueError(f"{source}: expected a JSON object, got {type(document).__name__}")
    expected = {"id", "description", "config", "realizations"}
    missing = sorted(expected - document.keys())
    if missing:
        raise ValueError(f"{source}: missing field(s) {', '.join(missing)}")
    unknown = sorted(document.keys() - expected)
    if unknown:
        raise ValueError(
            f"{source}: unknown field(s) {', '.join(unknown)} (accepted: {', '.join(sorted(expected))})"
        )
    set_id, description, config_name = document["id"], document["description"], document["config"]
    if not isinstance(set_id, str) or not ID_PATTERN.match(set_id):
        raise ValueError(
            f"{source}: id: expected lowercase words ending in a version suffix like 'mine-v1', "
            f"got {set_id!r}"
        )
    if not isinstance(description, str):
        raise ValueError(f"{source}: description: expected a string, got {description!r}")
    if not isinstance(config_name, str):
        raise ValueError(f"{source}: config: expected a preset name, got {config_name!r}")
    try:
        config = CCSConfig.preset(config_name)
    except ValueError as error:
        raise ValueError(f"{source}: config: {error}") from None
    realizations = document["realizations"]
    if not isinstance(realizations, list) or not realizations:
        raise ValueError(f"{source}: realizations: expected a non-empty list")
    parsed = tuple(
        _realization(f"{source}: realizations[{i}]", r, config) for i, r in enumerate(realizations)
    )
    first_with_seed: dict[int, int] = {}
    for i, realization in enumerate(parsed):
        j = first_with_seed.setdefault(realization.seed, i)
        if j != i:
            raise ValueError(
                f"{source}: realizations[{i}].seed: duplicate of realizations[{j}].seed "
                f"({realization.seed}); each scenario needs its own seed"
            )
    return ScenarioSet(set_id, description, config_name, parsed, content_hash(document))


def _realization(where: str, item: Any, config: CCSConfig) -> Realization:
    if not isinstance(item, dict):
        raise ValueError(f"{where}: expected an object with {', '.join(REALIZATION_FIELDS)} and seed")
    fields = (*REALIZATION_FIELDS, "seed")
    missing = [f for f in fields if f not in item]
    if missing:
        raise ValueError(f"{where}: missing field(s) {', '.join(missing)}")
    unknown = sorted(item.keys() - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}")
    values = {}
    for name in REALIZATION_FIELDS:
        value = _number(f"{where}.{name}", item[name])
        low, high = getattr(config, _PRIOR_FIELD[name])
        if not low <= value <= high:
            raise ValueError(
                f"{where}.{name}: expected a value in the prior's range [{low}, {high}], got {value}"
            )
        values[name] = value
    seed = item["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{where}.seed: expected an integer >= 0, got {seed!r}")
    return Realization(**values, seed=seed)


class _DuplicateKeyError(Exception):
    pass


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """JSON objects with a key given twice are ambiguous (json.loads would keep the last silently)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKeyError(key)
        out[key] = value
    return out


def load_file(path: str | Path) -> ScenarioSet:
    """Load and validate a scenario-set JSON file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ValueError(f"--scenarios: cannot read {path}: {error.strerror}") from None
    try:
        document = json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as error:
        raise ValueError(f"--scenarios: {path} is not valid JSON: {error}") from None
    except _DuplicateKeyError as error:
        raise ValueError(f"--scenarios: {path}: duplicate key {error.args[0]!r} in one object") from None
    return parse(document, source=str(path))


def registered() -> dict[str, ScenarioSet]:
    """The scenario sets shipped with ccsbench, by id."""
    sets = {}
    for entry in sorted(resources.files("ccsbench_core.data").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".json"):
            scenario_set = parse(json.loads(entry.read_text(encoding="utf-8")), source=entry.name)
            if scenario_set.id in sets:
                raise ValueError(f"scenario sets: duplicate id {scenario_set.id!r} in {entry.name}")
            sets[scenario_set.id] = dataclasses.replace(scenario_set, public=True)
    return sets


def prior_draw(text: str, secret: bytes) -> ScenarioSet:
    """The secret draw ``prior:N[@preset]`` of the store whose secret is ``secret`` (see the module
    docstring); ValueError on a malformed text."""
    from ccsbench_core.episode import prior_draw_seed

    match = PRIOR_DRAW.match(text)
    if match is None or not 1 <= int(match.group(1)) <= MAX_PRIOR_DRAW:
        raise ValueError(
            f"--scenarios: expected prior:N or prior:N@preset with 1 <= N <= {MAX_PRIOR_DRAW}, got {text!r}"
        )
    n, preset = int(match.group(1)), match.group(2) or "paper"
    try:
        CCSConfig.preset(preset)
    except ValueError as error:
        raise ValueError(f"--scenarios: {text}: {error}") from None
    description = (
        f"{n} realizations drawn from the prior of the {preset!r} preset with the results store's secret "
        "seed (private; `ccsbench draw` exports them)"
    )
    seed = prior_draw_seed(secret, n, preset)
    return parse(generate(f"prior-{preset.lower()}-n{n}-v1", description, n, seed, preset), source=text)


def resolve(name_or_path: str, secret: bytes | None = None) -> ScenarioSet:
    """A registered set by id, a scenario-set file by path (anything ending in .json), or, given the
    store's ``secret``, a secret draw ``prior:N[@preset]``."""
    if name_or_path.startswith("prior:"):
        if secret is None:
            raise ValueError(f"--scenarios: {name_or_path} is drawn with a results store's secret: give --db")
        return prior_draw(name_or_path, secret)
    if name_or_path.endswith(".json"):
        return load_file(name_or_path)
    sets = registered()
    if name_or_path not in sets:
        raise ValueError(
            f"--scenarios: unknown scenario set {name_or_path!r} "
            f"(registered: {', '.join(sets)}; or a path to a .json file)"
        )
    return sets[name_or_path]


def generate(set_id: str, description: str, n: int, seed: int, config_name: str = "paper") -> dict[str, Any]:
    """A new scenario-set document: n realizations drawn from the preset's prior with ``default_rng(seed)``,
    rounded to 6 decimals so the JSON is exact; scenario seeds 0..n-1."""
    config = CCSConfig.preset(config_name)
    rng = np.random.default_rng(seed)
    bounds = config.prior_bounds
    draws = np.round(rng.uniform(bounds[:, 0], bounds[:, 1], size=(n, 4)), 6)
    realizations = [
        dict(zip(REALIZATION_FIELDS, map(float, row), strict=True)) | {"seed": i}
        for i, row in enumerate(draws)
    ]
    return {"id": set_id, "description": description, "config": config_name, "realizations": realizations}
