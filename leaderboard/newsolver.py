"""``ccsbench new-solver NAME``: write a pip-installable solver plugin skeleton.

The skeleton is a complete distribution that works as written, so a newcomer starts from green tests::

    ccsbench-NAME/
      pyproject.toml              the distribution, with the entry point in the group 'ccsbench'
      README.md                   install, test, rank
      ccsbench_NAME/__init__.py   __version__ from the installed metadata
      ccsbench_NAME/agent.py      the agent: act() / observe(), a one-step greedy lookahead on a
                                  bootstrap particle belief, respecting Budget(tree_queries, cpu_seconds)
      ccsbench_NAME/plugin.py     the SolverSpec (name, version, description, parameters, factory) + hook
      tests/test_NAME.py          the ccsbench conformance kit and a unit test

Then ``pip install -e ccsbench-NAME`` makes ``ccsbench solvers`` list it and ``ccsbench run --solver NAME``
evaluate it. Names follow the solver-name rule of :data:`ccsbench_core.plugins.SOLVER_NAME_RE`; the
distribution is ``ccsbench-NAME`` (``NAME`` itself if it already starts with ``ccsbench-``) and the package
its name with every character other than a letter or digit turned into ``_``.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path
from string import Template

from ccsbench_core.plugins import SOLVER_NAME_RE

__all__ = ["Skeleton", "add_arguments", "main", "skeleton", "write_skeleton"]


@dataclass(frozen=True)
class Skeleton:
    """Names of a generated plugin: solver, distribution and package."""

    solver: str
    distribution: str
    package: str

    @classmethod
    def of(cls, name: str) -> Skeleton:
        """The names for solver ``name``; ValueError for a name that is not a valid solver name."""
        if not isinstance(name, str) or not SOLVER_NAME_RE.fullmatch(name):
            raise ValueError(
                "NAME: expected a solver name of letters, digits, '.', '_' and '-' starting with a letter "
                f"or digit (e.g. 'my-solver'), got {name!r}"
            )
        distribution = name.lower() if name.lower().startswith("ccsbench-") else f"ccsbench-{name.lower()}"
        package = re.sub(r"[^a-z0-9]", "_", distribution)
        return cls(name, distribution, package)

    def substitutions(self) -> dict[str, str]:
        """The template placeholders: ``$solver``, ``$distribution``, ``$package``."""
        return {"solver": self.solver, "distribution": self.distribution, "package": self.package}


_PYPROJECT = """\
[build-system]
requires = ["setuptools>=64"]
build-backend = "setuptools.build_meta"

[project]
name = "$distribution"
version = "0.1.0"
description = "The $solver solver for ccsbench (geological CO2 storage POMDP benchmark)."
readme = "README.md"
requires-python = ">=3.11"
dependencies = [
    "ccsbench>=0.3,<0.4",
    "numpy>=1.26",
]

[project.optional-dependencies]
test = ["pytest>=8"]

# ccsbench finds solvers through this entry-point group: key = any unique name, value = the hook module.
[project.entry-points.ccsbench]
$package = "$package.plugin"

[tool.setuptools.packages.find]
include = ["$package*"]

[tool.pytest.ini_options]
testpaths = ["tests"]

[tool.ruff]
line-length = 100
"""

_INIT = '''\
"""The $solver solver for ccsbench."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("$distribution")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
'''

_AGENT = """\
\"\"\"The $solver agent: a one-step greedy lookahead on a particle belief.

A starting point: replace :meth:`GreedyAgent.decide` with your planner; keep the rules it follows.

* The agent never sees the true state: it is built with a POMDP it may *simulate*
  (``pomdp.gen``), then asked for actions (``act``) and told the observations (``observe``).
* :class:`~ccsbench_core.BeliefTrackingAgent` keeps the belief: ``observe`` only records the
  observation, and the next ``act`` first updates the belief with it, then calls :meth:`decide`.
  So the CPU budget of a decision (``Budget.cpu_seconds``) covers its belief update, and
  ``search_cpu_seconds()`` is what the update left of it: the search never runs past the budget.
* Belief: ``particles`` particles. On a POMDP with hidden static parameters (a
  :class:`~ccsbench_core.pomdp.ReplayModel`, such as the CCS POMDP) the paper's SIR filter over the
  parameters (:class:`ccsbench_core.beliefs.SIRFilter`: every observation so far weighs each
  sample), else the bootstrap filter (:class:`ccsbench_core.beliefs.BootstrapFilter`: propagate each
  particle with ``gen``, weight it by ``obs_weight``, resample). An SIR update may use at most half
  of ``Budget.cpu_seconds`` (and at most ``belief_cpu_seconds``).
* Decision: for every legal action a, Q(a) = mean of r over belief samples s with
  (s', o, r) = gen(s, a); the action of highest Q wins (ties: the first in order). ``samples``
  samples per action, in rounds over the actions, at most ``Budget.tree_queries`` simulations in
  all and no more CPU time than the update left of ``Budget.cpu_seconds``.
* Randomness only from ``rng`` (same seed, same actions: the conformance kit checks it).

On the CCS POMDP this drills where the belief expects nothing worse, injects while no sampled
reservoir predicts a leak and stops once every rate looks dangerous; it never observes
(observations cost reward now and pay off only later, which a one-step lookahead cannot see).
\"\"\"

from __future__ import annotations

import time
from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np
from ccsbench_core import BeliefTrackingAgent, Budget, Parameter
from ccsbench_core.beliefs import BootstrapFilter, SIRFilter
from ccsbench_core.pomdp import POMDP, ReplayModel

#: Declared parameters: type, default, meaning and accepted range (validated by ccsbench).
PARAMETERS: dict[str, Parameter] = {
    "particles": Parameter(int, 200, "particles of the belief", low=1),
    "samples": Parameter(int, 20, "belief samples per action in the lookahead", low=1),
    "belief_cpu_seconds": Parameter(float, 5.0, "CPU cap of one SIR belief update", low=1e-3),
}


def make_filter(pomdp: POMDP, params: Mapping[str, Any], budget: Budget) -> Any:
    \"\"\"SIR over the hidden parameters of a ReplayModel, else the bootstrap filter.\"\"\"
    n = int(params["particles"])
    if not isinstance(pomdp, ReplayModel):
        return BootstrapFilter(pomdp, n_particles=n)
    seconds = float(params["belief_cpu_seconds"])
    if budget.cpu_seconds is not None:
        seconds = min(seconds, 0.5 * budget.cpu_seconds)  # at least half is left to the search
    return SIRFilter(pomdp, n_particles=n, max_cpu_seconds=seconds)


class GreedyAgent(BeliefTrackingAgent):
    \"\"\"One-step greedy lookahead on a particle belief (see the module docstring). The class is the
    solver's factory: ``GreedyAgent(pomdp, params, budget, rng)`` builds one agent per episode.\"\"\"

    def __init__(
        self, pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator
    ):
        super().__init__(make_filter(pomdp, params, budget), budget, rng)
        self.pomdp = pomdp
        self.samples = int(params["samples"])

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        \"\"\"The legal action with the highest sampled one-step reward, and its diagnostics.\"\"\"
        start = time.process_time()
        seconds = self.search_cpu_seconds()  # the decision's budget minus its belief update
        legal = list(self.pomdp.belief_actions(self.belief.particles))
        limit = len(legal) * self.samples
        if self.budget.tree_queries is not None:
            limit = min(limit, self.budget.tree_queries)
        totals, counts = np.zeros(len(legal)), np.zeros(len(legal))
        for sim in range(limit):
            if seconds is not None and sim > 0 and time.process_time() - start >= seconds:
                break
            # rounds over the actions: every action gets a sample before any gets two
            i = sim % len(legal)
            state = self.belief.sample(self.rng)
            totals[i] += self.pomdp.gen(state, legal[i], self.rng).reward
            counts[i] += 1
        q = np.where(counts > 0, totals / np.maximum(counts, 1), -np.inf)
        best = int(np.argmax(q))
        return legal[best], {"simulations": int(counts.sum()), "q": float(q[best]), "n_legal": len(legal)}
"""

_PLUGIN = '''\
"""ccsbench entry point of the $solver solver: the hook that offers its SolverSpec."""

from __future__ import annotations

from ccsbench_core.agent import SolverSpec
from ccsbench_core.plugins import hookimpl

from $package import __version__
from $package.agent import PARAMETERS, GreedyAgent

SOLVER = SolverSpec(
    name="$solver",
    version=__version__,
    description="One-step greedy lookahead on a bootstrap particle belief.",
    factory=GreedyAgent,  # the agent class is its own factory: GreedyAgent(pomdp, params, budget, rng)
    parameters=PARAMETERS,
)


@hookimpl
def ccsbench_solvers() -> list[SolverSpec]:
    """The solvers of this distribution (ccsbench calls this once per discovery)."""
    return [SOLVER]
'''

_TEST = '''\
"""Tests of the $solver solver: the ccsbench conformance kit and a unit test."""

import numpy as np
from ccsbench_core.agent import Budget
from ccsbench_core.ccs import Drill, SpillpointPOMDP
from ccsbench_core.testing import conformance_tests

from $package.plugin import SOLVER

# Every check of the kit (spec, legal actions, determinism, budget, alarms, no true state) on
# Tiger and the CCS POMDP. The budget check counts gen calls per decision (the observe before an
# act plus the act): at most tree_queries simulations in act() plus, on Tiger, one per particle of
# the bootstrap update (the SIR filter of the CCS POMDP replays histories without gen).
TestConformance = conformance_tests(
    "$solver",
    overrides={"particles": 20, "samples": 2},
    gen_per_query=1,
    gen_allowance=20,
)


def test_first_ccs_action_is_a_drill():
    pomdp = SpillpointPOMDP()
    rng = np.random.default_rng(0)
    agent = SOLVER.build(pomdp, {"particles": 20}, Budget(tree_queries=18), rng)
    assert isinstance(agent.act(), Drill)
    assert agent.info["simulations"] == 18
'''

_README = """\
# $distribution

The `$solver` solver for [ccsbench](https://pypi.org/project/ccsbench/), the benchmark for planning under
uncertainty in geological CO2 storage. Generated by `ccsbench new-solver $solver`.

## Install and check

```sh
pip install -e .                 # registers the entry point: ccsbench finds the solver
ccsbench solvers                 # lists $solver with status ok
ccsbench solvers $solver         # its parameters
python -m pytest                 # the ccsbench conformance kit and the unit test
```

## Rank it

```sh
ccsbench run --solver $solver --scenarios paper-v1 --tree-queries 100
ccsbench leaderboard --solvers "$solver,random" --scenarios paper-v1
```

Parameter overrides go in the solver string: `$solver[particles=500,samples=50]`.

## Did my change make it better?

Play the old and the new version into two stores that share one secret (the same noise in every
episode) and compare them episode by episode; `.github/workflows/ccsbench.yml` does this on every pull
request against the main branch:

```sh
ccsbench secret --db old.sqlite --set HEX && ccsbench secret --db new.sqlite --set HEX   # one secret
ccsbench run --solver $solver --scenarios dev-v1 --db old.sqlite     # with the old version installed
ccsbench run --solver $solver --scenarios dev-v1 --db new.sqlite     # with the new one
ccsbench compare --db old.sqlite --against new.sqlite $solver        # exit 1 on a regression
```

## Where to change what

* `$package/agent.py`: the agent. `act()` returns the next action, `observe(action, observation)` takes the
  observation that followed it. Plan with `self.pomdp.gen(state, action, rng)`; never keep a true state.
  Respect `budget.tree_queries` (simulations per decision) and `budget.cpu_seconds` (CPU per decision).
* `$package/agent.py`, `PARAMETERS`: declared parameters (type, default, meaning, range).
* `$package/plugin.py`: the solver's name, description and version.
* `tests/`: when your agent makes more simulations per decision than `tree_queries` (belief updates count
  too), declare the bound with `gen_per_query` / `gen_allowance` in `conformance_tests(...)`.
"""


_WORKFLOW = """\
# On every pull request: the conformance kit, then this change against the main branch on common noise.
# Both stores get one new secret, so each episode of the change pairs with the main branch's episode of
# the same scenario and noise; `ccsbench compare` exits 1 on a significant regression (return lower or
# leak fraction higher, CI excluding 0) or a new fault, which fails the job.
name: ccsbench
on: [pull_request]
jobs:
  compare:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Conformance kit
        run: |
          python -m venv .venv && .venv/bin/pip install -q -e . pytest
          .venv/bin/python -m pytest
      - name: This change against main, on common noise
        run: |
          git worktree add ../base origin/main
          python -m venv ../base-env && ../base-env/bin/pip install -q -e ../base
          python -c "import secrets; print(secrets.token_hex(32))" > ../secret.txt
          ../base-env/bin/ccsbench secret --db ../base.sqlite --set "`cat ../secret.txt`"
          .venv/bin/ccsbench secret --db ../change.sqlite --set "`cat ../secret.txt`"
          ../base-env/bin/ccsbench run --solver $solver --scenarios dev-v1 --db ../base.sqlite --quiet
          .venv/bin/ccsbench run --solver $solver --scenarios dev-v1 --db ../change.sqlite --quiet
          .venv/bin/ccsbench compare --db ../base.sqlite --against ../change.sqlite $solver
"""


def skeleton(name: str) -> dict[str, str]:
    """The skeleton's files for solver ``name``: relative path -> text."""
    names = Skeleton.of(name)
    subs = names.substitutions()
    test_name = re.sub(r"[^a-z0-9]", "_", name.lower())
    files = {
        "pyproject.toml": _PYPROJECT,
        "README.md": _README,
        f"{names.package}/__init__.py": _INIT,
        f"{names.package}/agent.py": _AGENT,
        f"{names.package}/plugin.py": _PLUGIN,
        f"tests/test_{test_name}.py": _TEST,
        ".github/workflows/ccsbench.yml": _WORKFLOW,
    }
    return {path: Template(text).substitute(subs) for path, text in files.items()}


def write_skeleton(name: str, directory: str | Path | None = None) -> list[Path]:
    """Write the skeleton of solver ``name`` into ``directory`` (default ``./ccsbench-NAME``).

    The directory may exist but must be empty, so nothing is ever overwritten. Returns the written paths.
    """
    names = Skeleton.of(name)
    root = Path(directory) if directory is not None else Path(names.distribution)
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise ValueError(f"--dir: {root} exists and is not an empty directory; choose a new one")
    files = skeleton(name)
    written = []
    for relative, text in files.items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``ccsbench new-solver``."""
    parser.add_argument("name", metavar="NAME", help="solver name, e.g. 'my-solver'")
    parser.add_argument(
        "--dir", type=Path, default=None, metavar="PATH",
        help="directory to create (must be new or empty; default ./ccsbench-NAME)",
    )  # fmt: skip


def main(args: argparse.Namespace) -> int:
    """``ccsbench new-solver``: write the skeleton and say what to do next."""
    written = write_skeleton(args.name, args.dir)
    root = written[0].parent
    print(f"wrote {len(written)} files into {root}:")
    for path in written:
        print(f"  {path.relative_to(root)}")
    print(
        "next:\n"
        f"  pip install -e {root}\n"
        f"  ccsbench solvers\n"
        f"  python -m pytest {root / 'tests'}\n"
        f"  ccsbench run --solver {args.name} --scenarios paper-v1 --tree-queries 100"
    )
    return 0
