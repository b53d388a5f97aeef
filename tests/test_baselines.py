"""Baselines (issue 4): each method's own guarantee in isolation, the
infeasible fallbacks, short env episodes in 2D/3D, and collision-free
random_swap runs. Issue 18: the deadlock resolutions and the task-rule
tuning, and the literal mode (``deadlock_resolution=False``) replaying the
pre-issue-18 actions bit for bit."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("daqp")

from policies import make_policy  # noqa: E402
from policies.baselines._common import random_directions, right_hand, task_rng  # noqa: E402
from policies.baselines.orca import (  # noqa: E402
    linear_program2, orca_lines, orca_planes, solve_orca_2d, solve_orca_3d)
from policies.baselines.ra_cbf import responsibility_shares  # noqa: E402
from policies.baselines.sbc import (  # noqa: E402
    centralized_pair_rows, di_rows, si_rows, solve_barrier_qp)
from policies.baselines.wbvc import (  # noqa: E402
    closest_point, wbvc_cell, wbvc_velocity, wbvc_weights)
from stt_env import nav2d_v0, nav3d_v0  # noqa: E402
from stt_apps.evaluation import run_episode  # noqa: E402

BASELINES = [("sbc", {"mode": "centralized"}), ("sbc", {"mode": "decentralized"}),
             ("ra_cbf", {}), ("wbvc", {}), ("orca", {})]
IDS = ["sbc-central", "sbc-decentral", "ra_cbf", "wbvc", "orca"]


def _random_agents(rng, n, d, spread=2.0, min_gap=0.45):
    pts = []
    while len(pts) < n:
        p = rng.uniform(-spread, spread, d)
        if all(np.linalg.norm(p - q) > min_gap for q in pts):
            pts.append(p)
    return np.array(pts)


# --- SBC: the QP output satisfies every barrier row --------------------------
@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("d", [2, 3])
def test_sbc_centralized_output_satisfies_every_barrier_row(order, d):
    rng = np.random.default_rng(10 * order + d)
    solved = 0
    for _ in range(60):
        n = int(rng.integers(2, 7))
        pos = _random_agents(rng, n, d)
        vel = rng.uniform(-1, 1, (n, d)) if order == 2 else np.zeros((n, d))
        rho = np.full(n, 0.15)
        reach = np.full((n, d), 3.0)
        alpha = np.full(n, 1.5)
        gamma = 10.0 if order == 1 else 1.0
        A, b, _ = centralized_pair_rows(pos, vel, rho, reach, order, gamma, 0.1, alpha)
        u_hat = rng.uniform(-3, 3, n * d)
        u, status = solve_barrier_qp(u_hat, A, b, -reach.ravel(), reach.ravel())
        if status != "ok":
            continue
        solved += 1
        # every row, including those pruned as inactive over the box
        A_all, b_all, _ = centralized_pair_rows(pos, vel, rho, reach, order, gamma, 0.1, alpha,
                                                prune_rows=False)
        assert np.all(A_all @ u <= b_all + 1e-6 * (1 + np.abs(b_all)))
        assert np.all(np.abs(u) <= 3.0 + 1e-9)
    assert solved >= 40


def test_sbc_rows_match_the_barrier_derivative():
    """Row a·(u_i − u_j) ≤ b is exactly ḣ ≥ −γh³ (finite differences)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        dp, dv, da = rng.normal(size=(3, 2)) * 2
        D, A, gam, eps = 0.4, 3.0, 1.0, 1e-6
        if np.linalg.norm(dp) <= D + 0.05:
            continue

        def h(p, v):
            dist = np.linalg.norm(p)
            return np.sqrt(2 * A * (dist - D)) + p @ v / dist

        a, b, h0 = di_rows(dp, dv, D, A, gam)
        hdot = (h(dp + eps * dv, dv + eps * da) - h(dp, dv)) / eps
        # ḣ + γh³ ≥ 0  ⇔  a·da ≤ b ; both sides differ by the same affine map
        assert np.isclose(-(hdot + gam * h0 ** 3) * np.linalg.norm(dp), a @ da - b, rtol=1e-4, atol=1e-4)
        a1, b1, h1 = si_rows(dp, D, 10.0)
        assert np.isclose(h1, dp @ dp - D * D) and np.allclose(a1, -2 * dp)


def test_sbc_decentralized_rows_hold_and_halves_add_up():
    env = nav2d_v0.parallel_env(scenario="swap_circle", n_agents=8)
    obs, infos = env.reset(seed=0)
    pol = make_policy("sbc", env, mode="decentralized")
    pol.reset(obs, infos)
    checked = 0
    for _ in range(120):
        acts = pol.act(obs)
        for k, a in enumerate(obs):
            A, b = pol.last_rows[k]
            if A.shape[0]:
                checked += 1
                assert np.all(A @ acts[a].astype(float) <= b + 1e-5 * (1 + np.abs(b)))
        obs, *_ = env.step(acts)
    assert checked > 0
    assert pol.diagnostics()["relaxed"] == 0


# --- RA-CBF: shares ------------------------------------------------------------
def test_ra_cbf_shares_sum_to_one_and_altruists_yield():
    rng = np.random.default_rng(0)
    s_i, s_j = rng.uniform(0.01, 0.99, (2, 1000))
    w_ij, w_ji = responsibility_shares(s_i, s_j), responsibility_shares(s_j, s_i)
    assert np.allclose(w_ij + w_ji, 1.0)
    assert np.all((w_ij >= 0) & (w_ij <= 1))
    assert np.isclose(responsibility_shares(0.5, 0.5), 0.5)
    # the more altruistic agent (larger s) gets the smaller allowance
    assert np.all((w_ij < w_ji) == (s_i > s_j))


def test_ra_cbf_egoist_deviates_less_than_altruist():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, social=[0.1, 0.9], max_cycles=300)
    obs, infos = env.reset(seed=0)
    pol = make_policy("ra_cbf", env)
    nom = make_policy("nominal", env)
    pol.reset(obs, infos)
    nom.reset(obs, infos)
    dev = np.zeros(2)
    while env.agents:
        acts, ref = pol.act(obs), nom.act(obs)
        dev += [np.linalg.norm(acts[a] - ref[a]) for a in ("agent_0", "agent_1")]
        obs, *_ = env.step(acts)
    assert dev[1] > dev[0] > 0.0


# --- WBVC: next position inside the cell ---------------------------------------
def test_wbvc_weights_split_the_buffer():
    rng = np.random.default_rng(1)
    d, r_i, r_j = rng.uniform(0.5, 5, (3, 200))
    g_i, g_j = rng.uniform(0, 1, (2, 200))
    assert np.allclose(wbvc_weights(d, r_i, r_j, g_i, g_j) + wbvc_weights(d, r_j, r_i, g_j, g_i),
                       2 * (r_i + r_j) * d)
    assert np.allclose(wbvc_weights(d, r_i, r_j, 0.4, 0.4), (r_i + r_j) * d)  # plain BVC


@pytest.mark.parametrize("d", [2, 3])
def test_wbvc_next_position_inside_its_cell(d):
    rng = np.random.default_rng(d)
    dt, inside = 0.02, 0
    for trial in range(200):
        pts = _random_agents(rng, int(rng.integers(2, 7)), d, spread=1.5, min_gap=0.5)
        r = 0.2
        rel = pts[1:] - pts[0]
        obs_rel = rng.uniform(-2, 2, (2, d))
        clear = np.full(2, 0.4)
        keep = np.linalg.norm(obs_rel, axis=1) > 0.5
        g_i, g_j = rng.uniform(0, 1), rng.uniform(0, 1, len(rel))
        A, b = wbvc_cell(rel, r, r, g_i, g_j, obs_rel[keep], clear[keep])
        assert np.all(b >= -1e-12)  # the agent's own position is in its cell
        # every other goal lies beyond the nearest neighbour: q* sits on a face close by,
        # where a step longer than ‖q*‖ would leave the cell
        nearest = rel[np.argmin(np.linalg.norm(rel, axis=1))]
        x_star = closest_point(A, b, rng.uniform(-5, 5, d) if trial % 2 else 4.0 * nearest)
        assert x_star is not None
        # fast agents and a gain above 1/dt: only the rule k = min(gain, 1/dt),
        # |u| <= k |q*| keeps the step on the segment [p, q*]
        u = wbvc_velocity(x_star, rng.uniform(0.1, 10.0), [200.0, 5.0][trial % 2], dt)
        inside += bool(np.all(A @ (dt * u) <= b + 1e-7))  # counts only steps that stay in the cell
        # the cells of two neighbours are separated by r_i + r_j along their axis
        e = rel[0]
        Ai, bi = wbvc_cell(rel[:1], r, r, g_i, g_j[:1])
        Aj, bj = wbvc_cell(-rel[:1], r, r, g_j[0], np.array([g_i]))
        xi = closest_point(Ai, bi, e)  # push i towards j as far as its cell allows
        xj = closest_point(Aj, bj, -e)
        gap = (e + xj - xi) @ (e / np.linalg.norm(e))
        assert gap >= 2 * r - 1e-7
    assert inside == 200


def _wbvc_steps_in_cells(n_agents, seed, steps, **kw):
    """Run WBVC and check at every step that each agent's next position is in its cell."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=n_agents, max_cycles=steps)
    obs, infos = env.reset(seed=seed)
    pol = make_policy("wbvc", env, **kw)
    pol.reset(obs, infos)
    dt = env.unwrapped.task_spec("agent_0")["dt"]
    while env.agents:
        acts = pol.act(obs)
        for k, a in enumerate(obs):
            A, b = pol.last_cells[k]
            assert np.all(A @ (dt * acts[a].astype(float)) <= b + 1e-5)
        obs, *_ = env.step(acts)
    return pol


@pytest.mark.parametrize("resolution", [False, True])
def test_wbvc_policy_steps_stay_in_cells(resolution):
    _wbvc_steps_in_cells(5, 1, 200, deadlock_resolution=resolution)


# --- ORCA: velocity satisfies every half-plane ---------------------------------
def _random_orca_problem(rng, d):
    k = int(rng.integers(1, 7))
    rel_pos = rng.uniform(-3, 3, (k, d))
    rel_pos[np.linalg.norm(rel_pos, axis=1) < 0.5] *= 3
    rel_vel = rng.uniform(-2, 2, (k, d))
    R = np.full(k, 0.4)
    alpha = rng.uniform(0.1, 1.0, k)
    v_i = rng.uniform(-1, 1, d)
    return rel_pos, rel_vel, R, np.full(k, 2.0), alpha, v_i


def test_orca_velocity_satisfies_every_half_plane_2d():
    rng = np.random.default_rng(5)
    feasible = 0
    for _ in range(300):
        rel_pos, rel_vel, R, tau, alpha, v_i = _random_orca_problem(rng, 2)
        point, direc = orca_lines(rel_pos, rel_vel, R, tau, alpha, v_i, 0.02)
        lines = [(tuple(p), tuple(q)) for p, q in zip(point, direc)]
        v_pref = tuple(rng.uniform(-2, 2, 2))
        v, ok = solve_orca_2d(lines, v_pref, 2.0)
        assert np.all(np.isfinite(v)) and np.hypot(*v) <= 2.0 + 1e-9
        if not ok:
            continue
        feasible += 1
        v = np.array(v)
        viol = direc[:, 0] * (point[:, 1] - v[1]) - direc[:, 1] * (point[:, 0] - v[0])
        assert np.all(viol <= 1e-7)
        # optimality spot check: no feasible grid point is closer to v_pref
        g = np.stack(np.meshgrid(np.linspace(-2, 2, 81), np.linspace(-2, 2, 81)), -1).reshape(-1, 2)
        g = g[np.hypot(g[:, 0], g[:, 1]) <= 2.0]
        ok_g = np.all(direc[None, :, 0] * (point[None, :, 1] - g[:, None, 1])
                      - direc[None, :, 1] * (point[None, :, 0] - g[:, None, 0]) <= 0, axis=1)
        if ok_g.any():
            best = np.min(np.linalg.norm(g[ok_g] - v_pref, axis=1))
            assert np.linalg.norm(v - v_pref) <= best + 1e-9
    assert feasible >= 100


def test_orca_lines_leave_the_velocity_obstacle():
    """The reciprocal lines with α_ij + α_ji = 1: if both pick velocities on
    their half-planes, the relative velocity is outside VO^τ (no collision within τ)."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        p_j = rng.uniform(-3, 3, 2)
        if np.linalg.norm(p_j) < 0.6:
            continue
        v_i, v_j = rng.uniform(-1.5, 1.5, (2, 2))
        s_i, s_j = rng.uniform(0.1, 0.9, 2)
        a_ij = s_i / (s_i + s_j)
        pi, di = orca_lines(p_j[None], (v_i - v_j)[None], np.array([0.4]), np.array([2.0]),
                            np.array([a_ij]), v_i, 0.02)
        pj, dj = orca_lines(-p_j[None], (v_j - v_i)[None], np.array([0.4]), np.array([2.0]),
                            np.array([1 - a_ij]), v_j, 0.02)
        _, vi_new = linear_program2([(tuple(pi[0]), tuple(di[0]))], 5.0, tuple(v_i))
        _, vj_new = linear_program2([(tuple(pj[0]), tuple(dj[0]))], 5.0, tuple(v_j))
        rel = np.array(vi_new) - np.array(vj_new)
        # no collision within τ: ‖p_j − t·rel‖ ≥ R for t ∈ [0, τ]
        t = np.linspace(0, 2.0, 401)
        dist = np.linalg.norm(p_j[None] - t[:, None] * rel[None], axis=1)
        assert dist.min() >= 0.4 - 1e-3


def test_orca_velocity_satisfies_every_plane_3d():
    rng = np.random.default_rng(6)
    feasible = 0
    for _ in range(200):
        rel_pos, rel_vel, R, tau, alpha, v_i = _random_orca_problem(rng, 3)
        point, normal = orca_planes(rel_pos, rel_vel, R, tau, alpha, v_i, 0.02)
        v, ok = solve_orca_3d(point, normal, rng.uniform(-2, 2, 3), 2.0)
        assert np.all(np.isfinite(v)) and np.all(np.abs(v) <= 2.0 + 1e-6)
        if ok:
            feasible += 1
            assert np.all(np.einsum("ki,ki->k", normal, v - point) >= -1e-6)
    assert feasible >= 80


# --- infeasible problems fall back and are counted -----------------------------
def _trapped_obs(env, obs, agent="agent_0", gap=0.05):
    """agent's observation with four neighbours overlapping it from ±x, ±y."""
    lay = env.unwrapped.obs_layout
    o = obs[agent].copy()
    v = lay.unpack(o)
    rho = 0.15
    dirs = [(1, 0), (-1, 0), (0, 1), (0, -1)]
    v["nbr_tokens"][:] = 0.0
    for k, (x, y) in enumerate(dirs[: lay.n_neighbors]):
        v["nbr_rel_pos"][k] = np.array([x, y]) * (2 * rho - gap)
        v["nbr_social"][k] = 0.5
        v["nbr_mask"][k] = 1.0
    return {**obs, agent: o}


@pytest.mark.parametrize("name,kw,counter", [
    ("sbc", {"mode": "decentralized"}, "relaxed"), ("ra_cbf", {}, "relaxed"),
    ("wbvc", {}, "empty_cell"), ("orca", {}, "lp_fallback")])
def test_infeasible_problem_falls_back_and_counts(name, kw, counter):
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    obs, infos = env.reset(seed=0)
    pol = make_policy(name, env, **kw)
    pol.reset(obs, infos)
    before = pol.diagnostics()[counter]
    acts = pol.act(_trapped_obs(env, obs))
    assert pol.diagnostics()[counter] == before + 1
    for a, u in acts.items():
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 3.0 + 1e-6)


def test_sbc_relaxed_qp_directly():
    A = np.array([[1.0, 0.0], [-1.0, 0.0]])
    b = np.array([-1.0, -1.0])  # u_x ≤ −1 and u_x ≥ 1
    u, status = solve_barrier_qp(np.array([0.5, 0.5]), A, b, -np.ones(2) * 3, np.ones(2) * 3)
    assert status == "relaxed" and np.all(np.isfinite(u))
    assert np.allclose(u, [0.0, 0.5], atol=1e-3)  # the symmetric compromise


# --- short env episodes: actions finite and in bounds ---------------------------
ENV_CASES = [
    (nav2d_v0, dict(scenario="random_swap", n_agents=5)),
    (nav2d_v0, dict(scenario="narrow_passage")),  # static obstacles
    (nav2d_v0, dict(scenario="random_swap", n_agents=5, n_obstacles=2, order=2, disturbance=0.3)),
    (nav3d_v0, dict(scenario="random_swap", n_agents=5, n_obstacles=1, side_range=(9.0, 10.0))),  # order 2
    (nav3d_v0, dict(scenario="swap_cube", order=1)),
]


@pytest.mark.parametrize("name,kw", BASELINES, ids=IDS)
@pytest.mark.parametrize("case", range(len(ENV_CASES)), ids=["2d", "passage", "2d-o2-obst", "3d-obst", "3d-o1"])
def test_short_episode_actions_in_bounds(name, kw, case):
    mod, env_kw = ENV_CASES[case]
    env = mod.parallel_env(max_cycles=40, **env_kw)
    obs, infos = env.reset(seed=2)
    pol = make_policy(name, env, **kw)
    pol.reset(obs, infos)
    while env.agents:
        acts = pol.act(obs)
        assert set(acts) == set(obs)
        for a, u in acts.items():
            spec = env.unwrapped.task_spec(a)
            assert u.shape == (spec["dim"],) and u.dtype == np.float32
            assert np.all(np.isfinite(u))
            assert np.all(u >= spec["action_low"] - 1e-6) and np.all(u <= spec["action_high"] + 1e-6)
        obs, _, _, _, step_infos = env.step(acts)
        assert not any(i["action_clipped"] for i in step_infos.values())
    diag = pol.diagnostics()
    assert diag["steps"] == 40


def test_make_policy_rejects_bad_modes():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    with pytest.raises(ValueError, match="mode"):
        make_policy("sbc", env, mode="both")


# --- random_swap n=5, 2D, nominal dynamics: collision-free on a fixed seed ------
@pytest.mark.parametrize("name,kw", BASELINES, ids=IDS)
def test_random_swap_collision_free(name, kw):
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    res = run_episode(env, make_policy(name, env, **kw), seed=0)
    assert res.summary["collision_free"], res.summary["contact_pairs"]
    assert res.summary["min_clearance_agents"] > 0.0


def test_nominal_collides_on_the_same_seed():
    """The collision-free test above can fail: without avoidance the agents collide."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    res = run_episode(env, make_policy("nominal", env), seed=0)
    assert not res.summary["collision_free"]


@pytest.mark.parametrize("name", ["nominal", "sbc", "orca", "stt"])
def test_policies_read_task_specs_from_the_env_they_were_built_with(name):
    """The specs come from env.unwrapped.task_spec at reset, not from the infos:
    a policy reset with empty infos acts as one reset with the env's infos."""
    import warnings

    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3)
    obs, infos = env.reset(seed=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = make_policy(name, env), make_policy(name, env)
        a.reset(obs, infos)
        b.reset(obs, {agent: {} for agent in obs})
    acts_a, acts_b = a.act(obs), b.act(obs)
    assert any(np.abs(u).max() > 0 for u in acts_a.values())
    for agent in obs:
        np.testing.assert_array_equal(acts_a[agent], acts_b[agent])


def test_task_policy_needs_an_env_that_publishes_task_specs():
    from policies import NominalPolicy

    class NoSpecs:
        obs_layout, possible_agents = None, ["agent_0"]

        @property
        def unwrapped(self):
            return self

    with pytest.raises(TypeError, match="task_spec"):
        NominalPolicy(NoSpecs())


# --- issue 18: deadlock resolution, tuning, literal mode ------------------------
# tests/data/baselines_literal_actions.npz holds the actions of the baselines as they
# were before issue 18 (commit 7fadbc7), recorded with exactly the loop of
# _literal_actions below (seed 2, 200 steps, the three cases of LITERAL_CASES). The
# "2d-o2-obst" entries are literal mode's actions on random_swap's current obstacle
# layout (two obstacles now orbit inside obstacle_ball, starts kept clear of it).
LITERAL_FIXTURE = Path(__file__).parent / "data" / "baselines_literal_actions.npz"
LITERAL_CASES = {
    "2d": (nav2d_v0, dict(scenario="random_swap", n_agents=5)),
    "2d-o2-obst": (nav2d_v0, dict(scenario="random_swap", n_agents=5, n_obstacles=2, order=2,
                                  disturbance=0.3)),
    "3d-obst": (nav3d_v0, dict(scenario="random_swap", n_agents=5, n_obstacles=1, side_range=(9.0, 10.0))),
}


def _pre_feasibility_t_c(mod, env_kw, seed):
    """random_swap's default t_c before defaults were raised to the feasible one
    (docs/feasibility.md): max(5, longest travel / speed 1), the task the fixture saw."""
    probe = mod.parallel_env(**env_kw)
    probe.reset(seed=seed)
    task = probe.unwrapped.task
    return max(5.0, float(np.linalg.norm(task.target - task.start, axis=1).max()))


def _literal_actions(name, kw, case, **extra):
    mod, env_kw = LITERAL_CASES[case]
    env_kw = dict(env_kw, t_c=_pre_feasibility_t_c(mod, env_kw, 2))
    env = mod.parallel_env(max_cycles=200, **env_kw)
    obs, infos = env.reset(seed=2)
    pol = make_policy(name, env, **kw, **extra)
    pol.reset(obs, infos)
    acts = []
    while env.agents:
        a = pol.act(obs)
        acts.append(np.stack([a[k] for k in env.possible_agents]))
        obs, *_ = env.step(a)
    return np.array(acts)


@pytest.mark.parametrize("case", list(LITERAL_CASES))
@pytest.mark.parametrize("name,kw", BASELINES, ids=IDS)
def test_literal_mode_replays_the_pre_issue_18_actions_bit_for_bit(name, kw, case):
    recorded = np.load(LITERAL_FIXTURE)[f"{IDS[BASELINES.index((name, kw))]}/{case}"]
    literal = _literal_actions(name, kw, case, deadlock_resolution=False)
    np.testing.assert_array_equal(literal, recorded)
    # the fixture tells the two modes apart: the default (resolution and tuning) acts otherwise
    assert not np.array_equal(_literal_actions(name, kw, case), recorded)


def test_right_hand_is_a_unit_vector_to_the_right():
    rng = np.random.default_rng(0)
    for d in (2, 3):
        e = rng.normal(size=(200, d))
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        r = right_hand(e)
        assert np.allclose(np.linalg.norm(r, axis=1), 1.0)
        assert np.allclose(np.einsum("ki,ki->k", r, e), 0.0, atol=1e-12)
    assert np.allclose(right_hand(np.array([1.0, 0.0])), [0.0, -1.0])  # heading east: right is south
    assert np.allclose(right_hand(np.array([1.0, 0.0, 0.0])), [0.0, -1.0, 0.0])  # same sense in 3D
    assert np.allclose(right_hand(np.array([0.0, 0.0, 1.0])), [0.0, 1.0, 0.0])  # e_z: e × e_x fallback


def test_task_rng_follows_the_task_not_global_state():
    tasks = {"agent_0": {"start": np.array([1.0, 2.0]), "target": np.array([-1.0, -2.0])}}
    other = {"agent_0": {"start": np.array([1.0, 2.5]), "target": np.array([-1.0, -2.0])}}
    np.random.seed(1)
    a = task_rng(tasks, 3).random(4)
    np.random.seed(2)
    assert np.array_equal(a, task_rng(tasks, 3).random(4))
    assert not np.array_equal(a, task_rng(other, 3).random(4))
    assert not np.array_equal(a, task_rng(tasks, 4).random(4))
    v = random_directions(np.random.default_rng(0), (1000, 3))
    n = np.linalg.norm(v, axis=1)
    assert n.max() <= 1.0 and n.min() >= 0.0 and abs(v.mean(axis=0)).max() < 0.05


def _timed(pol, dist, t, t_c, vmax=3.0):
    views = {"target_offset": np.array([[dist, 0.0]]), "time_to_go": np.array([[t_c - t]])}
    arrays = {"t_c": np.array([t_c]), "vmax": np.array([vmax])}
    return float(np.linalg.norm(pol.timed_velocity(views, arrays)))


def test_tuned_desired_velocity_aims_to_arrive_by_a_fraction_of_t_c():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    obs, infos = env.reset(seed=0)
    pol = make_policy("sbc", env)
    pol.reset(obs, infos)
    k = pol.arrive_fraction
    assert np.isclose(_timed(pol, 6.0, 0.0, 8.0), 6.0 / (k * 8.0))  # on time from the start
    assert np.isclose(_timed(pol, 3.0, 0.5 * k * 8.0, 8.0), 3.0 / (0.5 * k * 8.0))  # on schedule: same speed
    assert np.isclose(_timed(pol, 4.0, 0.5 * k * 8.0, 8.0), 4.0 / (0.5 * k * 8.0))  # held up: faster
    assert np.isclose(_timed(pol, 6.0, 5.5, 8.0), 3.0)  # late: the action bound
    assert np.isclose(_timed(pol, 0.4, 9.0, 8.0), 0.4)  # after t_c: the nominal 1 * dist approach
    assert np.isclose(_timed(pol, 6.0, 0.0, 16.0), 6.0 / (k * 16.0))  # t_c comes from the task


def test_tuned_rules_read_t_c_from_the_task():
    speeds = {}
    for t_c in (8.0, 16.0):
        env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5, t_c=t_c)
        obs, infos = env.reset(seed=0)
        orca = make_policy("orca", env)
        orca.reset(obs, infos)
        _, _, arrays = orca.batch(obs)
        assert np.allclose(orca.time_horizon(arrays), t_c / 2)  # ORCA's rule tau = t_c / 2
        sbc = make_policy("sbc", env)
        sbc.reset(obs, infos)
        speeds[t_c] = np.linalg.norm(sbc.act(obs)["agent_0"])
        literal = make_policy("orca", env, deadlock_resolution=False)
        literal.reset(obs, infos)
        assert np.allclose(literal.time_horizon(arrays), 2.0)
    spec = env.unwrapped.task_spec("agent_0")
    dist = np.linalg.norm(spec["target"] - spec["start"])
    assert np.isclose(speeds[16.0], dist / (0.7 * 16.0), rtol=1e-5)
    assert np.isclose(speeds[8.0], dist / (0.7 * 8.0), rtol=1e-5)


def test_deadlock_resolution_is_reproducible_and_leaves_the_global_rng_alone():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5, max_cycles=150)
    state = np.random.get_state()
    runs = [run_episode(env, make_policy(name, env), seed=seed).positions
            for name in ("orca", "sbc") for seed in (7, 7, 8)]
    after = np.random.get_state()
    assert np.array_equal(state[1], after[1]) and state[2:] == after[2:]  # global RNG untouched
    for i in (0, 3):
        assert np.array_equal(runs[i], runs[i + 1])  # the same seed: the same episode
        assert not np.array_equal(runs[i], runs[i + 2])


@pytest.mark.parametrize("name", ["sbc", "ra_cbf", "orca"])
def test_deadlock_logic_runs_inside_act(name):
    """The perturbation is drawn in ``act`` (so the time per step the comparison
    reports includes it), and not at all in the literal mode."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    obs, infos = env.reset(seed=0)
    for resolution in (True, False):
        pol = make_policy(name, env, deadlock_resolution=resolution)
        pol.reset(obs, infos)
        before = pol.rng.bit_generator.state
        pol.act(obs)
        assert (pol.rng.bit_generator.state != before) == resolution


@pytest.mark.parametrize("name", ["sbc", "ra_cbf", "wbvc", "orca"])
def test_deadlock_resolution_breaks_the_symmetric_deadlock(name):
    """random_swap 2D, n = 10, a held-out seed: the literal method stalls
    collision-free; with its deadlock resolution every agent arrives by t_c."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=10)
    literal = run_episode(env, make_policy(name, env, deadlock_resolution=False), seed=5002).summary
    resolved = run_episode(env, make_policy(name, env), seed=5002).summary
    assert literal["collision_free"] and not literal["success"]
    assert resolved["success"], resolved["reach_time"]


def test_wbvc_right_hand_rule_is_counted_and_keeps_the_cell():
    assert _wbvc_steps_in_cells(10, 5002, 400).diagnostics()["right_hand"] > 0
    assert _wbvc_steps_in_cells(10, 5002, 400, deadlock_resolution=False).diagnostics()["right_hand"] == 0


def test_bad_deadlock_keywords_are_rejected():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    with pytest.raises(TypeError, match="deadlock_resolution"):
        make_policy("sbc", env, deadlock_resolution="yes")
    with pytest.raises(ValueError, match="arrive_fraction"):
        make_policy("orca", env, arrive_fraction=1.5)
    with pytest.raises(ValueError, match="perturbation"):
        make_policy("orca", env, perturbation=-1.0)
    with pytest.raises(ValueError, match="right_hand_gain"):
        make_policy("ra_cbf", env, right_hand_gain=-1.0)
    with pytest.raises(ValueError, match="right_hand_distance"):
        make_policy("wbvc", env, right_hand_distance=0.0)
