"""Actions, observations and the configuration of the CCS POMDP (every number of the model)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "CONSTRAINT_FIELDS",
    "COST_MODELS",
    "FLOAT32_EPS",
    "Action",
    "CCSConfig",
    "CCSObservation",
    "Drill",
    "Inject",
    "Observe",
    "Stop",
    "config_hash",
]

#: Float32 machine epsilon: the original code's threshold for the leak indicator.
FLOAT32_EPS = float(np.finfo(np.float32).eps)

#: Cost signals of the constrained variants: none; the volume that exits in a step (a cost rate,
#: discounted like the reward); the indicator of the step where CO2 first exits (a chance constraint).
COST_MODELS = ("none", "exited-volume", "first-exit")

#: The constraint fields of CCSConfig: left out of ``to_dict`` (and so of ``config_hash``) when
#: ``cost_model`` is ``"none"``, so the unconstrained presets keep the hashes their results are keyed by.
CONSTRAINT_FIELDS = ("cost_model", "constraint_budget")


# ---------------------------------------------------------------------------------------------------------
# actions and observations


@dataclass(frozen=True, slots=True)
class Drill:
    """Drill the injector at x (the only kind of action before drilling)."""

    x: float


@dataclass(frozen=True, slots=True)
class Inject:
    """Inject CO2 at ``rate`` for one step (volume rate·Δt)."""

    rate: float


@dataclass(frozen=True, slots=True)
class Observe:
    """Measure (top height, CO2 thickness) at each of ``locations``."""

    locations: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Stop:
    """End the operation (terminal)."""


Action = Drill | Inject | Observe | Stop


class CCSObservation(NamedTuple):
    """Leak sensors, the drill reading (Drill only) and the sensor readings (Observe only)."""

    leak_left: bool
    leak_right: bool
    drill_height: float | None = None
    sensors: tuple[tuple[float, float], ...] = ()

    @property
    def leak(self) -> bool:
        """The leak alarm: a sensor at either end fired."""
        return self.leak_left or self.leak_right


# ---------------------------------------------------------------------------------------------------------
# configuration


def _linspace(start: float, stop: float, step: float) -> tuple[float, ...]:
    count = round((stop - start) / step) + 1
    return tuple(round(start + i * step, 12) for i in range(count))


@dataclass(frozen=True)
class CCSConfig:
    """Every number of the CCS POMDP. ``CCSConfig.paper()`` is the paper's experiment."""

    dt: float = 0.1
    drill_locations: tuple[float, ...] = _linspace(0.1, 0.9, 0.1)
    injection_rates: tuple[float, ...] = (0.01, 0.07)
    observation_configurations: tuple[tuple[float, ...], ...] = (
        _linspace(0.25, 0.75, 0.25),
        _linspace(0.125, 0.875, 0.125),
    )
    lambda_obs: float = -0.1
    sigma_height: float = 0.01
    sigma_thickness: float = 0.01
    sigma_drill: float = 0.001
    lambda_leak: float = -1000.0
    lambda_exited: float = -1000.0
    lambda_trapped: float = 100.0
    leak_threshold: float = FLOAT32_EPS
    discount: float = 0.9
    prior_lobe: tuple[float, float] = (0.05, 0.25)
    prior_center: tuple[float, float] = (0.05, 0.5)
    prior_elev: tuple[float, float] = (0.05, 0.5)
    prior_porosity: tuple[float, float] = (0.5, 1.5)
    grid_nodes: int = 51
    max_steps: int = 50
    cost_model: str = "none"
    constraint_budget: float = 0.0

    def __post_init__(self) -> None:
        self._check_positive("dt", "sigma_height", "sigma_thickness", "sigma_drill")
        if not 0 < self.discount <= 1:
            raise ValueError(f"discount: expected a value in (0, 1], got {self.discount}")
        if self.leak_threshold < 0:
            raise ValueError(f"leak_threshold: expected a value >= 0, got {self.leak_threshold}")
        if not isinstance(self.grid_nodes, int) or self.grid_nodes < 3:
            raise ValueError(f"grid_nodes: expected an integer >= 3, got {self.grid_nodes!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps: expected an integer >= 1, got {self.max_steps!r}")
        self._check_locations("drill_locations", self.drill_locations)
        for i, config in enumerate(self.observation_configurations):
            self._check_locations(f"observation_configurations[{i}]", config, closed=True)
        if not self.injection_rates or any(not (r > 0 and math.isfinite(r)) for r in self.injection_rates):
            raise ValueError(f"injection_rates: expected finite rates > 0, got {self.injection_rates}")
        for name in ("prior_lobe", "prior_center", "prior_elev", "prior_porosity"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(
                    f"{name}: expected finite bounds (low, high) with low < high, got {(low, high)}"
                )
        if self.prior_porosity[0] <= 0:
            raise ValueError(f"prior_porosity: expected a lower bound > 0, got {self.prior_porosity[0]}")
        if self.cost_model not in COST_MODELS:
            raise ValueError(f"cost_model: expected one of {list(COST_MODELS)}, got {self.cost_model!r}")
        budget = self.constraint_budget
        high = 1.0 if self.cost_model == "first-exit" else math.inf
        if not (isinstance(budget, int | float) and math.isfinite(budget) and 0 <= budget <= high):
            raise ValueError(f"constraint_budget: expected a finite value in [0, {high}], got {budget!r}")
        if self.cost_model == "none" and budget != 0:
            raise ValueError(f"constraint_budget: needs a cost_model other than 'none', got {budget!r}")

    def _check_positive(self, *names: str) -> None:
        for name in names:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")

    @staticmethod
    def _check_locations(name: str, locations: Sequence[float], closed: bool = False) -> None:
        ok = len(locations) > 0 and all(
            math.isfinite(v) and ((0.0 <= v <= 1.0) if closed else (0.0 < v < 1.0)) for v in locations
        )
        if not ok:
            interval = "[0, 1]" if closed else "(0, 1)"
            raise ValueError(f"{name}: expected a non-empty list of positions in {interval}, got {locations}")

    @classmethod
    def paper(cls) -> CCSConfig:
        """The paper's experiment (Table 2 and its experiment script)."""
        return cls()

    @classmethod
    def original_package(cls) -> CCSConfig:
        """The defaults of the original SpillpointPOMDP.jl package (not the paper's experiment)."""
        return cls(sigma_height=0.1, sigma_thickness=0.02, lambda_leak=-10.0, lambda_exited=-10000.0)

    @classmethod
    def cpomdp_icaps23(cls) -> CCSConfig:
        """The CPOMDP of Jamgochian et al. (ICAPS 2023), as in sisl/CPOMDPExperiments: no leak penalty,
        cost ΔV_exited per step with E[Σ γ^t c_t] <= 0, σ_drill = σ_thickness = 0.01, the package's other
        defaults (σ_height 0.1), 25 steps (docs/variants.md)."""
        return cls(
            sigma_height=0.1,
            sigma_thickness=0.01,
            sigma_drill=0.01,
            lambda_leak=0.0,
            lambda_exited=0.0,
            max_steps=25,
            cost_model="exited-volume",
            constraint_budget=0.0,
        )

    @classmethod
    def cobets_icra24(cls) -> CCSConfig:
        """COBeTS (Jamgochian et al., ICRA 2024), as in sisl/COBTSExperiments: ``cpomdp-icaps23`` with a
        budget of 1e-6."""
        return dataclasses.replace(cls.cpomdp_icaps23(), constraint_budget=1e-6)

    @classmethod
    def ccpomdp_ijcai24(cls) -> CCSConfig:
        """ConstrainedZero (Moss et al., IJCAI 2024), as in sisl/BetaZero.jl (branch ``safety``): the
        chance constraint P(any CO2 exited at the end) <= 0.05, no leak penalty, every noise 0.01,
        γ = 0.99, 25 steps."""
        return cls(
            sigma_height=0.01,
            sigma_thickness=0.01,
            sigma_drill=0.01,
            lambda_leak=0.0,
            lambda_exited=0.0,
            discount=0.99,
            max_steps=25,
            cost_model="first-exit",
            constraint_budget=0.05,
        )

    @classmethod
    def preset_names(cls) -> tuple[str, ...]:
        """Every preset's name."""
        return tuple(_PRESETS)

    @classmethod
    def preset(cls, name: str) -> CCSConfig:
        """A named preset: ``paper``, ``original-package`` or one of the constrained variants
        (``cpomdp-icaps23``, ``cobets-icra24``, ``ccpomdp-ijcai24``; docs/variants.md)."""
        if name not in _PRESETS:
            raise ValueError(f"preset: expected one of {sorted(_PRESETS)}, got {name!r}")
        return getattr(cls, _PRESETS[name])()

    @property
    def constrained(self) -> bool:
        """Whether the configuration has a cost signal and a constraint."""
        return self.cost_model != "none"

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dictionary of every setting (the constraint fields only when there is a cost model)."""
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if self.constrained or f.name not in CONSTRAINT_FIELDS
        }

    @property
    def prior_bounds(self) -> np.ndarray:
        """(4, 2) array of the uniform prior's bounds for (lobe, center, elev, porosity)."""
        return np.array([self.prior_lobe, self.prior_center, self.prior_elev, self.prior_porosity])


#: Preset name -> the CCSConfig class method building it.
_PRESETS = {
    "paper": "paper",
    "original-package": "original_package",
    "cpomdp-icaps23": "cpomdp_icaps23",
    "cobets-icra24": "cobets_icra24",
    "ccpomdp-ijcai24": "ccpomdp_ijcai24",
}


def config_hash(config: CCSConfig | dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a POMDP configuration (what results are keyed by)."""
    data = config.to_dict() if isinstance(config, CCSConfig) else config
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
