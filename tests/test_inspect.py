"""The search tree a solver may record (planning.bounded_tree) and ``ccsbench inspect``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
from html.parser import HTMLParser

import pytest

from ccsbench_core.agent import MAX_INFO_BYTES
from ccsbench_core.planning import MAX_TREE_NODES, TREE_INFO, bounded_tree, tree_bytes
from leaderboard.inspector import add_arguments, decision, find_row, main, tree_lines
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


def _wide_tree(branching: int = 12, depth: int = 3) -> dict:
    """A search tree of ``branching`` visited actions per belief node and ``branching // 3`` beliefs per
    action, ``depth`` action levels: thousands of nodes, far over the leaderboard's bytes per info."""
    tree: dict = {"total_n": [], "tried": [], "n": [], "v": [], "a_labels": [], "generated": []}

    def belief(visits: int, level: int) -> int:
        h = len(tree["total_n"])
        tree["total_n"].append(visits)
        tree["tried"].append([])
        for i in range(branching if level < depth else 0):
            a = len(tree["n"])
            tree["tried"][h].append(a)
            tree["n"].append(visits - i)
            tree["v"].append(0.123456789 * i)
            tree["a_labels"].append(f"Inject(rate={0.01 * (i + 1):.6f})")
            tree["generated"].append([])
            for j in range(branching // 3):
                tree["generated"][a].append(belief(visits - i - j - 1, level + 1))
        return h

    belief(10**6, 0)
    return tree


WIDE = _wide_tree()


def test_a_byte_budget_cuts_the_tree_breadth_first_and_says_how_many_nodes_it_left_out():
    full = bounded_tree(**WIDE, max_nodes=MAX_TREE_NODES)
    assert full["nodes"] == MAX_TREE_NODES and "size_capped" not in full
    assert len(json.dumps(full)) > MAX_INFO_BYTES
    for budget in (20_000, MAX_INFO_BYTES, 300):
        cut = bounded_tree(**WIDE, max_nodes=MAX_TREE_NODES, max_bytes=budget)
        assert len(json.dumps(cut)) <= budget
        marker = cut.pop("size_capped")
        assert marker == {"max_bytes": budget, "left_out": MAX_TREE_NODES - cut["nodes"]}
        # the tree of a smaller node count: the same breadth-first prefix, the same count of what is left out
        assert cut == bounded_tree(**WIDE, max_nodes=cut["nodes"])
        # and the largest one within the bytes: one more node would not fit
        one_more = bounded_tree(**WIDE, max_nodes=cut["nodes"] + 1) | {"size_capped": marker}
        assert len(json.dumps(one_more)) > budget


def test_a_tree_within_its_byte_budget_is_not_marked_and_the_root_is_always_kept():
    assert bounded_tree(**TREE, max_bytes=10**6) == bounded_tree(**TREE)
    root = bounded_tree(**WIDE, max_nodes=500, max_bytes=10)
    assert root["nodes"] == 1 and root["children"] == []
    assert root["size_capped"] == {"max_bytes": 10, "left_out": 499}
    assert root["truncated"] == len(WIDE["total_n"]) + len(WIDE["n"]) - 1


def test_the_tree_bytes_keep_the_whole_info_within_the_leaderboards_limit():
    """An info whose root statistics already take 29 KB (a default cpomcpow decision's): the recorded
    tree fills the rest of the 64 KB and no more, whatever the record_tree."""
    info = {
        "action": "Inject(rate=0.07)",
        "search": {"root": [{"action": "x" * 270, "n": i} for i in range(100)]},
    }
    assert 28_000 < len(json.dumps(info)) < 31_000
    info[TREE_INFO] = bounded_tree(**WIDE, max_nodes=MAX_TREE_NODES, max_bytes=tree_bytes(info))
    size = len(json.dumps(info))
    assert MAX_INFO_BYTES - 200 < size <= MAX_INFO_BYTES  # within one node of the limit
    assert tree_bytes(info) == tree_bytes({k: v for k, v in info.items() if k != TREE_INFO})
    assert tree_bytes({}) == MAX_INFO_BYTES - len('{"tree": }')
    assert tree_bytes({"a": 1}, limit=100) == 100 - len('{"a": 1, "tree": }')


def test_inspect_reads_a_size_capped_tree_and_names_the_cap(tmp_path, capsys):
    tree = bounded_tree(**WIDE, max_nodes=MAX_TREE_NODES, max_bytes=20_000)
    lines = list(tree_lines(tree, depth=3, width=2))
    left_out = tree["size_capped"]["left_out"]
    assert (
        f"({tree['nodes']} nodes kept, {tree['truncated']} left out, {left_out} of them to stay" in lines[0]
    )
    row = _row_with_tree()
    row.trajectory["agent_info"][0] = {TREE_INFO: tree}
    with Store(tmp_path / "s.sqlite") as store:
        store.add(row)
    assert main(_args("--db", str(tmp_path / "s.sqlite"), "--solver", "s", "--scenario", "0")) == 0
    out = capsys.readouterr().out
    assert "search tree:" in out and "Inject(rate=0.010000)" in out
    from leaderboard.report.decision import tree_html

    assert f"{left_out} of them to stay within 20000 bytes" in tree_html(tree)  # the page names it too


@pytest.mark.parametrize("name", ["pomcpow-sir", "cpomcpow", "best-guess-mdp"])
def test_record_tree_never_takes_a_decisions_info_over_the_limit(name):
    """At the defaults, the largest record_tree: every decision's info within the leaderboard's 64 KB
    (pomcpow-sir's and cpomcpow's cut by the byte budget), and the decisions those of record_tree=0."""
    import numpy as np

    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from ccsbench_core.plugins import discover
    from ccsbench_core.simulate import simulate, to_jsonable

    pomdp = SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23" if name == "cpomcpow" else "paper"))
    truth = pomdp.state_from_realization(0.3, 0.5, 0.2, 1.0)
    spec = discover().spec(name)
    episodes = {
        record: simulate(
            pomdp, spec.build(pomdp, {"record_tree": record}, Budget(), np.random.default_rng(0)), truth,
            np.random.default_rng(1), max_steps=3,
        )
        for record in (0, MAX_TREE_NODES)
    }  # fmt: skip
    assert episodes[0].actions == episodes[MAX_TREE_NODES].actions
    trees = [info[TREE_INFO] for info in episodes[MAX_TREE_NODES].agent_info if TREE_INFO in info]
    assert trees
    for info in episodes[MAX_TREE_NODES].agent_info:
        assert len(json.dumps(to_jsonable(info))) <= MAX_INFO_BYTES
    if name != "best-guess-mdp":  # its state trees are small: 2000 nodes fit
        assert any("size_capped" in tree for tree in trees)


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
    assert "search tree:" in out and "'a1'  N=9  Q=1.500" in out and "root belief  N=14" in out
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


# A real stored run: each solver records its trees through the sandboxed runner, on a constrained variant
BEST_GUESS = "best-guess-mdp[iterations=100,n_particles=20,record_tree=100,samples_per_iteration=20]"
CPOMCPOW = "cpomcpow[n_particles=20,record_tree=100,samples_per_iteration=20,tree_queries=40]"
#: At its default 1000 tree queries and the largest record_tree: over 64 KB of info but for the byte cap
CAPPED = "cpomcpow[n_particles=20,record_tree=2000,samples_per_iteration=20]"
STORED_SET = "cpomdp-icaps23-dev-v1"


@pytest.fixture(scope="module")
def stored_trees(tmp_path_factory):
    """A store holding scenario 0 of cpomdp-icaps23-dev-v1 played by best-guess-mdp and cpomcpow, both
    with record_tree=100 and tiny budgets, and by cpomcpow at its default tree queries with
    record_tree=2000."""
    from ccsbench_core.scenarios import resolve
    from leaderboard import runner
    from leaderboard.catalog import sandboxed_registry
    from leaderboard.isolation import COMPILED_IN_SANDBOX

    db = tmp_path_factory.mktemp("trees") / "trees.sqlite"
    solvers = runner.resolve_solvers([BEST_GUESS, CPOMCPOW, CAPPED], sandboxed_registry())
    with Store(db) as store:
        tasks = runner.plan(resolve(STORED_SET), solvers, runner.RunOptions(), store)
        for task in tasks:
            if task.key.scenario_index == 0:
                row = runner.run_episode(task)
                assert row.fault is None, row.fault_detail
                # the recording's kernel (best-guess-mdp's successors) was warmed before the sandbox
                assert not any(COMPILED_IN_SANDBOX in info for info in row.trajectory["agent_info"])
                store.add(row)
    return db


def _stored_row(db, solver):
    with Store(db, readonly=True) as store:
        return find_row(store, solver, 0, 0, STORED_SET)


def test_a_tree_over_the_leaderboards_bytes_is_cut_to_them_in_the_sandboxed_run(stored_trees, capsys):
    """The episode played in the sandbox has no fault (a tree the cap cuts would have taken its info over
    64 KB: the fault malformed-action); each search's info is within 64 KB, a cut tree marked so."""
    from ccsbench_core.simulate import to_jsonable

    row = _stored_row(stored_trees, CAPPED)
    assert row.fault is None
    searches = [info for info in row.trajectory["agent_info"] if TREE_INFO in info]
    assert searches and any("size_capped" in info[TREE_INFO] for info in searches)
    for info in searches:
        agent_sent = {
            k: v for k, v in info.items() if k not in ("measured_cpu_seconds", "compiled_in_sandbox")
        }
        assert len(json.dumps(to_jsonable(agent_sent))) <= MAX_INFO_BYTES
    step = row.trajectory["agent_info"].index(searches[0])
    assert (
        main(_args("--db", str(stored_trees), "--solver", CAPPED, "--scenario", "0", "--step", str(step)))
        == 0
    )
    assert "of them to stay within" in capsys.readouterr().out


def test_inspect_prints_the_state_tree_of_best_guess_mdp(stored_trees, capsys):
    row = _stored_row(stored_trees, BEST_GUESS)
    info = decision(row, 1)["info"]  # decision 0 drills; decision 1 is the first UCT search
    tree = info[TREE_INFO]
    assert tree["kind"] == "state" and 1 < tree["nodes"] <= 100
    assert (
        main(_args("--db", str(stored_trees), "--solver", BEST_GUESS, "--scenario", "0", "--step", "1")) == 0
    )
    out = capsys.readouterr().out
    assert f"root state  N={tree['n']}" in out
    best = tree["children"][0]
    assert f"{best['label']}  N={best['n']}  Q={best['q']:.3f}" in out
    assert "\n        s  N=" in out  # a state node below a root action
    assert "Qc=" not in out and "λ=" not in out


def test_inspect_prints_the_cost_estimates_policy_and_multipliers_of_cpomcpow(stored_trees, capsys):
    row = _stored_row(stored_trees, CPOMCPOW)
    info = decision(row, 1)["info"]
    tree = info[TREE_INFO]
    assert tree["kind"] == "belief" and tree["lambda"] == info["search"]["lambda"]
    assert main(_args("--db", str(stored_trees), "--solver", CPOMCPOW, "--scenario", "0", "--step", "1")) == 0
    out = capsys.readouterr().out
    lam = ", ".join(f"{x:.4g}" for x in tree["lambda"])
    assert f"root belief  N={tree['n']}  λ=[{lam}]" in out
    best = tree["children"][0]
    qc = ", ".join(f"{c:.3f}" for c in best["qc"])
    assert f"{best['label']}  N={best['n']}  Q={best['q']:.3f}  Qc=[{qc}]  π={best['p']:.2f}" in out
    assert f"remaining cost budget: {json.dumps(info['remaining_budget'])}" in out
    (line,) = [line for line in out.splitlines() if line.startswith("root policy: ")]
    shares = re.findall(r"(.+?) π=([0-9.]+)(?:, |$)", line.removeprefix("root policy: "))
    policy = info["search"]["policy"]  # the root action nodes the decision was drawn from, uniformly
    assert sorted(shares) == sorted((label, f"{1 / len(policy):.2f}") for label in policy)


@pytest.mark.parametrize(
    ("solver", "summary", "annotation"), [(BEST_GUESS, "root state", "Q="), (CPOMCPOW, "λ=", "Qc=")]
)
def test_the_picture_shows_the_root_actions_with_their_estimates(
    stored_trees, tmp_path, solver, summary, annotation
):
    """The bars' notes carry each root action's estimates (Q, and Qc and π of a constrained planner), the
    policy's nodes are orange, and the title names the root."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb

    from leaderboard.inspector import draw_root_actions

    row = _stored_row(stored_trees, solver)
    info = decision(row, 1)["info"]
    figure, axes = plt.subplots()
    draw_root_actions(axes, info, 1)
    bars, notes = figure.axes  # the notes are the tick labels of a twin axis on the right
    texts = [t.get_text() for t in notes.get_yticklabels()]
    assert summary in axes.get_title(loc="left")
    assert len(texts) == min(12, len(info[TREE_INFO]["children"])) and all(annotation in t for t in texts)
    in_policy = [t for t in texts if "π=" in t and "π=0.00" not in t]
    orange = [bar for bar in bars.patches if bar.get_facecolor()[:3] == to_rgb("#dd8452")]
    assert (
        len(orange) == len(in_policy) == (len(info["search"]["policy"]) if "policy" in info["search"] else 0)
    )
    plt.close(figure)
    out = tmp_path / "d.png"
    assert main(_args("--db", str(stored_trees), "--solver", solver, "--scenario", "0", "--step", "1",
                      "--out", str(out))) == 0  # fmt: skip
    assert out.read_bytes().startswith(b"\x89PNG")


# ---------------------------------------------------------------------------------------------------------
# the inspector's page (--html)


class _Nodes(HTMLParser):
    """Counts the tree's nodes, images, particle rows and charts of a decision page."""

    def __init__(self):
        super().__init__()
        self.nodes: list[dict[str, str]] = []
        self.images = 0
        self.particle_rows = 0
        self.charts: list[str] = []
        self._in_particles = False

    def handle_starttag(self, tag, attrs):
        attrs = {k: v or "" for k, v in attrs}
        if "node" in attrs.get("class", "").split():
            self.nodes.append(attrs)
        self.images += tag == "img"
        if tag == "table" and attrs.get("id") == "particles":
            self._in_particles = True
        if tag == "tr" and self._in_particles:
            self.particle_rows += 1
        if tag == "div" and "chart" in attrs.get("class", "").split():
            self.charts.append(attrs["id"])

    def handle_endtag(self, tag):
        if tag == "table":
            self._in_particles = False


def _simulated_row_with_tree():
    """A real episode of a schedule policy (so that its reservoir can be drawn) whose decision 1 carries the
    tree of TREE with cost estimates, a root policy and multipliers."""
    import numpy as np

    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from tests.leaderboard.test_report import episode_row

    pomdp = SpillpointPOMDP(CCSConfig.paper())
    row = episode_row(pomdp, "s", pomdp.sample_prior_params(np.random.default_rng(3), 1)[0], 0)
    values = {"qc": [(0.25,), (0.0,), (1.5,)], "p": [0.5, 0.5, None]}
    infos = list(row.trajectory["agent_info"])
    infos[1] = {TREE_INFO: bounded_tree(**TREE, action_values=values, root_values={"lambda": (1000.0,)})}
    infos[2] = {"search": {"root": [{"action": "Stop()", "n": 7, "q": 0.0}]}}
    return dataclasses.replace(row, trajectory=row.trajectory | {"agent_info": infos})


@pytest.fixture(scope="module")
def page_store(tmp_path_factory):
    db = tmp_path_factory.mktemp("page") / "s.sqlite"
    with Store(db) as store:
        store.add(_simulated_row_with_tree())
    return db


@pytest.mark.parametrize("interactive", [True, False])
def test_the_page_shows_every_recorded_node_beside_the_reservoir_and_the_particles(interactive):
    from leaderboard.report.decision import decision_page

    if interactive:
        pytest.importorskip("vl_convert")
    row = _simulated_row_with_tree()
    page = decision_page(row, 1, interactive=interactive)
    parsed = _Nodes()
    parsed.feed(page)
    tree = row.trajectory["agent_info"][1][TREE_INFO]
    assert len(parsed.nodes) == tree["nodes"] - 1
    assert [n.get("data-label") for n in parsed.nodes[:1]] == ["'a1'"]  # most visited first
    assert {n["data-kind"] for n in parsed.nodes} == {"action", "belief"}
    assert "root belief  N=14  λ=[1000]" in page and "Qc=[0.000] π=0.50" in page
    assert parsed.images == 1 and parsed.particle_rows == 1 + 4  # the header and one row per parameter
    assert parsed.charts == (["chart-particles", "chart-root-actions"] if interactive else [])
    assert ("vegaEmbed" in page) == interactive and "<script src" not in page


def test_inspect_html_writes_the_page_and_refuses_a_bad_name(page_store, tmp_path, capsys):
    out = tmp_path / "d.html"
    argv = ("--db", str(page_store), "--solver", "s", "--scenario", "0", "--step", "2")
    assert main(_args(*argv, "--html", str(out))) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    page = out.read_text()
    assert 'id="root-actions"' in page and "Stop()" in page and "No tree recorded" in page
    with pytest.raises(ValueError, match=r"--html: expected a file name ending in \.html, got d\.png"):
        main(_args(*argv, "--html", "d.png"))
    with pytest.raises(ValueError, match=r"--html: the directory .* does not exist"):
        main(_args(*argv, "--html", str(tmp_path / "missing" / "d.html")))


def test_tree_html_opens_the_first_levels():
    from leaderboard.report.decision import tree_html

    closed = tree_html(bounded_tree(**TREE), open_levels=0)
    assert " open>" not in closed
    assert tree_html(bounded_tree(**TREE), open_levels=1).count(" open>") == 2  # the root's two actions
    with pytest.raises(ValueError, match="open_levels: expected an integer >= 0, got -1"):
        tree_html(bounded_tree(**TREE), open_levels=-1)
