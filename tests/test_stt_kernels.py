"""The compiled STT kernels (policies/stt/kernels/) against the slow oracles
(tubes_reference.py, control_reference.py) where there is one (radii, the step of a
tube with nothing in reach, control), the tube filter's guarantees along a trajectory
(where there is none), and the neighbour search: a uniform grid gives bitwise the
same results as all pairs."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from policies.stt import kernels as K
from policies.stt import tubes as T
from policies.stt import tubes_reference as R
from policies.stt.control import stt_control
from policies.stt.control_reference import control_reference
from stt_cases import filter_shortfalls, filter_step, random_case, with_velocities

TOL = 1e-9




@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("literal", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_radii_match_oracle(dim, literal, seed):
    """The radii (eq. rad_sol), crowded box with obstacles, times before and after the
    t_c's (so shares decay)."""
    rng = np.random.default_rng(1000 * dim + 10 * seed + literal)
    n, slots = int(rng.integers(2, 8)), int(rng.integers(0, 4))
    centres, obstacles, params = random_case(rng, n, dim, slots, literal)
    for t in (0.0, float(rng.uniform(1, 10)), 12.0):
        np.testing.assert_allclose(T.tube_radii_at(centres, t, params, obstacles),
                                   R.radii_reference(centres, t, params, obstacles),
                                   atol=TOL, rtol=0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(8))
def test_lone_tube_step_matches_oracle(dim, seed):
    """One env step (3 sub-steps) of tubes with nothing in reach (100 m apart, obstacles
    1 km away) = tubes_reference.lone_tube_step_reference, per tube: centres,
    velocities and the capped flag, from random velocities below the speed cap, at
    times before, across and after the t_c's, caps of either order or none."""
    rng = np.random.default_rng(100 * dim + seed)
    n, slots = int(rng.integers(1, 6)), int(rng.integers(0, 3))
    _, obstacles, params = random_case(rng, n, dim, slots)
    centres = np.zeros((n, dim))
    centres[:, 0] = 100.0 * np.arange(n)
    centres += rng.uniform(-1, 1, (n, dim))
    params = dataclasses.replace(params, target=centres + rng.uniform(-3, 3, (n, dim)))
    far = T.Obstacles(obstacles.positions - 1000.0, obstacles.radii, obstacles.mask)
    cap = np.where(np.isfinite(params.max_speed), params.max_speed, 2.0)
    v0 = rng.normal(size=(n, dim))
    v0 *= (cap * rng.uniform(0, 1, n) / np.linalg.norm(v0, axis=1))[:, None]
    for t in (0.0, float(params.t_c[0]) - 0.01, float(rng.uniform(1, 10)), 12.0):
        fast, rep = T.step_tubes(centres, t, 0.02, params, far, substeps=3, velocities=v0)
        for k in range(n):
            c, v, capped = R.lone_tube_step_reference(centres[k], v0[k], t, 0.02, k, params, 3)
            np.testing.assert_allclose(fast[k], c, atol=TOL, rtol=0)
            np.testing.assert_allclose(rep.velocities[k], v, atol=1e-7, rtol=0)   # TOL / h
            assert rep.capped[k] == capped
        assert rep.violations == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_trajectory_through_t_c_keeps_the_filter_guarantees(dim):
    """60 env steps across the t_c of every agent, crowded, moving obstacles moving on,
    state fed back: every sub-step keeps the filter's guarantees (stt_cases.
    filter_shortfalls) unless the filter reports a fallback, and an env step of
    step_tubes (4 sub-steps) equals its sub-steps one by one (obstacles placed where
    their velocities take them) when none fell back."""
    rng = np.random.default_rng(7 + dim)
    n, dt, substeps = 5, 0.02, 4
    h = dt / substeps
    centres, obstacles, params = random_case(rng, n, dim, 2, crowd=3.0)
    obstacles = with_velocities(obstacles, rng, scale=0.5)
    params = dataclasses.replace(params, t_c=rng.uniform(0.3, 0.9, n))
    c, v = centres.copy(), np.zeros_like(centres)
    checked = {"pairs": 0, "rest": 0, "steps": 0}
    for step in range(60):
        t = step * dt
        new, rep = T.step_tubes(c, t, dt, params, obstacles, substeps=substeps, velocities=v)
        ci, vi, fell_back = c, v, False
        for i in range(substeps):
            at = T.Obstacles(obstacles.positions + i * h * obstacles.velocities, obstacles.radii,
                             obstacles.mask, obstacles.velocities)
            c1, v1, soft, hard, _ = filter_step(ci, vi, t + i * h, h, params, at)
            short = filter_shortfalls(ci, vi, c1, t + i * h, h, params, at)
            if soft == 0:
                assert short.pairs.max() <= 1e-9
                checked["pairs"] += 1
            if hard == 0:
                assert short.obstacles.max() <= 1e-9
                assert max(short.speed[~np.isfinite(params.max_accel)].max(initial=-np.inf),
                           short.accel.max()) <= 1e-12
                checked["rest"] += 1
            fell_back = fell_back or soft > 0 or hard > 0
            ci, vi = c1, v1
        if not fell_back:
            np.testing.assert_allclose(new, ci, atol=TOL, rtol=0)
            np.testing.assert_allclose(rep.velocities, vi, atol=1e-7, rtol=0)
            checked["steps"] += 1
        c, v = new, rep.velocities
        obstacles = T.Obstacles(obstacles.positions + dt * obstacles.velocities, obstacles.radii,
                                obstacles.mask, obstacles.velocities)
    # the guarantees were checked on most of the way, not vacuously
    assert min(checked["pairs"], checked["rest"]) > 0.5 * 60 * substeps
    assert checked["steps"] > 30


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


@pytest.mark.parametrize("dim", [2, 3])
def test_grid_lists_with_uneven_reaches_equal_all_pairs(dim):
    """A few fast tubes with long reaches among many slow ones (the order-2 braking
    reach of list_reach): the grid list, which sizes its cells by the shortest reach
    and lets each tube search as far as its own, equals the all-pairs list."""
    rng = np.random.default_rng(10 + dim)
    n = 400
    c3 = np.zeros((n, 3))
    c3[:, :dim] = rng.uniform(-6.0, 6.0, (n, dim))
    reach = rng.uniform(0.3, 0.6, n)
    fast = rng.choice(np.arange(4, n), 5, replace=False)
    reach[fast] = rng.uniform(2.0, 5.0, 5)
    reach[:3] = reach[3]                 # ties: the pair is found from the lower index
    for skin in (0.0, 0.25):
        grid = K.build_neighbour_list(c3, dim, reach, skin, True)
        pairs = K.build_neighbour_list(c3, dim, reach, skin, False)
        lengths = np.diff(pairs[0])      # the fast tubes see far: a real test
        assert lengths[fast].min() > 3 * max(np.median(lengths), 1.0)
        assert np.array_equal(grid[0], pairs[0])
        assert np.array_equal(grid[1][:grid[0][-1]], pairs[1][:pairs[0][-1]])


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


def _policy_with_obstacle_views(dim, seed=3):
    from policies import make_policy
    from stt_env import nav2d_v0, nav3d_v0
    mod = nav2d_v0 if dim == 2 else nav3d_v0
    env = mod.parallel_env(scenario="random_swap", n_agents=6, n_obstacles=2 if dim == 2 else 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = make_policy("stt", env)
        obs, infos = env.reset(seed=seed)
        pol.reset(obs, infos)
    return env, pol, obs


def _observed(pol, obs):
    """The policy's observations as arrays and its sensed obstacles (observed velocities)."""
    views = pol.layout.unpack(np.stack([obs[a] for a in pol.agents]).astype(float))
    obstacles = T.Obstacles(views["pos"][:, None, :] + views["obs_rel_pos"], views["obs_radius"],
                            views["obs_mask"] > 0.5,
                            views["vel"][:, None, :] + views["obs_rel_vel"])
    return views, obstacles


@pytest.mark.parametrize("dim", [2, 3])
def test_policy_step_matches_oracles(dim):
    """STTPolicy.act (one compiled call) = radii_reference + control_reference on the
    same observations, with the policy's tube step as feed-forward (its own oracles:
    test_lone_tube_step_matches_oracle and the filter's guarantees), with moving
    obstacles (2D) / order 2 (3D)."""
    env, pol, obs = _policy_with_obstacle_views(dim)
    p, cfg = pol.params, pol.config
    for step in range(80):
        if not env.agents:
            break
        c, t = pol.system.centres.copy(), pol.system.t
        views, obstacles = _observed(pol, obs)
        radii = R.radii_reference(c, t, p, obstacles)
        actions = pol.act(obs)
        new = pol.system.centres           # the tubes move first: the feed-forward
        ctrl = control_reference(pol.order, views["pos"], views["vel"], c, radii,
                                 pol.body_radius, t - pol.t_start, pol.dt, pol.action_low,
                                 pol.action_high, cfg.kappa1, cfg.kappa2, pol.funnel_p,
                                 pol.funnel_q, cfg.mu, cfg.error_clip, pol.velocity_cap,
                                 feedforward=(new - c) / pol.dt,
                                 input_limit=np.abs(pol.action_high).min(axis=1),
                                 brake=pol.brake, slack=pol.correction_slack)
        np.testing.assert_allclose(pol.tubes[1], radii, atol=TOL, rtol=0)
        np.testing.assert_allclose(pol.last_control.action, ctrl["action"], atol=TOL, rtol=1e-12)
        got = np.array([actions[a] for a in pol.agents])
        np.testing.assert_allclose(got, ctrl["action"].astype(np.float32), atol=1e-6)
        assert np.array_equal(pol.diagnostics.left_tube, ctrl["left_tube"])
        obs, *_ = env.step(actions)


@pytest.mark.parametrize("dim", [2, 3])
def test_policy_tube_step_matches_step_tubes(dim):
    """The policy's tube advance (its neighbour list kept from step to step) = the
    stateless tubes.step_tubes (a fresh list) on the observed obstacles with their
    observed velocities and the policy's tube velocities, while no tube yields or
    escapes (break_deadlocks: state step_tubes does not keep)."""
    env, pol, obs = _policy_with_obstacle_views(dim)
    n, compared = pol.params.n, 0
    for step in range(80):
        if not env.agents:
            break
        c, t = pol.system.centres.copy(), pol.system.t
        _, obstacles = _observed(pol, obs)
        calm = not ((pol._region(K.W_YIELD, n) >= 0).any() or (pol._region(K.W_ESCAPE, n) > t).any())
        new, _ = T.step_tubes(c, t, pol.dt, pol.params, obstacles, pol.system.substeps,
                              velocities=pol.tube_velocities)
        obs, *_ = env.step(pol.act(obs))
        if calm:
            np.testing.assert_allclose(pol.system.centres, new, atol=TOL, rtol=0)
            compared += 1
    assert compared > 40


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
