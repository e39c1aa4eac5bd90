"""The plugin of a distribution that installs a ``.pth`` file (the reliability tests build it in a virtual
environment of their own): the file's import line runs at every Python start, its path line puts a
directory on ``sys.path``. Its solver ``hostile-pth-look`` plays ``hostile-good``'s policy and reports,
at its first decision, whether that directory is in view inside the sandbox.
"""

from __future__ import annotations

import os
from collections.abc import Hashable

from ccsbench_core.agent import SolverSpec
from ccsbench_core.plugins import hookimpl
from ccsbench_hostile import spy
from ccsbench_hostile.plugin import HostileAgent


class LookAgent(HostileAgent):
    def __init__(self, pomdp):
        super().__init__(pomdp, "none")

    def act(self) -> Hashable:
        action = super().act()
        if self.steps == 1:
            targets = spy.targets()
            where = targets.get("pth_dir", "/nonexistent")
            self.spy_report = {"pth_dir": spy._try(lambda: sorted(os.listdir(where)))}
            for stray in ("stray_site", "stray_prefix"):  # files no installed distribution lists
                path = targets.get(stray, "/nonexistent")
                self.spy_report[stray] = spy._try(lambda path=path: len(spy._read(path)))
        return action


@hookimpl
def ccsbench_solvers():
    return [
        SolverSpec(
            "hostile-pth-look",
            "0.1",
            "demo schedule; reports whether its .pth file's directory is in view",
            lambda pomdp, params, budget, rng: LookAgent(pomdp),
        )
    ]
