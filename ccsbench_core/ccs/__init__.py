"""The CCS POMDP of Corso et al. (2022): safe CO2 injection on a 2D spillpoint model.

State s = (θ, x_inj, V_injected, V_trapped, V_exited, stopped) with θ = (h_lobe, h_center, h_elev, ρ) the
hidden surface parameters and porosity. Actions: before drilling only ``Drill(x)``; afterwards
``Inject(rate)``, ``Observe(configuration)`` and ``Stop()``. The transition is deterministic given θ
(exact spillpoint physics, :mod:`ccsbench_core.spillpoint`); observations are noisy:

* always: the two noiseless leak sensors at the domain ends (1 on a side once any CO2 has exited there);
* after ``Drill(x)``: the top-surface height at the first node with x_node >= x, plus N(0, σ_drill²);
* after ``Observe(locations)``: per location (top height + N(0, σ_height²), thickness + N(0, σ_thickness²))
  where there is CO2, and exactly (0, 0) where there is none.

Reward (equation 1 of the paper):
    R(s, a, s') = λ_leak·1{ΔV_exited > ε_leak} + λ_exited·ΔV_exited + λ_trapped·ΔV_trapped + λ_obs·N_obs,
with N_obs the number of sensor locations of an Observe action and ε_leak = eps(Float32) ≈ 1.19e-7 as in
the paper's code. Stop is absorbing (terminal).

Where the paper's text and its code differ (see docs/ccs-pomdp.md and REFERENCE-NOTES): λ_obs is per
location (-0.1), which equals the code's -0.3 / -0.7 per configuration; the leak indicator uses the code's
threshold; the drill observation is the code's (first node at or after the drill location, σ = 0.001); the
package defaults of the original (λ_leak -10, λ_exited -10000, σ_height 0.1, σ_thickness 0.02) are the
``original-package`` preset, the experiment's numbers the ``paper`` preset. The constrained variants of
the later literature (``cpomdp-icaps23``, ``cobets-icra24``, ``ccpomdp-ijcai24``, docs/variants.md) add
a cost per step (exited volume, or the first exit) and a constraint (``SpillpointPOMDP.constraint``).
The physics differs from the original code on purpose: lakes that filled upstream stay full after a
merge, and depths are exact.

The package: ``config`` (actions, observations, :class:`CCSConfig`), ``model`` (:class:`CCSState`,
:class:`SpillpointPOMDP`), ``replay`` (a history replayed for all θ at once), ``metrics`` (the Table 1
metrics) and ``codec`` (JSON of actions and observations).
"""

from ccsbench_core.ccs.codec import ACTION_TYPES, decode_action, decode_observation
from ccsbench_core.ccs.config import (
    FLOAT32_EPS,
    Action,
    CCSConfig,
    CCSObservation,
    Drill,
    Inject,
    Observe,
    Stop,
    config_hash,
)
from ccsbench_core.ccs.metrics import TABLE1_METRICS, episode_metrics
from ccsbench_core.ccs.model import CCSState, SpillpointPOMDP

__all__ = [
    "ACTION_TYPES",
    "FLOAT32_EPS",
    "TABLE1_METRICS",
    "Action",
    "CCSConfig",
    "CCSObservation",
    "CCSState",
    "Drill",
    "Inject",
    "Observe",
    "SpillpointPOMDP",
    "Stop",
    "config_hash",
    "decode_action",
    "decode_observation",
    "episode_metrics",
]
