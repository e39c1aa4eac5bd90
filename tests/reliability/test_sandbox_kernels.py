"""Compiled code inside the sandbox: a plugin's own numba kernel, and a core kernel called with argument
types its warm-up never used, compile inside the agent's read-only root and cache in the agent's private
scratch, which is new for every agent (a cache one agent writes is never read by the next)."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from ccsbench_core.agent import PLANNER_ERROR
from leaderboard.isolation import COMPILED_IN_SANDBOX

from .tools import Cli, run_args, stored_rows, write_dist_info

PLUGIN = textwrap.dedent(
    '''
    """A solver whose first decision compiles two numba kernels inside the sandbox."""
    import os

    import numpy as np
    from numba import njit

    from ccsbench_core.agent import Agent, SolverSpec
    from ccsbench_core.ccs import Drill, Stop
    from ccsbench_core.plugins import hookimpl
    from ccsbench_core.spillpoint import _kernels

    CACHE = os.path.join(os.environ.get("TMPDIR", "/tmp"), "numba-cache")


    @njit(cache=True)
    def own_kernel(x):
        return 2.0 * x + 1.0


    def _cached():
        return sorted(f for _, _, files in os.walk(CACHE) for f in files) if os.path.isdir(CACHE) else []


    class KernelAgent(Agent):
        def __init__(self, pomdp, params, budget, rng):
            self.t = 0
            self._info = {}

        def act(self):
            self.t += 1
            if self.t > 1:
                self._info = {}
                return Stop()
            before = _cached()
            value = own_kernel(1.5)
            xs = np.linspace(0.0, 1.0, 5).astype(np.float32)  # float32: a signature no warm-up compiled
            core = float(_kernels.interpolate(xs, xs * 2, np.float32(0.25)))
            self._info = {"cache_before": before, "cache_after": _cached(), "values": [value, core]}
            return Drill(0.5)

        def observe(self, action, observation):
            pass

        @property
        def info(self):
            return dict(self._info)


    @hookimpl
    def ccsbench_solvers():
        return [SolverSpec("kernel-compiler", "0.1", "compiles numba kernels in the sandbox", KernelAgent)]
    '''
)


@pytest.fixture(scope="module")
def kernel_cli(tmp_path_factory) -> Cli:
    site = write_dist_info(
        tmp_path_factory.mktemp("kernel-site"), "ccsbench-kernelplugin", "0.1",
        {"kernelplugin": "ccsbench_kernelplugin"}, files=["ccsbench_kernelplugin.py"],
    )  # fmt: skip
    (site / "ccsbench_kernelplugin.py").write_text(PLUGIN)
    return Cli(site, tmp_path_factory.mktemp("kernel-cwd"))


def test_kernels_compile_in_the_sandbox_and_cache_only_in_the_agents_own_scratch(
    kernel_cli, scenario_file, tmp_path: Path
):
    db = tmp_path / "kernels.sqlite"
    result = kernel_cli.run(*run_args(scenario_file, db, ["kernel-compiler"], "--workers", "1"))
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    assert len(rows) == 2
    for row in rows.values():
        assert row.fault is None, row.fault_detail
        first = row.trajectory["agent_info"][0]
        assert PLANNER_ERROR not in first
        assert first["values"] == [4.0, 0.5]
        # compiled inside the sandbox (the agent's own kernel, and the core one for float32), and reported
        compiled = first[COMPILED_IN_SANDBOX]
        assert any(name.endswith("own_kernel") for name in compiled)
        assert "ccsbench_core.spillpoint._kernels.interpolate" in compiled
        # cached in this agent's scratch: empty when the agent started, so no agent reads another's cache
        assert first["cache_before"] == []
        assert any(name.endswith(".nbc") for name in first["cache_after"])
    assert "sandbox" in json.dumps(next(iter(rows.values())).machine)
