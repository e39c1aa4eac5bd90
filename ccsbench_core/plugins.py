"""Solver plugins: the hook specification third parties implement, and guarded discovery.

Writing a solver plugin
-----------------------
A plugin is any module (or object) with a function named ``ccsbench_solvers`` marked with
:data:`hookimpl` that returns a list of :class:`~ccsbench_core.agent.SolverSpec`::

    # my_solver/plugin.py
    from ccsbench_core.agent import Parameter, SolverSpec
    from ccsbench_core.plugins import hookimpl

    @hookimpl
    def ccsbench_solvers():
        return [SolverSpec(name="my-solver", version="1.0", description="...", factory=build,
                           parameters={"depth": Parameter(int, 10, "search depth", low=1)})]

and is announced in the entry-point group ``ccsbench`` of its distribution's ``pyproject.toml``::

    [project.entry-points.ccsbench]
    my_solver = "my_solver.plugin"

An entry point may also name the ``SolverSpec`` itself, or a list of them, as ``module:object``
(no hook needed), and an agent class whose ``__init__(pomdp, params, budget, rng)`` has the factory's
signature is its own factory::

    # my_solver/plugin.py
    SPEC = SolverSpec(name="my-solver", version="1.0", description="...", factory=MyAgent)

    [project.entry-points.ccsbench]
    my_solver = "my_solver.plugin:SPEC"

After ``pip install``, ``ccsbench solvers`` lists it. Its own tests should run the conformance kit
(:mod:`ccsbench_core.testing`).

Discovery is guarded: a plugin that fails to import, whose hook raises, or whose hook returns
anything but a list of ``SolverSpec`` becomes a :class:`BrokenPlugin` record and every other plugin
still works. A solver name offered twice is reported in :attr:`Registry.duplicates` with every
offering distribution, and is then only reachable under a qualified name ``distribution:solver``
(no silent overwrite, no dependence on installation order).

Solver strings
--------------
On the command line a solver is named with optional parameter overrides (:func:`parse_solver`)::

    pomcpow-sir[tree_queries=1000,c=20]    ->  ("pomcpow-sir", {"tree_queries": 1000, "c": 20})
"""

from __future__ import annotations

import re
import sys
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import pluggy

from ccsbench_core.agent import SolverSpec

__all__ = [
    "ENTRY_POINT_GROUP",
    "PROJECT",
    "SOLVER_NAME_RE",
    "SWEEP_SEPARATOR",
    "BrokenPlugin",
    "Duplicate",
    "PluginSource",
    "Registry",
    "SolverEntry",
    "ccsbench_solvers",
    "discover",
    "entry_point_sources",
    "expand_sweep",
    "format_solver",
    "hookimpl",
    "hookspec",
    "parse_solver",
    "parse_value",
]

#: Project name of the hook namespace; plugins mark their functions with :data:`hookimpl`.
PROJECT = "ccsbench"
#: Entry-point group scanned by :func:`discover`.
ENTRY_POINT_GROUP = "ccsbench"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

#: Solver names: start with a letter or digit, then letters, digits, '.', '_' or '-'.
SOLVER_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


@hookspec
def ccsbench_solvers() -> list[SolverSpec]:  # type: ignore[empty-body]
    """Return the solvers this plugin offers.

    Called once per discovery, with no arguments. Must return a ``list`` (or ``tuple``) of
    :class:`~ccsbench_core.agent.SolverSpec`, each with a unique name matching ``SOLVER_NAME_RE``
    (e.g. ``"pomcpow-sir"``), a version, a one-line description, a factory
    ``factory(pomdp, params, budget, rng) -> Agent`` and its declared parameters (each with a
    default and a doc line). It should be cheap: import heavy dependencies inside the factory, not
    at module import.
    Raising, or returning anything else, marks the plugin as broken (its error is shown by
    ``ccsbench solvers``); the other plugins are not affected.
    """


# ------------------------------------------------------------------------------------------ records


@dataclass(frozen=True)
class PluginSource:
    """Where a plugin comes from: an entry point, or an object registered directly.

    ``load()`` returns the plugin object (a module or any object holding hookimpls); it may raise.
    """

    name: str
    load: Callable[[], object]
    distribution: str | None = None
    distribution_version: str | None = None
    value: str = ""

    @classmethod
    def from_object(
        cls,
        name: str,
        plugin: object,
        distribution: str | None = None,
        distribution_version: str | None = None,
    ) -> PluginSource:
        """A source for a plugin object that is already at hand (tests, embedding)."""
        return cls(name, lambda: plugin, distribution, distribution_version, value=repr(plugin))

    @classmethod
    def from_entry_point(cls, entry_point: metadata.EntryPoint) -> PluginSource:
        """A source that imports ``entry_point`` when loaded."""
        dist = getattr(entry_point, "dist", None)
        dist_name = dist.metadata["Name"] if dist is not None else None
        dist_version = dist.version if dist is not None else None
        return cls(entry_point.name, entry_point.load, dist_name, dist_version, entry_point.value)


@dataclass(frozen=True)
class SolverEntry:
    """A solver offered by a plugin, with the provenance of the distribution that offers it."""

    spec: SolverSpec
    plugin: str
    distribution: str | None
    distribution_version: str | None

    @property
    def name(self) -> str:
        """The solver's name."""
        return self.spec.name

    @property
    def qualified_name(self) -> str:
        """``distribution:solver`` (or ``plugin:solver`` for a plugin without distribution)."""
        return f"{self.distribution or self.plugin}:{self.spec.name}"


@dataclass(frozen=True)
class BrokenPlugin:
    """A plugin that could not be used: which one, and why."""

    name: str
    distribution: str | None
    distribution_version: str | None
    error: str
    value: str = ""
    traceback: str = ""


@dataclass(frozen=True)
class Duplicate:
    """A solver name offered more than once, with every offering (in discovery order)."""

    name: str
    entries: tuple[SolverEntry, ...]

    def describe(self) -> str:
        """One line naming every distribution that offers the name."""
        who = ", ".join(_provenance(e.distribution, e.distribution_version, e.plugin) for e in self.entries)
        return f"solver {self.name!r} is offered by {who}"


def _provenance(distribution: str | None, version: str | None, plugin: str) -> str:
    if distribution is None:
        return f"plugin {plugin!r}"
    return f"{distribution} {version}" if version else distribution


@dataclass
class Registry:
    """The result of discovery: usable solvers, broken plugins and duplicate names.

    ``solvers`` holds only unambiguous names; a duplicated name is in ``duplicates`` and resolves
    only in its qualified form ``distribution:solver``. ``entries`` lists every offering in
    discovery order.
    """

    entries: list[SolverEntry] = field(default_factory=list)
    broken: list[BrokenPlugin] = field(default_factory=list)
    plugin_manager: pluggy.PluginManager | None = None

    @property
    def solvers(self) -> dict[str, SolverEntry]:
        """Unambiguous solver name -> entry."""
        dup = {d.name for d in self.duplicates}
        return {e.name: e for e in self.entries if e.name not in dup}

    @property
    def duplicates(self) -> list[Duplicate]:
        """Solver names offered more than once."""
        by_name: dict[str, list[SolverEntry]] = {}
        for entry in self.entries:
            by_name.setdefault(entry.name, []).append(entry)
        return [Duplicate(n, tuple(es)) for n, es in by_name.items() if len(es) > 1]

    def get(self, name: str) -> SolverEntry:
        """The entry of solver ``name`` (or ``distribution:name``); ValueError listing the known."""
        if ":" in name:
            for entry in self.entries:
                if entry.qualified_name == name:
                    return entry
        else:
            for dup in self.duplicates:
                if dup.name == name:
                    options = ", ".join(repr(e.qualified_name) for e in dup.entries)
                    raise ValueError(f"solver: {dup.describe()}; use a qualified name: {options}")
            solvers = self.solvers
            if name in solvers:
                return solvers[name]
        known = ", ".join(sorted({e.name for e in self.entries})) or "none installed"
        raise ValueError(f"solver: unknown solver {name!r} (known: {known})")

    def spec(self, name: str) -> SolverSpec:
        """Shortcut for ``get(name).spec``."""
        return self.get(name).spec


# ---------------------------------------------------------------------------------------- discovery


def entry_point_sources(group: str = ENTRY_POINT_GROUP) -> list[PluginSource]:
    """Sources of the installed entry points of ``group``, sorted by (distribution, name)."""
    sources = [PluginSource.from_entry_point(ep) for ep in metadata.entry_points(group=group)]
    return sorted(sources, key=lambda s: (s.distribution or "", s.name))


def discover(
    plugins: Iterable[PluginSource] | Mapping[str, object] = (),
    *,
    entry_points: bool = True,
    group: str = ENTRY_POINT_GROUP,
) -> Registry:
    """Load every plugin and collect its solvers, guarding each plugin separately.

    ``plugins`` adds sources (or a mapping name -> plugin object) to the installed entry points of
    ``group``; ``entry_points=False`` skips the installed ones (tests, embedding).
    """
    extra = (
        [PluginSource.from_object(n, p) for n, p in plugins.items()]
        if isinstance(plugins, Mapping)
        else list(plugins)
    )
    sources = (entry_point_sources(group) if entry_points else []) + extra
    pm = pluggy.PluginManager(PROJECT)
    pm.add_hookspecs(sys.modules[__name__])
    registry = Registry(plugin_manager=pm)
    for source in sources:
        _load_source(pm, source, registry)
    return registry


def _load_source(pm: pluggy.PluginManager, source: PluginSource, registry: Registry) -> None:
    """Load one plugin into ``registry``; any failure becomes a BrokenPlugin record."""
    stage = "import failed"
    plugin: object = None
    try:
        plugin = source.load()
        specs: list[Any] = []
        if isinstance(plugin, SolverSpec) or _is_spec_list(plugin):
            stage = "invalid solver list"  # an entry point naming its SolverSpec(s): no hook needed
            specs = _checked_specs([plugin] if isinstance(plugin, SolverSpec) else plugin)
            plugin = None
        else:
            stage = "registration failed"
            impls = _register(pm, source.name, plugin)
            stage = "ccsbench_solvers raised"
            for impl in impls:
                specs.extend(_checked_specs(impl.function()))
        stage = "invalid solver list"
        _check_unique_within(specs)
    except Exception as exc:  # a plugin's failure must never take the others down
        if plugin is not None and pm.get_plugin(source.name) is plugin:
            pm.unregister(name=source.name)  # a broken plugin must not answer later hook calls
        registry.broken.append(
            BrokenPlugin(
                name=source.name,
                distribution=source.distribution,
                distribution_version=source.distribution_version,
                error=f"{stage}: {type(exc).__name__}: {exc}",
                value=source.value,
                traceback=traceback.format_exc(),
            )
        )
        return
    registry.entries.extend(
        SolverEntry(spec, source.name, source.distribution, source.distribution_version) for spec in specs
    )


def _is_spec_list(obj: object) -> bool:
    return isinstance(obj, list | tuple) and bool(obj) and all(isinstance(o, SolverSpec) for o in obj)


def _register(pm: pluggy.PluginManager, name: str, plugin: object) -> list[pluggy.HookImpl]:
    """Register ``plugin`` and return its ``ccsbench_solvers`` implementations."""
    if pm.is_registered(plugin):
        other = pm.get_name(plugin)
        raise ValueError(f"the same plugin object is already registered as {other!r}")
    if pm.has_plugin(name):
        raise ValueError(f"another plugin is already registered under the name {name!r}")
    pm.register(plugin, name=name)
    impls = [i for i in pm.hook.ccsbench_solvers.get_hookimpls() if i.plugin is plugin]
    if not impls:
        raise ValueError("no @hookimpl function named 'ccsbench_solvers' found")
    return impls


def _checked_specs(result: object) -> list[SolverSpec]:
    """``result`` as a list of SolverSpec, or a TypeError/ValueError saying what is wrong."""
    if not isinstance(result, list | tuple):
        raise TypeError(f"expected a list of SolverSpec, got {type(result).__name__}")
    for i, item in enumerate(result):
        if not isinstance(item, SolverSpec):
            raise TypeError(f"item {i}: expected SolverSpec, got {type(item).__name__}")
        if not isinstance(item.name, str) or not SOLVER_NAME_RE.fullmatch(item.name):
            raise ValueError(
                f"item {i}: invalid solver name {item.name!r} (pattern {SOLVER_NAME_RE.pattern})"
            )
    return list(result)


def _check_unique_within(specs: list[SolverSpec]) -> None:
    """One plugin offering a name twice is its own bug, not a cross-distribution duplicate."""
    seen: set[str] = set()
    for spec in specs:
        if spec.name in seen:
            raise ValueError(f"solver name {spec.name!r} is offered twice by this plugin")
        seen.add(spec.name)


# ----------------------------------------------------------------------------------- solver strings

_BOOLS = {"true": True, "false": False}
_INT_RE = re.compile(r"[+-]?\d+")
_FLOAT_RE = re.compile(r"[+-]?(\d+\.\d*|\.\d+|\d+)([eE][+-]?\d+)?")
_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_QUALIFIED_RE = re.compile(rf"({SOLVER_NAME_RE.pattern}:)?{SOLVER_NAME_RE.pattern}")


def parse_value(text: str) -> int | float | bool | str:
    """Parse one override value: int, then float, then true/false (any case), else the string.

    A value in single or double quotes is always a string (quotes removed): ``'1'`` -> ``"1"``.
    """
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if _INT_RE.fullmatch(text):
        return int(text)
    if _FLOAT_RE.fullmatch(text):
        return float(text)
    return _BOOLS.get(text.lower(), text)


def parse_solver(text: str) -> tuple[str, dict[str, int | float | bool | str]]:
    """Split ``name[key=value,...]`` into the solver name and its overrides.

    Grammar: ``name`` or ``name[item(,item)*]`` or ``name[]``, with ``item = key=value``; whitespace
    around keys and values is ignored; values are parsed by :func:`parse_value`; commas and brackets
    inside a value need quotes. ``name`` may be qualified as ``distribution:solver``. Malformed text
    raises a ValueError naming the problem and its position. Values are validated against the
    solver's declared parameters later, by ``SolverSpec.resolve``.
    """
    if not isinstance(text, str):
        raise ValueError(f"solver: expected a string like 'name[key=value]', got {text!r}")
    text = text.strip()
    bracket = text.find("[")
    name = text if bracket < 0 else text[:bracket].strip()
    if not name:
        raise ValueError(f"solver: empty solver name in {text!r}")
    if not _QUALIFIED_RE.fullmatch(name):
        raise ValueError(
            f"solver: invalid solver name {name!r} in {text!r} "
            "(letters, digits, '.', '_', '-'; optionally 'distribution:' in front)"
        )
    if bracket < 0:
        return name, {}
    if not text.endswith("]"):
        raise ValueError(f"solver: unbalanced brackets in {text!r}: the text must end with ']'")
    body = text[bracket + 1 : -1]
    items = _split_items(body, text, offset=bracket + 1)
    return name, _parse_items(items, text)


def _split_items(body: str, text: str, offset: int) -> list[tuple[int, str]]:
    """Split ``body`` at commas outside quotes; returns (position in ``text``, item) pairs."""
    items: list[tuple[int, str]] = []
    quote: str | None = None
    start = 0
    for i, ch in enumerate(body):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[]":
            raise ValueError(f"solver: unbalanced brackets in {text!r}: unexpected {ch!r} at {offset + i}")
        elif ch == ",":
            items.append((offset + start, body[start:i]))
            start = i + 1
    if quote:
        raise ValueError(f"solver: unterminated quote {quote} in {text!r}")
    if body.strip() or items:
        items.append((offset + start, body[start:]))
    return items


def _parse_items(items: list[tuple[int, str]], text: str) -> dict[str, int | float | bool | str]:
    overrides: dict[str, int | float | bool | str] = {}
    for pos, item in items:
        if not item.strip():
            raise ValueError(f"solver: empty parameter at position {pos} in {text!r}")
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq:
            raise ValueError(f"solver: missing '=' in {item.strip()!r} at position {pos} in {text!r}")
        if not key:
            raise ValueError(f"solver: empty key in {item.strip()!r} at position {pos} in {text!r}")
        if not _KEY_RE.fullmatch(key):
            raise ValueError(f"solver: invalid key {key!r} at position {pos} in {text!r}")
        if not value:
            raise ValueError(f"solver: empty value for {key!r} at position {pos} in {text!r}")
        if key in overrides:
            raise ValueError(f"solver: duplicate key {key!r} in {text!r}")
        overrides[key] = parse_value(value)
    return overrides


#: Separates the values of a swept parameter: ``name[eps=0.005|0.01|0.02]``.
SWEEP_SEPARATOR = "|"


def expand_sweep(text: str) -> list[str]:
    """The solver strings of a sweep: each unquoted value holding ``|`` is a list of values, and the
    result is every combination, in order (``a[x=1|2,y=3|4]`` -> a[x=1,y=3], a[x=1,y=4], a[x=2,y=3],
    a[x=2,y=4]); text without a sweep is returned alone, in its canonical form. An empty value of a list
    is a ValueError."""
    import itertools

    name, overrides = parse_solver(text)
    bracket = text.find("[")
    raw = dict(
        (key.strip(), value.strip())
        for _, item in (
            _split_items(text.strip()[bracket + 1 : -1], text, bracket + 1) if bracket >= 0 else []
        )
        for key, _, value in [item.partition("=")]
    )
    axes: list[list[tuple[str, Any]]] = []
    for key, value in overrides.items():
        swept = raw.get(key, "")
        if swept[:1] not in ("'", '"') and SWEEP_SEPARATOR in swept:
            parts = [p.strip() for p in swept.split(SWEEP_SEPARATOR)]
            if not all(parts):
                raise ValueError(f"solver: empty value in the list {swept!r} of {key!r} in {text!r}")
            axes.append([(key, parse_value(p)) for p in parts])
        else:
            axes.append([(key, value)])
    return [format_solver(name, dict(combo)) for combo in itertools.product(*axes)]


def format_solver(name: str, overrides: Mapping[str, Any] | None = None) -> str:
    """Inverse of :func:`parse_solver`: ``name[key=value,...]`` with keys sorted (``name`` if none).

    Strings that would parse as something else (numbers, booleans, text with commas or brackets) are
    quoted, so ``parse_solver(format_solver(n, o)) == (n, o)`` for int, float, bool and str values.
    """
    if not overrides:
        return name
    return f"{name}[{','.join(f'{k}={_format_value(v)}' for k, v in sorted(overrides.items()))}]"


def _format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    text = str(value)
    if "'" in text and '"' in text:
        raise ValueError(f"overrides: cannot quote a value holding both kinds of quotes: {text!r}")
    if not text or text != text.strip() or parse_value(text) != text or any(c in text for c in ",[]='\"|"):
        quote = "'" if "'" not in text else '"'
        return f"{quote}{text}{quote}"
    return text
