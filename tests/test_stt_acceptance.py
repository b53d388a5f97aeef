"""Acceptance of the STT policy in the real envs (issue: the analytic STT policy).

Every episode is capped by the env's max_cycles (the scenario horizon), so a
failing policy cannot hang the suite. The tube certificate checks Theorem 1
(i)-(iv) and Theorem 2 at every step (stt_apps.evaluation.tube_certificate).
"""

import warnings

import numpy as np
import pytest

from policies import make_policy
from policies.stt import STTPolicy
from stt_env import nav2d_v0, nav3d_v0
from stt_apps.evaluation import run_episode


def _episode(mod, seed=0, policy=None, **kw):
    env = mod.parallel_env(**kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's swap_circle gains break h1 > 1/t_c
        pol = make_policy("stt", env) if policy is None else policy
        return run_episode(env, pol, seed=seed), pol


def _assert_tras_and_certificate(res):
    s, c = res.summary, res.certificate
    assert s["collision_free"] and s["n_contact_pairs"] == 0
    assert s["all_reached_by_tc"], s["reach_time"]
    assert s["success"]
    assert c["holds"], c
    assert c["tubes_disjoint"] and c["avoid_obstacles"] and c["radius_positive"]
    assert c["output_in_tube"] and c["body_in_tube"] and c["reach_stay"]
    assert c["steps_output_outside"] == 0


def test_swap_circle_paper_parameters_nominal():
    res, pol = _episode(nav2d_v0, scenario="swap_circle")
    _assert_tras_and_certificate(res)
    assert pol.diagnostics.barrier_violations == 0
    # every agent reached by its own t_c = 5 + k seconds
    assert np.all(np.array(res.summary["reach_time"]) <= np.array(res.summary["t_c"]) + 1e-9)


def test_swap_circle_randomized_dynamics_and_disturbance():
    res, _ = _episode(nav2d_v0, scenario="swap_circle", dynamics="randomized", disturbance=0.3)
    _assert_tras_and_certificate(res)


def test_swap_cube_second_order_paper_parameters():
    res, pol = _episode(nav3d_v0, scenario="swap_cube")
    assert res.positions.shape[-1] == 3 and pol.order.tolist() == [2] * 8
    _assert_tras_and_certificate(res)


@pytest.mark.parametrize("seed", [6000, 6009])
def test_uavs_between_orbiting_obstacles_stay_in_their_tubes(seed):
    """random_swap 3D, n = 10 among 8 orbiting obstacles (accepted by the feasibility
    check): tubes squeezed between two obstacles once had to reopen a predicted
    crossing at 100/s of its depth, were thrown at the other obstacle by emergency
    steps, shrank to 0.03 m and lost their bodies (docs/decisions.md #3: the reopening
    of an obstacle row is bounded by the acceleration cap)."""
    res, pol = _episode(nav3d_v0, seed=seed, scenario="random_swap", n_agents=10,
                        n_obstacles=8)
    _assert_tras_and_certificate(res)
    assert pol.diagnostics.left_tube_steps == 0


@pytest.mark.slow
@pytest.mark.parametrize("social", [(0.7, 0.3), (0.3, 0.7)])
def test_arena_two_robots_among_moving_obstacles(social):
    res, _ = _episode(nav2d_v0, scenario="arena", social=list(social))
    s = res.summary
    assert s["collision_free"] and s["min_clearance_obstacles"] > 0.0
    assert s["all_reached_by_tc"]
    assert res.certificate["holds"], res.certificate


def _crossing_times(res):
    """When each robot first crosses the wall at x = 0."""
    x = res.positions[:, :, 0]
    crossed = np.sign(x) != np.sign(x[0])
    assert crossed.any(axis=0).all(), "a robot never passed the gap"
    return res.times[np.argmax(crossed, axis=0)]


def test_narrow_passage_egoistic_agent_goes_first_and_order_swaps():
    first, _ = _episode(nav2d_v0, scenario="narrow_passage", social=[0.1, 0.9])
    swapped, _ = _episode(nav2d_v0, scenario="narrow_passage", social=[0.9, 0.1])
    for res in (first, swapped):
        assert res.summary["success"], res.summary
    t_first, t_swapped = _crossing_times(first), _crossing_times(swapped)
    assert t_first[0] < t_first[1]  # agent 0 (s = 0.1) passes first
    assert t_swapped[1] < t_swapped[0]  # now agent 1 is the egoistic one


@pytest.mark.slow
def test_one_policy_object_never_reads_the_dynamics():
    """The same policy object, built from the observation layout, the agent names and
    a source of task specs only (no env), passes the swap_circle tasks under several
    randomized draws of f, g and w: it cannot depend on them."""
    env = nav2d_v0.parallel_env(scenario="swap_circle", dynamics="randomized", disturbance=0.3)
    specs = env.unwrapped
    pol = STTPolicy(obs_layout=env.unwrapped.obs_layout, agents=env.possible_agents,
                    tasks=type("Specs", (), {"task_spec": staticmethod(specs.task_spec)})())
    draws = []
    for seed in (11, 12, 13):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run_episode(env, pol, seed=seed)
        draws.append(env.unwrapped.dynamics.P.copy())
        _assert_tras_and_certificate(res)
    assert not np.allclose(draws[0], draws[1])  # the draws did differ
