"""The compiled STT kernels (policies/stt/kernels/) against the slow oracles
(tubes_reference.py, control_reference.py), and the neighbour search: a uniform
grid gives bitwise the same results as all pairs."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from policies.stt import kernels as K
from policies.stt import tubes as T
from policies.stt import tubes_reference as R
from policies.stt.control import stt_control
from policies.stt.control_reference import control_reference
from stt_cases import random_case

TOL = 1e-9




@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("literal", [False, True])
@pytest.mark.parametrize("hold", [True, False])
@pytest.mark.parametrize("seed", range(6))
def test_step_and_radii_match_oracle(dim, literal, hold, seed):
    """One env step (3 sub-steps) and the radii, crowded box with obstacles, times
    before and after the t_c's (so shares decay and arrived tubes hold)."""
    rng = np.random.default_rng(1000 * dim + 10 * seed + literal + 2 * hold)
    n, slots = int(rng.integers(2, 8)), int(rng.integers(0, 4))
    centres, obstacles, params = random_case(rng, n, dim, slots, literal, hold)
    for t in (0.0, float(rng.uniform(1, 10)), 12.0):
        np.testing.assert_allclose(T.tube_radii_at(centres, t, params, obstacles),
                                   R.radii_reference(centres, t, params, obstacles),
                                   atol=TOL, rtol=0)
        fast, rep_f = T.step_tubes(centres, t, 0.02, params, obstacles, substeps=3)
        slow, rep_s = R.step_reference(centres, t, 0.02, params, obstacles, substeps=3)
        np.testing.assert_allclose(fast, slow, atol=TOL, rtol=0)
        assert np.array_equal(rep_f.capped, rep_s.capped)
        assert rep_f.violations == rep_s.violations
        assert rep_f.min_agent_gap == pytest.approx(rep_s.min_agent_gap, abs=TOL)
        assert rep_f.min_obstacle_gap == pytest.approx(rep_s.min_obstacle_gap, abs=TOL)


@pytest.mark.parametrize("dim", [2, 3])
def test_trajectory_through_t_c_matches_oracle(dim):
    """60 env steps across the t_c of every agent, state fed back each step."""
    rng = np.random.default_rng(7 + dim)
    n = 5
    centres, obstacles, params = random_case(rng, n, dim, 2, crowd=3.0)
    params = T.TubeParams(**{**{f: getattr(params, f) for f in (
        "target", "social", "h1", "h2", "h3", "hhat2", "hhat3", "r_min", "r_max", "nu", "b")},
        "t_c": rng.uniform(0.3, 0.9, n), "max_avoid_speed": 3.0})
    fast, slow = centres.copy(), centres.copy()
    for step in range(60):
        t = step * 0.02
        fast, rep_f = T.step_tubes(fast, t, 0.02, params, obstacles, substeps=4)
        slow, rep_s = R.step_reference(slow, t, 0.02, params, obstacles, substeps=4)
        np.testing.assert_allclose(fast, slow, atol=TOL, rtol=0)
        assert np.array_equal(rep_f.capped, rep_s.capped) and rep_f.violations == rep_s.violations


@pytest.mark.parametrize("order", [1, 2, "mixed"])
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(5))
def test_control_matches_oracle(order, dim, seed):
    """eq. Control_ras with every safeguard: inside, near and outside the tube,
    r below the body radius, saturated boxes, order 2 with a velocity limit and the
    correction brake."""
    rng = np.random.default_rng(100 * seed + dim + (0 if order == "mixed" else order))
    n = 12
    orders = (rng.integers(1, 3, n) if order == "mixed" else np.full(n, order))
    centre = rng.normal(size=(n, dim))
    radius = rng.uniform(0.05, 1.0, n)
    rho = rng.uniform(0.0, 0.5, n)
    direction = rng.normal(size=(n, dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    y = centre + direction * (rng.uniform(0, 1.5, n) * np.maximum(radius - rho, 1e-3))[:, None]
    x2 = rng.normal(scale=3.0, size=(n, dim))
    bound = rng.uniform(0.5, 20.0, (n, 1)) * np.ones(dim)
    q = rng.uniform(0.5, 2.0, n)
    p = q[:, None] + rng.uniform(0.1, 3.0, (n, dim))
    mu = rng.uniform(0.1, 1.0, n)
    args = (orders, y, x2, centre, radius, rho, float(rng.uniform(0, 5)), 0.02, -bound, bound,
            rng.uniform(0.5, 30.0, n), rng.uniform(0.5, 10.0, n), p, q, mu, 1e-3,
            rng.uniform(0.5, 5.0, n))
    # order 2's correction brake and its disturbance slack (decision 12): binding for
    # some agents, absent for others
    kw = {"brake": np.where(rng.random(n) < 0.5, np.inf, rng.uniform(0.05, 2.0, n)),
          "slack": np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0.0, 0.5, n))}
    fast = stt_control(*args, **kw)
    slow = control_reference(*args, **kw)
    for key in ("action", "r2", "error_ratio", "body_error"):
        np.testing.assert_allclose(getattr(fast, key), slow[key], atol=TOL, rtol=1e-12)
    for key in ("left_tube", "left_funnel", "saturated", "overshoot_limited"):
        assert np.array_equal(getattr(fast, key), slow[key]), key


@pytest.mark.parametrize("dim", [2, 3])
def test_grid_and_all_pairs_are_identical(dim):
    """Neighbour lists by uniform grid and by all pairs: bitwise equal steps, radii,
    reports and neighbour lists (n = 150, crowded, with obstacles)."""
    rng = np.random.default_rng(dim)
    n = 150
    centres, obstacles, params = random_case(rng, n, dim, 3, crowd=4.0 if dim == 2 else 2.5)
    for t in (0.0, 5.0, 11.0):
        a, rep_a = T.step_tubes(centres, t, 0.02, params, obstacles, 4, neighbour_search="grid")
        b, rep_b = T.step_tubes(centres, t, 0.02, params, obstacles, 4, neighbour_search="pairs")
        assert np.array_equal(a, b)
        assert np.array_equal(rep_a.capped, rep_b.capped)
        assert (rep_a.violations, rep_a.min_agent_gap, rep_a.min_obstacle_gap) == \
            (rep_b.violations, rep_b.min_agent_gap, rep_b.min_obstacle_gap)
        assert np.array_equal(T.tube_radii_at(centres, t, params, obstacles, "grid"),
                              T.tube_radii_at(centres, t, params, obstacles, "pairs"))
    c3 = K.pad3(centres)
    for skin in (0.0, 0.3):
        grid = K.build_neighbour_list(c3, dim, params.r_max.copy(), skin, True)
        pairs = K.build_neighbour_list(c3, dim, params.r_max.copy(), skin, False)
        assert np.array_equal(grid[0], pairs[0])
        assert np.array_equal(grid[1][:grid[0][-1]], pairs[1][:pairs[0][-1]])
    radii = T.tube_radii_at(centres, 0.0, params, obstacles)
    assert K.min_pair_gap(c3, dim, radii, True) == K.min_pair_gap(c3, dim, radii, False)


def _policy_run(mod, n, steps, grid=None, seed=0, **kw):
    from policies import make_policy
    env = mod.parallel_env(scenario="random_swap", n_agents=n, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = make_policy("stt", env)
        obs, infos = env.reset(seed=seed)
        pol.reset(obs, infos)
    if grid is not None:
        pol._k_fpar[K.F_USE_GRID] = float(grid)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        actions = pol.act(obs)
        out.append((np.array([actions[a] for a in env.possible_agents if a in actions]),
                    pol.tubes[0], pol.tubes[1]))
        obs, *_ = env.step(actions)
    return out, pol


@pytest.mark.parametrize("dim", [2, 3])
def test_policy_grid_and_all_pairs_identical(dim):
    from stt_env import nav2d_v0, nav3d_v0
    mod = nav2d_v0 if dim == 2 else nav3d_v0
    grid, pg = _policy_run(mod, 60, 60, grid=True)
    pairs, pp = _policy_run(mod, 60, 60, grid=False)
    for (a1, c1, r1), (a2, c2, r2) in zip(grid, pairs):
        assert np.array_equal(a1, a2) and np.array_equal(c1, c2) and np.array_equal(r1, r2)
    assert pg.diagnostics.summary() == pp.diagnostics.summary()


def test_policy_neighbour_list_outgrowing_its_buffer_changes_nothing():
    """A neighbour list longer than its buffer is used for the step, then the
    buffer is enlarged and the list rebuilt: same actions and tubes as a roomy buffer."""
    from stt_env import nav2d_v0
    dense = dict(layout="disc", swap="pairs")         # neighbours from the first step
    roomy, pr = _policy_run(nav2d_v0, 60, 150, **dense)
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=60, **dense)
    from policies import make_policy
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = make_policy("stt", env)
        obs, infos = env.reset(seed=0)
        pol.reset(obs, infos)
    pol._k_idx = np.zeros(1, dtype=np.int64)
    grown = []
    for (a1, c1, r1) in roomy:
        actions = pol.act(obs)
        grown.append(pol._k_idx.size)
        a2 = np.array([actions[a] for a in env.possible_agents])
        assert np.array_equal(a1, a2)
        assert np.array_equal(c1, pol.tubes[0]) and np.array_equal(r1, pol.tubes[1])
        obs, *_ = env.step(actions)
    assert max(grown) > 1                    # it did outgrow and grow
    assert pol.diagnostics.summary() == pr.diagnostics.summary()


@pytest.mark.parametrize("dim", [2, 3])
def test_policy_step_matches_oracles(dim):
    """STTPolicy.act (one compiled call) = radii_reference + control_reference +
    step_reference on the same observations, with moving obstacles (2D) / order 2 (3D)."""
    from policies import make_policy
    from stt_env import nav2d_v0, nav3d_v0
    mod = nav2d_v0 if dim == 2 else nav3d_v0
    env = mod.parallel_env(scenario="random_swap", n_agents=6, n_obstacles=2 if dim == 2 else 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = make_policy("stt", env)
        obs, infos = env.reset(seed=3)
        pol.reset(obs, infos)
    p, cfg = pol.params, pol.config
    for step in range(80):
        if not env.agents:
            break
        c, t = pol.system.centres.copy(), pol.system.t
        views = pol.layout.unpack(np.stack([obs[a] for a in pol.agents]).astype(float))
        mask = views["obs_mask"] > 0.5
        obstacles = T.Obstacles(views["pos"][:, None, :] + views["obs_rel_pos"],
                                views["obs_radius"], mask)
        radii = R.radii_reference(c, t, p, obstacles)
        # the tubes move first; their velocity over the step is the feed-forward
        new, _ = R.step_reference(c, t, pol.dt, p, obstacles, pol.system.substeps,
                                  velocities=pol.tube_velocities)
        ctrl = control_reference(pol.order, views["pos"], views["vel"], c, radii,
                                 pol.body_radius, t - pol.t_start, pol.dt, pol.action_low,
                                 pol.action_high, cfg.kappa1, cfg.kappa2, pol.funnel_p,
                                 pol.funnel_q, cfg.mu, cfg.error_clip, pol.velocity_cap,
                                 feedforward=(new - c) / pol.dt,
                                 input_limit=np.abs(pol.action_high).min(axis=1),
                                 brake=pol.brake, slack=pol.correction_slack)
        actions = pol.act(obs)
        np.testing.assert_allclose(pol.tubes[1], radii, atol=TOL, rtol=0)
        np.testing.assert_allclose(pol.last_control.action, ctrl["action"], atol=TOL, rtol=1e-12)
        got = np.array([actions[a] for a in pol.agents])
        np.testing.assert_allclose(got, ctrl["action"].astype(np.float32), atol=1e-6)
        np.testing.assert_allclose(pol.system.centres, new, atol=TOL, rtol=0)
        assert np.array_equal(pol.diagnostics.left_tube, ctrl["left_tube"])
        obs, *_ = env.step(actions)


def test_episode_diagnostics_accumulate_the_per_step_values():
    """The compiled step's episode counters and extremes equal the per-step values
    folded in Python, and reset() starts them afresh."""
    from policies import make_policy
    from stt_env import nav2d_v0
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=8, n_obstacles=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = make_policy("stt", env)
        obs, infos = env.reset(seed=4)
        pol.reset(obs, infos)
    assert pol.diagnostics.step == 0 and pol.diagnostics.left_tube is None
    folded = dict(sat=0, left=0, viol=0, capped=0, ratio=0.0, gap=np.inf, obs=np.inf, rad=np.inf)
    for _ in range(120):
        obs, *_ = env.step(pol.act(obs))
        d = pol.diagnostics
        folded["sat"] += bool(pol._k_scalars[K.S_ANY_SAT])
        folded["left"] += bool(pol._k_scalars[K.S_ANY_LEFT])
        folded["viol"] += int(pol._k_scalars[K.S_VIOL])
        folded["capped"] += bool(pol._k_scalars[K.S_ANY_CAPPED])
        folded["ratio"] = max(folded["ratio"], d.max_error_ratio)
        folded["gap"] = min(folded["gap"], d.min_tube_gap)
        folded["obs"] = min(folded["obs"], d.min_obstacle_gap)
        folded["rad"] = min(folded["rad"], d.min_radius)
    d = pol.diagnostics
    assert d.step == 120
    assert (d.saturated_steps, d.left_tube_steps, d.barrier_violations, d.capped_steps) == (
        folded["sat"], folded["left"], folded["viol"], folded["capped"])
    assert (d.worst_error_ratio, d.worst_tube_gap, d.worst_obstacle_gap, d.worst_radius) == (
        folded["ratio"], folded["gap"], folded["obs"], folded["rad"])
    assert np.isfinite(d.worst_obstacle_gap) and d.worst_radius > 0
    obs, infos = env.reset(seed=5)
    pol.reset(obs, infos)
    assert pol.diagnostics.step == 0 and pol.diagnostics.capped_steps == 0
