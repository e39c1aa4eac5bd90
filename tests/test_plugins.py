"""Tests of plugin discovery (guarded, duplicates reported) and of solver-string parsing."""

from __future__ import annotations

import types
from importlib import metadata

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ccsbench_core import plugins
from ccsbench_core.agent import Agent, Parameter, SolverSpec
from ccsbench_core.plugins import (
    PluginSource,
    discover,
    format_solver,
    hookimpl,
    parse_solver,
    parse_value,
)


class _NullAgent(Agent):
    def act(self):
        return 0

    def observe(self, action, observation):
        pass


def _spec(name: str, version: str = "1.0") -> SolverSpec:
    return SolverSpec(
        name=name,
        version=version,
        description=f"{name} for tests",
        factory=lambda pomdp, params, budget, rng: _NullAgent(),
        parameters={"depth": Parameter(int, 3, "search depth", low=1)},
    )


def _plugin(*results) -> object:
    """A plugin object whose hook returns ``results[0]`` (or raises it if it is an exception)."""

    class Plugin:
        @hookimpl
        def ccsbench_solvers(self):
            if isinstance(results[0], Exception):
                raise results[0]
            return results[0]

    return Plugin()


def _source(name, plugin, dist=None, version=None) -> PluginSource:
    return PluginSource.from_object(name, plugin, dist, version)


def _failing_import() -> object:
    raise ImportError("No module named 'missing_dependency'")


def test_direct_registration_lists_solvers_with_provenance():
    reg = discover([_source("p", _plugin([_spec("a"), _spec("b")]), "dist-p", "2.1")], entry_points=False)
    assert sorted(reg.solvers) == ["a", "b"]
    entry = reg.get("a")
    assert (entry.distribution, entry.distribution_version, entry.plugin) == ("dist-p", "2.1", "p")
    assert entry.qualified_name == "dist-p:a"
    assert reg.spec("b").name == "b"
    assert reg.broken == [] and reg.duplicates == []


def test_mapping_of_plugin_objects_is_accepted():
    reg = discover({"p": _plugin([_spec("a")])}, entry_points=False)
    assert list(reg.solvers) == ["a"]
    assert reg.get("a").distribution is None


def test_module_plugin_with_function_hookimpl():
    module = types.ModuleType("fake_plugin_module")

    @hookimpl
    def ccsbench_solvers():
        return (_spec("m"),)

    module.ccsbench_solvers = ccsbench_solvers
    reg = discover({"mod": module}, entry_points=False)
    assert list(reg.solvers) == ["m"]


@pytest.mark.parametrize(
    ("source", "needle"),
    [
        (PluginSource("imp", _failing_import, "dist-x", "0.1"), "import failed: ImportError"),
        (
            _source("raises", _plugin(RuntimeError("boom"))),
            "ccsbench_solvers raised: RuntimeError: boom",
        ),
        (_source("notlist", _plugin({"a": 1})), "expected a list of SolverSpec, got dict"),
        (_source("baditem", _plugin([_spec("ok"), "x"])), "item 1: expected SolverSpec, got str"),
        (_source("badname", _plugin([_spec("bad name")])), "invalid solver name 'bad name'"),
        (_source("twice", _plugin([_spec("t"), _spec("t")])), "offered twice by this plugin"),
        (_source("nohook", object()), "no @hookimpl function named 'ccsbench_solvers'"),
    ],
)
def test_broken_plugin_is_recorded_and_others_still_work(source, needle):
    good = _source("good", _plugin([_spec("fine")]), "dist-good", "1.0")
    reg = discover([source, good], entry_points=False)
    assert list(reg.solvers) == ["fine"]
    (broken,) = reg.broken
    assert broken.name == source.name
    assert (broken.distribution, broken.distribution_version) == (
        source.distribution,
        source.distribution_version,
    )
    assert needle in broken.error
    assert broken.traceback
    # A broken plugin must not keep answering hook calls.
    assert not reg.plugin_manager.has_plugin(source.name)


def test_hookimpl_with_unknown_argument_is_broken():
    class Plugin:
        @hookimpl
        def ccsbench_solvers(self, no_such_argument):
            return []

    reg = discover({"weird": Plugin()}, entry_points=False)
    assert "registration failed" in reg.broken[0].error


def test_same_object_twice_is_broken_not_double_counted():
    plugin = _plugin([_spec("a")])
    reg = discover([_source("one", plugin), _source("two", plugin)], entry_points=False)
    assert list(reg.solvers) == ["a"]
    assert reg.broken[0].name == "two" and "already registered as 'one'" in reg.broken[0].error


def test_duplicate_names_are_reported_with_both_distributions():
    reg = discover(
        [
            _source("p1", _plugin([_spec("dup", "1.0"), _spec("only1")]), "dist-one", "1.0"),
            _source("p2", _plugin([_spec("dup", "2.0")]), "dist-two", "3.0"),
        ],
        entry_points=False,
    )
    assert sorted(reg.solvers) == ["only1"]
    (dup,) = reg.duplicates
    assert dup.name == "dup"
    assert [e.distribution for e in dup.entries] == ["dist-one", "dist-two"]
    assert "dist-one 1.0" in dup.describe() and "dist-two 3.0" in dup.describe()
    with pytest.raises(ValueError, match=r"dist-one.*dist-two.*qualified name"):
        reg.get("dup")
    assert reg.get("dist-two:dup").spec.version == "2.0"
    assert reg.get("dist-one:dup").spec.version == "1.0"


def test_unknown_solver_lists_known_names():
    reg = discover({"p": _plugin([_spec("alpha"), _spec("beta")])}, entry_points=False)
    with pytest.raises(ValueError, match=r"unknown solver 'gamma' \(known: alpha, beta\)"):
        reg.get("gamma")
    with pytest.raises(ValueError, match="unknown solver 'nodist:alpha'"):
        reg.get("nodist:alpha")
    with pytest.raises(ValueError, match="none installed"):
        discover(entry_points=False).get("x")


def test_entry_points_are_loaded_and_failures_are_guarded(monkeypatch):
    fake = [
        metadata.EntryPoint("missing", "ccsbench_no_such_module_for_tests", plugins.ENTRY_POINT_GROUP),
        metadata.EntryPoint("attr", "ccsbench_core.plugins:no_such_attribute", plugins.ENTRY_POINT_GROUP),
    ]
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: fake)
    reg = discover({"good": _plugin([_spec("fine")])})
    assert list(reg.solvers) == ["fine"]
    errors = {b.name: b for b in reg.broken}
    assert "ModuleNotFoundError" in errors["missing"].error
    assert errors["missing"].value == "ccsbench_no_such_module_for_tests"
    assert "AttributeError" in errors["attr"].error
    assert errors["missing"].distribution is None


def test_installed_entry_points_never_raise():
    # Whatever is installed in this environment, discovery returns a registry.
    reg = discover()
    for entry in reg.entries:
        assert isinstance(entry.spec, SolverSpec)


# ------------------------------------------------------------------------------ solver strings


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("random", ("random", {})),
        ("  random  ", ("random", {})),
        ("random[]", ("random", {})),
        (
            "pomcpow-sir[tree_queries=1000,c=20]",
            ("pomcpow-sir", {"tree_queries": 1000, "c": 20}),
        ),
        (
            "x[a=1.5, b = true,c=False,d=sir,e=-3,f=1e-3,g='1,2',h=\"[x]\"]",
            (
                "x",
                {
                    "a": 1.5,
                    "b": True,
                    "c": False,
                    "d": "sir",
                    "e": -3,
                    "f": 1e-3,
                    "g": "1,2",
                    "h": "[x]",
                },
            ),
        ),
        ("dist-a:solver.v2[k=v]", ("dist-a:solver.v2", {"k": "v"})),
    ],
)
def test_parse_solver(text, expected):
    assert parse_solver(text) == expected


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty solver name"),
        ("[a=1]", "empty solver name"),
        ("x[a=1", "unbalanced brackets"),
        ("x]a=1]", "invalid solver name"),
        ("x[a=[1]]", "unbalanced brackets"),
        ("x[a=1]]", "unbalanced brackets"),
        ("x[a=1][b=2]", "unbalanced brackets"),
        ("x[=1]", "empty key"),
        ("x[a]", "missing '='"),
        ("x[a=]", "empty value for 'a'"),
        ("x[a=1,a=2]", "duplicate key 'a'"),
        ("x[a=1,]", "empty parameter at position"),
        ("x[,a=1]", "empty parameter at position"),
        ("x[1a=1]", "invalid key '1a'"),
        ("x[a='1]", "unterminated quote"),
        ("bad name[a=1]", "invalid solver name 'bad name'"),
    ],
)
def test_parse_solver_rejects_malformed(text, message):
    with pytest.raises(ValueError, match="solver: ") as err:
        parse_solver(text)
    assert message in str(err.value)


def test_parse_solver_rejects_non_string():
    with pytest.raises(ValueError, match="expected a string"):
        parse_solver(None)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("7", 7),
        ("-7", -7),
        ("0.25", 0.25),
        (".5", 0.5),
        ("2e3", 2000.0),
        ("TRUE", True),
        ("false", False),
        ("inf", "inf"),
        ("abc", "abc"),
        ("'12'", "12"),
        ('"true"', "true"),
    ],
)
def test_parse_value(text, value):
    parsed = parse_value(text)
    assert parsed == value and type(parsed) is type(value)


def test_overrides_feed_spec_resolution():
    name, overrides = parse_solver("s[depth=5]")
    assert _spec(name).resolve(overrides) == {"depth": 5}
    with pytest.raises(ValueError, match="unknown parameter 'nope'"):
        _spec(name).resolve(parse_solver("s[nope=1]")[1])


_keys = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True)
_values = st.one_of(
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=False, allow_infinity=False),
    st.booleans(),
    st.text(st.characters(codec="ascii", exclude_characters="'\r\n\t\x0b\x0c"), max_size=12),
)


@given(
    name=st.from_regex(plugins.SOLVER_NAME_RE, fullmatch=True),
    overrides=st.dictionaries(_keys, _values, max_size=5),
)
def test_format_parse_round_trip(name, overrides):
    assert parse_solver(format_solver(name, overrides)) == (name, overrides)


def test_format_solver_rejects_unquotable_value():
    with pytest.raises(ValueError, match="both kinds of quotes"):
        format_solver("x", {"a": 'it\'s "odd"'})


def test_a_sweep_expands_to_every_combination_in_order():
    from ccsbench_core.plugins import expand_sweep

    assert expand_sweep("chance-constrained[eps=0.005|0.01|0.02]") == [
        "chance-constrained[eps=0.005]", "chance-constrained[eps=0.01]", "chance-constrained[eps=0.02]"
    ]  # fmt: skip
    assert expand_sweep("a[y=3|4,x=1|2,z=true]") == [
        "a[x=1,y=3,z=true]", "a[x=2,y=3,z=true]", "a[x=1,y=4,z=true]", "a[x=2,y=4,z=true]"
    ]  # fmt: skip
    assert expand_sweep("a[ x = 1 ]") == ["a[x=1]"] and expand_sweep("a") == ["a"]
    # a quoted value is one value, and stays quoted so that it is never read as a list again
    assert expand_sweep("a[s='p|q']") == ["a[s='p|q']"]
    with pytest.raises(ValueError, match="empty value in the list '1\\|\\|2' of 'x'"):
        expand_sweep("a[x=1||2]")


def test_the_runner_resolves_each_combination_of_a_sweep_with_its_budget_label():
    from leaderboard.runner import resolve_solvers

    registry = discover({"p": _plugin([_spec("s")])}, entry_points=False)
    runs = resolve_solvers(["s[depth=1|2]@tree_queries=30"], registry)
    assert [r.text for r in runs] == ["s[depth=1]@tree_queries=30", "s[depth=2]@tree_queries=30"]
    assert [r.parameters["depth"] for r in runs] == [1, 2]
    assert all(r.budget == {"tree_queries": 30} for r in runs)
    with pytest.raises(ValueError, match="depth"):
        resolve_solvers(["s[depth=1|0]"], registry)  # every value is validated


def test_a_given_parameter_sets_what_it_implies_for_parameters_not_given():
    from ccsbench_core.agent import Parameter

    params = {
        "level": Parameter(float, 0.5, "a level", low=0.0, high=1.0),
        "source": Parameter(str, "auto", "where the level comes from", choices=("auto", "level")),
    }
    spec = SolverSpec("s", "1.0", "d", lambda *a: None, params, implies={"level": {"source": "level"}})
    assert spec.resolve({})["source"] == "auto"
    assert spec.resolve({"level": 0.2}) == {"level": 0.2, "source": "level"}
    assert spec.resolve({"level": 0.2, "source": "auto"})["source"] == "auto"  # named: kept
    with pytest.raises(ValueError, match=r"implies: names parameters s does not declare: \['missing'\]"):
        SolverSpec("s", "1.0", "d", lambda *a: None, params, implies={"level": {"missing": 1}})
