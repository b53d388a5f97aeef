"""Branches of the baselines and the policy base that no scenario reaches: the
constructors' refusals, keywords the comparison never sets, the ORCA LP's
parallel-line cases and observations numpy cannot read."""

import numpy as np
import pytest

from policies import make_policy
from policies.baselines.orca import linear_program2, linear_program3
from stt_env import nav2d_v0, nav3d_v0


def _env(mod=nav2d_v0, **kw):
    return mod.parallel_env(scenario="random_swap", n_agents=3, **kw)


@pytest.mark.parametrize("name, kw, message", [
    ("sbc", {"margin": -0.1}, r"^margin must be >= 0$"),
    ("sbc", {"brake_fraction": 0.0}, r"^brake_fraction must lie in \(0, 1\]$"),
    ("ra_cbf", {"right_hand_gain": -1.0}, r"^right_hand_gain must be >= 0, got -1.0$"),
    ("ra_cbf", {"right_hand_range": 0.0}, r"^right_hand_range must be > 0, got 0.0$"),
    ("sbc", {"perturbation": -0.1}, r"^perturbation must be >= 0, got -0.1$"),
    ("orca", {"time_horizon": 0.0}, r"^time horizons must be > 0$"),
    ("orca", {"obstacle_time_horizon": -1.0}, r"^time horizons must be > 0$"),
    ("orca", {"perturbation": -1.0}, r"^perturbation must be >= 0, got -1.0$"),
    ("wbvc", {"gain": 0.0}, r"^gain must be > 0$"),
    ("wbvc", {"right_hand_distance": -1.0}, r"^right_hand_distance must be > 0, got -1.0$"),
    ("sbc", {"arrive_fraction": 1.5}, r"^arrive_fraction must lie in \(0, 1\], got 1.5$"),
])
def test_baseline_keywords_out_of_range_are_refused_naming_them(name, kw, message):
    with pytest.raises(ValueError, match=message):
        make_policy(name, _env(), **kw)


def test_a_non_bool_deadlock_resolution_is_a_type_error():
    with pytest.raises(TypeError, match=r"^deadlock_resolution must be a bool, got 1$"):
        make_policy("orca", _env(), deadlock_resolution=1)


def test_orca_time_horizon_keyword_and_order_2_speed_limit_are_used():
    env = _env(nav3d_v0)   # order 2: the velocity limit is v_max, not the action bound
    obs, infos = env.reset(seed=0)
    policy = make_policy("orca", env, time_horizon=3.0, v_max=0.4)
    policy.reset(obs, infos)
    _, _, arrays = policy.batch(obs)
    np.testing.assert_array_equal(policy.time_horizon(arrays), [3.0, 3.0, 3.0])
    np.testing.assert_array_equal(arrays["vmax"], [0.4, 0.4, 0.4])
    assert all(np.all(np.isfinite(a)) for a in policy.act(obs).values())


def test_tuned_without_deadlock_resolution_uses_the_task_rule_alone():
    env = _env()
    obs, infos = env.reset(seed=0)
    tuned = make_policy("sbc", env, deadlock_resolution=False, tuned=True)
    tuned.reset(obs, infos)
    agents, views, arrays = tuned.batch(obs)
    before = tuned.rng.bit_generator.state
    np.testing.assert_array_equal(tuned.desired_input(obs, agents, views, arrays),
                                  tuned.timed_velocity(views, arrays))
    assert tuned.rng.bit_generator.state == before   # no perturbation drawn


def test_agents_of_mixed_order_are_refused():
    env = _env()
    obs, infos = env.reset(seed=0)
    policy = make_policy("wbvc", env)
    real = env.unwrapped.task_spec

    def spec(agent):
        s = real(agent)
        return {**s, "order": 2} if agent == "agent_1" else s

    policy.task_source.task_spec = spec
    with pytest.raises(ValueError, match=r"^agents of mixed order \[1, 2\] are not supported$"):
        policy.reset(obs, infos)


def test_orca_lp_with_parallel_lines():
    # permitted: det(direction, point - v) <= 0. y >= 1 (direction +x at y = 1) and
    # y <= -1 (direction -x at y = -1): parallel, facing away, no common point
    apart = [((0.0, 1.0), (1.0, 0.0)), ((0.0, -1.0), (-1.0, 0.0))]
    fail, _ = linear_program2(apart, 5.0, (0.0, 0.0))
    assert fail == 1
    # the fallback then minimises the largest violation: the midline y = 0
    v = linear_program3(apart, fail, 5.0, (0.0, 1.0))
    assert v[1] == pytest.approx(0.0, abs=1e-9)
    # parallel and nested (y >= 1 and y >= 2): the second implies the first
    nested = [((0.0, 1.0), (1.0, 0.0)), ((0.0, 2.0), (1.0, 0.0))]
    fail, v = linear_program2(nested, 5.0, (0.0, 0.0))
    assert fail == 2 and v[1] == pytest.approx(2.0)


class _Unreadable:
    def __array__(self, *args, **kwargs):
        raise RuntimeError("no array")

    def __len__(self):
        raise RuntimeError("no len")


def test_an_observation_numpy_cannot_read_is_refused_naming_the_agent():
    env = _env()
    obs, infos = env.reset(seed=0)
    policy = make_policy("nominal", env)
    policy.reset(obs, infos)
    with pytest.raises(ValueError, match=r"^observation of agent_1 must have shape \(\d+,\), got \(\)$"):
        policy.act({**obs, "agent_1": _Unreadable()})
