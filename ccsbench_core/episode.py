"""An episode's randomness: the one place that turns an episode key into the environment's and the agent's
streams (and a realization into the true state).

The randomness of episode (scenario set content hash H, POMDP configuration hash C, scenario index i,
repetition k) is keyed by a 256-bit key K:

    environment seed = HMAC-SHA256(K, "environment" ‖ H ‖ C ‖ i ‖ k)     (256 bits, observation noise)
    agent seed       = HMAC-SHA256(K, "agent" ‖ H ‖ C ‖ i ‖ k)[:16]      (128 bits, a plain integer)
    agent seed       = HMAC-SHA256(K, "agent" ‖ H ‖ C ‖ i ‖ k ‖ S)[:16]  (seed scheme "per-solver")

(‖: the canonical JSON list of the parts; S the solver string of the leaderboard entry). Which agent
derivation a store uses is its **seed scheme** (:data:`SEED_SCHEMES`, recorded in the store's meta):
``"common"`` (every solver's agent gets the same seed at the same episode; every store written before the
scheme was recorded, and every store that imports a published secret of such a table, keeps it, so the
published tables reproduce) or ``"per-solver"`` (new stores: each solver's agent has a stream of its own,
so no two solvers' agents can coordinate through a shared stream). The environment's seed is the same
for every solver in both. The leaderboard uses its results store's **secret** as K
(created with :func:`new_secret` when the store is created, never shown to agents): the agent receives only
its seed as an integer, so its Generator's seed material is an HMAC output that reveals neither the
scenario, nor the environment's noise, nor anything else. Every solver of one store meets the same truth
and the same noise (common random numbers: comparisons are paired), and a rerun on the same store is
bit-identical; a third party reproduces a published store with its revealed secret (``ccsbench secret``).

Local tools that have no store (``ccsbench render`` without ``--db``, the Gymnasium env's
``options={"scenario_set": ...}``) use :func:`public_seeds`, the same construction with the published key
:data:`PUBLIC_KEY`: anyone can compute those streams, which is what a tool replaying a scenario wants and
what a leaderboard must not use.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "PUBLIC_KEY",
    "SECRET_BYTES",
    "SEED_SCHEMES",
    "EpisodeSeeds",
    "episode_seeds",
    "new_secret",
    "parse_secret",
    "prior_draw_seed",
    "public_seeds",
    "seed_solver",
    "true_state",
]

SECRET_BYTES = 32
#: The agent-seed derivations (see the module docstring); the first is that of stores without a record.
SEED_SCHEMES = ("common", "per-solver")
#: The key of the public streams of local tools (not a secret: see the module docstring).
PUBLIC_KEY = b"ccsbench public episode streams"


def new_secret() -> bytes:
    """A fresh store secret."""
    return secrets.token_bytes(SECRET_BYTES)


def parse_secret(text: str) -> bytes:
    """A secret from its hex form; ValueError naming the accepted form."""
    try:
        secret = bytes.fromhex(text.strip())
    except ValueError:
        secret = b""
    if len(secret) != SECRET_BYTES:
        raise ValueError(f"--secret: expected {2 * SECRET_BYTES} hexadecimal digits, got {text[:80]!r}")
    return secret


def _digest(secret: bytes, purpose: str, *parts: object) -> bytes:
    message = json.dumps([purpose, *parts], separators=(",", ":")).encode()
    return hmac.new(secret, message, hashlib.sha256).digest()


@dataclass(frozen=True)
class EpisodeSeeds:
    """The environment's and the agent's seed of one episode (see the module docstring)."""

    environment: int
    agent: int

    def to_dict(self) -> dict[str, str]:
        """JSON form (hex strings: exact beyond 2**53)."""
        return {"environment": f"{self.environment:064x}", "agent": f"{self.agent:032x}"}

    def environment_rng(self) -> np.random.Generator:
        """The environment's observation-noise stream."""
        return np.random.default_rng(np.random.SeedSequence(self.environment))

    def agent_rng(self) -> np.random.Generator:
        """The agent's Generator: seeded with the plain integer, so its seed material is that integer."""
        return np.random.default_rng(self.agent)

    def extra_rng(self) -> np.random.Generator:
        """A third stream, independent of both (observer beliefs of ``ccsbench render``)."""
        return np.random.default_rng(np.random.SeedSequence(self.environment).spawn(1)[0])


def episode_seeds(
    secret: bytes,
    scenario_set_hash: str,
    config_hash: str,
    index: int,
    repetition: int,
    solver: str | None = None,
) -> EpisodeSeeds:
    """The seeds of episode (index, repetition) of a scenario set and POMDP configuration; with ``solver``
    (a solver string), the agent's seed of the ``"per-solver"`` scheme, else of the ``"common"`` one."""
    key = (scenario_set_hash, config_hash, int(index), int(repetition))
    agent_key = key if solver is None else (*key, str(solver))
    return EpisodeSeeds(
        environment=int.from_bytes(_digest(secret, "environment", *key), "big"),
        agent=int.from_bytes(_digest(secret, "agent", *agent_key)[:16], "big"),
    )


def seed_solver(seed_scheme: str, solver: str) -> str | None:
    """The ``solver`` argument of :func:`episode_seeds` for the solver string ``solver`` in a store of
    ``seed_scheme`` (:data:`SEED_SCHEMES`): the string itself under ``"per-solver"``, None under
    ``"common"``."""
    if seed_scheme not in SEED_SCHEMES:
        raise ValueError(f"seed_scheme: expected one of {list(SEED_SCHEMES)}, got {seed_scheme!r}")
    return solver if seed_scheme == "per-solver" else None


def public_seeds(scenario_set_hash: str, config_hash: str, index: int, repetition: int) -> EpisodeSeeds:
    """The public seeds of an episode (see the module docstring): for local tools, never the leaderboard."""
    return episode_seeds(PUBLIC_KEY, scenario_set_hash, config_hash, index, repetition)


def true_state(pomdp: Any, realization: Mapping[str, float] | Any) -> Any:
    """The initial state of ``realization`` ({lobe, center, elev, porosity}, a mapping or an object with
    those attributes) in a POMDP with ``state_from_realization`` (the CCS POMDP)."""
    names = ("lobe", "center", "elev", "porosity")
    values = [realization[n] if isinstance(realization, Mapping) else getattr(realization, n) for n in names]
    return pomdp.state_from_realization(*values)


def prior_draw_seed(secret: bytes, n: int, preset: str) -> int:
    """The seed of the secret draw ``prior:N@preset`` of a store (see ``ccsbench_core.scenarios``)."""
    return int.from_bytes(_digest(secret, "prior-draw", int(n), preset), "big")
