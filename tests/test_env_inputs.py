"""Bad inputs to the env raise errors that name the argument, before any state
changes; actions are checked per step."""

import numpy as np
import pytest

from stt_env import nav2d_v0, nav3d_v0
from stt_env.dynamics import Disturbance, Dynamics


@pytest.mark.parametrize("kw,message", [
    (dict(render_mode="video"), r"render_mode must be one of \['human', 'rgb_array'\], got 'video'"),
    (dict(dt=0.0), r"dt must be a finite number in \[1e-06, 1\], got 0.0"),
    (dict(dt=float("nan")), r"dt must be a finite number in \[1e-06, 1\], got nan"),
    (dict(substeps=0), r"substeps must be an integer in \[1, 1000\], got 0"),
    (dict(dynamics="learned"), r"dynamics must be one of \['nominal', 'randomized'\], got 'learned'"),
    (dict(dynamics="randomized", g_min=0.0), r"g_min must be a finite number in \(0, 1e\+06\], got 0.0"),
    (dict(disturbance=-0.1), r"disturbance must be a finite number in \[0, 1e\+06\], got -0.1"),
    (dict(disturbance=float("inf")), r"disturbance must be a finite number in \[0, 1e\+06\], got inf"),
    (dict(reward_weights={"reach": 1.0, "speed": 1.0}), r"unknown reward_weights keys \['speed'\]; valid: \['collision'"),
    (dict(step_infos="none"), r"step_infos must be one of \['full', 'arrays'\], got 'none'"),
    (dict(max_cycles=0), r"max_cycles must be an integer in \[1, inf\), got 0"),
    (dict(obs_neighbors=-1), r"obs_neighbors must be an integer in \[0, 1024\], got -1"),
    (dict(obs_obstacles=-2), r"obs_obstacles must be an integer in \[0, 1024\], got -2"),
])
def test_constructor_rejects_bad_arguments_naming_them(kw, message):
    with pytest.raises(ValueError, match=f"^{message}"):
        nav2d_v0.parallel_env(scenario="swap_circle", **kw)


def test_dynamics_and_disturbance_reject_bad_bounds():
    with pytest.raises(ValueError, match=r"g_min must be a finite number in \(0"):
        Dynamics(2, 2, 1, "randomized", rng=np.random.default_rng(0), g_min=-1.0)
    with pytest.raises(ValueError, match="dynamics must be one of"):
        Dynamics(2, 2, 1, "other")
    with pytest.raises(ValueError, match=r"disturbance must be a finite number in \[0"):
        Disturbance(2, 2, 1, -1.0)
    assert np.array_equal(Disturbance(2, 3, 2, 0.0)(1.0), np.zeros((2, 2, 3)))


def test_bad_actions_raise_naming_the_problem_and_leave_the_state():
    env = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=3, max_cycles=2)
    env.reset(seed=0)
    base = env.unwrapped
    pos = base.pos.copy()
    good = {a: np.zeros(2, np.float32) for a in env.agents}
    with pytest.raises(ValueError, match="^no action for live agent agent_2$"):
        env.step({a: v for a, v in good.items() if a != "agent_2"})
    with pytest.raises(ValueError, match=r"actions must have shape \(2,\) per agent, got \(3,\)"):
        env.step({a: np.zeros(3) for a in env.agents})
    with pytest.raises(ValueError, match=r"actions must all have shape \(2,\)"):
        env.step({**good, "agent_1": np.zeros(3)})
    assert np.array_equal(base.pos, pos) and base.steps == 0
    env.step(good)
    env.step(good)
    assert not env.agents
    with pytest.raises(RuntimeError, match=r"^step\(\) called on a finished episode; call reset\(\)$"):
        env.step(good)


def test_actions_on_the_bound_pass_and_beyond_it_are_clipped_on_both_sides():
    env = nav3d_v0.parallel_env(scenario="random_swap", n_agents=3, order=1)
    env.reset(seed=0)
    base = env.unwrapped
    b = float(base.task.action_bound[0])
    acts = {"agent_0": np.array([b, -b, 0.0], np.float32),
            "agent_1": np.array([-100.0, 0.0, 0.0], np.float32),
            "agent_2": np.array([0.0, 0.0, 100.0], np.float32)}
    before = base.pos.copy()
    _, _, _, _, infos = env.step(acts)
    assert [infos[a]["action_clipped"] for a in env.agents] == [False, True, True]
    np.testing.assert_allclose((base.pos - before) / base.dt,
                               [[b, -b, 0.0], [-b, 0.0, 0.0], [0.0, 0.0, b]], rtol=1e-6)
    env.step(acts)
    env.step({**acts, "agent_1": np.zeros(3, np.float32)})
    assert base.clipped_steps.tolist() == [0, 2, 3]  # counted over the episode


@pytest.mark.parametrize("order,w_max", [(1, 0.0), (2, 0.0), (2, 0.2)])
def test_terminated_agents_stay_put_while_the_others_go_on(order, w_max):
    """terminate_on_collision with four agents: 0 drives into a still 1, both end
    at their first contact; 2 and 3 keep moving, alone in the dicts, and the dead
    bodies are stopped: they do not move and their velocity state is 0, with or
    without a disturbance (order 2 used to keep integrating w2 into x2)."""
    env = nav3d_v0.parallel_env(scenario="random_swap", n_agents=4, order=order,
                                terminate_on_collision=True, max_cycles=200, disturbance=w_max)
    env.reset(seed=2)
    base = env.unwrapped
    p = base.pos
    u0 = 2.0 * (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    go = {"agent_2": np.array([0.0, 0.0, 0.5]), "agent_3": np.array([0.4, -0.3, 0.0])}
    act = {a: u.astype(np.float32) for a, u in go.items()}
    while len(env.agents) == 4:
        _, _, term, _, _ = env.step({"agent_0": u0.astype(np.float32),
                                     "agent_1": np.zeros(3, np.float32), **act})
    assert term == {"agent_0": True, "agent_1": True, "agent_2": False, "agent_3": False}
    assert env.agents == ["agent_2", "agent_3"]
    frozen = base.pos[:2].copy()
    for _ in range(5):
        before, x2_before = base.pos.copy(), base.x2.copy()
        obs, rewards, term, trunc, infos = env.step(act)
        assert set(obs) == set(rewards) == set(term) == set(infos) == set(go)
        arrays = base.step_arrays
        assert arrays["collided"].shape == (4,)
        for k, a in ((2, "agent_2"), (3, "agent_3")):
            names = [key for key in infos[a] if key.startswith("reward_")]
            terms = [arrays[name][k] for name in names]
            assert rewards[a] == pytest.approx(sum(terms))
            assert [infos[a][name] for name in names] == terms
            assert infos[a]["clearance_agents"] == arrays["clearance_agents"][k]
            np.testing.assert_array_equal(obs[a], base._geom.obs[k])
            moved = base.x2[k] - x2_before[k] if order == 2 else base.pos[k] - before[k]
            np.testing.assert_allclose(moved, base.dt * go[a], rtol=1e-6, atol=2 * w_max * base.dt)
        np.testing.assert_array_equal(base.pos[:2], frozen)
        np.testing.assert_array_equal(base.x2[:2], 0.0)


def test_render_snapshot_overlay_and_close():
    env = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=3, render_mode="rgb_array",
                                render_size=(64, 48))
    with pytest.raises(RuntimeError, match=r"^call reset\(\) before render\(\)$"):
        env.render()
    env.reset(seed=0)
    base = env.unwrapped
    env.set_overlay(base.pos, np.full(3, 0.5), name="tubes", color="r")
    snap = base.snapshot()
    assert set(snap) == {"t", "dim", "pos", "body_radius", "target", "target_radius", "start", "social",
                         "obstacle_pos", "obstacle_radius", "bounds", "overlays"}
    assert snap["dim"] == 2 and snap["bounds"] is None
    np.testing.assert_array_equal(snap["overlays"]["tubes"]["radii"], [0.5] * 3)
    assert snap["overlays"]["tubes"]["color"] == "r"
    snap["pos"][:] = 99.0  # a copy: the renderer cannot move the bodies
    snap["overlays"]["tubes"]["color"] = "b"
    assert not np.any(base.pos == 99.0) and base.overlays["tubes"]["color"] == "r"
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
    assert base._renderer is None
    assert env.render().shape == (48, 64, 3)  # a new renderer after close
    env.close()
    plain = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=3)
    plain.reset(seed=0)
    with pytest.warns(UserWarning, match=r"render\(\) called without a render_mode\x1b\[0m$"):
        assert plain.render() is None


def test_stepping_without_a_render_mode_warns_nothing_and_human_mode_draws_each_step():
    import warnings

    env = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=3)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert env.unwrapped._renderer is None
    human = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=3, render_mode="human",
                                  render_size=(32, 32))
    human.reset(seed=0)
    assert human.unwrapped._renderer is None
    human.step({a: np.zeros(2, np.float32) for a in human.agents})
    assert human.unwrapped._renderer is not None  # headless (Agg): drawn, nothing shown
    human.close()


def test_spaces_defaults_and_metadata():
    """The spaces PettingZoo wrappers and learners read, and the documented
    defaults: K = min(6, n - 1) neighbour slots (at least 1), M = min(m, 8)
    obstacle slots, max_cycles = horizon / dt, nominal bounds for the policy."""
    env = nav2d_v0.parallel_env(scenario="swap_circle")  # 8 agents, horizon: latest paper t_c 12 + 3 s
    assert env.agents == [] and env.unwrapped.overlays == {} and env.unwrapped.step_arrays == {}
    base = env.unwrapped
    assert base.metadata["name"] == "nav2d_v0" and base.max_cycles == round(15.0 / base.dt)
    assert base.obs_layout.n_neighbors == 6 and base.obs_layout.n_obstacles == 0
    space = env.observation_space("agent_0")
    assert space.shape == (base.obs_layout.size,) and space.dtype == np.float32
    assert np.all(space.low == -np.inf) and np.all(space.high == np.inf)
    act = env.action_space("agent_3")
    assert act.dtype == np.float32 and act.shape == (2,)
    np.testing.assert_array_equal(act.low, [-10.0, -10.0])
    np.testing.assert_array_equal(act.high, [10.0, 10.0])
    st = base.state_space
    assert st.dtype == np.float32 and np.all(st.low == -np.inf) and st.shape == (1 + 8 * 8,)
    assert nav2d_v0.parallel_env(scenario="swap_circle", n_agents=4).unwrapped.obs_layout.n_neighbors == 3
    assert nav2d_v0.parallel_env(scenario="swap_circle", n_agents=2).unwrapped.obs_layout.n_neighbors == 1
    assert nav2d_v0.parallel_env(scenario="swap_circle", max_cycles=1).unwrapped.max_cycles == 1
    assert nav2d_v0.parallel_env(scenario="swap_circle", n_agents=1).unwrapped.obs_layout.n_neighbors == 1
    many = nav2d_v0.parallel_env(scenario="narrow_passage", wall_columns=3).unwrapped
    assert many.task.obstacles.m > 8 and many.obs_layout.n_obstacles == 8
    assert nav2d_v0.parallel_env(scenario="swap_circle", obs_neighbors=0).unwrapped.obs_layout.n_neighbors == 0
    randomized = nav3d_v0.parallel_env(scenario="random_swap", n_agents=2, dynamics="randomized")
    assert randomized.unwrapped.known_bounds() == pytest.approx(
        {"g_min": 0.5, "f_max": 0.3 * np.sqrt(3), "w_max": 0.0, "w_rate_max": 0.0})
    disturbed = nav3d_v0.parallel_env(scenario="random_swap", n_agents=2, disturbance=0.2)
    assert disturbed.unwrapped.known_bounds()["w_rate_max"] == pytest.approx(3.0 * np.sqrt(3) * 0.2)
    assert randomized.unwrapped.comfort_distance == 0.5


def test_g_span_and_g_skew_reach_the_dynamics():
    """g_span = g_skew = 0 leaves g = g_min I exactly: both keywords are passed on."""
    env = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=3, dynamics="randomized",
                                g_min=0.7, g_span=0.0, g_skew=0.0)
    env.reset(seed=0)
    _, g = env.unwrapped.dynamics.f_g(np.random.default_rng(0).normal(size=(3, 2)))
    np.testing.assert_array_equal(g, np.broadcast_to(0.7 * np.eye(2), g.shape))


# one clearly wrong value per env keyword: the error names exactly that keyword (as a
# word, in its own case), so a message naming the wrong keyword is a failure
_BAD_KEYWORDS = [
    ("dim", 4), ("dim", 2.5), ("dt", 0.0), ("substeps", 0), ("max_cycles", 0), ("dynamics", "wild"),
    ("g_min", -1.0), ("g_span", -1.0), ("g_skew", -1.0), ("f_max", -1.0), ("disturbance", -1.0),
    ("obs_neighbors", -1), ("obs_obstacles", -1), ("reward_weights", {"bogus": 1.0}),
    ("comfort_distance", -1.0), ("cost_weights", {"contact": -1.0}), ("safety_margin", 0.0),
    ("terminate_on_collision", "yes"), ("step_infos", "some"), ("render_mode", "window"),
    ("render_size", (0, 480)), ("render_size", (480, 8193)),
]


@pytest.mark.parametrize("keyword, value", _BAD_KEYWORDS)
def test_a_bad_keyword_is_named_exactly_in_its_error(keyword, value):
    import re

    from stt_env.env import NavEnv
    with pytest.raises((ValueError, TypeError)) as err:
        NavEnv("random_swap", **{keyword: value})
    assert re.search(rf"(?<![A-Za-z_]){keyword}(?![A-Za-z_])", str(err.value)), str(err.value)


def test_render_size_accepts_its_documented_extremes():
    from stt_env.env import NavEnv
    assert NavEnv("random_swap", render_size=(1, 8192)).render_size == (1, 8192)
