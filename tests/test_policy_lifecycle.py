"""Policies outside "a fresh object for the first 120 steps": act before reset, empty
dicts, dicts in another key order, a policy reset with another env's observations,
the same object over many episodes and seeds, a reset in the middle of an episode,
long episodes and agents that end early."""

import copy
import importlib.util
import warnings

import numpy as np
import pytest

from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0

POLICIES = ["stt", "sbc", "ra_cbf", "wbvc", "orca", "nominal", "random"]
HAS_TORCH = importlib.util.find_spec("torch") is not None
WITH_PPO = POLICIES + [pytest.param("ppo", marks=pytest.mark.skipif(not HAS_TORCH, reason="torch"))]


def _env(mod=nav2d_v0, **kw):
    return mod.parallel_env(**{"scenario": "random_swap", "n_agents": 5, **kw})


def _policy(name, env, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return make_policy(name, env, **kw)


def _reset(policy, obs, infos):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy.reset(obs, infos)


def _rows(actions, agents):
    return np.stack([np.asarray(actions[a], np.float64) for a in agents])


def _episode(env, policy, seed, steps):
    """Actions (steps, n, d) of ``policy`` on ``env`` from ``reset(seed)``."""
    obs, infos = env.reset(seed=seed)
    _reset(policy, obs, infos)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        act = policy.act(obs)
        out.append(_rows(act, env.agents))
        obs, *_ = env.step(act)
    return np.stack(out)


@pytest.mark.parametrize("name", WITH_PPO)
def test_act_before_reset_raises_runtime_error_naming_reset(name):
    env = _env()
    obs, _ = env.reset(seed=0)
    policy = _policy(name, env)
    with pytest.raises(RuntimeError, match=r"call reset\(obs, infos\) before act\(obs\)"):
        policy.act(obs)


@pytest.mark.parametrize("name", WITH_PPO)
def test_act_on_an_empty_dict_is_a_value_error_naming_what_is_missing(name):
    env = _env()
    obs, infos = env.reset(seed=0)
    policy = _policy(name, env)
    _reset(policy, obs, infos)
    with pytest.raises(ValueError, match=r"^no observations: act\(obs\) needs \{agent: observation\}"):
        policy.act({})


@pytest.mark.parametrize("name", POLICIES)
def test_the_dict_order_of_the_observations_does_not_change_any_action(name):
    # the seeded deadlock nudges of sbc / ra_cbf / orca (and random's draws) are
    # handed out by agent, not by the position of the agent in the dict
    runs = []
    for reverse in (False, True):
        env = _env(n_agents=6)
        obs, infos = env.reset(seed=3)
        policy = _policy(name, env)
        _reset(policy, obs, infos)
        acts = []
        for _ in range(25):
            given = dict(reversed(list(obs.items()))) if reverse else obs
            act = policy.act(given)
            assert set(act) == set(env.agents)
            acts.append(_rows(act, env.possible_agents))
            obs, *_ = env.step(act)
        runs.append(np.stack(acts))
    assert np.array_equal(runs[0], runs[1]), np.abs(runs[0] - runs[1]).max()


@pytest.mark.parametrize("name", WITH_PPO)
def test_a_policy_reset_with_another_envs_observations_says_so(name):
    env_a, env_b = _env(), _env()
    obs_a, infos_a = env_a.reset(seed=0)
    policy = _policy(name, env_a)
    _reset(policy, obs_a, infos_a)
    obs_b, infos_b = env_b.reset(seed=5)   # another layout of the same scenario
    with pytest.raises(ValueError, match=r"the observation of agent_0 shows its target at .* its task "
                                         r"spec at .* another env or episode than the specs; a policy "
                                         r"reads each agent's task from the env it was built with"):
        policy.reset(obs_b, infos_b)
    # the same seed on env B: the same tasks, so the policy acts as it would on A
    obs_b, infos_b = env_b.reset(seed=0)
    _reset(policy, obs_b, infos_b)
    assert set(policy.act(obs_b)) == set(env_b.agents)


@pytest.mark.parametrize("n_b, message", [
    (7, r"^observation for 'agent_5', which the policy's env does not have \(it has 5 agents: "
        r"agent_0, agent_1, agent_2 \.\.\.\)"),
    (3, r"^observation of agent_0 must have shape|^the observation of"),   # fewer neighbour slots
])
@pytest.mark.parametrize("name", WITH_PPO)
def test_a_policy_reset_with_an_env_of_another_size_is_refused(name, n_b, message):
    env_a, env_b = _env(n_agents=5), _env(n_agents=n_b)
    obs, infos = env_a.reset(seed=0)
    policy = _policy(name, env_a)
    _reset(policy, obs, infos)
    obs_b, infos_b = env_b.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        policy.reset(obs_b, infos_b)


def test_a_policy_reset_with_another_clock_is_refused():
    env = _env()
    obs, infos = env.reset(seed=0)
    policy = _policy("nominal", env)
    time_to_go, social = 3 * env.unwrapped.dim, 3 * env.unwrapped.dim + 1   # own-block columns
    late = {a: o.copy() for a, o in obs.items()}
    late["agent_3"][time_to_go] += 1.0
    with pytest.raises(ValueError, match=r"the observation of agent_3 gives time t = t_c - time_to_go = "
                                         r"-1 s .* not one clock at or after 0"):
        policy.reset(late, infos)
    other = {a: o.copy() for a, o in obs.items()}
    other["agent_2"][social] = 0.5
    with pytest.raises(ValueError, match=r"the observation of agent_2 shows social index 0.5, its task spec"):
        policy.reset(other, infos)


@pytest.mark.parametrize("name", WITH_PPO)
def test_one_policy_over_many_episodes_and_seeds_acts_as_a_fresh_one(name):
    # seeds 4, 5, 0 of random_swap n = 5 have t_c = 11.8, 11.3, 10.6 s: anything the
    # policy derives from one episode's tasks and keeps into the next shows here
    env = _env()
    t_c = []
    for seed in (4, 5, 0):
        env.reset(seed=seed)
        t_c.append(float(env.unwrapped.task.t_c[0]))
    assert len(set(t_c)) == 3
    reused = _policy(name, env)
    _episode(env, reused, 1, 20)            # an episode abandoned halfway
    for seed, steps in ((4, 40), (5, 40), (0, 40)):
        again = _episode(env, reused, seed, steps)
        fresh = _episode(env, _policy(name, env), seed, steps)
        assert np.array_equal(again, fresh), (name, seed, np.abs(again - fresh).max())


@pytest.mark.parametrize("name", ["sbc", "ra_cbf", "wbvc", "orca"])
def test_the_baselines_cache_is_keyed_by_the_episode_not_only_by_the_agents(name):
    env = _env()
    policy = _policy(name, env)
    obs, infos = env.reset(seed=0)
    _reset(policy, obs, infos)
    _, _, first = policy.batch(obs)
    assert np.array_equal(first["t_c"], env.unwrapped.task.t_c)
    obs, infos = env.reset(seed=5)
    assert env.unwrapped.task.t_c[0] != first["t_c"][0]
    policy.set_tasks({a: env.unwrapped.task_spec(a) for a in env.possible_agents})  # no reset
    _, _, second = policy.batch(obs)
    assert np.array_equal(second["t_c"], env.unwrapped.task.t_c)
    assert np.array_equal(second["rows"], np.arange(5))


@pytest.mark.parametrize("mod, kw", [(nav2d_v0, {"n_agents": 5}),
                                     (nav3d_v0, {"n_agents": 4, "dynamics": "randomized",
                                                 "disturbance": 0.2})])
def test_stt_reset_in_the_middle_of_an_episode_keeps_the_env_clock_and_lands_by_t_c(mod, kw):
    env = _env(mod, **kw)
    obs, infos = env.reset(seed=4)
    policy = _policy("stt", env)
    _reset(policy, obs, infos)
    for _ in range(10):
        obs, _, _, _, infos = env.step(policy.act(obs))
    _reset(policy, obs, infos)          # a researcher's restart at t = 0.2 s
    base = env.unwrapped
    assert policy.t_start == pytest.approx(0.2) and policy.system.t == pytest.approx(base.t)
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        assert policy.system.t == pytest.approx(base.t, abs=1e-9)
    summary = base.monitor.summary()
    assert summary["success"], summary
    assert np.all(np.asarray(summary["reach_time"]) <= base.task.t_c + 1e-9)


@pytest.mark.parametrize("kw, seed", [
    ({"scenario": "random_swap", "n_agents": 3, "max_cycles": 3000}, 2),   # 60 s, 5 x t_c
    # the arena: t_c = 120 s, 6250 steps among moving obstacles
    pytest.param({"scenario": "arena"}, 3, marks=pytest.mark.slow),
])
def test_stt_over_thousands_of_steps_keeps_its_clock_its_tubes_and_its_targets(kw, seed):
    env = nav2d_v0.parallel_env(**kw)
    obs, infos = env.reset(seed=seed)
    policy = _policy("stt", env)
    _reset(policy, obs, infos)
    base, steps = env.unwrapped, 0
    while env.agents:
        obs, *_ = env.step(policy.act(obs))
        steps += 1
        assert policy.system.t == pytest.approx(base.t, abs=1e-9)
    assert steps == base.max_cycles >= 3000
    assert policy.diagnostics.step == steps and policy.diagnostics.left_tube_steps == 0
    assert base.monitor.summary()["success"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sbc", "wbvc", "orca"])
def test_baselines_over_thousands_of_steps_arrive_and_stay(name):
    env = _env(n_agents=3, max_cycles=2500)
    obs, infos = env.reset(seed=2)
    policy = _policy(name, env)
    _reset(policy, obs, infos)
    steps = 0
    while env.agents:
        act = policy.act(obs)
        assert all(np.all(np.isfinite(v)) for v in act.values())
        obs, *_ = env.step(act)
        steps += 1
    summary = env.unwrapped.monitor.summary()
    assert steps == 2500 and summary["collision_free"] and summary["success"], summary
    assert policy.diagnostics()["steps"] == 2500


@pytest.mark.parametrize("name", WITH_PPO)
def test_policies_go_on_for_the_agents_left_when_others_end_early(name):
    env = _env(n_agents=4, terminate_on_collision=True)
    obs, infos = env.reset(seed=0)
    policy = _policy(name, env)
    _reset(policy, obs, infos)
    base = env.unwrapped
    ended_at = None
    for step in range(400):
        act = policy.act(obs)
        assert set(act) == set(env.agents)
        low = np.stack([env.action_space(a).low for a in act])
        high = np.stack([env.action_space(a).high for a in act])
        rows = _rows(act, list(act))
        assert np.all(np.isfinite(rows)) and np.all(rows >= low - 1e-6) and np.all(rows <= high + 1e-6)
        if ended_at is None:   # agents 0 and 1 are driven into each other
            meet = base.pos[1] - base.pos[0]
            act = {**act, "agent_0": 5.0 * meet, "agent_1": -5.0 * meet}
        obs, _, term, trunc, _ = env.step(act)
        obs = {a: obs[a] for a in env.agents}
        if ended_at is None and any(term.values()):
            ended_at = step
            assert env.agents == ["agent_2", "agent_3"]
        if not env.agents or (ended_at is not None and step > ended_at + 60):
            break
    assert ended_at is not None


@pytest.mark.parametrize("name", ["sbc", "orca"])
def test_baseline_nudges_are_handed_out_by_agent_name_whoever_else_is_alive(name):
    from policies.baselines._common import random_directions

    env = _env()
    obs, infos = env.reset(seed=0)
    policy = _policy(name, env)
    _reset(policy, obs, infos)
    agents, _, arrays = policy.batch({a: obs[a] for a in ("agent_3", "agent_1")})
    assert agents == ["agent_1", "agent_3"]    # the env's order, whatever the dict's
    twin = copy.deepcopy(policy.rng)
    every = random_directions(twin, (5, 2))    # one row per possible agent, in the env's order
    np.testing.assert_array_equal(policy.agent_directions(arrays), every[[1, 3]])


def test_random_actions_fill_the_box_and_follow_the_seed():
    from policies.basic import RandomPolicy

    env = _env(action_bound=2.0)
    obs, infos = env.reset(seed=0)

    def draws(policy, steps=200):
        _reset(policy, obs, infos)
        out = np.stack([_rows(policy.act(obs), env.possible_agents) for _ in range(steps)])
        assert policy.act(obs)["agent_0"].dtype == np.float32
        return out

    default = draws(make_policy("random", env))
    assert np.array_equal(default, draws(RandomPolicy(env, seed=0)))   # seed 0 by default
    assert default.min() >= -2.0 and default.max() <= 2.0
    assert default.min() < -1.9 and default.max() > 1.9                # the whole box [-2, 2]
    seven = draws(RandomPolicy(env, seed=7))
    assert np.array_equal(seven, draws(RandomPolicy(env, seed=7)))
    assert not np.array_equal(seven, default)
    fresh = [draws(RandomPolicy(env, seed=None), steps=3) for _ in range(2)]
    assert not np.array_equal(*fresh)                                  # fresh entropy
