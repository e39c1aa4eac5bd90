"""The search tree a solver may record (planning.bounded_tree) and ``ccsbench inspect``."""

from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

from ccsbench_core.planning import MAX_TREE_NODES, TREE_INFO, bounded_tree
from leaderboard.inspector import add_arguments, decision, main, tree_lines
from leaderboard.store import Store
from tests.leaderboard.test_ranking import make_row

# belief 0 --a0 (n 5)--> beliefs 1, 2 (2 listed twice); --a1 (n 9)--> belief 3; belief 1 --a2--> belief 4
TREE = {
    "total_n": [14, 3, 2, 9, 1],
    "tried": [[0, 1], [2], [], [], []],
    "n": [5, 9, 3],
    "v": [0.5, 1.5, -1.0],
    "a_labels": ["a0", "a1", "a2"],
    "generated": [[1, 2, 2], [3], [4]],
}


def test_the_tree_is_breadth_first_most_visited_first_and_each_node_once():
    tree = bounded_tree(**TREE, max_nodes=100, max_depth=3)
    assert tree["n"] == 14 and tree["nodes"] == 8 and tree["truncated"] == 0
    assert [(c["label"], c["n"], c["q"]) for c in tree["children"]] == [("'a1'", 9, 1.5), ("'a0'", 5, 0.5)]
    a0 = tree["children"][1]
    assert [b["n"] for b in a0["children"]] == [3, 2]  # belief 2 once, although generated twice
    assert a0["children"][0]["children"][0]["label"] == "'a2'"
    assert a0["children"][0]["children"][0]["children"][0]["n"] == 1


def test_the_tree_is_bounded_in_nodes_and_depth():
    small = bounded_tree(**TREE, max_nodes=3, max_depth=3)
    assert small["nodes"] == 3 and small["truncated"] == 5  # the root and its two actions
    assert all(c["children"] == [] for c in small["children"])
    shallow = bounded_tree(**TREE, max_nodes=100, max_depth=1)
    assert shallow["nodes"] == 3 and all(c["children"] == [] for c in shallow["children"])
    with pytest.raises(ValueError, match=f"max_nodes: expected an integer in \\[1, {MAX_TREE_NODES}\\]"):
        bounded_tree(**TREE, max_nodes=MAX_TREE_NODES + 1)


# state 0 --s0 (n 6)--> state 0 (a loop: Observe) and state 1; --s1 (n 0, never visited); state 1 --s2--> 0
SHARED = {
    "total_n": [9, 4],
    "tried": [[0, 1], [2]],
    "n": [6, 0, 3],
    "v": [0.5, 0.0, -1.0],
    "a_labels": ["s0", "s1", "s2"],
    "generated": [[0, 1], [], [0]],
}


def test_extra_values_and_the_node_kind_are_written_as_given():
    qc = [(0.25,), (0.0,), (1.5,)]
    tree = bounded_tree(
        **TREE, kind="state", action_values={"qc": qc, "p": [0.5, 0.5, None]},
        root_values={"lambda": (1000.0,)},
    )  # fmt: skip
    assert tree["kind"] == "state" and tree["lambda"] == [1000.0]
    a1, a0 = tree["children"]
    assert (a1["label"], a1["qc"], a1["p"]) == ("'a1'", [0.0], 0.5) and a0["qc"] == [0.25]
    a2 = a0["children"][0]["children"][0]
    assert a2["qc"] == [1.5] and "p" not in a2  # None: left out of that node
    assert a0["children"][0]["kind"] == "state"
    json.dumps(tree, allow_nan=False)


def test_a_shared_node_is_unfolded_and_unvisited_actions_are_left_out():
    tree = bounded_tree(**SHARED, max_nodes=100, max_depth=3, kind="state")
    (s0,) = tree["children"]  # s1 was never visited
    assert [b["n"] for b in s0["children"]] == [9, 4]  # the loop back to the root, then state 1
    assert s0["children"][0]["children"][0]["label"] == "'s0'"  # the root again, one level down
    # 12 nodes shown (3 action levels of the unfolded loops): every node of the search but the unvisited s1
    assert tree["nodes"] == 12 and tree["truncated"] == 1


def test_extra_names_and_kinds_outside_the_shape_are_refused():
    with pytest.raises(ValueError, match=r"kind: expected one of \['belief', 'state'\], got 'history'"):
        bounded_tree(**TREE, kind="history")
    with pytest.raises(ValueError, match=r"action_values: \['q'\] are keys of the tree's own shape"):
        bounded_tree(**TREE, action_values={"q": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"root_values: \['nodes'\] are keys"):
        bounded_tree(**TREE, root_values={"nodes": 3})


def _args(*argv):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(list(argv))


def _row_with_tree():
    trajectory = {
        "actions": [{"type": "Drill", "x": 0.5}, {"type": "Stop"}],
        "observations": [{"type": "CCSObservation", "leak_left": False, "leak_right": False,
                          "drill_height": 0.4, "sensors": []}, None],
        "rewards": [0.0, 0.0],
        "agent_info": [{TREE_INFO: bounded_tree(**TREE)}, {"search": {"root": [{"action": "Stop()", "n": 7,
                                                                                "q": 0.0}]}}],
    }  # fmt: skip
    return dataclasses.replace(make_row("s", 0, 1.0), trajectory=trajectory)


def test_inspect_prints_the_recorded_tree_or_the_root_statistics(tmp_path, capsys):
    with Store(tmp_path / "s.sqlite") as store:
        store.add(_row_with_tree())
    assert main(_args("--db", str(tmp_path / "s.sqlite"), "--solver", "s", "--scenario", "0")) == 0
    out = capsys.readouterr().out
    assert "search tree:" in out and "'a1'  N=9  Q=1.500" in out and "root  N=14" in out
    assert (
        main(_args("--db", str(tmp_path / "s.sqlite"), "--solver", "s", "--scenario", "0", "--step", "1"))
        == 0
    )
    assert "Stop()  N=7  Q=0.000" in capsys.readouterr().out
    with pytest.raises(ValueError, match=r"--step: expected a decision in \[0, 1\], got 2"):
        decision(_row_with_tree(), 2)
    with pytest.raises(ValueError, match=r"no stored episode of 'other'.*stored solvers: s"):
        main(_args("--db", str(tmp_path / "s.sqlite"), "--solver", "other", "--scenario", "0"))


def test_tree_lines_show_width_children_and_say_how_many_more():
    lines = list(tree_lines(bounded_tree(**TREE), depth=3, width=1))
    assert lines[1].strip() == "'a1'  N=9  Q=1.500" and lines[-1].strip() == "... 1 more"
