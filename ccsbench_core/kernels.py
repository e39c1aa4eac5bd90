"""The registry of ccsbench's compiled kernels: the numba functions of the core and the warm-ups that
compile them.

Every module of the core that defines numba kernels is covered by one registered warm-up
(:func:`warm_up`): a function that calls the module's kernels with the argument types the core passes
them, so that numba compiles them, or loads them from its cache. :func:`warm_all` imports every module of
``ccsbench_core``, refuses to go on when a module defining a kernel is covered by no warm-up (the error
names it, so the registry cannot fall behind the code), and runs every warm-up. The leaderboard's agent
server calls it before it enters the sandbox, whose file system is read-only: every agent then starts with
all of the core's kernels in memory.

Inside the sandbox, :func:`cache_privately` points numba's cache at the agent's private scratch directory,
for the core's kernels and for any kernel a plugin defines later, so that a kernel compiled there (a plugin's
own, or a core kernel called with new argument types) compiles and caches where the agent may write, and
nowhere another agent could read it. :func:`count_compilations` counts what numba compiles while a block
runs: after :func:`warm_all`, playing a shipped solver compiles nothing (a test holds it).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pkgutil
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "KernelRegistryError",
    "cache_privately",
    "count_compilations",
    "dispatchers",
    "import_core",
    "uncovered_modules",
    "warm_all",
    "warm_up",
    "watch_compilations",
]

#: The package whose kernels the registry covers.
PACKAGE = "ccsbench_core"


class KernelRegistryError(RuntimeError):
    """A module of the core defines numba kernels that no registered warm-up covers."""


@dataclass(frozen=True)
class WarmUp:
    """A registered warm-up: the function and the modules whose kernels it compiles."""

    function: Callable[[], None]
    covers: tuple[str, ...]


_WARM_UPS: dict[str, WarmUp] = {}


def warm_up(function: Callable[[], None] | None = None, *, covers: Sequence[str] = ()) -> Any:
    """Register ``function`` as the warm-up of the kernels of its own module and of ``covers`` (module
    names). Use as ``@warm_up`` or ``@warm_up(covers=["pkg._kernels"])``; returns the function."""

    def register(func: Callable[[], None]) -> Callable[[], None]:
        name = f"{func.__module__}.{func.__qualname__}"
        _WARM_UPS[name] = WarmUp(func, (func.__module__, *covers))
        return func

    return register(function) if function is not None else register


def _is_dispatcher(obj: object) -> bool:
    numba = sys.modules.get("numba")
    if numba is None:
        return False
    from numba.core.dispatcher import Dispatcher

    return issubclass(type(obj), Dispatcher)  # type(), not isinstance(): some module objects are proxies


def import_core() -> list[str]:
    """Import every module of ``ccsbench_core``; returns the names of those skipped because an optional
    dependency is missing (their kernels cannot run in this environment either)."""
    package = importlib.import_module(PACKAGE)
    skipped = []
    for info in pkgutil.walk_packages(package.__path__, prefix=f"{PACKAGE}."):
        try:
            importlib.import_module(info.name)
        except ImportError as error:
            if _missing_dependency(error) is None:
                raise
            skipped.append(info.name)
    return skipped


def _missing_dependency(error: ImportError) -> str | None:
    """The name of the module outside the core whose absence caused ``error`` (directly, or as the cause
    of an ImportError that explains it, as the physics kit raises one), else None."""
    for candidate in (error, error.__cause__):
        if isinstance(candidate, ModuleNotFoundError) and candidate.name:
            return None if candidate.name.split(".")[0] == PACKAGE else candidate.name
    return None


def dispatchers(modules: Sequence[str] | None = None) -> dict[str, Any]:
    """``module.function`` -> numba dispatcher of every kernel defined in the loaded ``modules`` (default:
    every loaded module of the core). Kernels inlined into their callers (``inline="always"``) are left
    out: numba never compiles them on their own."""
    names = modules if modules is not None else [m for m in sys.modules if m.split(".")[0] == PACKAGE]
    found = {}
    for module_name in names:
        module = sys.modules.get(module_name)
        for attribute, obj in list(vars(module).items()) if module is not None else []:
            if (
                _is_dispatcher(obj)
                and getattr(obj.py_func, "__module__", None) == module_name
                and obj.targetoptions.get("inline", "never") != "always"
            ):
                found[f"{module_name}.{attribute}"] = obj
    return found


def uncovered_modules() -> list[str]:
    """Loaded modules of the core that define kernels but are covered by no registered warm-up."""
    covered = {m for w in _WARM_UPS.values() for m in w.covers}
    defining = {name.rsplit(".", 1)[0] for name in dispatchers()}
    return sorted(defining - covered)


def warm_all() -> list[str]:
    """Import the whole core, check every kernel module is covered, run every warm-up (in name order).

    Returns the names of the warm-ups run. Raises :class:`KernelRegistryError` naming the modules with
    kernels but no warm-up, before compiling anything.
    """
    import_core()
    missing = uncovered_modules()
    if missing:
        raise KernelRegistryError(
            f"numba kernels without a registered warm-up in {', '.join(missing)}: register one with "
            "ccsbench_core.kernels.warm_up"
        )
    for name in sorted(_WARM_UPS):
        _WARM_UPS[name].function()
    return sorted(_WARM_UPS)


def cache_privately(directory: str) -> int:
    """Make numba cache every kernel in ``directory`` from now on: the kernels already loaded (of every
    module, the core's and a plugin's) and those defined later. Returns how many loaded kernels were
    redirected. Compiled code already in memory is kept; only new compilations go to ``directory``."""
    numba = sys.modules.get("numba")
    if numba is None:
        return 0
    from numba.core.caching import FunctionCache, NullCache

    os.makedirs(directory, exist_ok=True)
    numba.config.CACHE_DIR = directory
    loaded = {
        id(obj): obj
        for module in list(sys.modules.values())
        for obj in list(getattr(module, "__dict__", {}).values())
        if _is_dispatcher(obj) and not isinstance(obj._cache, NullCache)
    }  # each kernel once, however many modules import it
    for obj in loaded.values():
        try:
            obj._cache = FunctionCache(obj.py_func)
        except Exception:  # no locator accepts the function: compile in memory only
            obj._cache = NullCache()
    return len(loaded)


@dataclass
class Compilations:
    """What numba compiled while a :func:`count_compilations` block ran: ``kernels`` in order."""

    kernels: list[str] = field(default_factory=list)

    @property
    def count(self) -> int:
        return len(self.kernels)


def _listener(seen: Compilations) -> Any:
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            py_func = getattr(ev.data.get("dispatcher"), "py_func", None)
            seen.kernels.append(
                f"{getattr(py_func, '__module__', '?')}.{getattr(py_func, '__qualname__', '?')}"
            )

        def on_end(self, ev: Any) -> None:
            pass

    return _Listener()


def watch_compilations() -> Compilations:
    """Record numba's compilations (not loads from its cache) of any kernel from now on, for the rest of
    the process."""
    from numba.core import event

    seen = Compilations()
    event.register("numba:compile", _listener(seen))
    return seen


@contextlib.contextmanager
def count_compilations() -> Iterator[Compilations]:
    """Count numba's compilations (not loads from its cache) of any kernel while the block runs."""
    from numba.core import event

    seen = Compilations()
    listener = _listener(seen)
    event.register("numba:compile", listener)
    try:
        yield seen
    finally:
        event.unregister("numba:compile", listener)
