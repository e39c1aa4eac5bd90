"""The physics kit itself: it fails broken implementations, runs custom surfaces and variants without the
optional callables, and its pytest class, CLI and missing-hypothesis error work as documented."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import strategies as st

from ccsbench_core import spillpoint
from ccsbench_core.physics_kit import (
    CONTRACT,
    FAMILIES,
    PROPERTIES,
    Case,
    PhysicsImplementation,
    cases_from_surfaces,
    physics_tests,
    run_physics_checks,
)
from ccsbench_core.physics_kit.cli import FAMILY_NAMES
from ccsbench_core.physics_kit.runner import FAILED, PASSED, SKIPPED, builtin_families
from leaderboard.cli import main

PAPER = {"paper": FAMILIES["paper"]}


def _status(report, prop: str, family: str = "paper") -> str:
    (result,) = [r for r in report.results if (r.property, r.family) == (prop, family)]
    return result.status


def _lossy_inject(x, h, x_inj, volume, porosity):
    """Loses 1% of every injection."""
    return spillpoint.inject(x, h, x_inj, 0.99 * volume, porosity)


def test_an_inject_that_loses_one_percent_fails_the_kit():
    lossy = PhysicsImplementation(inject=_lossy_inject, capacity=spillpoint.capacity, name="lossy")
    report = run_physics_checks(lossy, PAPER, examples=20, random_seed=1)
    assert not report.ok
    assert _status(report, "conservation") == FAILED
    assert _status(report, "trapped_and_exited_from_the_lake_geometry") == FAILED
    failure = next(r for r in report.failures if r.property == "conservation")
    assert "!= injected" in failure.message
    assert "Case(family='paper', x=np.array([" in failure.message  # the falsifying example, paste-able
    # no batch functions: those properties are skipped with the reason, not passed
    assert _status(report, "inject_batch_agrees_exactly_with_inject") == SKIPPED
    assert len(report.results) == len(PROPERTIES)
    assert "conservation" in report.table() and "failed" in report.table()


def test_the_lake_geometry_catches_what_the_conservation_contract_cannot():
    """Bookkeeping right (trapped + exited == V by construction) but the lakes of 0.99·V: the contract
    passes, its independent twin fails."""

    def inject(x, h, x_inj, volume, porosity):
        plume = spillpoint.inject(x, h, x_inj, volume, porosity)
        return dataclasses.replace(plume, lakes=spillpoint.inject(x, h, x_inj, 0.99 * volume, porosity).lakes)

    impl = PhysicsImplementation(inject=inject, capacity=spillpoint.capacity, name="lakes-off")
    names = ["conservation", "trapped_and_exited_from_the_lake_geometry"]
    report = run_physics_checks(impl, PAPER, examples=50, properties=names, random_seed=2)
    assert [r.status for r in report.results] == [PASSED, FAILED]


def test_the_reference_model_catches_a_porosity_error_the_scaling_contract_cannot():
    """Effective porosity 1.01·ρ everywhere: capacity and trapped stay linear in ρ (the contract passes),
    but differ from ρ × the reference capacity (its independent twin fails)."""
    impl = PhysicsImplementation(
        inject=lambda x, h, x_inj, volume, rho: spillpoint.inject(x, h, x_inj, volume, 1.01 * rho),
        capacity=lambda x, h, x_inj, rho: spillpoint.capacity(x, h, x_inj, 1.01 * rho),
        name="porosity-off",
    )
    names = ["porosity_scaling", "porosity_scaling_by_the_reference_model"]
    report = run_physics_checks(impl, PAPER, examples=50, properties=names, random_seed=3)
    assert [r.status for r in report.results] == [PASSED, FAILED]


@st.composite
def gaussian_bumps(draw) -> tuple[np.ndarray, np.ndarray]:
    """A custom surface generator: 1 to 4 Gaussian bumps on a uniform grid of 5 to 40 nodes."""
    x = np.linspace(0.0, 2.0, draw(st.integers(5, 40)))
    centers = draw(st.lists(st.floats(0.1, 1.9), min_size=1, max_size=4))
    widths = draw(st.lists(st.floats(0.05, 0.5), min_size=len(centers), max_size=len(centers)))
    h = sum(np.exp(-(((x - c) / w) ** 2)) for c, w in zip(centers, widths, strict=True))
    return x, h


def test_a_custom_surface_generator_runs_every_property_on_the_builtin_physics():
    families = {"bumps": cases_from_surfaces(gaussian_bumps(), "bumps")}
    report = run_physics_checks(families=families, examples=15, random_seed=4)
    assert [(r.property, r.message) for r in report.results if r.status != PASSED] == []
    assert {r.family for r in report.results} == {"bumps"}
    assert all(r.examples >= 1 for r in report.results)


def test_an_implementation_without_the_optional_callables_reads_plume_observe():
    plain = PhysicsImplementation(inject=spillpoint.inject, capacity=spillpoint.capacity, name="plain")
    report = run_physics_checks(plain, PAPER, examples=10, random_seed=5)
    statuses = {r.property: r.status for r in report.results}
    assert statuses.pop("inject_batch_agrees_exactly_with_inject") == SKIPPED
    assert statuses.pop("observe_batch_agrees_exactly_with_observe") == SKIPPED
    assert set(statuses.values()) == {PASSED}


def test_physics_tests_builds_one_pytest_test_per_property():
    lossy = PhysicsImplementation(inject=_lossy_inject, capacity=spillpoint.capacity, name="lossy")
    test_class = physics_tests(implementation=lossy, families=PAPER, examples=10)
    tests = {name for name in vars(test_class) if name.startswith("test_")}
    assert tests == {f"test_{p}" for p in PROPERTIES}
    instance = test_class()
    with pytest.raises(AssertionError, match="!= injected"):
        instance.test_conservation(family="paper")
    instance.test_mirror_symmetry(family="paper")  # the 1% loss does not break the symmetry
    with pytest.raises(pytest.skip.Exception, match="lossy has no inject_batch"):
        instance.test_inject_batch_agrees_exactly_with_inject(family="paper")


def test_run_physics_checks_rejects_bad_arguments():
    with pytest.raises(ValueError, match=r"^examples: expected an integer >= 1"):
        run_physics_checks(examples=0)
    with pytest.raises(ValueError, match=r"^property: unknown 'no_such'"):
        run_physics_checks(properties=["no_such"], examples=1)
    with pytest.raises(ValueError, match=r"^family: unknown 'flat'; built in: paper, random, dyadic$"):
        builtin_families(["flat"])
    assert tuple(FAMILIES) == FAMILY_NAMES


def test_cases_are_pasteable_python():
    case = Case([0.0, 1.0, 2.0], [0.0, 1.0, 0.5], 1.5, 1, "mine")  # lists and ints become arrays and floats
    copy = eval(repr(case), {"Case": Case, "np": np})
    assert np.array_equal(copy.x, case.x) and np.array_equal(copy.h, case.h) and copy.h.dtype == np.float64
    assert (copy.x_inj, copy.porosity, copy.family) == (1.5, 1.0, "mine") and type(copy.porosity) is float


def test_cli_check_physics_prints_the_table_and_exits_zero(capsys):
    argv = ["check-physics", "--examples", "3", "--family", "paper", "dyadic", "--property", "conservation"]
    assert main([*argv, "mirror_symmetry", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split() == ["property", "family", "examples", "result"]
    assert lines[2].split() == ["conservation", "paper", "3", "passed"]
    assert lines[5].split() == ["mirror_symmetry", "dyadic", "3", "passed"]
    assert "ccsbench_core.spillpoint: 4 of 4 passed, 0 failed" in out


def test_cli_check_physics_rejects_an_unknown_family(capsys):
    assert main(["check-physics", "--family", "flat"]) == 2
    assert "family: unknown 'flat'" in capsys.readouterr().err
    assert main(["check-physics", "--examples", "0"]) == 2


def test_without_hypothesis_the_kit_imports_and_says_what_to_install():
    code = (
        "import sys; sys.modules['hypothesis'] = None\n"
        "import ccsbench_core.physics_kit as kit\n"
        "assert kit.SPILLPOINT.capacity is not None\n"
        "from ccsbench_core.physics_kit import reference\n"
        "try:\n"
        "    kit.run_physics_checks\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
        "from leaderboard.cli import main\n"
        "print('exit', main(['check-physics', '--examples', '1']))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    hint = "pip install 'ccsbench[physics-kit]'"
    assert result.stdout.splitlines() == [
        f"the ccsbench physics kit needs hypothesis, which is not installed: {hint}",
        "exit 1",
    ]
    assert hint in result.stderr


DOC = Path(__file__).resolve().parents[2] / "docs" / "physics-kit.md"


def test_the_docs_list_every_property_with_its_kind_and_twins():
    rows = {}
    for line in DOC.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`") and cells[1] in ("contract", "independent"):
            rows[cells[0].strip("`")] = (cells[1], cells[3])
    assert list(rows) == list(PROPERTIES)
    for name, (kind, twins) in rows.items():
        prop = PROPERTIES[name]
        assert kind == ("contract" if prop.kind == CONTRACT else "independent"), name
        assert [t.strip(" `") for t in twins.split(",") if t.strip()] == list(prop.twins), name


def test_the_docs_custom_surface_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.DOTALL)
    namespace: dict = {}
    exec(blocks[-1], namespace)
    test_class = namespace["TestPhysics"]
    assert list(test_class.families) == ["paper", "random", "dyadic", "bumps"]
    test_class().test_trapped_and_exited_from_the_lake_geometry(family="bumps")
