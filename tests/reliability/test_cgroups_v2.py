"""The cgroup v2 path of ``leaderboard.cgroups``, on a machine that mounts both hierarchies (hybrid): the
v2 CPU counter (``cpu.stat`` ``usage_usec``, kept for every v2 group without a controller) is held to the
v1 counter (``cpuacct.usage``) of the same process tree, a child the kernel reaps itself included.
Skips where no writable v2 hierarchy (or no v1 ``cpuacct``) exists: the v1 path is what the run tests of
``test_tree_limits.py`` exercise on this kind of machine.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from leaderboard.cgroups import agent_cgroup

#: A process that, once told to start, ignores SIGCHLD and has a child burn about 0.6 CPU seconds.
BURNER = """\
import os, signal, sys, time
sys.stdin.readline()
signal.signal(signal.SIGCHLD, signal.SIG_IGN)
if os.fork() == 0:
    end = time.process_time() + 0.6
    while time.process_time() < end:
        pass
    os._exit(0)
while True:  # the kernel reaps the child; wait until it is gone
    try:
        os.waitpid(-1, 0)
    except ChildProcessError:
        break
"""


def test_the_v2_cpu_counter_counts_an_auto_reaped_child_as_the_v1_counter_does():
    v2, v1 = agent_cgroup(None, versions=(2,)), agent_cgroup(None, versions=(1,))
    try:
        if "cpu" not in v2.dirs or "cpu" not in v1.dirs:
            pytest.skip(f"needs both cgroup hierarchies writable: {v2.level} / {v1.level}")
        assert v2.dirs["cpu"][1] == 2 and v1.dirs["cpu"][1] == 1
        assert "cpu v2" in v2.level
        process = subprocess.Popen([sys.executable, "-c", BURNER], stdin=subprocess.PIPE, text=True)
        v2.add(process.pid)
        v1.add(process.pid)
        process.communicate("go\n", timeout=60)
        assert process.returncode == 0
        cpu1, cpu2 = v1.cpu_seconds(), v2.cpu_seconds()
        assert cpu1 is not None and cpu2 is not None
        assert cpu2 >= 0.55, (cpu1, cpu2)  # the child's 0.6 s, which no wait() of its parent collected
        assert abs(cpu2 - cpu1) <= 0.05 + 0.05 * cpu1, (cpu1, cpu2)
    finally:
        directories = [d for group in (v1, v2) for d, _ in group.dirs.values()]
        v2.remove()
        v1.remove()
    assert not any(d.exists() for d in directories)
    assert v2.cpu_seconds() == cpu2  # the last value survives the removal


def test_a_v2_group_is_killed_and_removed_with_whatever_is_left_in_it():
    group = agent_cgroup(None, versions=(2,))
    if "cpu" not in group.dirs:
        pytest.skip(f"needs a writable cgroup v2 hierarchy: {group.level}")
    process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    group.add(process.pid)
    directory = group.dirs["cpu"][0]
    group.remove()
    assert process.wait(timeout=30) < 0  # killed
    assert not directory.exists()
