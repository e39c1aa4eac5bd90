"""Fuzzing the input parsers and the physics/POMDP entry points: only the documented ValueError escapes.

Each property runs :data:`EXAMPLES` cases: a few thousand under the ``ci`` hypothesis profile (``.ci/run``),
fewer in the default ``dev`` profile. Inputs mix well-formed values, values just outside the accepted
ranges, non-finite and huge numbers, wrong types and arbitrary JSON/text.
"""

from __future__ import annotations

import copy
import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ccsbench_core import spillpoint
from ccsbench_core.agent import Parameter, SolverSpec
from ccsbench_core.ccs import CCSConfig, Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.plugins import format_solver, parse_solver
from ccsbench_core.scenarios import generate, load_file, parse

CI = os.environ.get("HYPOTHESIS_PROFILE") == "ci"
#: Cases per property: the issue asks for at least a few thousand in CI.
EXAMPLES = 2000 if CI else 100
fuzz = settings(
    max_examples=EXAMPLES, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much]
)


def only_value_error(call, *args, **kwargs):
    """Run ``call``; a ValueError is the documented refusal, anything else fails the property."""
    try:
        return call(*args, **kwargs)
    except ValueError:
        return None


# ---------------------------------------------------------------------------------------------------------
# values

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-2.0, 2.0),
    st.integers(-(10**20), 10**20),
    st.sampled_from([0, 0.0, -0.0, 1e-300, 1e308, -1e308, 0.5, 1.0]),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=8))
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=10)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


# ---------------------------------------------------------------------------------------------------------
# scenario parser

FIELDS = ("id", "description", "config", "realizations")
BASE_DOCUMENTS = [generate("fuzz-v1", "fuzzed", n, seed=seed) for n in (1, 2, 3) for seed in (0, 1)]
REALIZATION_FIELDS = ("lobe", "center", "elev", "porosity", "seed")


@st.composite
def scenario_documents(draw):
    """A valid scenario set with a few random edits: values replaced, fields removed or added."""
    document = copy.deepcopy(BASE_DOCUMENTS[draw(st.integers(0, len(BASE_DOCUMENTS) - 1))])
    for _ in range(draw(st.integers(0, 4))):
        target = draw(st.sampled_from(["top", "realization", "realizations"]))
        if target == "top":
            container, keys = document, FIELDS
        elif target == "realizations":
            document["realizations"] = draw(st.one_of(json_values, st.just([])))
            continue
        else:
            if not isinstance(document.get("realizations"), list) or not document["realizations"]:
                continue
            index = draw(st.integers(0, len(document["realizations"]) - 1))
            container, keys = document["realizations"][index], REALIZATION_FIELDS
            if not isinstance(container, dict):
                continue
        key = draw(st.one_of(st.sampled_from(keys), st.text(max_size=6)))
        action = draw(st.sampled_from(["replace", "delete"]))
        if action == "delete":
            container.pop(key, None)
        else:
            container[key] = draw(json_values)
    return document


@fuzz
@given(scenario_documents())
def test_scenario_parser_near_valid_documents(document):
    result = only_value_error(parse, document)
    if result is not None:
        assert len(result) == len(document["realizations"])
        assert result.hash == parse(document).hash


@fuzz
@given(json_values)
def test_scenario_parser_arbitrary_json(document):
    only_value_error(parse, document)


@settings(max_examples=max(EXAMPLES // 5, 50))
@given(st.binary(max_size=200) | json_values.map(lambda v: json.dumps(v).encode()))
def test_scenario_file_loader_arbitrary_bytes(tmp_path_factory, data):
    path = tmp_path_factory.getbasetemp() / "fuzzed-set.json"
    path.write_bytes(data)
    only_value_error(load_file, path)


# ---------------------------------------------------------------------------------------------------------
# solver strings and parameters

SOLVER_ALPHABET = "abz09_-.:[]=,'\" eE+-truefalsTRUE"
SPEC = SolverSpec(
    "fuzz-solver",
    "1",
    "parameters of every kind",
    factory=lambda *a: None,
    parameters={
        "depth": Parameter(int, 10, "an integer", low=1, high=10**6),
        "c": Parameter(float, 1.0, "a bounded float", low=0.0, high=100.0),
        "flag": Parameter(bool, False, "a boolean"),
        "mode": Parameter(str, "fast", "a choice", choices=("fast", "slow")),
        "scale": Parameter(float, 1.0, "an unbounded float"),
    },
)


@fuzz
@given(st.text(alphabet=SOLVER_ALPHABET, max_size=40) | st.text(max_size=40))
def test_solver_string_parser(text):
    parsed = only_value_error(parse_solver, text)
    if parsed is not None:
        name, overrides = parsed
        text = only_value_error(format_solver, name, overrides)
        if text is not None:
            assert parse_solver(text) == (name, overrides)


@fuzz
@given(
    st.dictionaries(
        st.sampled_from([*SPEC.parameters, "unknown"]),
        st.one_of(scalars, st.text(alphabet=SOLVER_ALPHABET, max_size=12)),
        max_size=5,
    )
)
def test_solver_parameters_resolve(overrides):
    resolved = only_value_error(SPEC.resolve, overrides)
    if resolved is not None:
        assert set(resolved) == set(SPEC.parameters)
        for name, value in resolved.items():
            assert isinstance(value, SPEC.parameters[name].kind)


@fuzz
@given(st.sampled_from(sorted(SPEC.parameters)), st.text(alphabet=SOLVER_ALPHABET, max_size=16))
def test_solver_string_to_validated_parameters(name, value):
    """The command-line path: text -> parse_solver -> SolverSpec.resolve."""
    parsed = only_value_error(parse_solver, f"fuzz-solver[{name}={value}]")
    if parsed is not None:
        only_value_error(SPEC.resolve, parsed[1])


@pytest.mark.parametrize("value", [float("inf"), 2.0**64, -(2**63) - 1, "1e999", "99999999999999999999"])
def test_int_parameter_beyond_int64(value):
    overrides = parse_solver(f"fuzz-solver[depth={value}]")[1] if isinstance(value, str) else {"depth": value}
    only_value_error(SPEC.resolve, overrides)


# ---------------------------------------------------------------------------------------------------------
# physics and POMDP entry points

GRID = np.linspace(0.0, 1.0, 11)
arrays = st.one_of(
    st.lists(numbers, max_size=12),
    st.lists(st.floats(0.0, 1.0), min_size=3, max_size=12).map(sorted),
    st.lists(st.lists(st.floats(-1, 1), min_size=1, max_size=4), max_size=3),
    st.just(GRID),
    st.just(np.sin(5 * GRID)),
)
surfaces = st.one_of(
    st.tuples(st.just(GRID), st.lists(st.floats(-1, 1), min_size=11, max_size=11)),
    st.tuples(arrays, arrays),
)


@fuzz
@given(scalars, scalars, scalars)
def test_paper_surface(lobe, center, elev):
    result = only_value_error(spillpoint.paper_surface, lobe, center, elev)
    if result is not None:
        assert result[1].shape == (51,)


@fuzz
@given(surfaces, scalars, scalars, scalars)
def test_inject_and_capacity(surface, x_inj, volume, porosity):
    x, h = surface
    plume = only_value_error(spillpoint.inject, x, h, x_inj, volume, porosity)
    if plume is not None:
        assert plume.trapped >= 0 and plume.exited >= 0
        assert math.isclose(plume.trapped + plume.exited, float(volume), rel_tol=1e-9, abs_tol=1e-12)
    only_value_error(spillpoint.capacity, x, h, x_inj, porosity)
    only_value_error(spillpoint.max_capacity, x, h, porosity)


@fuzz
@given(surfaces, st.one_of(scalars, arrays), st.one_of(numbers, arrays), st.one_of(numbers, arrays), arrays)
def test_batch_entry_points(surface, x_inj, volumes, porosities, x_obs):
    x, h = surface
    only_value_error(spillpoint.inject_batch, x, h, x_inj, volumes, porosities)
    only_value_error(spillpoint.observe_batch, x, h, x_inj, volumes, porosities, x_obs)


def test_observe_batch_with_scalar_volumes():
    only_value_error(spillpoint.observe_batch, GRID, GRID, 0.5, 0.0, 1.0, GRID)


POMDP = SpillpointPOMDP(CCSConfig.paper())
actions = st.one_of(
    st.builds(Drill, numbers),
    st.builds(Drill, st.sampled_from(CCSConfig.paper().drill_locations)),
    st.builds(Inject, numbers),
    st.builds(Inject, st.sampled_from(CCSConfig.paper().injection_rates)),
    st.builds(Observe, st.lists(numbers, max_size=4).map(tuple)),
    st.builds(Observe, st.sampled_from(CCSConfig.paper().observation_configurations)),
    st.just(Stop()),
    scalars,
)


def test_pomdp_state_from_realization_of_a_wrong_type():
    only_value_error(POMDP.state_from_realization, 0.1, None, 0.2, 1.0)


@fuzz
@given(st.tuples(numbers, numbers, numbers, numbers), st.lists(actions, max_size=6), st.integers(0, 2**32))
def test_pomdp_state_and_gen(params, plan, seed):
    state = only_value_error(POMDP.state_from_realization, *params)
    if state is None:
        return
    rng = np.random.default_rng(seed)
    for action in plan:
        step = only_value_error(POMDP.gen, state, action, rng)
        if step is None:
            continue
        state = step.next_state
        assert math.isfinite(step.reward) or step.reward == -math.inf


CONFIG_FIELDS = ("dt", "discount", "grid_nodes", "max_steps", "sigma_drill", "leak_threshold")
CONFIG_TUPLES = ("prior_lobe", "prior_porosity", "injection_rates", "drill_locations")


@fuzz
@given(
    st.text(max_size=20) | st.sampled_from(["paper", "original-package", "Paper", ""]),
    st.dictionaries(st.sampled_from(CONFIG_FIELDS), numbers, max_size=3),
    st.dictionaries(st.sampled_from(CONFIG_TUPLES), st.lists(numbers, max_size=3).map(tuple), max_size=2),
)
def test_config_presets_and_settings(name, values, tuples):
    only_value_error(CCSConfig.preset, name)
    only_value_error(CCSConfig, **values, **tuples)
