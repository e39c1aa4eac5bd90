"""Actions, observations and the configuration of the CCS POMDP (every number of the model)."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np

#: Float32 machine epsilon: the original code's threshold for the leak indicator.
FLOAT32_EPS = float(np.finfo(np.float32).eps)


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
    def preset(cls, name: str) -> CCSConfig:
        """A named preset: ``paper`` or ``original-package``."""
        presets = {"paper": cls.paper, "original-package": cls.original_package}
        if name not in presets:
            raise ValueError(f"preset: expected one of {sorted(presets)}, got {name!r}")
        return presets[name]()

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dictionary of every setting."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def prior_bounds(self) -> np.ndarray:
        """(4, 2) array of the uniform prior's bounds for (lobe, center, elev, porosity)."""
        return np.array([self.prior_lobe, self.prior_center, self.prior_elev, self.prior_porosity])


def config_hash(config: CCSConfig | dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a POMDP configuration (what results are keyed by)."""
    data = config.to_dict() if isinstance(config, CCSConfig) else config
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
