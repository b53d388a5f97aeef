"""The env's lifecycle outside "a fresh env, reset once": calls before reset, reset
arguments, refused actions, resets in the middle of an episode, long episodes and
agents that end early."""

import copy
import warnings

import numpy as np
import pytest

from stt_env import nav2d_v0, nav3d_v0


def _zero(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_state_before_reset_raises_like_step(mod):
    env = mod.parallel_env(scenario="random_swap", n_agents=3)
    with pytest.raises(RuntimeError, match=r"^call reset\(\) before state\(\)$"):
        env.state()
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        env.step({})
    env.reset(seed=0)
    assert env.state().shape == env.state_space.shape


def test_numpy_integer_seeds_are_accepted_and_reproduce_the_int_seed():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=4)
    obs_int, _ = env.reset(seed=3)
    for seed in (np.int64(3), np.int32(3), np.uint8(3)):
        obs, _ = env.reset(seed=seed)
        assert all(np.array_equal(obs[a], obs_int[a]) for a in obs)
    other, _ = env.reset(seed=4)
    assert not all(np.array_equal(other[a], obs_int[a]) for a in other)


@pytest.mark.parametrize("seed, kind", [(3.0, TypeError), (2.5, TypeError), ("3", TypeError),
                                         (True, TypeError), (-1, ValueError),
                                         (np.float64(3), TypeError), ([3], TypeError)])
def test_a_non_integer_or_negative_seed_is_a_value_error_naming_seed(seed, kind):
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3)
    env.reset(seed=0)
    env.step(_zero(env))
    before = (env.unwrapped.steps, env.unwrapped.pos.copy())
    with pytest.raises(ValueError, match=r"^seed must be an integer in \[0, inf\)") as err:
        env.reset(seed=seed)
    assert isinstance(err.value, kind)
    assert env.unwrapped.steps == before[0] and np.array_equal(env.unwrapped.pos, before[1])


def test_reset_options_unknown_keys_are_named_in_a_warning_and_a_non_dict_is_refused():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # None and {} warn nothing
        env.reset(seed=0, options=None)
        env.reset(seed=0, options={})
    with pytest.warns(UserWarning, match=r"ignores the unknown keys \['n_agents', 'tc'\]: it accepts none"):
        env.reset(seed=0, options={"tc": 3.0, "n_agents": 5})
    with pytest.raises(TypeError, match=r"^options must be a dict or None, got \['tc'\] \(list\)$"):
        env.reset(seed=0, options=["tc"])


@pytest.mark.parametrize("bad, shown", [
    ("0.5", "'0.5'"),
    (["0.5", "0.1"], r"\['0.5', '0.1'\]"),
    (np.array([0.5 + 1j, 0.0]), r"array\(\[0.5\+1.j, 0. \+0.j\]\)"),
    (np.array([0.5, None], dtype=object), r"array\(\[0.5, None\], dtype=object\)"),
    (object(), "<object object"),
    ({"x": 0.5}, r"\{'x': 0.5\}"),
])
def test_actions_that_are_not_real_numbers_are_refused_naming_the_agent(bad, shown):
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3)
    env.reset(seed=0)
    before = env.unwrapped.pos.copy()
    actions = {**_zero(env), "agent_1": bad}
    with pytest.raises(TypeError, match=rf"^action of agent_1 must be real numbers \(float or int\) of "
                                        rf"shape \(2,\), got {shown}") as err:
        env.step(actions)
    assert isinstance(err.value, ValueError)   # a TypeError that is also a ValueError
    assert np.array_equal(env.unwrapped.pos, before) and env.unwrapped.steps == 0
    env.step({**_zero(env), "agent_1": [0, 1]})   # integers and lists are numbers,
    env.step({a: np.array([True, False]) for a in env.agents})   # and bools are 0 and 1 (numpy's rule)
    assert env.unwrapped.steps == 2


def test_a_ragged_numeric_action_is_still_a_shape_error():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"^actions must all have shape \(2,\)"):
        env.step({**_zero(env), "agent_2": [[0.0, 1.0], [2.0]]})


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_a_reset_in_the_middle_of_an_episode_equals_a_reset_of_a_fresh_env(mod):
    kw = dict(scenario="random_swap", n_agents=4, dynamics="randomized", disturbance=0.2)
    used = mod.parallel_env(**kw)
    used.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(37):
        used.step({a: rng.uniform(-0.5, 0.5, used.unwrapped.dim) for a in used.agents})
    fresh = mod.parallel_env(**kw)
    trace = []
    for env in (used, fresh):
        obs, infos = env.reset(seed=5)
        rows = [np.stack([obs[a] for a in env.possible_agents])]
        rng = np.random.default_rng(1)
        while env.agents:
            obs, rew, term, trunc, infos = env.step(
                {a: rng.uniform(-0.3, 0.3, env.unwrapped.dim) for a in env.agents})
            rows.append(np.stack([obs[a] for a in env.possible_agents]))
        trace.append((np.stack(rows), env.unwrapped.monitor.summary(), env.unwrapped.t, env.state()))
    assert np.array_equal(trace[0][0], trace[1][0])
    assert trace[0][2] == trace[1][2] and np.array_equal(trace[0][3], trace[1][3])
    assert repr(trace[0][1]) == repr(trace[1][1])


def test_a_long_episode_of_thousands_of_steps_keeps_time_and_the_monitor_on_the_grid():
    # max_cycles beyond the scenario's horizon: 5000 steps, still exact time and counts
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, max_cycles=5000)
    obs, _ = env.reset(seed=2)
    base = env.unwrapped
    steps = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(_zero(env))
        steps += 1
        assert steps <= 5000
    assert steps == 5000 and base.t == 5000 * base.dt == infos["agent_0"]["t"]
    assert base.monitor.steps == 5000
    # never moved: never reached, nobody touched, late from t_c on
    summary = base.monitor.summary()
    assert summary["collision_free"] and not summary["success"]
    assert not any(i["in_target"] for i in infos.values())
    assert all(i["reward_late"] < 0 for i in infos.values())
    time_to_go = base.obs_layout.unpack(obs["agent_0"])["time_to_go"][0]
    np.testing.assert_allclose(time_to_go, base.task.t_c[0] - 100.0, rtol=0, atol=1e-4)


@pytest.mark.parametrize("order", [1, 2])
def test_agents_that_end_early_drop_out_of_everything_the_env_returns(order):
    env = nav3d_v0.parallel_env(scenario="random_swap", n_agents=4, order=order,
                                terminate_on_collision=True)
    env.reset(seed=0)
    base = env.unwrapped
    # drive agents 0 and 1 into each other, 2 and 3 stay
    ended = []
    for _ in range(400):
        p = base.pos
        meet = p[1] - p[0]
        damp = 2.0 * base.x2 if order == 2 else np.zeros_like(base.x2)   # no fly-through
        drive = {"agent_0": 5.0 * meet - damp[0], "agent_1": -5.0 * meet - damp[1]}
        live = set(env.agents)
        obs, rew, term, trunc, infos = env.step({a: drive.get(a, np.zeros(3)) for a in env.agents})
        ended += [a for a, done in term.items() if done]
        for d in (obs, rew, term, trunc, infos):   # this step still reports every agent it moved
            assert set(d) == live
        if ended:
            break
    assert sorted(ended) == ["agent_0", "agent_1"], ended
    assert env.agents == ["agent_2", "agent_3"]
    frozen = base.pos[:2].copy()
    for _ in range(20):
        obs, rew, term, trunc, infos = env.step(_zero(env))
        assert set(obs) == set(rew) == set(infos) == {"agent_2", "agent_3"}
    assert np.array_equal(base.pos[:2], frozen)   # the stopped bodies stay where they ended
    assert env.state().shape == env.state_space.shape
    # and a copy of the env in that state goes on alike
    twin = copy.deepcopy(env)
    a, b = env.step(_zero(env))[0], twin.step(_zero(twin))[0]
    assert all(np.array_equal(a[k], b[k]) for k in a)
