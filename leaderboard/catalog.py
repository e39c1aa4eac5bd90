"""Sandboxed discovery: the installed solvers, without importing a plugin in this process.

:func:`sandboxed_registry` reads the entry points of the ``ccsbench`` group from the installed
distributions' metadata (no import), then asks an agent server (``leaderboard.agentserver``) to import each
plugin in its own sandboxed process and describe its solvers: names, versions, descriptions and declared
parameters as JSON. The result is a :class:`Catalog`: a ``ccsbench_core.plugins.Registry`` whose specs
validate and resolve parameters like the real ones, but whose factories cannot be called here (agents are
built only inside the sandbox). A plugin that fails to import, raises, hangs or declares something that
cannot cross the boundary is a broken plugin, as in ``discover``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ccsbench_core.agent import Parameter, SolverSpec
from ccsbench_core.plugins import ENTRY_POINT_GROUP, BrokenPlugin, PluginSource, Registry, SolverEntry
from ccsbench_core.plugins import entry_point_sources as _entry_point_sources
from leaderboard.isolation import MAX_CATALOG_BYTES, AgentServer, AgentSetup, ServerOptions
from leaderboard.sitehooks import hooks_by_distribution

__all__ = ["DESCRIBE_SECONDS", "KINDS", "Catalog", "sandboxed_registry"]

#: Parameter kinds that can cross the sandbox boundary, by name.
KINDS: dict[str, type] = {"int": int, "float": float, "bool": bool, "str": str}
#: Seconds one plugin may take to import and describe itself.
DESCRIBE_SECONDS = 120.0


@dataclass
class Catalog(Registry):
    """A registry built from sandboxed descriptions; ``sources`` locates each plugin for the agent;
    ``sandbox`` says what held the describing processes (the agent server's description, ``"none: <why>"``
    without the sandbox; empty when no plugin was described)."""

    sources: dict[str, dict[str, str]] = field(default_factory=dict)
    site_hooks: dict[str, list[str]] = field(default_factory=dict)  # distribution -> its site hooks
    sandbox: str = ""


def _not_here(*_: Any) -> Any:
    raise RuntimeError("solver agents are built only inside the agent sandbox (leaderboard.isolation)")


def _parameter(name: str, data: dict[str, Any]) -> Parameter:
    kind = KINDS.get(data.get("kind", ""))
    if kind is None:
        raise ValueError(
            f"parameter {name!r}: kind {data.get('kind')!r} cannot be described (use int, float, bool, str)"
        )
    choices = data.get("choices")
    return Parameter(
        kind,
        data["default"],
        data["doc"],
        data.get("low"),
        data.get("high"),
        tuple(choices) if choices else None,
    )


def _describe(server: AgentServer, locator: dict[str, str]) -> dict[str, Any]:
    """The plugin's description from its sandboxed process, or {"error": why}."""
    setup = AgentSetup("", locator, {}, {}, "paper", 0, mode="describe")
    _, conn, report = server.spawn(setup.to_json())
    report.close()
    try:
        if not conn.poll(DESCRIBE_SECONDS):
            return {"error": f"import timed out: no description within {DESCRIBE_SECONDS:g} s"}
        message = json.loads(conn.recv_bytes(MAX_CATALOG_BYTES))
    except (EOFError, OSError, ValueError) as error:
        return {"error": f"the plugin's process failed: {error}"}
    finally:
        conn.close()
    if message[0] == "catalog":
        return message[1]
    return {
        "error": f"{message[1]}: {message[2]}"
        if message[0] == "error"
        else f"unexpected answer {message!r:.200}"
    }


def _locator(source: PluginSource, module: str | None = None) -> dict[str, str]:
    if module is not None:
        return {"module": module}
    return {"name": source.name, "value": source.value, "group": ENTRY_POINT_GROUP}


def sandboxed_registry(
    extra_plugins: Sequence[str] = (),
    *,
    sandbox: bool = True,
    entry_points: bool = True,
    hidden_paths: Sequence[str] = (),
) -> Catalog:
    """The installed solvers (and those of the modules ``extra_plugins``), described from the sandbox.

    The describing processes see what agents see: ``hidden_paths`` (a run's store and scenario files) and
    ccsbench's scenario data and committed results are masked. ``site_hooks`` maps each solver
    distribution that installs site hooks to them (``leaderboard.sitehooks``)."""
    from leaderboard.runner import hidden_package_data

    sources = [(s, None) for s in (_entry_point_sources() if entry_points else [])]
    sources += [(PluginSource(m, lambda: None, value=m), m) for m in extra_plugins]
    catalog = Catalog()
    if not sources:
        return catalog
    catalog.site_hooks = hooks_by_distribution({s.distribution for s, _ in sources if s.distribution})
    hidden = tuple(dict.fromkeys([*hidden_package_data(), *map(str, hidden_paths)]))
    server = AgentServer(ServerOptions(hidden_paths=hidden, sandbox=sandbox))
    catalog.sandbox = server.description
    try:
        for source, module in sources:
            locator = _locator(source, module)
            catalog.sources[source.name] = locator
            _add(catalog, source, _describe(server, locator))
    finally:
        server.close()
    return catalog


def _add(catalog: Catalog, source: PluginSource, description: dict[str, Any]) -> None:
    def broken(error: str, trace: str = "") -> None:
        catalog.broken.append(
            BrokenPlugin(
                source.name, source.distribution, source.distribution_version, error, source.value, trace
            )
        )

    if "error" in description:
        broken(str(description["error"]))
        return
    for failure in description.get("broken", []):
        broken(str(failure["error"]), str(failure.get("traceback", "")))
    try:
        specs = [
            SolverSpec(
                name=item["name"],
                version=item["version"],
                description=item["description"],
                factory=_not_here,
                parameters={n: _parameter(n, p) for n, p in item["parameters"].items()},
                problems=str(item.get("problems", "any")),
            )
            for item in description.get("solvers", [])
        ]
    except (KeyError, TypeError, ValueError) as error:
        broken(f"invalid solver description: {error}")
        return
    catalog.entries += [
        SolverEntry(spec, source.name, source.distribution, source.distribution_version) for spec in specs
    ]
