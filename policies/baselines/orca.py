"""ORCA – optimal reciprocal collision avoidance (van den Berg, Guy, Lin,
Manocha, "Reciprocal n-Body Collision Avoidance", ISRR 2009 / STAR 70, 2011),
with a social reciprocity split.

Card
----
**Assumes single-integrator (holonomic velocity-controlled) agents**: the
new velocity is applied at once. Order-2 agents track the ORCA velocity
with ``a = k_v (v_new − v)``, clipped to the acceleration box (the ORCA
guarantee then no longer holds exactly).

For agent i and each sensed neighbour j (relative position
``p = p_j − p_i``, relative velocity ``v = v_i − v_j``, combined radius
``R = r_i + r_j``, time horizon ``τ``): ``VO^τ_ij`` is the truncated cone
of relative velocities that collide within ``τ``; ``u`` is the smallest
change of the relative velocity that leaves it, ``n`` the outward normal
at ``v + u`` (paper §4, cut-off circle vs. legs; when already overlapping,
the cut-off circle of horizon ``dt``). The ORCA half-plane is::

    ORCA^τ_ij = { v' : (v' − (v_i + α_ij u)) · n ≥ 0 },   α_ij = s_i / (s_i + s_j)

instead of the paper's ``½``: the more altruistic agent (larger ``s``)
takes the larger part of the avoidance; ``α_ij + α_ji = 1`` keeps the
reciprocity argument. **Obstacles** are moving agents (observed velocity)
that take no responsibility: ``α = 1`` for the agent, horizon
``obstacle_time_horizon``.

New velocity (2D): ``v_i' = argmin_{v ∈ ∩ ORCA, ‖v‖ ≤ v_max} ‖v − v_pref‖``
by the paper's randomized-free incremental 2D linear program (one
constraint at a time, 1D LP on the new line); if the half-planes have no
common point with the speed disc, the paper's fallback 3D LP minimizes the
largest violation ``max_j d_j(v)`` (counted "lp_fallback"). ``v_pref`` is
the desired velocity of the task rule (Tuning below; literal: the
NominalPolicy velocity). ``v_max``: the order-1 action bound (the disc
lies inside the action box); for order 2 ``v_max=`` (default: the action
bound's number).

3D: the same planes (RVO2-3D construction: cut-off sphere or cone), solved
as a QP with DAQP over the velocity *box* instead of the speed ball (a
documented deviation from the paper's incremental 3D LP), with the
"minimize the largest violation" fallback solved as an LP-like QP (tiny
regularization); counted the same way.

Information used: own state, neighbours' relative position/velocity and
social index, obstacles' relative position/velocity/radius from the
observation; ``r = ρ + margin/2`` with **a neighbour assumed to have the
agent's own body radius** (not observed).

Parameters: ``time_horizon`` τ (2 s), ``obstacle_time_horizon`` (1 s),
``margin`` (0.1 m), ``k_v`` (4 1/s), ``v_max``.

This is a fresh Python implementation of the paper's algorithm (the C++
RVO2 library hard-codes ``α = ½``).

Deadlock resolution (``deadlock_resolution=True``, the default)
---------------------------------------------------------------
The RVO2 library's own remedy (``examples/Blocks.cc``,
``setPreferredVelocities``: "Perturb a little to avoid deadlocks due to
perfect symmetry"; RVO2's ``Circle.cc``, the antipodal circle, has none):
at every step ``v_pref ← v_pref + perturbation · v_max · ξ``, ``ξ`` a
random direction times a length uniform in [0, 1] (RVO2: a length
uniform in [0, 1e-4] on unit preferred speeds), ``perturbation = 1e-4``,
drawn from a stream seeded by the task (no global RNG).
``deadlock_resolution=False`` is the literal method, bit for bit.

Tuning (``tuned``, default: the value of ``deadlock_resolution``)
------------------------------------------------------------------
The preferred velocity arrives by ``0.7 t_c`` (``t_c`` from the task; the
shared rule of :class:`~policies.baselines._common.BaselinePolicy`), and
the time horizon is ``τ = t_c / 2`` (:meth:`ORCAPolicy.time_horizon`;
``time_horizon=`` overrides; literal: 2 s). Why: with ``τ = 2 s`` the swap
packs into a jam at the centre that RVO2's tiny perturbation does not
loosen (n = 10, seeds 5000–5019: 45 % strict success; perturbation 0.01:
50 %, 0.03: 90 %), while every ``τ`` from 3 to 9 s gave 100 % (robots give
way before the crowd forms); ``t_c / 2`` lies in that range and grows with
the task. Chosen on seeds 5000–5019.

Figures (random_swap nominal, strict success at n = 5 / 10, all runs
collision-free in 2D): comparison seeds 1000–1024, 2D: 100 % / 100 % (literal:
100 % / 12 %); held-out seeds 6000–6024, 2D: 100 % / 96 %; 3D, seeds 6000–6009:
100 % / 100 % (at the feasible 3D t_c of docs/feasibility.md). Commands and the full tables: ``docs/results/baselines.md``.
"""

from __future__ import annotations

import math

import numpy as np

from ._common import EXIT_OPTIMAL, INF, BaselinePolicy, scale_into_box, solve_qp

RVO_EPS = 1e-5


def _det(ax, ay, bx, by):
    return ax * by - ay * bx


# --- half-planes (vectorized over agents and tokens) -------------------------
def orca_lines(rel_pos, rel_vel, R, tau, alpha, v_i, dt):
    """ORCA lines in 2D: ``(point, direction)`` arrays (..., 2).

    ``rel_pos = p_j − p_i``, ``rel_vel = v_i − v_j`` (..., 2), ``R``, ``tau``,
    ``alpha`` (...), ``v_i`` broadcastable to (..., 2). The permitted side is
    the left of ``direction``: ``det(direction, point − v) ≤ 0``."""
    P, V = np.asarray(rel_pos, float), np.asarray(rel_vel, float)
    px, py, vx, vy = P[..., 0], P[..., 1], V[..., 0], V[..., 1]
    dist_sq = px * px + py * py
    R2 = R * R
    inv_tau = 1.0 / tau
    wx, wy = vx - inv_tau * px, vy - inv_tau * py
    w_len_sq = wx * wx + wy * wy
    dot1 = wx * px + wy * py
    cutoff = (dot1 < 0.0) & (dot1 * dot1 > R2 * w_len_sq)
    w_len = np.sqrt(np.maximum(w_len_sq, 1e-300))
    ux_w, uy_w = wx / w_len, wy / w_len
    # cut-off circle
    dcx, dcy = uy_w, -ux_w
    ucx, ucy = (R * inv_tau - w_len) * ux_w, (R * inv_tau - w_len) * uy_w
    # legs (they exist only outside the combined radius; inside, the values are unused
    # and a unit denominator keeps them finite)
    outside = dist_sq > R2
    leg = np.sqrt(np.maximum(dist_sq - R2, 0.0))
    ds = np.where(outside, dist_sq, 1.0)
    left = _det(px, py, wx, wy) > 0.0
    dlx = np.where(left, (px * leg - py * R) / ds, -(px * leg + py * R) / ds)
    dly = np.where(left, (px * R + py * leg) / ds, -(-px * R + py * leg) / ds)
    dot2 = vx * dlx + vy * dly
    ulx, uly = dot2 * dlx - vx, dot2 * dly - vy
    # already overlapping: cut-off circle of horizon dt
    w2x, w2y = vx - px / dt, vy - py / dt
    w2_len = np.sqrt(np.maximum(w2x * w2x + w2y * w2y, 1e-300))
    u2x_w, u2y_w = w2x / w2_len, w2y / w2_len
    dkx, dky = u2y_w, -u2x_w
    ukx, uky = (R / dt - w2_len) * u2x_w, (R / dt - w2_len) * u2y_w
    overlap = dist_sq <= R2
    dx = np.where(overlap, dkx, np.where(cutoff, dcx, dlx))
    dy = np.where(overlap, dky, np.where(cutoff, dcy, dly))
    ux = np.where(overlap, ukx, np.where(cutoff, ucx, ulx))
    uy = np.where(overlap, uky, np.where(cutoff, ucy, uly))
    v_i = np.broadcast_to(np.asarray(v_i, float), P.shape)
    point = np.stack([v_i[..., 0] + alpha * ux, v_i[..., 1] + alpha * uy], axis=-1)
    return point, np.stack([dx, dy], axis=-1)


def orca_planes(rel_pos, rel_vel, R, tau, alpha, v_i, dt):
    """ORCA planes in 3D (RVO2-3D construction): ``(point, normal)`` (..., 3);
    permitted: ``(v − point)·normal ≥ 0``."""
    P, V = np.asarray(rel_pos, float), np.asarray(rel_vel, float)
    dist_sq = np.einsum("...i,...i->...", P, P)
    R2 = R * R
    inv_tau = 1.0 / tau
    w = V - inv_tau[..., None] * P if np.ndim(inv_tau) else V - inv_tau * P
    w_len_sq = np.einsum("...i,...i->...", w, w)
    dot1 = np.einsum("...i,...i->...", w, P)
    cutoff = (dot1 < 0.0) & (dot1 * dot1 > R2 * w_len_sq)
    w_len = np.sqrt(np.maximum(w_len_sq, 1e-300))
    n_c = w / w_len[..., None]
    u_c = ((R * inv_tau - w_len))[..., None] * n_c
    # cone: project on the cone's side. It exists only outside the combined radius
    # (inside, the overlap branch below is used); there the gap dist_sq - R^2 is
    # floored relative to dist_sq so that a tangent pair cannot overflow c, and
    # inside a unit gap keeps the unused values finite.
    outside = dist_sq > R2
    a = np.where(outside, dist_sq, 1.0)
    b = np.einsum("...i,...i->...", P, V)
    cr = np.cross(P, V)
    gap = np.where(outside, np.maximum(dist_sq - R2, 1e-12 * dist_sq), 1.0)
    c = np.einsum("...i,...i->...", V, V) - np.einsum("...i,...i->...", cr, cr) / gap
    t = (b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / a
    w3 = V - t[..., None] * P
    w3_len = np.sqrt(np.maximum(np.einsum("...i,...i->...", w3, w3), 1e-300))
    n_l = w3 / w3_len[..., None]
    u_l = (R * t - w3_len)[..., None] * n_l
    # overlapping
    w2 = V - P / dt
    w2_len = np.sqrt(np.maximum(np.einsum("...i,...i->...", w2, w2), 1e-300))
    n_k = w2 / w2_len[..., None]
    u_k = (R / dt - w2_len)[..., None] * n_k
    overlap = (dist_sq <= R2)[..., None]
    cut = cutoff[..., None]
    normal = np.where(overlap, n_k, np.where(cut, n_c, n_l))
    u = np.where(overlap, u_k, np.where(cut, u_c, u_l))
    point = np.broadcast_to(np.asarray(v_i, float), P.shape) + np.asarray(alpha)[..., None] * u
    return point, normal


# --- the paper's incremental 2D LP (pure Python floats, tiny problems) --------
def _lp1(lines, no, radius, opt, direction_opt):
    (px, py), (dx, dy) = lines[no]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return None
    sq = math.sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for i in range(no):
        (qx, qy), (ex, ey) = lines[i]
        den = _det(dx, dy, ex, ey)
        num = _det(ex, ey, px - qx, py - qy)
        if abs(den) <= RVO_EPS:
            if num < 0.0:
                return None
            continue
        t = num / den
        if den >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if opt[0] * dx + opt[1] * dy > 0.0 else t_left
    else:
        t = dx * (opt[0] - px) + dy * (opt[1] - py)
        t = min(max(t, t_left), t_right)
    return (px + t * dx, py + t * dy)


def linear_program2(lines, radius, opt, direction_opt=False):
    """Incremental 2D LP: returns ``(fail_index, v)``; ``fail_index == len(lines)``
    means every line holds (``v`` optimal within the disc of ``radius``)."""
    ox, oy = opt
    if direction_opt:
        res = (ox * radius, oy * radius)
    elif ox * ox + oy * oy > radius * radius:
        n = math.hypot(ox, oy)
        res = (ox / n * radius, oy / n * radius)
    else:
        res = (ox, oy)
    for i, ((px, py), (dx, dy)) in enumerate(lines):
        if _det(dx, dy, px - res[0], py - res[1]) > 0.0:
            new = _lp1(lines, i, radius, opt, direction_opt)
            if new is None:
                return i, res
            res = new
    return len(lines), res


def linear_program3(lines, begin, radius, res):
    """The paper's fallback: minimize the largest violation, starting at ``begin``."""
    distance = 0.0
    for i in range(begin, len(lines)):
        (px, py), (dx, dy) = lines[i]
        if _det(dx, dy, px - res[0], py - res[1]) > distance:
            proj = []
            for j in range(i):
                (qx, qy), (ex, ey) = lines[j]
                det = _det(dx, dy, ex, ey)
                if abs(det) <= RVO_EPS:
                    if dx * ex + dy * ey > 0.0:
                        continue  # same direction: line j is implied
                    pt = (0.5 * (px + qx), 0.5 * (py + qy))
                else:
                    s = _det(ex, ey, px - qx, py - qy) / det
                    pt = (px + s * dx, py + s * dy)
                nx, ny = ex - dx, ey - dy
                nn = math.hypot(nx, ny)
                proj.append((pt, (nx / nn, ny / nn)))
            fail, new = linear_program2(proj, radius, (-dy, dx), True)
            if fail >= len(proj):
                res = new
            distance = _det(dx, dy, px - res[0], py - res[1])
    return res


def solve_orca_2d(lines, v_pref, v_max):
    """``(v, feasible)``: LP2, and LP3 from the failing line if infeasible."""
    fail, v = linear_program2(lines, v_max, v_pref)
    if fail < len(lines):
        return linear_program3(lines, fail, v_max, v), False
    return v, True


def solve_orca_3d(points, normals, v_pref, v_max):
    """3D: QP ``min ‖v − v_pref‖²`` s.t. ``nᵀv ≥ nᵀpoint``, ``|v_c| ≤ v_max``;
    infeasible → minimize the largest violation ``t`` (``nᵀ(v − point) + t ≥ 0``)."""
    d = v_pref.shape[0]
    lo, hi = np.full(d, -v_max), np.full(d, v_max)
    v_pref = np.clip(v_pref, lo, hi)
    if len(points) == 0:
        return v_pref, True
    A = -normals
    b = -np.einsum("ki,ki->k", normals, points)
    x, flag = solve_qp(2.0 * np.eye(d), -2.0 * v_pref, A, b, np.full(b.shape, -INF), lo, hi)
    if flag in EXIT_OPTIMAL:
        return x, True
    eps = 1e-4
    H = np.diag([eps] * d + [eps])
    f = np.append(-eps * v_pref, 1.0)
    As = np.hstack([A, -np.ones((A.shape[0], 1))])
    x, flag = solve_qp(H, f, As, b, np.full(b.shape, -INF), np.append(lo, 0.0), np.append(hi, INF))
    return (x[:d] if flag in EXIT_OPTIMAL else np.zeros(d)), False


class ORCAPolicy(BaselinePolicy):
    """ORCA with social reciprocity ``α_ij = s_i/(s_i+s_j)`` (see the card)."""

    name = "orca"

    @staticmethod
    def yield_share_rule(s_k, s_l):
        """k's share of the pair's velocity change: alpha_kl = s_k / (s_k + s_l)."""
        s_k, s_l = np.asarray(s_k, float), np.asarray(s_l, float)
        return s_k / (s_k + s_l)
    COUNTERS = ("steps", "lp_solves", "lp_fallback")

    def __init__(self, env, time_horizon: float | None = None, obstacle_time_horizon: float = 1.0,
                 margin: float = 0.1, v_max: float | None = None, perturbation: float = 1e-4, **kw):
        super().__init__(env, margin=margin, **kw)
        if (time_horizon is not None and time_horizon <= 0) or obstacle_time_horizon <= 0:
            raise ValueError("time horizons must be > 0")
        if perturbation < 0:
            raise ValueError(f"perturbation must be >= 0, got {perturbation}")
        self.perturbation = float(perturbation)
        self.tau_user = None if time_horizon is None else float(time_horizon)
        self.tau_obs = float(obstacle_time_horizon)
        self.v_max = v_max
        self.last_constraints: list | None = None  # per agent (point, direction|normal)

    def time_horizon(self, arrays) -> np.ndarray:
        """τ per agent (B,): ``time_horizon`` if given, else the task rule
        ``τ = t_c / 2`` (tuned) or the literal 2 s."""
        if self.tau_user is not None:
            return np.full(arrays["t_c"].shape, self.tau_user)
        return 0.5 * arrays["t_c"] if self.tuned else np.full(arrays["t_c"].shape, 2.0)

    def resolve_velocity(self, v, views, arrays):
        """RVO2's deadlock perturbation of the preferred velocity (see the card):
        ``v_pref + perturbation · v_max · ξ``, ``ξ`` a fresh seeded random
        direction times a length uniform in [0, 1] at every step."""
        return v + (self.perturbation * arrays["vmax"])[:, None] * self.agent_directions(arrays)

    def act(self, obs: dict) -> dict:
        agents, views, arrays = self.batch(obs)
        d = self.dim
        v_pref = self.desired_velocity(obs, agents, views, arrays)
        if self.deadlock_resolution:
            v_pref = self.resolve_velocity(v_pref, views, arrays)
        r = arrays["rho"] + 0.5 * self.margin
        vel = views["vel"]
        # neighbours: α = s_i/(s_i+s_j); obstacles: α = 1, R = r_o + ρ + margin
        s_i, s_j = views["social"], views["nbr_social"]
        alpha_n = s_i / np.maximum(s_i + s_j, 1e-12)
        R_n = (2.0 * r)[:, None] * np.ones(s_j.shape)
        R_o = views["obs_radius"] + (arrays["rho"] + self.margin)[:, None]
        rel_pos = np.concatenate([views["nbr_rel_pos"], views["obs_rel_pos"]], axis=1)
        rel_vel = -np.concatenate([views["nbr_rel_vel"], views["obs_rel_vel"]], axis=1)
        R = np.concatenate([R_n, R_o], axis=1)
        tau = np.concatenate([self.time_horizon(arrays)[:, None] * np.ones(s_j.shape),
                              np.full(R_o.shape, self.tau_obs)], axis=1)
        alpha = np.concatenate([alpha_n, np.ones(R_o.shape)], axis=1)
        mask = np.concatenate([views["nbr_mask"], views["obs_mask"]], axis=1) > 0.5
        build = orca_lines if d == 2 else orca_planes
        point, direc = build(rel_pos, rel_vel, R, tau, alpha, vel[:, None, :], self.dt)
        v_new = np.empty_like(v_pref)
        cons = []
        self.counts["steps"] += 1
        for k in range(len(agents)):
            m = mask[k]
            pk, dk = point[k][m], direc[k][m]
            cons.append((pk, dk))
            if d == 2:
                lines = [((float(p[0]), float(p[1])), (float(q[0]), float(q[1]))) for p, q in zip(pk, dk)]
                v, ok = solve_orca_2d(lines, (float(v_pref[k, 0]), float(v_pref[k, 1])),
                                      float(arrays["vmax"][k]))
                v_new[k] = v
            else:
                v_new[k], ok = solve_orca_3d(pk, dk, v_pref[k], float(arrays["vmax"][k]))
            self.counts["lp_solves"] += int(m.any())
            if not ok:
                self.counts["lp_fallback"] += 1
        v_new = scale_into_box(v_new, arrays["vmax"])
        self.last_constraints = cons
        return self.to_dict(agents, self.velocity_to_action(v_new, views, arrays), arrays)
