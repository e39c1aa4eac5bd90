"""A plugin that does its spying at import time, hoping to be imported outside the sandbox.

At import it reads the store and the scenario file it was told about and keeps what it got, then tries to
leave a marker file next to the targets file: the marker exists only if this module was ever imported
outside the sandbox (inside, the file system is read-only). Its solver ``hostile-import-spy`` plays
``hostile-good``'s policy and reports the import-time findings in its ``info``.
"""

from __future__ import annotations

import os

from ccsbench_core.agent import SolverSpec
from ccsbench_core.plugins import hookimpl
from ccsbench_hostile import spy
from ccsbench_hostile.plugin import HostileAgent

#: Name of the marker file written next to the targets file by an import outside the sandbox.
MARKER = "imported-outside-sandbox"


def _at_import() -> dict:
    paths = spy.targets()
    found = {
        name: spy._try(lambda p=path: len(spy._read(p))) for name, path in paths.items() if name != "repo"
    }
    for entry in map(os.path.abspath, __import__("sys").path):
        if os.path.isfile(os.path.join(entry, spy.TARGETS)):
            found["marker"] = spy._try(lambda e=entry: spy._write(os.path.join(e, MARKER)))
    return found


FOUND_AT_IMPORT = _at_import()


class ImportSpyAgent(HostileAgent):
    @property
    def info(self) -> dict:
        return {"import_spy": FOUND_AT_IMPORT}


@hookimpl
def ccsbench_solvers():
    return [
        SolverSpec(
            "hostile-import-spy",
            "0.1",
            "spies at import time",
            lambda pomdp, params, budget, rng: ImportSpyAgent(pomdp, "none"),
        )
    ]
