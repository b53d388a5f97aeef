"""env.step refuses actions keyed by agents that are not alive, leaving the state unchanged."""

import copy

import numpy as np
import pytest

from stt_env import nav2d_v0, nav3d_v0


def _state(env):
    base = env.unwrapped
    return (base.pos.copy(), base.x2.copy(), base.t, base.steps, list(base.agents),
            base.monitor.steps, base.clipped_steps.copy(),
            copy.deepcopy(base._np_random.bit_generator.state))


def _assert_same(a, b):
    for x, y in zip(a, b):
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y)
        else:
            assert x == y


def _zero(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


@pytest.mark.parametrize("mod,scenario", [(nav2d_v0, "random_swap"), (nav3d_v0, "random_swap")])
def test_action_for_an_unknown_agent_is_refused_and_state_unchanged(mod, scenario):
    env = mod.parallel_env(scenario=scenario, n_agents=3, dynamics="randomized", disturbance=0.2)
    env.reset(seed=0)
    env.step(_zero(env))
    before = _state(env)
    actions = {**_zero(env), "agent_99": np.zeros(env.unwrapped.dim, np.float32)}
    with pytest.raises(ValueError, match=r"agent_99.*not alive \(not an agent of this env; "
                                         r"possible agents: agent_0 \.\. agent_2\)"):
        env.step(actions)
    _assert_same(before, _state(env))
    with pytest.raises(ValueError, match="not alive"):
        env.step({**_zero(env), 7: np.zeros(env.unwrapped.dim)})   # not even a name
    _assert_same(before, _state(env))
    env.step(_zero(env))  # and the env goes on
    assert env.unwrapped.steps == before[3] + 1


def test_action_for_an_agent_whose_episode_ended_is_refused_and_state_unchanged():
    env = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=3, circle_radius=2.0, ball_radius=0.5,
                                terminate_on_collision=True)
    env.reset(seed=0)
    pos = env.unwrapped.pos
    meet = (pos[0] - pos[1]) / np.linalg.norm(pos[0] - pos[1])
    drive = {"agent_0": -5.0 * meet, "agent_1": 5.0 * meet, "agent_2": np.zeros(2)}  # 0 and 1 head-on
    for _ in range(200):
        env.step({a: drive[a] for a in env.agents})
        if len(env.agents) < 3:
            break
    assert env.agents == ["agent_2"], "agents 0 and 1 should have ended at their contact"
    before = _state(env)
    for gone in ("agent_0", "agent_1"):
        with pytest.raises(ValueError, match=rf"{gone}.*not alive \(its episode ended\)"):
            env.step({"agent_2": np.zeros(2, np.float32), gone: np.zeros(2, np.float32)})
        _assert_same(before, _state(env))
    env.step({"agent_2": np.zeros(2, np.float32)})
    assert env.unwrapped.steps == before[3] + 1


def test_actions_must_be_a_dict():
    env = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=2)
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"actions must be a dict \{agent: action\} or an array \(2, 2\) "
                                         r"in possible_agents order, got list$"):
        env.step([np.zeros(2), np.zeros(2)])


def test_run_episode_acts_only_for_live_agents_when_agents_end_mid_episode():
    from policies import make_policy
    from stt_apps.evaluation import run_episode

    env = nav2d_v0.parallel_env(scenario="swap_circle", terminate_on_collision=True)
    nominal, seen = make_policy("nominal", env), set()

    class Counting:
        def reset(self, obs, infos):
            nominal.reset(obs, infos)

        def act(self, obs):
            seen.add(len(obs))
            return nominal.act(obs)

    run_episode(env, Counting(), seed=0)  # step() would refuse the actions of ended agents
    assert len(seen) > 1 and max(seen) == 8, f"agents never ended one after another: {seen}"
