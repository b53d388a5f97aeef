"""The env's policy-neutral prescribed times (stt_env.timing, docs/decisions.md #20):
t_c >= k t_opt(A) by default, exactly k t_opt(A) with ``tightness``, STT's own
minimum only when asked for (policies.stt.feasibility.feasible_t_c)."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from policies.stt import feasibility, feasible_t_c
from stt_env import nav2d_v0, nav3d_v0, scenarios
from stt_env.timing import DEFAULT_TIGHTNESS, authority, time_optimal

BOTH = {"dynamics": "randomized", "disturbance": 0.3}


def _t_opt(env):
    task = env.unwrapped.task
    spec = env.unwrapped.task_spec(env.possible_agents[0])
    a = authority(task.action_bound, spec["g_min"], spec["f_max"], spec["w_max"])
    return time_optimal(task.order, np.linalg.norm(task.target - task.start, axis=1), a)


def test_time_optimal_is_the_bang_bang_manoeuvre():
    # order 1: full speed; order 2: accelerate half the time, brake the other half (L/2 = A (t/2)^2 / 2)
    assert time_optimal(1, 6.0, 3.0) == pytest.approx(2.0)
    t = float(time_optimal(2, 6.0, 3.0))
    assert 3.0 * (t / 2) ** 2 / 2 == pytest.approx(6.0 / 2)
    assert time_optimal(1, 1.0, 0.0) == np.inf and time_optimal(2, 1.0, -1.0) == np.inf


@pytest.mark.parametrize("make", [nav2d_v0, nav3d_v0])
@pytest.mark.parametrize("cond", [{}, BOTH])
@settings(max_examples=8, deadline=None)
@given(k=st.floats(0.5, 12.0), seed=st.integers(0, 10_000))
def test_tightness_poses_exactly_k_times_the_time_optimal_run(make, cond, k, seed):
    env = make.parallel_env(scenario="random_swap", n_agents=4, tightness=k, **cond)
    env.reset(seed=seed)
    t_c = env.unwrapped.task.t_c
    assert np.ptp(t_c) == 0.0                                    # random_swap's t_c is common
    assert t_c[0] == pytest.approx(k * _t_opt(env).max(), rel=1e-12)
    assert env.unwrapped.max_cycles * env.unwrapped.dt >= t_c.max()


def test_tightness_keeps_staggered_times_per_agent():
    env = nav2d_v0.parallel_env(scenario="swap_circle", tightness=2.0)
    env.reset(seed=0)
    assert np.allclose(env.unwrapped.task.t_c, 2.0 * _t_opt(env))


@pytest.mark.parametrize("make, order", [(nav2d_v0, 1), (nav3d_v0, 2)])
@pytest.mark.parametrize("cond", [{}, BOTH])
def test_the_default_meets_the_rule_and_keeps_longer_scenario_times(make, order, cond):
    env = make.parallel_env(scenario="random_swap", n_agents=10, **cond)
    env.reset(seed=3)
    t_c = env.unwrapped.task.t_c
    rule = np.ceil(DEFAULT_TIGHTNESS[order] * _t_opt(env).max() * 10.0) / 10.0
    own = scenarios.make("random_swap", order + 1, 3, n_agents=10).t_c[0]   # as built, no known bounds
    assert t_c[0] == max(rule, own)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "2"])
def test_bad_tightness_is_refused_naming_it(bad):
    with pytest.raises((ValueError, TypeError), match="tightness"):
        nav2d_v0.parallel_env(scenario="random_swap", tightness=bad).reset(seed=0)


def test_t_c_and_tightness_together_are_refused():
    with pytest.raises(ValueError, match="t_c or tightness"):
        nav2d_v0.parallel_env(scenario="random_swap", t_c=8.0, tightness=2.0).reset(seed=0)


@pytest.mark.parametrize("scenario, make, kw", [("random_swap", nav2d_v0, {"n_agents": 5}),
                                                ("random_swap", nav3d_v0, {"n_agents": 5}),
                                                ("swap_circle", nav2d_v0, {})])
def test_feasible_t_c_is_stts_own_minimum(scenario, make, kw):
    """Below STT's rule 2 (k = 1.5) the check refuses; feasible_t_c raises exactly
    enough that it accepts, and a common t_c stays common."""
    env = make.parallel_env(scenario=scenario, tightness=1.5, **kw)
    env.reset(seed=0)
    specs = [env.unwrapped.task_spec(a) for a in env.possible_agents]
    assert not feasibility(specs).feasible
    t_c = feasible_t_c(specs)
    assert np.all(t_c >= np.array([s["t_c"] for s in specs]))
    ok = make.parallel_env(scenario=scenario, t_c=t_c if np.ptp(t_c) else float(t_c[0]), **kw)
    ok.reset(seed=0)
    specs_ok = [ok.unwrapped.task_spec(a) for a in ok.possible_agents]
    assert feasibility(specs_ok).feasible
    assert t_c.max() - np.max(feasibility(specs_ok).t_c_min) < 0.1 + 1e-9       # at most 0.1 s above
    if scenario == "random_swap":
        assert np.ptp(t_c) == 0.0
