"""The kit's one optional dependency, hypothesis: every module of the kit that needs it imports it from here,
so that a missing install says how to get it."""

from __future__ import annotations

INSTALL_HINT = "pip install 'ccsbench[physics-kit]'"

try:
    from hypothesis import HealthCheck, assume, given, seed, settings
    from hypothesis import strategies as st
except ImportError as exc:  # pragma: no cover - exercised by a test that hides hypothesis
    raise ImportError(
        f"the ccsbench physics kit needs hypothesis, which is not installed: {INSTALL_HINT}"
    ) from exc

__all__ = ["INSTALL_HINT", "HealthCheck", "assume", "given", "seed", "settings", "st"]
