"""Pictures: reservoir frames (from episodes and stored trajectories), GIF/PNG output, CO2 curves, the
basic-vs-SIR belief comparison and ``ccsbench render`` with the leaderboard's seeds."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from ccsbench_core.beliefs import BootstrapFilter, SIRFilter
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP
from ccsbench_core.ccs.policies import ScheduleAgent
from ccsbench_core.simulate import simulate
from leaderboard import render
from leaderboard.cli import main as cli_main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def played():
    """One schedule episode (drill, inject, observe, ... until a leak or 50 steps) on a paper surface."""
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    episode = simulate(pomdp, ScheduleAgent(pomdp, drill_x=0.3), truth, np.random.default_rng(3))
    return pomdp, truth, episode


def test_episode_frames_follow_the_state_records(played):
    pomdp, truth, episode = played
    frames = render.episode_frames(pomdp, truth, episode)
    assert len(frames) == episode.steps + 1
    assert frames[0].plume is None and frames[0].action is None and frames[0].x_inj is None
    for t, frame in enumerate(frames):
        record = episode.state_records[t]
        assert frame.step == t
        assert frame.trapped == pytest.approx(record["trapped"], abs=1e-12)
        assert frame.exited == pytest.approx(record["exited"], abs=1e-12)
        if t:
            assert frame.action == episode.actions[t - 1] and frame.reward == episode.rewards[t - 1]
    observed = [f for f in frames if isinstance(f.action, Observe)]
    assert observed and all(len(f.sensors) == len(f.action.locations) for f in observed)


def test_trajectory_frames_equal_episode_frames(played):
    pomdp, truth, episode = played
    scenario = dict(zip(SpillpointPOMDP.param_names, truth.params, strict=True))
    stored = render.trajectory_frames(scenario, episode.to_json_dict(), {"grid_nodes": 51})
    direct = render.episode_frames(pomdp, truth, episode)
    assert [f.action for f in stored] == [f.action for f in direct]
    assert [f.observation for f in stored] == [f.observation for f in direct]
    assert [f.plume.lakes if f.plume else None for f in stored] == [
        f.plume.lakes if f.plume else None for f in direct
    ]
    assert [f.trapped for f in stored] == [f.trapped for f in direct]


def test_frames_reject_mismatched_inputs(played):
    pomdp, truth, episode = played
    with pytest.raises(ValueError, match="beliefs"):
        render.episode_frames(pomdp, truth, episode, beliefs=[None])
    with pytest.raises(ValueError, match="action"):
        render.trajectory_frames(
            {"lobe": 0.1, "center": 0.2, "elev": 0.2, "porosity": 1.0}, {"actions": [{}]}
        )


def test_gif_and_png_frames(played, tmp_path):
    pomdp, truth, episode = played
    frames = render.episode_frames(pomdp, truth, episode)[:4]
    gif = render.write_gif(frames, tmp_path / "episode.gif", fps=4)
    with Image.open(gif) as image:
        assert image.n_frames == 4 and image.size == (700, 360)
    paths = render.write_png_frames(frames, tmp_path / "frame.png")
    assert [p.name for p in paths] == [f"frame-{t:03d}.png" for t in range(4)]
    assert all(p.read_bytes().startswith(PNG_MAGIC) for p in paths)
    with pytest.raises(ValueError, match="fps"):
        render.write_gif(frames, tmp_path / "x.gif", fps=0)
    with pytest.raises(ValueError, match="frames"):
        render.write_png_frames([], tmp_path / "x.png")


def test_same_frame_same_png_bytes(played):
    pomdp, truth, episode = played
    frame = render.episode_frames(pomdp, truth, episode)[2]
    assert render.figure_png(render.frame_figure(frame)) == render.figure_png(render.frame_figure(frame))


def test_belief_surfaces_and_rgb(played):
    pomdp, truth, episode = played
    theta = pomdp.sample_prior_params(np.random.default_rng(0), 30)
    frames = render.episode_frames(pomdp, truth, episode, beliefs=[theta] * (episode.steps + 1))
    with_belief, without = (
        render.frame_rgb(frames[1]),
        render.frame_rgb(render.episode_frames(pomdp, truth, episode)[1]),
    )
    assert with_belief.shape == without.shape and not np.array_equal(with_belief, without)


def test_co2_curves(played):
    _, _, episode = played
    png = render.figure_png(render.co2_curves_figure({"schedule": episode.state_records}, capacity=0.09359))
    assert png.startswith(PNG_MAGIC)
    with pytest.raises(ValueError, match="episodes"):
        render.co2_curves_figure({})


def test_belief_comparison_panels_are_reproducible():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.2, 0.3, 0.1, 0.8)

    def panels():
        filters = {
            "basic": BootstrapFilter(pomdp, n_particles=30),
            "SIR": SIRFilter(pomdp, n_particles=30, max_iterations=20, max_cpu_seconds=1e6),
        }
        return render.belief_comparison(pomdp, truth, np.random.default_rng(4), filters, after=(0, 1, 3))

    first, second = panels(), panels()
    assert [(p.filter_name, p.observations) for p in first] == [
        ("basic", 0), ("basic", 1), ("basic", 3), ("SIR", 0), ("SIR", 1), ("SIR", 3),
    ]  # fmt: skip
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.frame.belief, b.frame.belief)
        assert a.n_unique == b.n_unique and a.n_particles == 30
    program = render.comparison_program(pomdp.config, 3)
    assert isinstance(program[0], Drill) and sum(isinstance(a, Observe) for a in program) == 3
    three = [p for p in first if p.observations == 3]
    assert all(isinstance(p.frame.action, Observe) and len(p.frame.sensors) == 7 for p in three)
    assert all(p.frame.injected == pytest.approx(3 * 0.001) for p in three)  # three injections of 0.01·Δt
    zero = [p for p in first if p.observations == 0]
    assert all(isinstance(p.frame.action, Inject) for p in zero)
    with pytest.raises(ValueError, match="after"):
        render.belief_comparison(pomdp, truth, np.random.default_rng(0), {}, after=(-1,))


def test_play_matches_the_leaderboard_episode(tmp_path):
    """In-process play with a store's seeds gives that store's actions and observations."""
    from ccsbench_core.scenarios import resolve
    from leaderboard import runner
    from leaderboard.catalog import sandboxed_registry
    from leaderboard.store import Store

    db = tmp_path / "results.sqlite"
    solvers = runner.resolve_solvers(["random"], sandboxed_registry())
    with Store(db) as store:
        tasks = runner.plan(resolve("paper-v1"), solvers, runner.RunOptions(), store)
    played = render.play("random", "paper-v1", 4, belief="none", db=db)
    public = render.play("random", "paper-v1", 4, belief="none")
    (task,) = [t for t in tasks if t.key.scenario_index == 4]
    row = runner.run_episode(task)
    assert row.fault is None, row.fault_detail
    mine = played.episode.to_json_dict()
    assert row.trajectory["actions"] == mine["actions"]
    assert row.trajectory["observations"] == mine["observations"]
    assert row.trajectory["rewards"] == mine["rewards"]
    # without the store, the public seeds: another noise stream
    assert public.episode.to_json_dict()["observations"] != mine["observations"]


def test_agent_belief_is_drawn_when_the_agent_exposes_one():
    played = render.play(
        "fixed-schedule[belief_particles=20,samples_per_iteration=20]", "paper-v1", 0, belief="agent"
    )
    assert played.frames[0].belief is not None and played.frames[0].belief_label == "agent's belief"
    # a BeliefTrackingAgent absorbs an observation in the next act(): current at every frame but the last
    assert all(f.belief is not None for f in played.frames[:-1])


def test_play_rejects_bad_input():
    with pytest.raises(ValueError, match="--scenario"):
        render.play("random", "paper-v1", 10)
    with pytest.raises(ValueError, match="belief"):
        render.play("random", "paper-v1", 0, belief="mine")
    with pytest.raises(ValueError, match="--belief agent"):
        render.play("random", "paper-v1", 0, belief="agent")


def test_cli_render_writes_every_picture(tmp_path, capsys):
    out, curves, beliefs = tmp_path / "ep.gif", tmp_path / "curves.png", tmp_path / "beliefs.png"
    argv = ["render", "--solver", "random", "--scenarios", "paper-v1", "--scenario", "3", "--out", str(out)]
    argv += ["--curves", str(curves), "--beliefs", str(beliefs), "--particles", "20"]
    assert cli_main(argv) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    with Image.open(out) as image:
        assert image.n_frames >= 2
    assert curves.read_bytes().startswith(PNG_MAGIC) and beliefs.read_bytes().startswith(PNG_MAGIC)
    single = tmp_path / "step.png"
    assert (
        cli_main(["render", "--solver", "random", "--out", str(single), "--step", "1", "--belief", "none"])
        == 0
    )
    assert single.read_bytes().startswith(PNG_MAGIC)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--out", "x.jpg"], "--out: expected a file name ending in .gif or .png"),
        (["--out", "nowhere/x.gif"], "does not exist"),
        (["--out", "x.png", "--curves", "c.svg"], "--curves"),
        (["--out", "x.png", "--scenario", "99"], "--scenario"),
        (["--out", "x.png", "--step", "99", "--belief", "none"], "--step"),
    ],
)
def test_cli_render_bad_input(tmp_path, monkeypatch, capsys, extra, message):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["render", "--solver", "random", *extra]) == 2
    assert message in capsys.readouterr().err
