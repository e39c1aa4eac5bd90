"""Shared test configuration: hypothesis profiles.

Profiles (choose with the environment variable ``HYPOTHESIS_PROFILE``, default ``dev``):

* ``dev``: fast feedback while developing, 50 examples per property;
* ``ci``: the thorough run of ``.ci/run``, 500 examples per property, no deadline (the first call of a
  numba kernel compiles it), derandomized so that a CI failure reproduces on every machine, and the
  failing example printed as a reproduction blob.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

_SLOW_DATA = [HealthCheck.too_slow, HealthCheck.data_too_large]

settings.register_profile("dev", max_examples=50, deadline=None, suppress_health_check=_SLOW_DATA)
settings.register_profile(
    "ci",
    max_examples=500,
    deadline=None,
    derandomize=True,
    print_blob=True,
    suppress_health_check=_SLOW_DATA,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
