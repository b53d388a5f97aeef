"""Tube synthesis: paper equations, decisions of docs/decisions.md, safety properties."""
from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from policies.stt import tubes as T
from policies.stt import tubes_reference as R
from policies.stt import feasibility
from policies.stt.config import STTConfig
from stt_cases import filter_shortfalls, filter_step, random_case, with_velocities

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# STT_EXAMPLES=200 runs the random-task property test longer than CI does.
SLOW = settings(max_examples=int(os.environ.get("STT_EXAMPLES", 15)), deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _params(targets, t_c, social, **kw):
    n = len(targets)
    base = dict(h1=1.5 / np.asarray(t_c, float), h2=1.0, h3=1.0, hhat2=0.05, hhat3=0.05,
                r_min=0.6, r_max=0.9, nu=50 / 0.9, b=0.5)
    base.update(kw)
    return T.TubeParams(target=np.asarray(targets, float), t_c=t_c, social=social, **base)


# --------------------------------------------------------------------------
# random admissible tasks (Assumption 3) with a few static obstacles
# --------------------------------------------------------------------------
@st.composite
def tasks_with_obstacles(draw):
    dim = draw(st.sampled_from([2, 3]))
    n = draw(st.integers(2, 5))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    layout = draw(st.sampled_from(["circle", "random"]))
    d_target = 1.0
    if layout == "circle":
        radius = rng.uniform(3.0, 5.0)
        angles = 2 * np.pi * np.arange(n) / n + rng.uniform(0, 2 * np.pi)
        starts = np.zeros((n, dim))
        starts[:, 0], starts[:, 1] = radius * np.cos(angles), radius * np.sin(angles)
        targets = -starts
    else:
        side = 3.0 * (2 * n) ** (1.0 / dim) + 2.0          # room for 2n separated points
        points = []
        for _attempt in range(10_000):
            p = rng.uniform(-side / 2, side / 2, dim)
            if all(np.linalg.norm(p - q) >= 2.2 for q in points):
                points.append(p)
                if len(points) == 2 * n:
                    break
        assert len(points) == 2 * n
        starts, targets = np.array(points[:n]), np.array(points[n:])
    obstacles, radii = [], []
    anchors = np.vstack([starts, targets])
    for _ in range(draw(st.integers(0, 3))):
        for _attempt in range(50):
            o = rng.uniform(-3.0, 3.0, dim)
            r_o = rng.uniform(0.2, 0.5)
            # Assumption 3: starts/targets at least r_max (+ slack) from the unsafe set.
            # Obstacles also keep room for a tube between them: two balls closer than a
            # tube diameter form a trap from which no centre reaches its target by t_c,
            # which breaks Assumption 3 at t_c (the paper's guarantee (i) presumes it).
            far_from_anchors = np.all(np.linalg.norm(anchors - o, axis=1) - r_o > d_target + 0.3)
            room = all(np.linalg.norm(o - q) - r_o - rq > 2 * d_target + 0.5
                       for q, rq in zip(obstacles, radii))
            if far_from_anchors and room:
                obstacles.append(o)
                radii.append(r_o)
                break
    tasks = [dict(start=starts[k], target=targets[k], start_radius=d_target,
                  target_radius=d_target, t_c=float(rng.uniform(3.0, 6.0)),
                  social=float(rng.uniform(0.05, 0.95)), body_radius=0.1, order=1,
                  action_low=-np.full(dim, 3.0), action_high=np.full(dim, 3.0))
             for k in range(n)]
    obs = (np.array(obstacles).reshape(-1, dim), np.array(radii))
    return tasks, obs


def _case(rows):
    """A pinned case: rows of (start, target, t_c, social), 2D, no obstacles,
    d_S = d_T = 1 (so r_max = 1), body radius 0.1, order 1."""
    tasks = [dict(start=np.array(s, float), target=np.array(g, float), start_radius=1.0,
                  target_radius=1.0, t_c=t_c, social=soc, body_radius=0.1, order=1,
                  action_low=-np.full(2, 3.0), action_high=np.full(2, 3.0))
             for s, g, t_c, soc in rows]
    return tasks, (np.zeros((0, 2)), np.zeros(0))


# Failed now and then before the bounded-input tube synthesis (issue: flaky property
# test): agent 3's tube ended 0.247 m outside its target at t = 3.28 s.
FLAKY_CASE = _case([((-4.385, 2.021), (4.331, -3.647), 5.622, 0.069),
                    ((-2.691, -3.184), (4.395, 3.086), 4.839, 0.724),
                    ((1.840, 4.415), (4.482, -0.493), 5.542, 0.337),
                    ((0.407, 1.716), (1.774, -2.762), 3.262, 0.890),
                    ((1.801, -5.543), (-0.313, -1.996), 4.176, 0.645)])


def parked_on_path(tasks) -> bool:
    """Whether some agent l, arrived at t_c,l < t_c,k, parks within r_max,k + r_max,l
    (d_T stands for r_max) of agent k's straight way s_k -> eta_k.  Theorem (i) needs
    Assumption 3 at t_c,k; a tube parked on the way makes k detour around it, and
    neither the paper nor our feasibility check bounds that detour: the pinned case's
    agent 0 never reached its target, at any t_c, behind agents 3 and 4 parked there."""
    for k, tk in enumerate(tasks):
        s, g = np.asarray(tk["start"], float), np.asarray(tk["target"], float)
        for l, tl in enumerate(tasks):
            if l == k or not tl["t_c"] < tk["t_c"]:
                continue
            p = np.asarray(tl["target"], float)
            u = np.clip(np.dot(p - s, g - s) / max(np.dot(g - s, g - s), 1e-12), 0.0, 1.0)
            if np.linalg.norm(s + u * (g - s) - p) < tk["target_radius"] + tl["target_radius"]:
                return True
    return False


def test_parked_on_path_excludes_the_flaky_case_and_not_a_plain_swap():
    tasks, _ = FLAKY_CASE
    assert parked_on_path(tasks)
    swap = _case([((-4.0, 0.0), (4.0, 0.0), 5.0, 0.5), ((0.0, -4.0), (0.0, 4.0), 5.0, 0.5)])[0]
    assert not parked_on_path(swap)          # one t_c: nobody parks before the other


def test_the_flaky_case_is_infeasible_at_its_drawn_t_c():
    """The pinned case asked agent 3 to cover 4.7 m in 3.26 s among four crossing tubes:
    below the minimum feasible t_c of its bounds, which the property now starts from."""
    tasks, _ = FLAKY_CASE
    result = feasibility(tasks)
    assert not result.feasible and result.t_c_min[3] > tasks[3]["t_c"]
    assert any("agent 3" in reason for reason in result.reasons)


@SLOW
@example(FLAKY_CASE)
@given(tasks_with_obstacles())
def test_random_tasks_tubes_are_safe_and_reach(case):
    """Integrate tubes alone to t_c + 1 s at dt = 0.02 s and check every step:
    disjoint tubes (Thm (iii)), off obstacles (ii), 0 < r <= r_max (iv),
    inside the target ball after t_c (i)."""
    tasks, (obs_pos, obs_rad) = case
    # Robots with |u_i| <= 3; each drawn t_c raised to the shortest feasible one
    # (policies.stt.feasibility): the guarantees are claimed for feasible tasks only.
    # Excluded: an earlier agent parked on a later one's way (parked_on_path).
    tasks = [dict(tk, t_c=max(tk["t_c"], feasibility(tk).t_c_min)) for tk in tasks]
    assume(not parked_on_path(tasks))
    cfg = STTConfig.auto(tasks).resolve(tasks)
    params = cfg.tube_params(tasks)
    starts = np.array([tk["start"] for tk in tasks])
    d_t = np.array([tk["target_radius"] for tk in tasks])
    obstacles = T.Obstacles.shared(obs_pos, obs_rad, params.n)
    system = T.TubeSystem(params, starts, substeps=cfg.substeps)
    dt = 0.02
    steps = int(math.ceil((params.t_c.max() + 1.0) / dt))
    violations = 0
    for _ in range(steps):
        radii = system.radii(obstacles)
        c = system.centres
        assert np.all(radii > 0) and np.all(radii <= params.r_max + 1e-12)
        dist = np.linalg.norm(c[:, None] - c[None], axis=-1)
        np.fill_diagonal(dist, np.inf)
        assert np.all(dist > radii[:, None] + radii[None, :]), "tubes intersect"
        if len(obs_rad):
            surface = np.linalg.norm(c[:, None] - obs_pos[None], axis=-1) - obs_rad[None]
            assert np.all(surface > radii[:, None]), "tube hits an obstacle"
        arrived = system.t >= params.t_c - 1e-12
        miss = np.linalg.norm(c - params.target, axis=1) + radii - d_t
        assert np.all(miss[arrived] <= 1e-9), "tube not inside its target after t_c"
        violations += system.step(dt, obstacles).violations
    assert violations == 0


@settings(max_examples=10, deadline=None)
@given(st.floats(1.0, 6.0), st.floats(1.05, 3.0), st.sampled_from([2, 3]),
       st.integers(0, 10_000))
def test_isolated_agent_follows_closed_form(t_c, h1_tc, dim, seed):
    """c(t) = eta + (s - eta) ((t_c - t)/t_c)^{h1 t_c} (Thm (i)) to 1e-9, then c = eta."""
    rng = np.random.default_rng(seed)
    start, target = rng.normal(size=dim) * 5, rng.normal(size=dim) * 5
    h1 = h1_tc / t_c
    params = _params(target[None], [t_c], [0.5], h1=h1)
    system = T.TubeSystem(params, start[None], substeps=3)
    dt = 0.02
    obstacles = T.Obstacles.empty(1, dim)
    for _ in range(int((t_c + 0.5) / dt)):
        system.step(dt, obstacles)
        t = system.t
        expected = target + (start - target) * (max(t_c - t, 0.0) / t_c) ** (h1 * t_c)
        assert np.allclose(system.centres[0], expected, atol=1e-9, rtol=0)
    assert np.array_equal(system.centres[0], target) or np.allclose(system.centres[0], target,
                                                                     atol=1e-12)


def test_goal_step_lands_on_target_when_crossing_t_c():
    params = _params([[3.0, 0.0]], [1.0], [0.5], h1=0.5)  # h1 t_c < 1 still lands exactly
    c = T.goal_step_exact(np.array([[0.0, 0.0]]), 0.99, 0.05, params)
    assert np.array_equal(c, [[3.0, 0.0]])
    c = T.goal_step_exact(np.array([[1.0, 1.0]]), 1.5, 0.05, params)   # after t_c: frozen
    assert np.array_equal(c, [[1.0, 1.0]])


# --------------------------------------------------------------------------
# social interaction function
# --------------------------------------------------------------------------
@FAST
@given(st.integers(2, 6), st.floats(0.0, 40.0), st.sampled_from([0.0, 0.1, 0.5, 1.0]),
       st.integers(0, 10_000))
def test_shares_sum_to_one(n, t, b, seed):
    rng = np.random.default_rng(seed)
    social = rng.uniform(0.01, 0.99, n)
    t_c = rng.uniform(1.0, 10.0, n)
    phi = T.pairwise_shares(social, t_c, t, np.full(n, b))
    off = ~np.eye(n, dtype=bool)
    assert np.all(np.isfinite(phi))
    assert np.allclose((phi + phi.T)[off], 1.0, atol=1e-15)
    assert np.all((phi >= 0) & (phi <= 1)) and np.all(np.diag(phi) == 0)
    before = t < t_c
    both = before[:, None] & before[None, :] & off
    paper = social[:, None] / (social[:, None] + social[None, :])
    assert np.allclose(phi[both], paper[both], atol=1e-12)   # identical to eq. SIF before t_c


def test_shares_hand_responsibility_to_the_travelling_agent():
    social, t_c, b = np.array([0.3, 0.7]), np.array([2.0, 10.0]), np.full(2, 0.5)
    phi = T.pairwise_shares(social, t_c, 4.0, b)
    assert phi[0, 1] < 1e-6 and phi[1, 0] > 1 - 1e-6
    lit = T.pairwise_shares(social, t_c, 4.0, b, literal=True)
    assert lit[0, 1] < 1e-6 and math.isclose(lit[1, 0], 0.7)        # sums to 0.7 only
    # both decayed with b = 0: 0/0 guarded, split by s
    phi0 = T.pairwise_shares(social, t_c, 20.0, np.zeros(2))
    assert np.allclose(phi0[0, 1], 0.3) and np.allclose(phi0[1, 0], 0.7)


def test_agent_distance_shares_add_up_to_distance():
    """d'_kl + d'_lk = ||c_k - c_l|| when phi_kl + phi_lk = 1 (docs/decisions.md #1)."""
    rng = np.random.default_rng(3)
    n = 6
    centres = rng.uniform(-2, 2, (n, 2))
    params = _params(np.zeros((n, 2)), rng.uniform(1, 5, n), rng.uniform(0.1, 0.9, n),
                     r_min=rng.uniform(0.3, 0.5, n), r_max=rng.uniform(0.6, 0.9, n))
    geom = T.geometry(centres, T.Obstacles.empty(n, 2))
    phi = T.pairwise_shares(params.social, params.t_c, 3.0, params.b)
    d_share = T.agent_distance_shares(geom, params, phi)
    off = ~np.eye(n, dtype=bool)
    assert np.allclose((d_share + d_share.T)[off], geom.agent_dist[off], atol=1e-12)


def test_literal_sif_overlaps_after_arrival_default_never():
    """Agent A sits on its target (t_c = 1 s); B (t_c = 10 s) drives through it.
    With the paper's literal SIF, A's share decays while B's stays s_B/(s_A+s_B)
    < 1, so d'_AB + d'_BA > D and the tubes overlap; the default never does."""
    starts = np.array([[0.0, 0.0], [-5.0, 0.2]])
    targets = np.array([[0.0, 0.0], [5.0, 0.2]])

    def worst_gap(literal):
        params = _params(targets, [1.0, 10.0], [0.5, 0.5], h1=[1.5, 0.15], hhat2=0.05,
                         hhat3=0.05, literal_sif=literal)
        system = T.TubeSystem(params, starts, substeps=2)
        obstacles = T.Obstacles.empty(2, 2)
        worst = np.inf
        for _ in range(int(11.0 / 0.02)):
            r = system.radii(obstacles)
            c = system.centres
            worst = min(worst, np.linalg.norm(c[0] - c[1]) - r.sum())
            system.step(0.02, obstacles)
        return worst

    assert worst_gap(literal=True) < -0.05        # tubes overlap by centimetres
    assert worst_gap(literal=False) > 0.0


# --------------------------------------------------------------------------
# radius (eq. rad_sol, docs/decisions.md #7)
# --------------------------------------------------------------------------
def test_radius_is_r_max_alone_and_drops_at_most_ln2_over_nu():
    params = _params(np.zeros((2, 2)), [5.0, 5.0], [0.5, 0.5])
    far = T.geometry(np.array([[0.0, 0.0], [10.0, 0.0]]), T.Obstacles.empty(2, 2))
    phi = T.pairwise_shares(params.social, params.t_c, 0.0, params.b)
    assert np.allclose(T.tube_radii(far, params, phi), 0.9)
    edge = T.geometry(np.array([[0.0, 0.0], [1.8, 0.0]]), T.Obstacles.empty(2, 2))
    r = T.tube_radii(edge, params, phi)                       # neighbour enters (D = r_max,kl)
    assert np.all(0.9 - r <= math.log(2) / params.nu + 1e-12)
    # an obstacle entering N_o at d'_j = r_max
    obstacles = T.Obstacles.shared([[0.9 + 0.3, 0.0]], [0.3], 1)
    one = _params(np.zeros((1, 2)), [5.0], [0.5])
    r = T.tube_radii(T.geometry(np.zeros((1, 2)), obstacles), one, np.zeros((1, 1)))
    assert 0.0 < 0.9 - r[0] <= math.log(2) / one.nu[0] + 1e-12


def test_radius_below_every_neighbour_distance():
    rng = np.random.default_rng(7)
    n = 5
    centres = rng.uniform(-1.5, 1.5, (n, 2))
    obstacles = T.Obstacles.shared(rng.uniform(-3, 3, (4, 2)), rng.uniform(0.1, 0.3, 4), n)
    params = _params(np.zeros((n, 2)), np.full(n, 5.0), rng.uniform(0.1, 0.9, n),
                     r_min=0.3, r_max=0.6, nu=50 / 0.6)
    geom = T.geometry(centres, obstacles)
    phi = T.pairwise_shares(params.social, params.t_c, 0.0, params.b)
    near_obs, near_agents = T.neighbourhoods(geom, params.r_max)
    r = T.tube_radii(geom, params, phi)
    d_share = T.agent_distance_shares(geom, params, phi)
    surface = geom.obs_dist - geom.obs_radius
    for k in range(n):
        assert r[k] <= params.r_max[k]
        assert np.all(r[k] < surface[k][near_obs[k]])
        assert np.all(r[k] < d_share[k][near_agents[k]])


# --------------------------------------------------------------------------
# tangential directions (docs/decisions.md #4)
# --------------------------------------------------------------------------
vectors3 = st.lists(st.floats(-1e3, 1e3, allow_subnormal=False), min_size=3, max_size=3)


@FAST
@given(st.lists(vectors3, min_size=1, max_size=8), st.floats(0.0, 5.0))
def test_tangential_3d_is_perpendicular_and_same_length(rows, z_only_scale):
    m = np.array(rows + [[0.0, 0.0, z_only_scale], [0.0, 0.0, -1.0], [1e-12, 0.0, 1.0]])
    v = T.tangential(m)
    assert np.allclose(np.einsum("kd,kd->k", m, v), 0.0, atol=1e-9 * (1 + np.abs(m).max()) ** 2)
    assert np.allclose(np.linalg.norm(v, axis=1), np.linalg.norm(m, axis=1), rtol=1e-9, atol=1e-12)
    for row, expect in zip(m, v):
        assert np.allclose(R.tangential_reference(list(row)), expect, atol=1e-9)


def test_tangential_2d_rotates_plus_90_degrees():
    m = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, 4.0]])
    v = T.tangential(m)
    assert np.allclose(v, [[0.0, 1.0], [-2.0, 0.0], [-4.0, 3.0]])
    assert np.allclose((m * v).sum(axis=1), 0)
    # pair terms are opposite: v_kl = -v_lk (consistent roundabout)
    assert np.allclose(T.tangential(-m), -v)


# --------------------------------------------------------------------------
# discrete-time barrier safety (docs/decisions.md #3)
# --------------------------------------------------------------------------
def test_crossed_margin_still_pushes_outward_and_is_reported():
    params = _params(np.array([[5.0, 0.0], [-5.0, 0.0]]), [5.0, 5.0], [0.5, 0.5])
    centres = np.array([[-0.5, 0.0], [0.5, 0.0]])       # D = 1.0 < r_min,kl = 1.2
    geom = T.geometry(centres, T.Obstacles.empty(2, 2))
    phi = T.pairwise_shares(params.social, params.t_c, 0.0, params.b)
    rep = T.repulsion_velocity(geom, params, phi, params.target - centres)
    assert np.all(np.einsum("kd,kd->k", rep, geom.agent_unit[[0, 1], [1, 0]]) > 0)  # outward
    new, report = T.step_tubes(centres, 0.0, 0.02, params, T.Obstacles.empty(2, 2), substeps=2)
    assert report.violations >= 1 and report.min_agent_gap < 0
    assert np.linalg.norm(new[0] - new[1]) >= 1.0 - 1e-12  # never closer


@FAST
@given(st.floats(1e-4, 0.3), st.floats(0.0, np.pi), st.floats(1.0, 1e4), st.integers(0, 999))
def test_one_step_never_closes_more_than_theta_of_a_gap(gap, angle, gain, seed):
    """Stiff gains, long step: every safety gap keeps >= (1 - theta) of itself."""
    rng = np.random.default_rng(seed)
    r_min = 0.6
    direction = np.array([np.cos(angle), np.sin(angle)])
    centres = np.array([[0.0, 0.0], direction * (2 * r_min + gap), rng.uniform(3, 4, 2)])
    obstacles = T.Obstacles.shared([[0.0, -(0.6 + r_min + gap)], [-3.0, 0.0]], [0.6, 0.4], 3)
    targets = -centres + rng.normal(size=(3, 2))
    params = _params(targets, [1.0, 1.0, 1.0], rng.uniform(0.1, 0.9, 3), hhat2=gain,
                     hhat3=gain, h2=gain, h3=gain, h1=3.0)
    geom0 = T.geometry(centres, obstacles)
    obs_gap0, agent_gap0 = T.safety_gaps(geom0, params.r_min)
    new, report = T.step_tubes(centres, 0.9, 0.09, params, obstacles, substeps=1)
    obs_gap1, agent_gap1 = T.safety_gaps(T.geometry(new, obstacles), params.r_min)
    theta = params.gap_fraction
    assert np.all(obs_gap0 > 0) and np.all(agent_gap0 > 0)   # admissible start
    assert np.all(obs_gap1 >= (1 - theta) * obs_gap0 - 1e-12)
    off = ~np.eye(3, dtype=bool)
    assert np.all(agent_gap1[off] >= (1 - theta) * agent_gap0[off] - 1e-12)
    assert report.violations == 0


# --------------------------------------------------------------------------
# the velocity filter (docs/decisions.md #3, #9, #15): what each sub-step guarantees
# --------------------------------------------------------------------------
def _velocities_below_the_caps(rng, params):
    """Random tube velocities at most the speed cap (2 m/s where there is none)."""
    n, dim = params.n, params.dim
    cap = np.where(np.isfinite(params.max_speed), params.max_speed, 2.0)
    v = rng.normal(size=(n, dim))
    return v * (cap * rng.uniform(0.0, 1.0, n) / np.linalg.norm(v, axis=1))[:, None]


def _filter_case(n, dim, slots, literal, hold, moving, crowd, seed):
    """A random crowded case; tubes 0 and 1 meet head-on at a small gap, and tube 2
    (else 0) heads for its first obstacle at a small gap, so that rows bind."""
    rng = np.random.default_rng(seed)
    centres, obstacles, params = random_case(rng, n, dim, slots, literal, hold, crowd=crowd)
    if moving:
        obstacles = with_velocities(obstacles, rng)
    target = params.target.copy()
    u = rng.normal(size=dim)
    u /= np.linalg.norm(u)
    if n >= 2:
        margin = params.r_min[0] + params.r_min[1]
        centres[1] = centres[0] + u * (margin + rng.uniform(1e-4, 0.05))
        target[0], target[1] = centres[0] + 3.0 * u, centres[1] - 3.0 * u
    k = 2 if n >= 3 else 0
    if slots and obstacles.mask[k, 0]:
        side = obstacles.radii[k, 0] + params.r_min[k]
        centres[k] = obstacles.positions[k, 0] + u * (side + rng.uniform(1e-4, 0.05))
        target[k] = centres[k] - 3.0 * u
        if moving:                              # ... and the obstacle heads for the tube
            obstacles.velocities[k, 0] = u * rng.uniform(0.0, 2.0)
    params = dataclasses.replace(params, target=target)
    return rng, centres, obstacles, params, _velocities_below_the_caps(rng, params)


filter_cases = st.tuples(st.integers(1, 7), st.sampled_from([2, 3]), st.integers(0, 3),
                         st.booleans(), st.booleans(), st.booleans(), st.floats(1.5, 4.0),
                         st.integers(0, 100_000))


@settings(FAST, max_examples=60)
@given(filter_cases, st.floats(0.0, 12.0), st.sampled_from([0.005, 0.02]))
def test_filter_sub_step_keeps_the_margins_and_the_caps(case, t, h):
    """One sub-step from a random crowded state (crossed margins, moving obstacles,
    caps of either order or none), checked from its inputs alone (stt_cases.
    filter_shortfalls): unless a tube broke a pair's part (soft), every pair's gap
    keeps 1 - theta (2 - phi_kl - phi_lk) of itself (1 - theta with summing shares);
    unless an obstacle row outgrew the caps (hard), every obstacle gap, at the
    obstacle's predicted position, keeps 1 - theta of the gap to its path, order 1
    moves at most min(r_min/2, v_cap h), order 2 changes its velocity by at most a h;
    with neither, an order-2 tube that senses no obstacle keeps its speed cap."""
    rng, c0, obstacles, params, v0 = _filter_case(*case)
    c1, _, soft, hard, _ = filter_step(c0, v0, t, h, params, obstacles)
    short = filter_shortfalls(c0, v0, c1, t, h, params, obstacles)
    if soft == 0:
        assert short.pairs.max(initial=-np.inf) <= 1e-9
    if hard == 0:
        assert short.obstacles.max(initial=-np.inf) <= 1e-9
        assert short.accel.max(initial=-np.inf) <= 1e-12
        order1 = ~np.isfinite(params.max_accel)
        assert short.speed[order1].max(initial=-np.inf) <= 1e-12
        if soft == 0:
            alone = ~obstacles.mask.any(axis=1)
            assert short.speed[alone].max(initial=-np.inf) <= 1e-12


@settings(FAST, max_examples=40)
@given(filter_cases, st.floats(0.0, 12.0))
def test_filter_step_does_not_depend_on_the_order_of_the_agents(case, t):
    """The first pass gives every tube its own part of each pair (docs/decisions.md
    #3), so relabelling the agents relabels the result (to rounding), over a whole
    env step of 3 sub-steps, when no tube needed a repair or a fallback."""
    rng, c0, obstacles, params, v0 = _filter_case(*case)
    perm = rng.permutation(params.n)
    swapped = dataclasses.replace(params, **{
        f.name: getattr(params, f.name)[perm] for f in dataclasses.fields(params)
        if isinstance(getattr(params, f.name), np.ndarray)})
    vel = obstacles.velocities
    moved = T.Obstacles(obstacles.positions[perm], obstacles.radii[perm], obstacles.mask[perm],
                        None if vel is None else vel[perm])
    a = filter_step(c0, v0, t, 0.02, params, obstacles, substeps=3)
    b = filter_step(c0[perm], v0[perm], t, 0.02, swapped, moved, substeps=3)
    assume(a[2] == a[3] == b[2] == b[3] == 0)
    np.testing.assert_allclose(b[0], a[0][perm], atol=1e-12, rtol=0)
    np.testing.assert_allclose(b[1], a[1][perm], atol=1e-9, rtol=0)
    assert np.array_equal(b[4], a[4][perm])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("beyond", [False, True])
def test_an_obstacle_row_beyond_the_caps_grows_the_ball_to_the_authority_and_no_further(
        dim, beyond):
    """Decision 9: an order-2 tube heading for an obstacle faster than its acceleration
    cap a can brake within the obstacle row's allowance, h sqrt(2 theta a gap) here,
    gets up to the whole authority G a, G = 1 / tube share (hard is counted): when the
    cap's best braking misses the allowance by less than (G - 1) a h^2, G a meets the
    row (and the gap keeps 1 - theta of itself); when it misses by more, the tube
    brakes at exactly G a and the row stays broken (soft is counted too: no point of
    the ball met the hard rows)."""
    from policies.stt.budget import EMERGENCY_GROWTH, TUBE_SHARE

    growth = EMERGENCY_GROWTH[2]
    assert growth == pytest.approx(1.0 / TUBE_SHARE[2]) and growth > 1.0
    excess = 2.0 * growth if beyond else 0.5 * (1.0 + growth)
    a, h, gap, r_o, r_min, theta = 1.5, 0.005, 0.01, 0.3, 0.3, 0.5
    allow = min(theta * gap, h * math.sqrt(2.0 * theta * a * gap))   # pair_allowance
    speed = (allow + excess * a * h * h) / h          # the cap's best braking misses by excess
    e = np.zeros(dim)
    e[0] = 1.0
    params = _params(np.array([[20.0] + [0.0] * (dim - 1)]), [10.0], [0.5], h2=0.1, h3=0.1,
                     r_min=r_min, r_max=r_min + 0.3, max_accel=a, max_speed=10.0,
                     max_avoid_speed=10.0)
    obstacles = T.Obstacles.shared([e * (r_o + r_min + gap)], [r_o], 1)
    c0, v0 = np.zeros((1, dim)), speed * e[None]
    c1, _, soft, hard, capped = filter_step(c0, v0, 0.0, h, params, obstacles)
    short = filter_shortfalls(c0, v0, c1, 0.0, h, params, obstacles)
    braking = float(np.linalg.norm(c1 - c0 - v0 * h)) / (a * h * h)
    approach = float((c1 - c0)[0, 0])                 # toward the obstacle
    assert hard == 1 and capped[0]
    assert 1.0 < braking <= growth + 1e-9
    if not beyond:
        assert soft == 0 and approach <= allow + 1e-12
        assert short.obstacles.max() <= 1e-12
    else:
        assert soft == 1 and approach > allow
        assert braking == pytest.approx(growth, abs=1e-9)
        assert approach == pytest.approx(speed * h - growth * a * h * h, abs=1e-12)


# --------------------------------------------------------------------------
# vectorised vs reference
# --------------------------------------------------------------------------
@FAST
@given(st.integers(1, 5), st.sampled_from([2, 3]), st.integers(0, 4), st.floats(0.0, 12.0),
       st.booleans(), st.integers(0, 100_000))
def test_vectorised_shares_radii_and_repulsion_match_reference(n, dim, slots, t, literal, seed):
    """pairwise_shares, tube_radii and repulsion_velocity against the per-agent loops of
    tubes_reference (the step itself: the filter tests above and test_stt_kernels)."""
    rng = np.random.default_rng(seed)
    # a crowded box so neighbourhoods, near-margin and crossed-margin cases all occur
    centres, obstacles, params = random_case(rng, n, dim, slots, literal=literal)
    phi = T.pairwise_shares(params.social, params.t_c, t, params.b, literal)
    assert np.allclose(phi, R.shares_reference(params.social, params.t_c, t, params.b, literal),
                       atol=1e-12)
    geom = T.geometry(centres, obstacles)
    assert np.allclose(T.tube_radii(geom, params, phi),
                       R.radii_reference(centres, t, params, obstacles), atol=1e-9, rtol=0)
    fast = T.repulsion_velocity(geom, params, T.centre_shares(phi, t, params), params.target - centres)
    slow = R.repulsion_reference(centres, t, params, obstacles)
    assert np.allclose(fast, slow, rtol=1e-9, atol=1e-9)


def test_sub_step_displacement_cap_is_half_r_min_as_documented():
    """docs/decisions.md #3: each sub-step moves a tube by at most r_min / 2, derived here
    from the config's r_min (not from the parameter object), and the cap binds on a tube
    whose goal flow alone would jump far (no speed cap, h1 t_c = 50)."""
    tasks = [dict(start=np.zeros(2), target=np.array([40.0, 0.0]), start_radius=1.0,
                  target_radius=1.0, t_c=2.0, social=0.5, body_radius=0.1, order=1)]
    cfg = STTConfig.auto(tasks)
    cfg.h1 = 25.0
    cfg = cfg.resolve(tasks)
    params = cfg.tube_params(tasks)
    cap = 0.5 * float(cfg.r_min[0])                       # the documented rule
    c = np.zeros((1, 2))
    moved = []
    for i in range(20):
        new, _ = T.step_tubes(c, 0.02 * i, 0.02, params, T.Obstacles.empty(1, 2), substeps=1)
        moved.append(float(np.linalg.norm(new - c)))
        c = new
    assert max(moved) <= cap + 1e-12
    assert max(moved) > 0.99 * cap                        # it binds: the flow wanted more


@pytest.mark.parametrize("order, g_min, f_max, w_max", [(1, 1.0, 0.0, 0.0), (1, 0.5, 0.4, 0.3),
                                                         (2, 1.0, 0.0, 0.0), (2, 0.5, 0.4, 0.3)])
def test_tube_speed_and_acceleration_caps_follow_the_documented_rules(order, g_min, f_max, w_max):
    """docs/decisions.md #9 and #18, derived here from the task (not from the parameter
    object): A = g_min u_max - f_max - w_max; order 1: |c'| <= 0.8 A; order 2:
    |c''| <= 0.75 A and |c'| <= 4 L / t_land (L the travel, t_land = (1 - landing
    reserve) t_c).  A lone tube with a short t_c runs into the caps: they hold at every
    step and they bind (it reaches 95 % of them).  The caps are the filter's ball
    (#15), so for order 2 the acceleration cap is the harder one: a tube handed 3 x
    the speed cap slows down at exactly the acceleration cap, step by step, until it
    is back under the speed cap."""
    u_max, L = 3.0, 12.0
    t_c = 0.8 * L / (0.8 * (g_min * u_max - f_max - w_max)) if order == 1 else 6.0
    tasks = [dict(start=np.zeros(2), target=np.array([L, 0.0]), start_radius=1.0,
                  target_radius=1.0, t_c=t_c, social=0.5, body_radius=0.1, order=order,
                  action_low=-np.full(2, u_max), action_high=np.full(2, u_max), dt=0.02,
                  g_min=g_min, f_max=f_max, w_max=w_max)]
    cfg = STTConfig.auto(tasks).resolve(tasks)
    A = g_min * u_max - f_max - w_max                     # the documented rules
    speed_cap = 0.8 * A if order == 1 else 4.0 * L / ((1.0 - cfg.landing_reserve) * t_c)
    accel_cap = math.inf if order == 1 else 0.75 * A
    params = cfg.tube_params(tasks)
    c, v = np.zeros((1, 2)), np.zeros((1, 2))
    speeds, accels = [], []
    for i in range(int(t_c / 0.02)):
        new, rep = T.step_tubes(c, 0.02 * i, 0.02, params, T.Obstacles.empty(1, 2),
                                substeps=cfg.substeps, velocities=v)
        speeds.append(float(np.linalg.norm(rep.velocities)))
        accels.append(float(np.linalg.norm(rep.velocities - v)) / 0.02)   # >= the per-sub-step one / substeps
        c, v = new, rep.velocities
    assert max(speeds) <= speed_cap * (1 + 1e-9)
    assert max(speeds) >= 0.95 * speed_cap or max(accels) >= 0.95 * accel_cap
    if order == 2:
        # over an env step the velocity changes by at most the cap x dt (the sub-steps add up)
        assert max(accels) <= accel_cap * (1 + 1e-9)
        v = np.array([[3.0 * speed_cap, 0.0]])
        c = np.zeros((1, 2))
        braking_steps = 0
        for i in range(int(2.0 * speed_cap / (accel_cap * 0.02)) + 2):
            c, rep = T.step_tubes(c, 0.02 * i, 0.02, params, T.Obstacles.empty(1, 2),
                                  substeps=cfg.substeps, velocities=v)
            before, after = float(np.linalg.norm(v)), float(np.linalg.norm(rep.velocities))
            v = rep.velocities
            slowest = before - accel_cap * 0.02
            if slowest <= speed_cap:      # back under the cap within this step
                assert slowest - 1e-9 <= after <= speed_cap * (1 + 1e-9)
                break
            assert after == pytest.approx(slowest, abs=1e-9)   # braking at the full cap
            braking_steps += 1
        assert np.linalg.norm(v) <= speed_cap * (1 + 1e-9)
        assert braking_steps == int(2.0 * speed_cap / (accel_cap * 0.02))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(gap=st.floats(1e-4, 5.0), phi=st.floats(0.0, 1.0), a_k=st.floats(0.1, 5.0),
       a_l=st.floats(0.1, 5.0), h=st.floats(1e-3, 0.05))
def test_braking_parts_follow_the_social_shares_and_still_stop_together(gap, phi, a_k, a_l, h):
    """own_allowance (docs/decisions.md #3): each tube's closing speed is one its own cap
    stops within its share b of theta x gap, the shares of the pair add up to one (so
    the two stopping distances add up to at most theta gap), and the more altruistic
    tube (larger phi) never gets the larger share."""
    from policies.stt.kernels import advance as A

    theta = 0.5
    part_k = A.own_allowance(gap, theta, h, a_k, a_l, phi)
    part_l = A.own_allowance(gap, theta, h, a_l, a_k, 1.0 - phi)
    stop = (part_k / h) ** 2 / (2 * a_k) + (part_l / h) ** 2 / (2 * a_l)
    assert stop <= theta * gap * (1 + 1e-9)
    b_k, b_l = A.braking_share(phi), A.braking_share(1.0 - phi)
    assert b_k + b_l == pytest.approx(1.0)
    assert A.BRAKE_SHARE_MIN <= b_k <= 1.0 - A.BRAKE_SHARE_MIN
    if phi > 0.5:
        assert b_k <= b_l
    # equal caps: the altruistic tube's part is at most sqrt(b_k / b_l) of the other's
    # (an even split of the braking, whatever phi, fails this once braking binds)
    even_k = A.own_allowance(gap, theta, h, a_k, a_k, phi)
    even_l = A.own_allowance(gap, theta, h, a_k, a_k, 1.0 - phi)
    if phi > 0.5:
        assert even_k <= even_l * math.sqrt(b_k / b_l) * (1 + 1e-9) + 1e-300
