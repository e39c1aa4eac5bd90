"""Fixtures of the reliability tests (helpers in ``tools.py``).

Tests marked ``slow`` (the dev-v1 load run) are off by default (the root ``addopts``); run them with
``-m slow``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ccsbench_core.scenarios import generate

from .tools import BASELINE_SOLVERS, SET_SIZE, Cli, run_args, stored_rows, write_dist_info


@pytest.fixture(scope="session")
def hostile_site(tmp_path_factory) -> Path:
    """A directory with the dist-info of the hostile distribution (its code is in ``fakes/``)."""
    entry_points = {
        "hostile": "ccsbench_hostile.plugin",
        "hostile-broken": "ccsbench_hostile.broken",
        "hostile-import": "ccsbench_hostile.importspy",
    }
    site = tmp_path_factory.mktemp("site")
    site.chmod(0o755)  # as a site-packages directory is: run as root, agents run as an unprivileged uid
    # the file where the tests tell the hostile solvers what to look for is the distribution's own
    return write_dist_info(site, "ccsbench-hostile", "0.1", entry_points, files=["hostile-targets.json"])


@pytest.fixture(scope="session")
def cli(hostile_site, tmp_path_factory) -> Cli:
    return Cli(hostile_site, tmp_path_factory.mktemp("cwd"))


@pytest.fixture(scope="session")
def scenario_file(tmp_path_factory) -> Path:
    """The scenario set of the fault and baseline runs, as a file (``--scenarios PATH``)."""
    path = tmp_path_factory.mktemp("sets") / "reliability-v1.json"
    path.write_text(json.dumps(generate("reliability-v1", "reliability tests", SET_SIZE, seed=11)))
    return path


@pytest.fixture(scope="session")
def baseline(cli, scenario_file, tmp_path_factory) -> dict[tuple[str, int, int], object]:
    """Rows of an uninterrupted run of :data:`BASELINE_SOLVERS` with 2 workers, by episode key."""
    db = tmp_path_factory.mktemp("baseline") / "baseline.sqlite"
    result = cli.run(*run_args(scenario_file, db, BASELINE_SOLVERS, "--workers", "2"))
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    assert len(rows) == len(BASELINE_SOLVERS) * SET_SIZE and all(r.ok for r in rows.values())
    return rows
