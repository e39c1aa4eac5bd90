"""The author's front door: one lazy import of the public API, a SolverSpec named by its entry point, an
agent class as its own factory, and the shared belief parameter."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import ccsbench_core
from ccsbench_core import beliefs
from ccsbench_core.agent import Budget, SolverSpec
from ccsbench_core.plugins import PluginSource, discover


def test_importing_the_core_loads_none_of_its_modules():
    code = (
        "import sys, ccsbench_core\n"
        "print(sorted(m for m in sys.modules if m.startswith(('ccsbench_core.', 'numpy'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_public_name_is_its_defining_modules_object():
    import importlib

    for name, module in ccsbench_core._EXPORTS.items():
        assert getattr(ccsbench_core, name) is getattr(importlib.import_module(module), name), name
    assert set(ccsbench_core.__all__) == {"__version__", *ccsbench_core._EXPORTS}
    # no public name is also a submodule: importing the submodule would replace the name on the package
    import pkgutil

    submodules = {m.name for m in pkgutil.iter_modules(ccsbench_core.__path__)}
    assert set(ccsbench_core._EXPORTS) & submodules == set()
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        ccsbench_core.nothing  # noqa: B018


class Echo(ccsbench_core.Agent):
    """An agent class with the factory's signature: its own factory."""

    def __init__(self, pomdp, params, budget, rng):
        self.pomdp, self.params = pomdp, params

    def act(self):
        return ccsbench_core.Stop()

    def observe(self, action, observation):
        pass


SPEC = SolverSpec("echo", "1.0", "stops at once", Echo, {"x": ccsbench_core.Parameter(int, 3, "a number")})


@pytest.mark.parametrize("target", [SPEC, [SPEC], (SPEC,)], ids=["spec", "list", "tuple"])
def test_an_entry_point_may_name_its_solver_specs_directly(target):
    registry = discover(
        [PluginSource("echo-plugin", lambda: target, "ccsbench-echo", "1.0")], entry_points=False
    )
    assert registry.broken == [] and list(registry.solvers) == ["echo"]
    agent = registry.spec("echo").build(
        ccsbench_core.SpillpointPOMDP(), {"x": 5}, Budget(), np.random.default_rng(0)
    )
    assert isinstance(agent, Echo) and agent.params == {"x": 5}


def test_a_spec_list_with_something_else_is_a_broken_plugin():
    registry = discover([PluginSource("mixed", lambda: [SPEC, "not a spec"])], entry_points=False)
    assert registry.solvers == {} and "hookimpl" in registry.broken[0].error


def test_the_belief_parameter_lists_the_posteriors_it_allows():
    every = beliefs.belief_parameter("paper-sir")
    assert every.choices == beliefs.POSTERIORS and every.default == "paper-sir"
    assert all(f"{name} (" in every.doc for name in beliefs.POSTERIORS)
    some = beliefs.belief_parameter("smc", ("smc", "paper-sir"))
    assert some.choices == ("smc", "paper-sir") and "bootstrap" not in some.doc
    with pytest.raises(ValueError, match="belief: choices and default must be among"):
        beliefs.belief_parameter("kalman")
    with pytest.raises(ValueError, match="belief"):
        beliefs.belief_parameter("smc", ("paper-sir",))


def test_no_shipped_solver_lists_the_posteriors_by_hand():
    registry = discover()
    for name, entry in registry.solvers.items():
        belief = entry.spec.parameters.get("belief")
        if belief is not None:
            assert set(belief.choices) <= set(beliefs.POSTERIORS), name
            assert belief.doc == beliefs.belief_parameter(belief.default, belief.choices).doc, name
