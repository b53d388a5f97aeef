"""The safe-RL cost (Safety-Gymnasium convention): a non-negative per-step
``cost`` per agent beside the reward, positive on contact, 0 when nothing
unsafe happens; optional components with their own weights."""

import warnings

import numpy as np
import pytest

from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0
from stt_env.env import DEFAULT_COST_WEIGHTS


def _costs_of_episode(env, policy, seed, cap):
    """(costs, collided) as (steps, n) arrays over possible_agents, from the infos."""
    obs, infos = env.reset(seed=seed)
    policy.reset(obs, infos)
    costs, collided = [], []
    while env.agents and len(costs) < cap:
        obs, _, _, _, infos = env.step(policy.act(obs))
        costs.append([infos[a]["cost"] for a in env.possible_agents])
        collided.append([infos[a]["collided"] for a in env.possible_agents])
    return np.array(costs), np.array(collided)


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_nominal_head_on_costs_exactly_its_contact_steps(mod):
    """Two nominal agents driven through each other: cost 1 at every step an
    agent is in contact, 0 at every other step; step_infos="arrays" carries
    the same costs."""
    kw = dict(scenario="random_swap", n_agents=2, max_cycles=400)
    env, lean = mod.parallel_env(**kw), mod.parallel_env(step_infos="arrays", **kw)
    costs, collided = _costs_of_episode(env, make_policy("nominal", env), seed=0, cap=400)
    assert collided.any() and not collided.all()  # the run has contact and contact-free steps
    np.testing.assert_array_equal(costs, collided.astype(float))
    obs, infos = lean.reset(seed=0)
    pol = make_policy("nominal", lean)
    pol.reset(obs, infos)
    lean_costs = []
    while lean.agents:
        obs, *_ = lean.step(pol.act(obs))
        lean_costs.append(lean.unwrapped.step_arrays["cost"].copy())
    np.testing.assert_array_equal(np.array(lean_costs), costs)


def test_stt_swap_circle_costs_nothing_throughout():
    """The paper's 8-robot swap under STT has no contact: cost 0 at every step."""
    env = nav2d_v0.parallel_env(scenario="swap_circle")
    pol = make_policy("stt", env)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper preset's h1 t_c < 1 warning
        costs, collided = _costs_of_episode(env, pol, seed=0, cap=env.unwrapped.max_cycles)
    assert costs.shape == (env.unwrapped.max_cycles, 8)  # the whole episode ran
    assert not collided.any() and np.all(costs == 0.0)
    assert env.unwrapped.monitor.summary()["collision_free"]


def test_clearance_and_lateness_components_with_their_own_weights():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, n_obstacles=0,
                                cost_weights={"contact": 0.0, "clearance": 2.0, "late": 3.0},
                                safety_margin=0.5)
    env.reset(seed=0)
    base = env.unwrapped
    base.pos[:] = [[0.0, 0.0], [0.55, 0.0]]  # bodies of radius 0.15: clearance 0.25
    zero = {a: np.zeros(2, np.float32) for a in env.agents}
    _, _, _, _, infos = env.step(zero)
    for a in env.agents:
        assert infos[a]["clearance_agents"] == pytest.approx(0.25)
        assert infos[a]["cost_clearance"] == pytest.approx(2.0 * (1.0 - 0.25 / 0.5))
        assert infos[a]["cost_contact"] == 0.0 and infos[a]["cost_late"] == 0.0
        assert infos[a]["cost"] == pytest.approx(1.0)
    base.pos[:] = [[-5.0, 0.0], [5.0, 0.0]]  # far apart, both outside their targets
    t_c = base.task.t_c
    for _ in range(int(np.ceil(t_c.max() / base.dt)) + 2):
        _, _, _, _, infos = env.step(zero)
        late = base.t >= t_c - 1e-9
        for k, a in enumerate(env.agents):
            assert infos[a]["cost_clearance"] == 0.0
            assert infos[a]["cost_late"] == (3.0 if late[k] else 0.0)
            assert infos[a]["cost"] == infos[a]["cost_late"]
    assert late.all()


def test_cost_weights_are_checked():
    with pytest.raises(ValueError, match="unknown cost_weights keys"):
        nav2d_v0.parallel_env(scenario="random_swap", cost_weights={"speed": 1.0})
    with pytest.raises(ValueError, match="cost_weights"):
        nav2d_v0.parallel_env(scenario="random_swap", cost_weights={"contact": -1.0})
    with pytest.raises(ValueError, match="safety_margin"):
        nav2d_v0.parallel_env(scenario="random_swap", safety_margin=0.0)
    assert set(DEFAULT_COST_WEIGHTS) == {"contact", "clearance", "late"}


def test_clearance_cost_is_capped_at_its_weight_when_bodies_overlap():
    """stt_env.rewards.cost_terms: the clearance component runs from 0 at the margin to
    its weight at contact, and stays at the weight for an overlap (negative clearance)."""
    from stt_env.rewards import cost_terms
    weights = {"contact": 1.0, "clearance": 2.0, "late": 0.5}
    clearance = np.array([0.2, 0.1, 0.05, 0.0, -0.05, -1.0])
    terms = cost_terms(weights, 1.0, np.full(6, 5.0), np.ones(6, bool), np.zeros(6, bool),
                       clearance, 0.1)
    np.testing.assert_allclose(terms["cost_clearance"], [0.0, 0.0, 1.0, 2.0, 2.0, 2.0])
    np.testing.assert_allclose(terms["cost"], terms["cost_clearance"])
