"""Site hooks: code and paths that installed files give every Python process at start-up, outside the sandbox.

Python's ``site`` module reads every ``.pth`` file of a site directory when an interpreter starts: a line
starting with ``import`` is executed, any other line is a directory appended to ``sys.path``. A
distribution that installs a ``.pth`` file (or a top-level ``sitecustomize``/``usercustomize`` module) thus
runs its code in every Python process, before ccsbench runs any: in the main process, which holds the
store's secret, and in the agent server before it enters the sandbox.

* The agent server and the environment workers are started without ``site`` (:func:`start_hookless`:
  ``python -s -S -P``; the server also with a whitelisted environment, which holds no ``PYTHON*`` variable
  but ``PYTHONHASHSEED``) and with an explicit ``sys.path``, :func:`server_path`: the main process's
  ``sys.path`` without the directories ``.pth`` path lines added; the packages of editable installs (whose
  ``.pth`` files install an import finder) are found through their finders' mappings
  (:func:`editable_mapping`), data, not code. The sandbox shows those directories only. Dask's workers are
  Dask's processes: on ``--executor dask`` site hooks run in them, as in the main process.
* :func:`distribution_hooks` lists what a distribution installs that ``site`` would run, and
  :func:`foreign_packages` the packages of other distributions it installs files into (code that the
  main process and the workers import from there runs outside the sandbox): ``ccsbench solvers`` flags
  it, ``ccsbench run`` and ``ccsbench leaderboard`` refuse its solvers unless ``--allow-site-hooks`` is
  given (its hooks have run in the main process by then: only the evaluator can
  decide to trust it). The files of an editable install (``__editable__.*.pth`` and its finder, with
  ``direct_url.json`` saying ``editable``) are made by the evaluator's own ``pip install -e`` and are not
  flagged.
"""

from __future__ import annotations

import contextlib
import json
import os
import site
import subprocess
import sys
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = [
    "BOOTSTRAP",
    "DASK_SCRATCH",
    "STARTUP_MODULES",
    "check_site_hooks",
    "distribution_hooks",
    "editable_mapping",
    "foreign_packages",
    "hooks_by_distribution",
    "pth_directories",
    "server_path",
    "site_directories",
    "start_hookless",
]

#: Top-level module names ``site`` imports at start-up.
STARTUP_MODULES = ("sitecustomize", "usercustomize")

#: The first code of a process started by :func:`start_hookless` (``python -s -S -P``: no site hook has
#: run): read the start message (JSON) from the descriptor ``argv[2]``, set the explicit ``sys.path`` and,
#: for editable installs, a finder of their mapping (top-level name -> package directory or module file),
#: registered as an ``__editable__`` module so that the sandbox shows those directories, then call the
#: message's ``entry`` (``module:function``) with the descriptor ``argv[1]`` and the message.
BOOTSTRAP = """\
import importlib, importlib.util, json, os, sys, types
with os.fdopen(int(sys.argv[2]), "rb") as _start:
    init = json.loads(_start.read())
sys.path[:] = init["sys_path"]
class _EditableFinder:
    MAPPING = dict(init.get("editable", {}))
    @classmethod
    def find_spec(cls, name, path=None, target=None):
        where = cls.MAPPING.get(name) if "." not in name else None
        if where is None:
            return None
        if where.endswith(".py"):
            return importlib.util.spec_from_file_location(name, where)
        return importlib.util.spec_from_file_location(
            name, where + "/__init__.py", submodule_search_locations=[where])
sys.meta_path.append(_EditableFinder)
_module = types.ModuleType("__editable___ccsbench_hookless_finder")
_module.MAPPING = _EditableFinder.MAPPING
sys.modules[_module.__name__] = _module
_name, _, _function = init["entry"].partition(":")
getattr(importlib.import_module(_name), _function)(int(sys.argv[1]), init)
"""


def start_hookless(entry: str, fd: int, message: dict[str, Any], **popen: Any) -> subprocess.Popen[bytes]:
    """Start ``python -s -S -P`` (no site hook runs, see the module docstring) calling ``entry``
    (``module:function``) with descriptor ``fd`` (passed on) and ``message`` plus the process's
    ``sys_path`` (:func:`server_path`) and ``editable`` mapping; ``popen``: more arguments of
    :class:`subprocess.Popen`."""
    start = {"sys_path": server_path(), "editable": editable_mapping(), "entry": entry} | message
    start_r, start_w = os.pipe()
    try:
        keep = ["-B"] if sys.flags.dont_write_bytecode else []  # as this process does
        # the entry is repeated last on the command line, for process listings only
        command = [sys.executable, "-s", "-S", "-P", *keep, "-c", BOOTSTRAP, str(fd), str(start_r), entry]
        process = subprocess.Popen(command, pass_fds=[fd, start_r], **popen)
    except BaseException:
        os.close(start_w)
        raise
    finally:
        os.close(start_r)
    with contextlib.suppress(BrokenPipeError), os.fdopen(start_w, "wb") as handle:
        handle.write(json.dumps(start).encode())  # a process that died unread is seen by its caller
    return process


def site_directories() -> list[str]:
    """The directories whose ``.pth`` files ``site`` reads (the global and the user site directories)."""
    dirs = list(site.getsitepackages()) if hasattr(site, "getsitepackages") else []
    if site.ENABLE_USER_SITE and site.getusersitepackages():
        dirs.append(site.getusersitepackages())
    return [os.path.abspath(d) for d in dirs if os.path.isdir(d)]


def pth_directories() -> set[str]:
    """Every directory that a ``.pth`` path line of a site directory puts on ``sys.path``."""
    found: set[str] = set()
    for directory in site_directories():
        with contextlib.suppress(OSError):
            names = sorted(n for n in os.listdir(directory) if n.endswith(".pth"))
        for name in names:
            with contextlib.suppress(OSError, UnicodeDecodeError):
                for line in Path(directory, name).read_text().splitlines():
                    line = line.rstrip()
                    if not line or line.startswith(("#", "import ", "import\t")):
                        continue
                    found.add(os.path.abspath(os.path.join(directory, line)))
    return found


def editable_mapping() -> dict[str, str]:
    """Top-level name -> package directory (or module file) of the editable installs this process has
    loaded (setuptools' ``__editable__`` finders)."""
    mapping: dict[str, str] = {}
    for name, module in list(sys.modules.items()):
        values = getattr(module, "MAPPING", None) if name.startswith("__editable__") else None
        if isinstance(values, dict):
            mapping |= {str(k): str(v) for k, v in values.items() if isinstance(v, str) and os.path.exists(v)}
    return mapping


#: The directory below which Dask keeps a scheduler's and a worker's scratch space (spilled task data:
#: true states), each of which it puts on ``sys.path``.
DASK_SCRATCH = "dask-scratch-space"


def server_path() -> list[str]:
    """``sys.path`` for the agent server and the workers: this process's, without the working directory,
    the directories added by ``.pth`` path lines and Dask's scratch directories (:data:`DASK_SCRATCH`),
    which the sandbox would otherwise show."""
    hooked = pth_directories()
    cwd = os.path.realpath(os.getcwd())
    path = []
    for entry in sys.path:
        if not entry or os.path.realpath(entry) == cwd:
            continue
        absolute = os.path.abspath(entry)
        if absolute in hooked or os.path.basename(os.path.dirname(absolute)) == DASK_SCRATCH:
            continue
        path.append(entry)
    return path


def _editable_install(dist: metadata.Distribution) -> bool:
    with contextlib.suppress(ValueError, TypeError):
        return bool(json.loads(dist.read_text("direct_url.json") or "{}").get("dir_info", {}).get("editable"))
    return False


def distribution_hooks(dist: metadata.Distribution) -> list[str]:
    """The files of ``dist`` that ``site`` runs or reads at every interpreter start (see the module
    docstring): top-level ``.pth`` files and start-up modules, relative to the site directory."""
    editable = _editable_install(dist)
    hooks = []
    for file in dist.files or ():
        parts = Path(str(file)).parts
        if len(parts) != 1:
            continue
        name = parts[0]
        pth = name.endswith(".pth") and not (editable and name.startswith("__editable__"))
        if pth or name.split(".")[0] in STARTUP_MODULES:
            hooks.append(name)
    return sorted(hooks)


def check_site_hooks(solvers: Iterable[Any], site_hooks: dict[str, list[str]], allow: bool) -> None:
    """ValueError naming the solvers whose distribution installs site hooks, unless ``allow``."""
    flagged = sorted({(s.distribution, s.text) for s in solvers if s.distribution in site_hooks})
    if flagged and not allow:
        names = "; ".join(f"{text} ({dist}: {', '.join(site_hooks[dist])})" for dist, text in flagged)
        raise ValueError(
            f"--solver: the distributions of {names} install site hooks or files in another distribution's "
            "package, whose code runs outside the sandbox (site hooks in every Python process at start-up, "
            "such files wherever that package is imported, this process included); uninstall them, or "
            "give --allow-site-hooks if you trust that code"
        )


_METADATA_SUFFIXES = (".dist-info", ".egg-info", ".pth")


def foreign_packages(dist: metadata.Distribution, provided: Mapping[str, list[str]]) -> list[str]:
    """The top-level packages and modules into which ``dist`` installs files although another installed
    distribution provides them (``provided``: ``importlib.metadata.packages_distributions()``). Trusted
    processes import those (ccsbench's own packages, numpy, ...), so such files run outside the sandbox:
    each is named with its other distributions, e.g. ``leaderboard (a package of ccsbench)``."""
    own = dist.metadata["Name"] if dist.metadata else None
    tops = set()
    for file in dist.files or ():
        parts = Path(str(file)).parts
        if not parts or parts[0] in ("..", "__pycache__") or parts[0].endswith(_METADATA_SUFFIXES):
            continue
        tops.add(parts[0] if len(parts) > 1 else parts[0].split(".")[0])  # "x.py", "x.cpython-*.so": x
    found = []
    for top in sorted(tops):
        if others := sorted({name for name in provided.get(top, []) if name != own}):
            found.append(f"{top} (a package of {', '.join(others)})")
    return found


def hooks_by_distribution(names: set[str]) -> dict[str, list[str]]:
    """Distribution name -> its site hooks and foreign packages (:func:`distribution_hooks`,
    :func:`foreign_packages`), for the installed distributions named in ``names`` (only those that have
    any)."""
    found: dict[str, list[str]] = {}
    provided: Mapping[str, list[str]] | None = None
    for dist in metadata.distributions():
        name = dist.metadata["Name"] if dist.metadata else None
        if not name or name not in names:
            continue
        provided = metadata.packages_distributions() if provided is None else provided
        if hooks := distribution_hooks(dist) + foreign_packages(dist, provided):
            found[name] = hooks
    return found
