"""Documented rules tested directly, not only through golden replays: the STT
neighbour-list rebuild rule on recorded runs, the tube certificate's numbers
against a hand computation, the social shares of each baseline on a constructed
two-agent encounter, and the length scale of the randomized dynamics."""

import math
import warnings

import numpy as np
import pytest

from policies import make_policy
from policies.baselines.orca import orca_lines
from policies.baselines.ra_cbf import responsibility_shares
from policies.baselines.sbc import si_rows
from policies.stt import kernels
from stt_apps.evaluation import tube_certificate
from stt_env import nav2d_v0, nav3d_v0


# --- STT: the neighbour list never misses a true neighbour ----------------------
def _true_pairs(c, r_max):
    """Every ordered pair (k, l), k != l, within eq. neighborhood: ||c_k - c_l|| <= r_max,k + r_max,l."""
    dist = np.linalg.norm(c[:, None] - c[None], axis=-1)
    near = dist <= r_max[:, None] + r_max[None, :]
    np.fill_diagonal(near, False)
    return {(int(k), int(l)) for k, l in zip(*np.nonzero(near))}


@pytest.mark.parametrize("mod, n, seed", [(nav2d_v0, 8, 1), (nav3d_v0, 6, 2),
                                          (nav2d_v0, kernels.GRID_MIN_AGENTS + 2, 0)])
def test_stt_neighbour_list_holds_every_true_neighbour_at_every_step(mod, n, seed):
    """The Verlet rule (kernels.build_neighbour_list / list_still_valid): a list built
    with at least r_max,k + r_max,l + skin stays in use while no centre moved more than skin/2,
    and then holds every pair within r_max,k + r_max,l. Checked against brute force
    after every step of a recorded episode, on the list the next step will use."""
    kw = dict(layout="disc", swap="pairs") if n >= kernels.GRID_MIN_AGENTS else {}
    env = mod.parallel_env(scenario="random_swap", n_agents=n, **kw)
    obs, infos = env.reset(seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = make_policy("stt", env)
        policy.reset(obs, infos)
    r_max = np.asarray(policy.config.r_max, float) * np.ones(n)
    skin = float(policy._k_fpar[kernels.F_SKIN])
    assert skin == pytest.approx(0.5 * r_max.max())
    used = rebuilt = checked_pairs = 0
    for _ in range(250):
        if not env.agents:
            break
        obs, *_ = env.step(policy.act(obs))
        centres = policy._k_centres            # advanced to the next observation's time
        ref = policy._region(kernels.W_REF, n, 3)
        ptr = policy._iregion(kernels.I_PTR)
        listed = {(k, int(l)) for k in range(n) for l in policy._k_idx[ptr[k]:ptr[k + 1]]}
        true = _true_pairs(centres[:, :env.unwrapped.dim], r_max)
        if kernels.list_still_valid(centres, ref, skin, policy._k_built):
            used += 1
            assert true <= listed, f"missing true neighbours {sorted(true - listed)[:5]}"
            checked_pairs += len(true)
            # and the list holds the rule's pairs, those within r_max,k + r_max,l + skin of
            # ref (more where the tubes' speeds need a longer reach, docs/decisions.md #16)
            dist = np.linalg.norm(ref[:, None] - ref[None], axis=-1)
            rule = {(int(k), int(l)) for k, l in zip(*np.nonzero(dist <= r_max[:, None] + r_max + skin))
                    if k != l}
            assert rule <= listed
        else:
            rebuilt += 1
    assert used > 50 and rebuilt >= 1 and checked_pairs > 0, (used, rebuilt, checked_pairs)
    assert policy._k_fpar[kernels.F_USE_GRID] == float(n >= kernels.GRID_MIN_AGENTS)


# --- the certificate's numbers ---------------------------------------------------
def test_tube_certificate_reports_the_numbers_of_a_hand_computation():
    """Two tubes, one obstacle, three instants; every reported number by hand."""
    times = np.array([0.0, 1.0, 2.0, 3.0])
    centres = np.array([[[0.0, 0.0], [3.0, 0.0]],
                        [[0.5, 0.0], [2.5, 0.0]],
                        [[1.0, 0.0], [2.2, 0.0]]])
    radii = np.array([[0.5, 0.6], [0.4, 0.5], [0.3, 0.4]])
    positions = np.array([[[0.1, 0.0], [3.0, 0.2]],
                          [[0.5, 0.35], [2.5, 0.0]],
                          [[1.0, 0.0], [2.2, -0.1]],
                          [[1.0, 0.0], [2.2, 0.0]]])
    body = np.array([0.05, 0.1])
    obstacle_pos = np.tile(np.array([[[1.0, 1.2]]]), (4, 1, 1))
    obstacle_radius = np.array([0.5])
    target = np.array([[1.0, 0.0], [2.0, 0.0]])
    target_radius = np.array([0.35, 0.7])
    t_c = np.array([2.0, 1.0])
    cert = tube_certificate(times, positions, obstacle_pos, obstacle_radius, body, target,
                            target_radius, t_c, centres, radii)
    # (i) from t_c on: agent 0 at t = 2: 0.35 - (0 + 0.3) = 0.05; agent 1 at t = 1:
    # 0.7 - (0.5 + 0.5) = -0.3, at t = 2: 0.7 - (0.2 + 0.4) = 0.1
    assert cert["min_reach_margin"] == pytest.approx(-0.3)
    # (ii) tube 0 to the obstacle: t=0: 1.2^2+1 -> sqrt(2.44) - 0.5 - 0.5; t=1: sqrt(0.25+1.44) - 0.9;
    # t=2: 1.2 - 0.8 = 0.4; tube 1: t=2: sqrt(1.44+1.44) - 0.9 = 0.797
    assert cert["min_tube_obstacle_gap"] == pytest.approx(min(math.sqrt(2.44) - 1.0,
                                                              math.sqrt(1.69) - 0.9, 0.4))
    # (iii) 3 - 1.1 = 1.9, 2 - 0.9 = 1.1, 1.2 - 0.7 = 0.5
    assert cert["min_tube_gap"] == pytest.approx(0.5)
    assert cert["min_radius"] == pytest.approx(0.3)
    # Theorem 2: errors 0.1/0.5, 0.2/0.6, 0.35/0.4, 0, 0, 0.1/0.4
    assert cert["max_normalised_error"] == pytest.approx(0.875)
    # body margins: r - err - rho: 0.35, 0.3, 0.4-0.35-0.05 = 0.0, 0.4, 0.25, 0.4-0.1-0.1 = 0.2
    assert cert["min_body_margin"] == pytest.approx(0.0, abs=1e-12)
    assert cert["steps_output_outside"] == 0
    assert cert["failed"] == ["reach_stay"] and not cert["holds"], cert
    # a tube pair farther apart than 3 largest radii is not searched: its gap is inf
    far = tube_certificate(times, positions, obstacle_pos[:, :0], obstacle_radius[:0], body, target,
                           np.array([9.0, 9.0]), t_c, centres * [[[1.0, 1.0], [10.0, 1.0]]], radii)
    assert far["min_tube_gap"] == math.inf and far["min_tube_obstacle_gap"] == math.inf
    assert far["tubes_disjoint"] and far["avoid_obstacles"]
    # an output outside its tube is counted once per step
    positions[1, 0] = [0.5, 0.45]
    out = tube_certificate(times, positions, obstacle_pos, obstacle_radius, body, target,
                           target_radius, t_c, centres, radii)
    assert out["steps_output_outside"] == 1 and out["max_normalised_error"] == pytest.approx(1.125)


# --- the social shares of each baseline, measured ----------------------------------
S0, S1 = 0.2, 0.7


def _encounter(name, **kw):
    """A baseline on a two-agent env, then its step on a constructed head-on encounter:
    agent_0 at (-0.3, 0) moving +x, agent_1 at (0.3, 0) moving -x, social 0.2 and 0.7."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, social=[S0, S1])
    obs, infos = env.reset(seed=0)
    policy = make_policy(name, env, **kw)
    policy.reset(obs, infos)
    layout = env.unwrapped.obs_layout
    pos, vel = np.array([[-0.3, 0.0], [0.3, 0.0]]), np.array([[0.4, 0.0], [-0.4, 0.0]])
    social = np.array([S0, S1])
    built = {}
    for k, a in enumerate(env.possible_agents):
        o = np.zeros(layout.size, np.float32)
        v = layout.unpack(o)
        v["pos"][:], v["vel"][:] = pos[k], vel[k]
        v["target_offset"][:] = [3.0 * (1 - 2 * k), 0.0]
        v["time_to_go"][:] = 5.0
        v["social"][:] = social[k]
        v["nbr_rel_pos"][0], v["nbr_rel_vel"][0] = pos[1 - k] - pos[k], vel[1 - k] - vel[k]
        v["nbr_social"][0], v["nbr_mask"][0] = social[1 - k], 1.0
        built[a] = o
    policy.act(built)
    as_observed = lambda x: x.astype(np.float32).astype(float)   # noqa: E731 - float32 observations
    return policy, as_observed(pos), as_observed(vel)


def test_ra_cbf_shares_are_cos_squared_of_the_social_ratio_and_sum_to_the_pair_budget():
    policy, pos, _ = _encounter("ra_cbf")
    rho = float(policy.tasks["agent_0"]["body_radius"])
    D = 2 * rho + policy.margin
    _, b_full, _ = si_rows(pos[0] - pos[1], np.array(D), policy.gamma)
    shares = [policy.last_rows[k][1][0] / b_full for k in range(2)]
    s = np.float32([S0, S1]).astype(float)
    assert shares[0] == pytest.approx(math.cos(0.5 * math.pi * s[0] / (s[0] + s[1])) ** 2, rel=1e-9)
    assert shares[1] == pytest.approx(math.cos(0.5 * math.pi * s[1] / (s[0] + s[1])) ** 2, rel=1e-9)
    assert shares[0] + shares[1] == pytest.approx(1.0, rel=1e-9)
    assert shares[0] > shares[1]          # the egoist (small s) keeps more of the budget
    assert responsibility_shares(s[0], s[1]) == pytest.approx(shares[0], rel=1e-12)


def test_sbc_gives_the_whole_pair_row_centrally_and_half_to_each_agent_decentralized():
    policy, pos, _ = _encounter("sbc")
    A, b = policy.last_qp
    rho = float(policy.tasks["agent_0"]["body_radius"])
    a_full, b_full, _ = si_rows(pos[0] - pos[1], np.array(2 * rho + policy.margin), policy.gamma)
    assert b[0] == pytest.approx(float(b_full), rel=1e-9)
    np.testing.assert_allclose(A[0], np.concatenate([a_full, -a_full]), rtol=1e-6)
    dec, _, _ = _encounter("sbc", mode="decentralized")
    for k in range(2):
        assert dec.last_rows[k][1][0] == pytest.approx(0.5 * float(b_full), rel=1e-9)


def test_orca_takes_the_share_alpha_of_the_avoidance_by_its_social_index():
    policy, pos, vel = _encounter("orca")
    r = float(policy.tasks["agent_0"]["body_radius"]) + 0.5 * policy.margin
    tau = float(policy.time_horizon({"t_c": np.array([policy.tasks["agent_0"]["t_c"]])})[0])
    s = np.float32([S0, S1]).astype(float)
    alpha = []
    for k in range(2):
        j = 1 - k
        # the whole avoidance u (alpha = 1) of the documented construction, then the share taken
        full, _ = orca_lines(pos[j] - pos[k], vel[k] - vel[j], 2 * r, tau, 1.0, vel[k], policy.dt)
        u = full - vel[k]
        point, _ = policy.last_constraints[k]
        alpha.append(float(np.dot(point[0] - vel[k], u) / np.dot(u, u)))
    assert alpha[0] == pytest.approx(s[0] / (s[0] + s[1]), rel=1e-6)
    assert alpha[1] == pytest.approx(s[1] / (s[0] + s[1]), rel=1e-6)
    assert alpha[0] + alpha[1] == pytest.approx(1.0, rel=1e-6)   # reciprocity kept


def test_wbvc_weights_follow_gamma_one_minus_s_and_share_one_slab():
    policy, pos, _ = _encounter("wbvc")
    r = float(policy.tasks["agent_0"]["body_radius"]) + 0.5 * policy.margin
    R, d = 2 * r, float(np.linalg.norm(pos[1] - pos[0]))
    s = np.float32([S0, S1]).astype(float)
    w = []
    for k in range(2):
        A, b = policy.last_cells[k]
        np.testing.assert_allclose(A[0], 2 * (pos[1 - k] - pos[k]), rtol=1e-6)
        w.append(d * d - float(b[0]))          # 2 e^T x <= ||e||^2 - w
    for k in range(2):
        dg = (1 - s[k]) - (1 - s[1 - k])       # gamma = 1 - s: egoism
        assert w[k] == pytest.approx((1 + 0.5 * dg) * R * d - 0.5 * dg * d * d, rel=1e-5)
    assert w[0] + w[1] == pytest.approx(2 * R * d, rel=1e-5)   # one slab of width r_i + r_j
    # the egoist (agent 0, gamma 0.8) claims the larger part of the space between them
    reach = [(d * d - w[k]) / (2 * d) for k in range(2)]
    assert reach[0] > reach[1]


# --- the length scale of the randomized dynamics -------------------------------------
@pytest.mark.parametrize("mod, kw", [(nav2d_v0, dict(scenario="swap_circle", n_agents=4,
                                                     circle_radius=7.0)),
                                     (nav3d_v0, dict(scenario="random_swap", n_agents=5))])
def test_randomized_dynamics_use_the_largest_extent_of_the_layout_as_length_scale(mod, kw):
    env = mod.parallel_env(dynamics="randomized", **kw)
    env.reset(seed=4)
    task, dyn = env.unwrapped.task, env.unwrapped.dynamics
    extent = np.vstack([task.start, task.target])
    L = float((extent.max(axis=0) - extent.min(axis=0)).max())
    if kw["scenario"] == "swap_circle":
        assert L == pytest.approx(14.0)        # the circle's diameter
    assert dyn.scale == pytest.approx(1.0 / L, rel=1e-12)
    # f and g see x / L: the drift at x equals the unit-scale dynamics' at x / L
    x = np.random.default_rng(0).normal(scale=L, size=(task.n_agents, dyn.dim * dyn.order))
    f, g = dyn.f_g(x)
    dyn.scale = 1.0
    f1, g1 = dyn.f_g(x / L)
    np.testing.assert_allclose(f, f1, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(g, g1, rtol=1e-12, atol=1e-15)
