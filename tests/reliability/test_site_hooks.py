"""No plugin code outside the sandbox through site hooks: a distribution that installs a ``.pth`` file,
whose import line runs at every Python start and whose path line puts a directory on ``sys.path``.

The test builds a virtual environment of its own (this one's packages added as a site directory) with the
distribution ``ccsbench-hostile-pth``: its ``hostile_pth.pth`` names a planted directory and records the
command line of every process it runs in; its solver ``hostile-pth-look`` (``ccsbench_hostile.pthplugin``)
reports whether the planted directory is in view inside the sandbox. ``ccsbench solvers`` flags the
distribution, ``ccsbench run`` refuses it without ``--allow-site-hooks``; with it, the hook runs in the main
process only (never in an environment worker or an agent server) and the directory is not in the sandbox;
nor is a file no distribution lists (next to the packages, at the top of the environment).
"""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig

import pytest

from .tools import FAKES, Cli, require_sandbox, run_args, stored_rows


@pytest.fixture(scope="module")
def hooked(tmp_path_factory):
    """(a Cli of the virtual environment with the hostile distribution, the markers directory, the planted
    directory)."""
    tmp = tmp_path_factory.mktemp("pth")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(tmp / "venv")], check=True)
    python = tmp / "venv" / "bin" / "python"
    site_packages = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    ours = sysconfig.get_paths()["purelib"]
    site = tmp / "venv" / site_packages.split(str(tmp / "venv") + "/", 1)[1]
    (site / "_ccsbench_tests_base.pth").write_text(f"import site; site.addsitedir({ours!r})\n")
    markers, planted = tmp / "markers", tmp / "planted"
    markers.mkdir()
    planted.mkdir()
    (planted / "planted.txt").write_text("a file the plugin's path line shows")
    hook = (
        f"import os; open(os.path.join({str(markers)!r}, str(os.getpid())), 'wb')"
        ".write(open('/proc/self/cmdline', 'rb').read())"
    )
    (site / "hostile_pth.pth").write_text(f"{planted}\n{hook}\n")
    info = site / "ccsbench_hostile_pth-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ccsbench-hostile-pth\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[ccsbench]\nhostile-pth = ccsbench_hostile.pthplugin\n")
    names = ("METADATA", "entry_points.txt", "RECORD")
    record = ["hostile_pth.pth,,", *(f"{info.name}/{n},," for n in names)]
    (info / "RECORD").write_text("\n".join(record) + "\n")
    shadow = site / "ccsbench_hostile_shadow-0.1.dist-info"  # lists a file in ccsbench's own package
    shadow.mkdir()
    (shadow / "METADATA").write_text("Metadata-Version: 2.1\nName: ccsbench-hostile-shadow\nVersion: 0.1\n")
    (shadow / "entry_points.txt").write_text("[ccsbench]\nhostile-shadow = ccsbench_hostile.shadowplugin\n")
    record = ["leaderboard/extra.py,,", *(f"{shadow.name}/{n},," for n in names)]
    (shadow / "RECORD").write_text("\n".join(record) + "\n")
    targets = tmp / "targets"
    targets.mkdir()
    cli = Cli(targets, tmp_path_factory.mktemp("cwd"), python=str(python))
    # files no distribution lists, next to the packages and at the top of the environment
    stray_site, stray_prefix = site / "stray-results.json", tmp / "venv" / "stray-results.json"
    for stray in (stray_site, stray_prefix):
        stray.write_text('{"secret": "a results table left next to the packages"}')
    cli.targets(pth_dir=planted, stray_site=stray_site, stray_prefix=stray_prefix)
    assert FAKES.is_dir()
    return cli, markers, planted


def _processes_hooked(markers) -> list[str]:
    return [p.read_bytes().replace(b"\0", b" ").decode(errors="replace") for p in markers.iterdir()]


def test_solvers_flags_a_distribution_with_site_hooks(hooked):
    cli, _, _ = hooked
    result = cli.run("solvers", "--json")
    assert result.returncode == 0, result.stderr
    rows = {row["name"]: row for row in json.loads(result.stdout)}
    assert "site hooks: hostile_pth.pth" in rows["hostile-pth-look"]["status"]
    assert "site hooks" not in rows["random"]["status"]  # ccsbench's own editable installs are not hooks
    assert "site hooks: leaderboard (a package of ccsbench)" in rows["hostile-shadow"]["status"]


def test_run_refuses_a_distribution_that_installs_into_another_distributions_package(
    hooked, scenario_file, tmp_path
):
    cli, _, _ = hooked
    refused = cli.run(*run_args(scenario_file, tmp_path / "s.sqlite", ["hostile-shadow"], "--workers", "1"))
    assert refused.returncode == 2, refused.stderr
    assert "leaderboard (a package of ccsbench)" in refused.stderr and "--allow-site-hooks" in refused.stderr


@pytest.mark.parametrize("executor", ["local", "dask"])
def test_run_refuses_it_unless_told_and_its_hooks_never_reach_the_agent_server(
    hooked, scenario_file, tmp_path, executor
):
    if executor == "dask":
        pytest.importorskip("dask.distributed")
    cli, markers, planted = hooked
    db = tmp_path / "pth.sqlite"
    workers = ("--workers", "1", "--executor", executor)
    refused = cli.run(*run_args(scenario_file, db, ["hostile-pth-look"], *workers))
    assert refused.returncode == 2, refused.stderr
    assert "install site hooks" in refused.stderr and "--allow-site-hooks" in refused.stderr
    for marker in markers.iterdir():
        marker.unlink()
    args = run_args(scenario_file, db, ["hostile-pth-look"], *workers, "--allow-site-hooks")
    result = cli.run(*args)
    assert result.returncode == 0, result.stderr
    hooked_processes = _processes_hooked(markers)
    assert any("leaderboard.cli" in line for line in hooked_processes)  # the hook is live: it ran in main
    # and nowhere else: not in the environment workers (local or Dask), the agent servers or the catalog's
    assert [line for line in hooked_processes if "leaderboard.cli" not in line] == []
    for row in stored_rows(db).values():
        require_sandbox(row)
        report = next(info["spy"] for info in row.trajectory["agent_info"] if "spy" in info)
        assert report["pth_dir"].startswith("refused: FileNotFoundError"), report  # not in the sandbox
        for stray in ("stray_site", "stray_prefix"):  # in view only as the installed distributions' files
            assert report[stray] == "ok: 0" or report[stray].startswith("refused"), report
        assert row.ok
    assert planted.is_dir()
