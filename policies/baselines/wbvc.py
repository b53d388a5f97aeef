"""WBVC – weighted buffered Voronoi cells (Pierson, Schwarting, Karaman, Rus,
"Weighted Buffered Voronoi Cells for Distributed Semi-Cooperative Behavior",
ICRA 2020; after Zhou et al., "Fast, On-line Collision Avoidance for Dynamic
Vehicles Using Buffered Voronoi Cells", RA-L 2017).

Card
----
**Assumes single-integrator dynamics** ``ṗ = u`` (the cell guarantee is a
statement about where the agent can be after a step). 2D and 3D (the
cells are half-space polytopes in any dimension).

Cell of agent i at positions ``p`` (each sensed neighbour j)::

    2 (p_j − p_i)ᵀ q ≤ ‖p_j‖² − ‖p_i‖² − w_ij
    w_ij = (1 + ½Δγ)(r_i + r_j) d − ½Δγ d²,   d = ‖p_j − p_i‖,
    γ = 1 − s_a  (egoism),   Δγ = γ_i − γ_j.

``w_ij + w_ji = 2 (r_i + r_j) d``, so the two cells are separated by a slab
of width ``r_i + r_j``: bodies in their own cells never touch. A more
egoistic agent (larger γ) gets the larger part of the space between the two.
Here ``r = ρ + margin/2`` (body radius plus half the margin). Neighbour body
radii are not observed: **a neighbour is assumed to have the agent's own
body radius**. Obstacles enter as agents that claim their whole ball: the
half-space ``nᵀ(q − p_i) ≤ ‖o − p_i‖ − (r_o + ρ_i + margin) − dt·max(0, −nᵀv_o)``,
``n = (o − p_i)/‖o − p_i‖``, shifted by one step of the obstacle's
approach speed (the obstacle takes no share).

Control (Zhou et al.): ``q* = argmin_{q ∈ cell} ‖q − η_i‖`` (closest point
of the cell to the goal η_i, one DAQP projection QP), and::

    u_i = unit(q* − p_i) · min(‖û_i‖, k ‖q* − p_i‖),   k ≤ 1/dt

with ``û_i`` the desired velocity (its speed rule: the task rule of
Tuning below; literal: the NominalPolicy velocity), scaled uniformly
into the action box. Since ``k dt ≤ 1`` the next position
``p_i + dt u_i`` lies on the segment ``[p_i, q*]`` inside the (convex) cell.

Order-2 agents: the method is single-integrator by nature, so its velocity
is tracked with ``a = k_v (v_des − v)``, clipped to the acceleration box
(no cell guarantee then). ``v_max=`` bounds the desired speed of order-2
agents (default: the action bound's number).

Parameters: ``gain`` k (default 5 1/s, capped at 1/dt), ``margin``
(0.1 m), ``k_v`` (4 1/s).

Empty cell (possible only when the agent is already inside a buffer, e.g.
pushed there by a disturbance) or solver failure: brake, counted
"empty_cell". Solver: DAQP.

Deadlock resolution (``deadlock_resolution=True``, the default)
---------------------------------------------------------------
The right-hand rule of Zhou et al. 2017, the buffered-Voronoi-cell paper
WBVC builds on: a robot whose cell stops it short of its goal moves along
its cell's boundary to the right. Here: when the cell holds the agent
below half its desired speed (``k ‖q*‖ < ½ ‖v_des‖`` while the goal lies
outside the cell, :meth:`WBVCPolicy.stalled`), ``q*`` is replaced by the
closest point of the cell to ``q* + L right(ĝ)`` (``ĝ`` towards the goal,
``right(ĝ) = ĝ × e_z``, 2D ``ĝ`` turned by −90°; ``L = 3 r``, as the
right-hand point of public BVC implementations, e.g.
m-abdulhak/Buffered-Voronoi-Cell-Deadlock-Avoidance), counted
"right_hand". The velocity rule is unchanged, so the next position is
still inside the cell (tested). ``deadlock_resolution=False`` is the
literal method, bit for bit.

Tuning (``tuned``, default: the value of ``deadlock_resolution``)
------------------------------------------------------------------
The desired velocity arrives by ``0.7 t_c`` (``t_c`` from the task; the
shared rule of :class:`~policies.baselines._common.BaselinePolicy`); for
order-2 agents the desired speed is also capped at ``sqrt(a ‖q*‖)``
(``a`` the action bound), so that braking at half the bound stops at
``q*`` (the method is single-integrator; without the cap the tracked
velocity overshoots the cell and robots touch in 3D: on seeds 5000–5009,
3D n = 10, 60 % collision-free without it, 100 % with it); ``L = 3 r``;
``k = 5`` (literal). Chosen on seeds 5000–5019.

Figures (random_swap nominal, strict success at n = 5 / 10, all runs
collision-free in 2D): comparison seeds 1000–1024, 2D: 100 % / 100 % (literal:
0 % / 0 %); held-out seeds 6000–6024, 2D: 100 % / 100 %; 3D, seeds 6000–6009:
100 % / 100 % (at the feasible 3D t_c of docs/feasibility.md). Commands and the full tables: ``docs/results/baselines.md``.
"""

from __future__ import annotations

import numpy as np

from ._common import (EXIT_OPTIMAL, INF, BaselinePolicy, require_daqp, right_hand, scale_into_box,
                      solve_qp, unit)


def wbvc_weights(d, r_i, r_j, gamma_i, gamma_j):
    """``w_ij = (1 + ½Δγ)(r_i + r_j) d − ½Δγ d²`` with ``Δγ = γ_i − γ_j``."""
    dg = np.asarray(gamma_i, float) - np.asarray(gamma_j, float)
    R = np.asarray(r_i, float) + np.asarray(r_j, float)
    return (1.0 + 0.5 * dg) * R * d - 0.5 * dg * d * d


def wbvc_cell(rel_pos, r_i, r_j, gamma_i, gamma_j, obs_rel=None, obs_clear=None):
    """Half-spaces ``A x ≤ b`` of the cell in coordinates relative to ``p_i``
    (``x = q − p_i``).

    ``rel_pos (K, d) = p_j − p_i``: from ``2(p_j − p_i)ᵀ(p_i + x) ≤ ‖p_j‖² − ‖p_i‖² − w``
    follows ``2 eᵀx ≤ ‖e‖² − w`` with ``e = p_j − p_i``. Obstacles:
    ``obs_rel (M, d) = o − p_i`` and ``obs_clear (M,)`` the distance the centre
    must keep from the obstacle centre: ``nᵀx ≤ ‖o − p_i‖ − obs_clear``."""
    e = np.asarray(rel_pos, float)
    d = np.linalg.norm(e, axis=-1)
    A = 2.0 * e
    b = d * d - wbvc_weights(d, r_i, r_j, gamma_i, gamma_j)
    if obs_rel is not None and len(obs_rel):
        do = np.linalg.norm(obs_rel, axis=-1)
        n = obs_rel / np.maximum(do, 1e-12)[:, None]
        A = np.concatenate([A, n])
        b = np.concatenate([b, do - obs_clear])
    return A, b


def closest_point(A, b, goal):
    """``argmin ‖x − goal‖²`` s.t. ``A x ≤ b`` (None when the cell is empty)."""
    goal = np.asarray(goal, float)
    if A.shape[0] == 0:
        return goal.copy()
    nv = goal.shape[0]
    x, flag = solve_qp(2.0 * np.eye(nv), -2.0 * goal, A, b, np.full(b.shape, -INF))
    return x if flag in EXIT_OPTIMAL else None


def wbvc_velocity(x_star, speed, gain, dt):
    """``u = unit(x*) · min(speed, k ‖x*‖)``, ``k = min(gain, 1/dt)``."""
    dist = float(np.linalg.norm(x_star))
    if dist < 1e-12:
        return np.zeros_like(x_star)
    k = min(gain, 1.0 / dt)
    return x_star / dist * min(speed, k * dist)


class WBVCPolicy(BaselinePolicy):
    """Weighted buffered Voronoi cells (see the card)."""

    name = "wbvc"

    @staticmethod
    def yield_share_rule(s_k, s_l):
        """k's share of the free gap it leaves to the other: the weighted bisector gives k
        (1 + (gamma_k - gamma_l)/2) / 2 of it, gamma = 1 - s, so k yields
        1/2 + (s_k - s_l)/4."""
        return 0.5 + 0.25 * (np.asarray(s_k, float) - np.asarray(s_l, float))
    COUNTERS = ("steps", "qp_solves", "empty_cell", "right_hand")

    def __init__(self, env, gain: float = 5.0, margin: float = 0.1, v_max: float | None = None,
                 right_hand_distance: float | None = None, **kw):
        super().__init__(env, margin=margin, **kw)
        require_daqp()
        if gain <= 0:
            raise ValueError("gain must be > 0")
        if right_hand_distance is not None and right_hand_distance <= 0:
            raise ValueError(f"right_hand_distance must be > 0, got {right_hand_distance}")
        self.right_hand_distance = right_hand_distance
        self.gain = float(gain)
        self.v_max = v_max
        self.last_cells: list | None = None  # per agent (A, b) in relative coordinates

    def stalled(self, x_star, goal, speed) -> bool:
        """The cell holds the agent below half its desired speed short of its
        goal: ``k ‖x*‖ < ½ ‖v_des‖`` while the goal lies outside the cell."""
        return bool(min(self.gain, 1.0 / self.dt) * np.linalg.norm(x_star) < 0.5 * speed
                    and np.linalg.norm(goal - x_star) > 1e-6)

    def act(self, obs: dict) -> dict:
        agents, views, arrays = self.batch(obs)
        v_nom = self.desired_velocity(obs, agents, views, arrays)
        speed = np.linalg.norm(v_nom, axis=1)
        rho = arrays["rho"]
        r = rho + 0.5 * self.margin
        gam = 1.0 - views["social"][:, 0]
        nm = views["nbr_mask"] > 0.5
        om = views["obs_mask"] > 0.5
        # obstacle clearance: r_o + ρ + margin + one step of approach speed
        n_o = views["obs_rel_pos"] / np.maximum(np.linalg.norm(views["obs_rel_pos"], axis=-1), 1e-12)[..., None]
        v_o = views["vel"][:, None, :] + views["obs_rel_vel"]
        approach = np.maximum(0.0, -np.einsum("bmi,bmi->bm", n_o, v_o))
        clear = views["obs_radius"] + (rho + self.margin)[:, None] + self.dt * approach
        goal = views["target_offset"]
        right = right_hand(unit(goal.astype(np.float64))[0])
        L = 3.0 * r if self.right_hand_distance is None else np.full(r.shape, self.right_hand_distance)
        v_des = np.zeros_like(v_nom)
        cells = []
        self.counts["steps"] += 1
        for k in range(len(agents)):
            A, b = wbvc_cell(views["nbr_rel_pos"][k][nm[k]], r[k], r[k], gam[k],
                             1.0 - views["nbr_social"][k][nm[k]],
                             views["obs_rel_pos"][k][om[k]], clear[k][om[k]])
            cells.append((A, b))
            x_star = closest_point(A, b, goal[k])
            self.counts["qp_solves"] += int(A.shape[0] > 0)
            if x_star is None:
                self.counts["empty_cell"] += 1
                continue  # v_des = 0: brake
            if self.deadlock_resolution and self.stalled(x_star, goal[k], speed[k]):
                # Zhou et al. 2017 right-hand rule: head for the closest point of
                # the cell to a point L to the right of the line of sight
                self.counts["right_hand"] += 1
                x_right = closest_point(A, b, x_star + L[k] * right[k])
                x_star = x_star if x_right is None else x_right
            spd = speed[k]
            if self.tuned and self.order == 2:  # can brake to rest at q* with half the bound
                spd = min(spd, float(np.sqrt(arrays["bound"][k] * np.linalg.norm(x_star))))
            v_des[k] = wbvc_velocity(x_star, spd, self.gain, self.dt)
        v_des = scale_into_box(v_des, arrays["vmax"])
        self.last_cells = cells
        return self.to_dict(agents, self.velocity_to_action(v_des, views, arrays), arrays)
