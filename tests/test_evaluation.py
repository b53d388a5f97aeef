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


# --- the certificate against the true state: a stated float32 tolerance ----------
def _tube_by_obstacle(gap):
    """One static tube of radius 1 whose surface is ``gap`` from a ball of radius 0.5."""
    case = _two_tubes(5.0)
    case["obstacle_pos"] = np.zeros((4, 1, 2)) + np.array([1.0 + 0.5 + gap, 0.0])
    case["obstacle_radius"] = np.array([0.5])
    return case


def test_observation_tolerance_is_the_float32_rounding_of_the_scene():
    eps = float(np.finfo(np.float32).eps)
    from stt_apps.evaluation import observation_tolerance

    assert observation_tolerance(np.array([[40.0, -3.0]])) == pytest.approx(4 * eps * 40.0)
    assert observation_tolerance(np.zeros((3, 2))) == pytest.approx(4 * eps)   # at least 1 m


@pytest.mark.parametrize("check,spoil", [
    ("avoid_obstacles", lambda c, d: c.update(obstacle_pos=_tube_by_obstacle(-d)["obstacle_pos"],
                                               obstacle_radius=np.array([0.5]))),
    ("body_in_tube", lambda c, d: c.update(positions=c["positions"] + np.array([0.8 + d, 0.0]))),
    ("output_in_tube", lambda c, d: c.update(positions=c["positions"] + np.array([1.0 + d, 0.0]),
                                              body_radius=np.zeros(2))),
])
def test_checks_against_the_true_state_allow_the_tolerance_and_no_more(check, spoil):
    tol = 1e-5
    inside = _two_tubes(5.0)
    spoil(inside, 0.5 * tol)
    assert tube_certificate(**inside, obs_tol=tol)[check]          # float32 rounding: no alarm
    outside = _two_tubes(5.0)
    spoil(outside, 2.0 * tol)
    result = tube_certificate(**outside, obs_tol=tol)
    assert not result[check] and check in result["failed"]
    assert not tube_certificate(**inside, obs_tol=0.0)[check]      # exact: the overlap counts


def test_exact_checks_get_no_observation_tolerance():
    case = _two_tubes(-1e-6)          # tubes overlap by 1 um, far below the float32 allowance
    assert not tube_certificate(**case, obs_tol=1e-3)["tubes_disjoint"]


def test_a_failed_certificate_says_which_margin_and_its_allowance():
    from stt_apps.evaluation import certificate_rows

    result = tube_certificate(**_tube_by_obstacle(-1e-3), obs_tol=1e-5)
    assert result["failed"] == ["avoid_obstacles"]
    verdict = dict(certificate_rows(result))["tube certificate"]
    assert "avoid_obstacles: tube-obstacle gap -0.001" in verdict and "allowed 1e-05 m" in verdict


def test_table_rounds_small_numbers():
    from stt_apps.metrics import fmt_length

    assert fmt_length(3.6e-5) == "3.6e-05" and fmt_length(0.6842) == "0.684"
    assert fmt_length(-5.55e-17) == "0.000" and fmt_length(float("inf")) == "inf"
    env = nav2d_v0.parallel_env(scenario="swap_circle", max_cycles=400)
    text = run_episode(env, make_policy("nominal", env), seed=0).table()
    assert "latest reach time / its t_c" in text
    for token in text.replace("/", " ").replace(",", " ").split():
        if token.replace(".", "").replace("-", "").isdigit() and "." in token:
            assert len(token.split(".")[1]) <= 3, token
