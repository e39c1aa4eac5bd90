"""Running the physics properties: without pytest (:func:`run_physics_checks`, a report) and under pytest
(:func:`physics_tests`, a test class)."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from ccsbench_core.physics_kit._hypothesis import HealthCheck, given, seed, settings, st
from ccsbench_core.physics_kit.implementation import SPILLPOINT, PhysicsImplementation
from ccsbench_core.physics_kit.properties import PROPERTIES, PhysicsProperty
from ccsbench_core.physics_kit.strategies import FAMILIES, Case, tie_free_cases
from ccsbench_core.tables import plain_table

Families = Mapping[str, st.SearchStrategy[Case]]

PASSED, FAILED, SKIPPED = "passed", "failed", "skipped"

#: Health checks the kit turns off: the physics is slow to compile on first use and draws big surfaces.
SUPPRESSED_HEALTH_CHECKS = (HealthCheck.too_slow, HealthCheck.data_too_large)


@dataclass(frozen=True)
class PropertyResult:
    """One property on one family: ``status`` passed, failed or skipped; ``examples`` the examples that
    ran to completion; ``message`` the failure with hypothesis' falsifying example (paste-able Python), or
    the reason of a skip."""

    property: str
    family: str
    kind: str
    status: str
    examples: int
    seconds: float
    message: str = ""


@dataclass(frozen=True)
class PhysicsReport:
    """The results of :func:`run_physics_checks`, one per (property, family)."""

    implementation: str
    results: tuple[PropertyResult, ...]

    @property
    def ok(self) -> bool:
        """No property failed."""
        return not self.failures

    @property
    def failures(self) -> list[PropertyResult]:
        """The failed results."""
        return [r for r in self.results if r.status == FAILED]

    def table(self) -> str:
        """A fixed-width table: property, family, examples, result."""
        rows = [[r.property, r.family, str(r.examples), r.status] for r in self.results]
        return plain_table(("property", "family", "examples", "result"), rows)


def select_properties(names: Iterable[str] | None = None) -> list[PhysicsProperty]:
    """The named properties (all when None); ValueError names an unknown one."""
    if names is None:
        return list(PROPERTIES.values())
    chosen = []
    for name in names:
        if name not in PROPERTIES:
            raise ValueError(f"property: unknown {name!r}; known: {', '.join(PROPERTIES)}")
        chosen.append(PROPERTIES[name])
    return chosen


def builtin_families(names: Iterable[str] | None = None) -> dict[str, st.SearchStrategy[Case]]:
    """The named built-in families (all when None); ValueError names an unknown one."""
    if names is None:
        return dict(FAMILIES)
    chosen = {}
    for name in names:
        if name not in FAMILIES:
            raise ValueError(f"family: unknown {name!r}; built in: {', '.join(FAMILIES)}")
        chosen[name] = FAMILIES[name]
    return chosen


def missing_capabilities(prop: PhysicsProperty, implementation: PhysicsImplementation) -> list[str]:
    """The optional callables ``prop`` needs that ``implementation`` lacks."""
    return [name for name in prop.requires if not implementation.has(name)]


def property_test(
    prop: PhysicsProperty,
    implementation: PhysicsImplementation,
    name: str,
    cases: st.SearchStrategy[Case],
    tie_free_families: Families | None = None,
    test_settings: settings | None = None,
    counter: list[int] | None = None,
    random_seed: int | None = None,
) -> Callable[[], None]:
    """``prop`` on family ``name`` as a hypothesis test: call it with no arguments to run it.

    ``test_settings`` None keeps the loaded hypothesis profile; ``counter[0]`` counts completed examples.
    """
    strategy = tie_free_cases(name, cases, tie_free_families) if prop.tie_free else cases

    @functools.wraps(prop.check)  # hypothesis keys its example database on the check's source
    def check(impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject) -> None:
        prop.check(impl, cases, data)
        if counter is not None:
            counter[0] += 1

    test = given(data=st.data())(check)
    if test_settings is not None:
        test = test_settings(test)
    if random_seed is not None:
        test = seed(random_seed)(test)
    return functools.partial(test, implementation, strategy)


def kit_settings(**changes: Any) -> settings:
    """The loaded hypothesis profile with no deadline (the first call of a kernel compiles it) and the
    slow-data health checks off, plus ``changes``."""
    loaded = settings.default
    assert loaded is not None  # None only while hypothesis itself is being imported
    suppressed = {*loaded.suppress_health_check, *SUPPRESSED_HEALTH_CHECKS}
    return settings(deadline=None, suppress_health_check=list(suppressed), **changes)


def _failure_text(exc: BaseException) -> str:
    """The error and hypothesis' notes (the falsifying example), for one failure or a group of them."""
    parts = []
    if isinstance(exc, BaseExceptionGroup):
        for inner in exc.exceptions:
            parts.append(_failure_text(inner))
        return "\n".join(parts)
    parts.append(f"{type(exc).__name__}: {exc}".rstrip(": "))
    parts.extend(str(note) for note in getattr(exc, "__notes__", ()))
    return "\n".join(parts)


def run_physics_checks(
    implementation: PhysicsImplementation | None = None,
    families: Families | None = None,
    examples: int = 100,
    *,
    properties: Iterable[str] | None = None,
    tie_free_families: Families | None = None,
    random_seed: int | None = None,
) -> PhysicsReport:
    """Run every property (or the named ``properties``) on every family with hypothesis,
    ``settings(max_examples=examples, deadline=None)``, no example database; failures are recorded in the
    report, not raised.

    ``implementation`` defaults to :data:`SPILLPOINT`, ``families`` to the built-in :data:`FAMILIES`
    (a mapping name -> strategy of :class:`Case`; add your own generator to it), ``tie_free_families`` gives
    tie-free variants of custom families for the mirror property (default: filtered by ``is_tie_free``).
    ``random_seed`` makes the run reproducible.
    """
    if isinstance(examples, bool) or not isinstance(examples, int) or examples < 1:
        raise ValueError(f"examples: expected an integer >= 1, got {examples!r}")
    impl = SPILLPOINT if implementation is None else implementation
    chosen = dict(FAMILIES if families is None else families)
    if not chosen:
        raise ValueError("families: expected at least one family")
    run_settings = kit_settings(max_examples=examples, database=None)
    results = []
    for prop in select_properties(properties):
        for name, cases in chosen.items():
            missing = missing_capabilities(prop, impl)
            if missing:
                reason = f"{impl.name} has no {' or '.join(missing)}"
                results.append(PropertyResult(prop.name, name, prop.kind, SKIPPED, 0, 0.0, reason))
                continue
            counter = [0]
            test = property_test(
                prop, impl, name, cases, tie_free_families, run_settings, counter, random_seed
            )
            start = time.perf_counter()
            status, message = PASSED, ""
            try:
                test()
            except Exception as exc:  # a failing property, or hypothesis' own error (e.g. Unsatisfiable)
                status, message = FAILED, _failure_text(exc)
            seconds = time.perf_counter() - start
            results.append(PropertyResult(prop.name, name, prop.kind, status, counter[0], seconds, message))
    return PhysicsReport(impl.name, tuple(results))


def physics_tests(
    implementation: PhysicsImplementation | None = None,
    families: Families | None = None,
    *,
    properties: Iterable[str] | None = None,
    tie_free_families: Families | None = None,
    examples: int | None = None,
) -> type:
    """A pytest test class with one ``test_<property>`` per property, parametrized by family; assign it
    to a ``Test*`` name in a test module::

        TestPhysics = physics_tests(implementation=mine, families={**FAMILIES, "mine": my_cases})

    Each test runs under the loaded hypothesis profile (its ``max_examples``, database, derandomization)
    with ``deadline=None``; ``examples`` overrides ``max_examples``.
    """
    import pytest  # only needed when generating pytest tests

    impl = SPILLPOINT if implementation is None else implementation
    chosen = dict(FAMILIES if families is None else families)
    overrides = {} if examples is None else {"max_examples": examples}

    def method(prop: PhysicsProperty) -> Any:
        @pytest.mark.parametrize("family", list(chosen))
        def test(self: Any, family: str) -> None:
            missing = missing_capabilities(prop, impl)
            if missing:
                pytest.skip(f"{impl.name} has no {' or '.join(missing)}")
            test_settings = kit_settings(**overrides)  # built when the test runs: the loaded profile
            property_test(prop, impl, family, chosen[family], tie_free_families, test_settings)()

        test.__name__ = test.__qualname__ = f"test_{prop.name}"
        test.__doc__ = prop.check.__doc__
        return test

    namespace: dict[str, Any] = {
        "__doc__": f"The ccsbench physics kit's properties on {impl.name} (see ccsbench_core.physics_kit).",
        "implementation": impl,
        "families": chosen,
    }
    for prop in select_properties(properties):
        namespace[f"test_{prop.name}"] = method(prop)
    return type("TestPhysics", (), namespace)


__all__ = [
    "FAILED",
    "PASSED",
    "SKIPPED",
    "PhysicsReport",
    "PropertyResult",
    "builtin_families",
    "kit_settings",
    "missing_capabilities",
    "physics_tests",
    "property_test",
    "run_physics_checks",
    "select_properties",
]
