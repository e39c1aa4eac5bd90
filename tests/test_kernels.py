"""The kernel registry (ccsbench_core.kernels): every kernel module of the core has a warm-up, the warm-ups
compile every kernel from a cold cache, nothing compiles after them while the shipped planners play, and
a kernel redirected to a private cache compiles where the read-only tree would refuse it."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import textwrap
import types

import numpy as np
import pytest
from numba import njit

from ccsbench_core import kernels


def test_every_kernel_module_of_the_core_is_covered_by_a_warm_up():
    kernels.import_core()
    defining = {name.rsplit(".", 1)[0] for name in kernels.dispatchers()}
    # the modules known to hold kernels today are among them (the scan finds what is there)
    assert {
        "ccsbench_core.spillpoint._kernels",
        "ccsbench_core.beliefs.importance",
        "ccsbench_core._compiled.ccs",
        "ccsbench_core._compiled.ccs_uct",
        "ccsbench_core._compiled.finite",
    } <= defining
    assert kernels.uncovered_modules() == []


def test_a_kernel_module_without_a_warm_up_stops_the_warm_up_and_is_named(monkeypatch):
    module = types.ModuleType("ccsbench_core.zz_unregistered")
    exec("def double(x):\n    return 2 * x\n", module.__dict__)
    module.double = njit(cache=False)(module.double)
    monkeypatch.setitem(sys.modules, module.__name__, module)
    assert kernels.uncovered_modules() == ["ccsbench_core.zz_unregistered"]
    with pytest.raises(kernels.KernelRegistryError, match=r"ccsbench_core\.zz_unregistered"):
        kernels.warm_all()
    monkeypatch.setattr(kernels, "_WARM_UPS", dict(kernels._WARM_UPS))
    kernels.warm_up(covers=[module.__name__])(lambda: None)  # registered: covered from then on
    assert kernels.uncovered_modules() == []


def test_modules_whose_optional_dependency_is_missing_are_skipped_and_others_fail(monkeypatch):
    real = importlib.import_module

    def fake(name, *args):
        if name == "ccsbench_core.physics_kit._hypothesis":
            try:
                raise ModuleNotFoundError("No module named 'hypothesis'", name="hypothesis")
            except ModuleNotFoundError as missing:
                raise ImportError("the physics kit needs hypothesis") from missing
        if name == "ccsbench_core.models.tiger" and broken:
            raise ModuleNotFoundError("No module named 'ccsbench_core.gone'", name="ccsbench_core.gone")
        return real(name, *args)

    broken = False
    monkeypatch.setattr(importlib, "import_module", fake)
    assert "ccsbench_core.physics_kit._hypothesis" in kernels.import_core()
    broken = True  # a missing module of the core itself is a bug, never skipped
    with pytest.raises(ModuleNotFoundError, match=r"ccsbench_core\.gone"):
        kernels.import_core()


def test_inlined_kernels_are_not_listed():
    names = kernels.dispatchers(["ccsbench_core.spillpoint._kernels"])
    assert "ccsbench_core.spillpoint._kernels._segment_area" not in names  # inline="always"
    assert "ccsbench_core.spillpoint._kernels.area_above" in names


def test_count_compilations_sees_a_compilation_and_not_a_second_call():
    @njit(cache=False)
    def triple(x):
        return 3 * x

    with kernels.count_compilations() as first:
        triple(1.0)
        triple(2.0)
    with kernels.count_compilations() as second:
        triple(3.0)
        triple(np.int64(3))  # a new type: compiled again
    assert first.count == 1 and first.kernels[0].endswith("triple")
    assert second.count == 1


COLD_WARM_UP = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from ccsbench_core import kernels
    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from ccsbench_core.plugins import discover
    from ccsbench_core.simulate import simulate

    with kernels.count_compilations() as warm:
        kernels.warm_all()
    missing = [n for n, d in kernels.dispatchers().items() if not d.signatures]
    registry = discover()
    played = {}
    with kernels.count_compilations() as after:
        for name, preset in json.loads(sys.argv[1]).items():
            pomdp = SpillpointPOMDP(CCSConfig.preset(preset))
            rng = np.random.default_rng(3)
            state = pomdp.state_from_realization(0.3, 0.5, 0.2, 1.0)
            agent = registry.spec(name).build(pomdp, {}, Budget(tree_queries=20), rng)
            episode = simulate(pomdp, agent, state, rng, max_steps=4)
            played[name] = len(episode.actions)
    print(json.dumps({"warm": warm.count, "missing": missing, "after": after.kernels, "played": played}))
    """
)

#: Every shipped solver with a problem it plays.
SHIPPED = {
    "random": "paper",
    "fixed-schedule": "paper",
    "best-guess-mdp": "paper",
    "pomcpow-basic": "paper",
    "pomcpow-sir": "paper",
    "chance-constrained": "paper",
    "cpomcpow": "cpomdp-icaps23",
    "cpft-dpw": "cpomdp-icaps23",
    "cpomcp-dpw": "cpomdp-icaps23",
    "cobets": "cobets-icra24",
}


def test_from_a_cold_cache_the_warm_ups_compile_every_kernel_and_the_shipped_planners_compile_nothing(
    tmp_path,
):
    """In a new process whose numba cache is empty: the warm-ups compile every kernel of the core, and
    then a few steps of every shipped solver compile nothing more (so nothing is left to compile inside
    the sandbox)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cold")}
    result = subprocess.run(
        [sys.executable, "-c", COLD_WARM_UP, json.dumps(SHIPPED)],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["warm"] > 0  # the cache was cold: the warm-ups compiled
    assert report["missing"] == []
    assert report["after"] == []
    assert set(report["played"]) == set(SHIPPED) and all(n >= 1 for n in report["played"].values())


def test_a_kernel_redirected_to_a_private_cache_caches_there_and_not_in_its_tree(tmp_path):
    """The sandbox's defect: a core kernel whose cache lies in the (read-only) source tree, called with new
    argument types, wrote into that tree. After cache_privately the new compilation is cached in the
    private directory and the tree's cache gets no new file."""
    package = tmp_path / "tree" / "privkernel"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef add(x, y):\n    return x + y\n"
    )
    private = tmp_path / "private"
    script = textwrap.dedent(
        f"""
        import json, os, sys
        sys.path.insert(0, {str(tmp_path / "tree")!r})
        import privkernel
        from ccsbench_core import kernels
        privkernel.add(1.0, 2.0)  # compiled and cached in the tree
        tree = {str(package / "__pycache__")!r}
        before = sorted(os.listdir(tree))
        if sys.argv[1] == "private":
            kernels.cache_privately({str(private)!r})
        privkernel.add(1, 2)  # new types: compiled now
        found = [f for _, _, files in os.walk({str(private)!r}) for f in files]
        print(json.dumps({{"tree_new": sorted(set(os.listdir(tree)) - set(before)), "private": found}}))
        """
    )
    reports = {}
    for mode in ("tree", "private"):
        result = subprocess.run(
            [sys.executable, "-c", script, mode], capture_output=True, text=True, env={**os.environ}
        )
        assert result.returncode == 0, result.stderr[-2000:]
        reports[mode] = json.loads(result.stdout.strip().splitlines()[-1])
    assert any(name.endswith(".nbc") for name in reports["tree"]["tree_new"])  # the unredirected control
    assert reports["private"]["tree_new"] == []
    assert any(name.endswith(".nbc") for name in reports["private"]["private"])
