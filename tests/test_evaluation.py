"""Episode runner, tube certificate, figures and the CLI."""

import json

import numpy as np
import pytest

from policies import make_policy, names
from stt_env import nav2d_v0, nav3d_v0
from stt_apps.cli import main
from stt_apps.evaluation import run_episode, tube_certificate
from stt_apps.plotting import snapshot_figure, write_video


def test_registry_makes_both_worlds():
    import pettingzoo

    import stt_env  # noqa: F401 - registers on import

    env = pettingzoo.make("parallel", "stt_env/nav2d_v0", scenario="arena", max_cycles=7)
    assert env.unwrapped.dim == 2 and env.unwrapped.max_cycles == 7
    aec = pettingzoo.make("aec", "stt_env/nav3d_v0")
    assert aec.unwrapped.dim == 3


def test_make_policy_rejects_unknown_names():
    env = nav2d_v0.parallel_env(scenario="swap_circle")
    with pytest.raises(ValueError, match="valid:"):
        make_policy("nope", env)
    assert {"random", "nominal"} <= set(names())


def test_random_policy_acts_within_bounds():
    env = nav3d_v0.parallel_env(scenario="swap_cube", max_cycles=30)
    obs, infos = env.reset(seed=0)
    pol = make_policy("random", env)
    pol.reset(obs, infos)
    while env.agents:
        acts = pol.act(obs)
        for a, u in acts.items():
            assert env.action_space(a).contains(u)
        obs, _, _, _, infos = env.step(acts)
    assert env.unwrapped.clipped_steps.sum() == 0


def test_run_episode_records_everything():
    env = nav2d_v0.parallel_env(scenario="swap_circle", max_cycles=40)
    res = run_episode(env, make_policy("nominal", env), seed=0)
    assert res.positions.shape == (41, 8, 2) and res.times[-1] == pytest.approx(0.8)
    assert res.act_seconds.shape == (40,) and res.certificate is None
    assert res.summary["steps"] == 40
    assert "success (TRAS)" in res.table()
    json.dumps(res.to_json())


def _two_tubes(gap):
    """Two static tubes of radius 1 whose surfaces are ``gap`` apart."""
    T = 3
    times = np.arange(T + 1) * 0.1
    centres = np.zeros((T, 2, 2))
    centres[:, 1, 0] = 2.0 + gap
    radii = np.ones((T, 2))
    pos = np.concatenate([centres, centres[-1:]], axis=0)
    return dict(times=times, positions=pos, obstacle_pos=np.zeros((T + 1, 0, 2)),
                obstacle_radius=np.zeros(0), body_radius=np.full(2, 0.2), target=centres[0],
                target_radius=np.full(2, 1.5), t_c=np.full(2, 0.1), centres=centres, radii=radii)


def test_certificate_holds_and_fails_where_it_should():
    ok = tube_certificate(**_two_tubes(0.5))
    assert ok["holds"] and ok["min_tube_gap"] == pytest.approx(0.5)
    bad = tube_certificate(**_two_tubes(-0.1))
    assert not bad["holds"] and bad["failed"] == ["tubes_disjoint"]
    case = _two_tubes(0.5)
    case["positions"] = case["positions"] + np.array([0.95, 0.0])
    out = tube_certificate(**case)
    assert "body_in_tube" in out["failed"] and out["output_in_tube"]
    case["positions"] = case["positions"] + np.array([0.1, 0.0])
    assert "output_in_tube" in tube_certificate(**case)["failed"]
    case = _two_tubes(0.5)
    case["target_radius"] = np.full(2, 0.9)
    assert tube_certificate(**case)["failed"] == ["reach_stay"]


@pytest.mark.parametrize("mod,name", [(nav2d_v0, "arena"), (nav3d_v0, "swap_cube")])
def test_figure_and_video_are_written(tmp_path, mod, name):
    env = mod.parallel_env(scenario=name, max_cycles=12)
    res = run_episode(env, make_policy("nominal", env), seed=0)
    snapshot_figure(res, tmp_path / "snap.png")
    video = write_video(res, tmp_path / "ep.gif", fps=5)
    assert (tmp_path / "snap.png").stat().st_size > 1000 and video.stat().st_size > 1000


def test_rgb_array_frames_show_the_scene():
    env = nav2d_v0.parallel_env(scenario="arena", render_mode="rgb_array", render_size=(120, 160))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (160, 120, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # not a blank canvas
    pos = env.unwrapped.pos.copy()
    env.render()
    assert np.array_equal(pos, env.unwrapped.pos)  # drawing never steps physics


def test_cli_run_writes_outputs(tmp_path, capsys):
    code = main(["run", "--scenario", "random_swap", "--policy", "nominal", "--out", str(tmp_path),
                 "--max-steps", "15", "--no-video", "--set", "n_agents=3"])
    assert code == 0
    assert (tmp_path / "snapshot.png").exists()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["summary"]["steps"] == 15
    assert "collision-free" in capsys.readouterr().out


def test_cli_reports_bad_input(capsys):
    assert main(["run", "--scenario", "nope", "--policy", "nominal", "--no-video"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
