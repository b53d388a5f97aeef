"""SBC – safety barrier certificates (Wang, Ames, Egerstedt, "Safety Barrier
Certificates for Collisions-Free Multirobot Systems", IEEE T-RO 33(3), 2017).

Card
----
**Assumes known dynamics**: single integrator ``ṗ = u`` for order-1 agents,
double integrator ``ṗ = v, v̇ = a`` for order-2 agents (the env's
randomized ``f, g`` and disturbance ``w`` break this assumption: that is
the point of the comparison). Agents and obstacles are balls.

Desired input ``û_i``: straight to the target, at the speed of the task
rule that arrives by ``0.7 t_c`` (see Tuning below), turned by the
deadlock resolution (below); literal: the
:class:`~policies.basic.NominalPolicy` command (``1.2 · dist / t_c``).

QP (one per step for everyone, ``mode="centralized"``)::

    min_u  Σ_i ‖u_i − û_i‖²   s.t.  barrier rows below,  u_i ∈ [action_low, action_high]

*Order 1* (paper eq. for single integrators, the Robotarium form):
``h_ij = ‖Δp_ij‖² − D_ij²``, ``Δp_ij = p_i − p_j``,
``ḣ_ij ≥ −γ h_ij³``  ⇔  ``−2Δp_ijᵀ(u_i − u_j) ≤ γ h_ij³``.

*Order 2* (paper §IV, braking-distance barrier of the double integrator)::

    h_ij = √(2 A_ij (‖Δp‖ − D_ij)) + Δpᵀ Δv / ‖Δp‖,     A_ij = α_i + α_j
    ḣ_ij ≥ −γ h_ij³  ⇔  −Δpᵀ(a_i − a_j) ≤ γ h_ij³ ‖Δp‖ + A_ij Δpᵀ Δv / √(2 A_ij (‖Δp‖ − D_ij))
                                            + ‖Δv‖² − (Δpᵀ Δv)² / ‖Δp‖²

``α_i = brake_fraction · action bound`` is the braking acceleration each
agent reserves (the per-coordinate box contains the ball of that radius).

*Obstacles* are barrier rows of the agent alone, with the obstacle's
observed velocity as a known drift (order 2: zero obstacle acceleration,
``A = α_i``) and the whole right-hand side for the agent.

``mode="decentralized"``: each agent solves its own QP with only its sensed
neighbours; the pairwise right-hand side is split in half
(``−2Δpᵀu_i ≤ ½ γ h³`` resp. ``−Δpᵀa_i ≤ ½ b_ij``, which with
``α_i = α_j`` is the paper's ``α_i/(α_i+α_j)`` split); the two halves add up
to the centralized row if the neighbour does the same.

Parameters: ``gamma`` (default 10 for order 1, 1 for order 2), ``margin``
(m, added to ``ρ_i + ρ_j``: ``D_ij = ρ_i + ρ_j + margin``),
``brake_fraction`` (0.5), ``slack_weight`` (1e4).

Information used: the centralized controller is a central computer that
receives every agent's own state (``pos``, ``vel`` from each observation)
and reads every agent's task spec (body radius, bounds) — it may, being
central. Obstacles come from each agent's own observation tokens. The
decentralized variant sees only its observation; a neighbour's body radius
is not observed, so it **assumes the neighbour's radius equals its own**.

Rows that cannot be active anywhere in the action box
(``b ≥ max_{u ∈ box} aᵀu``) are dropped before solving — exact pruning,
it only shrinks the QP.

Infeasible QP (fallback, counted in ``diagnostics()``): the barrier rows
are relaxed by one shared slack ``δ ≥ 0`` (``a u ≤ b + δ``, cost
``slack_weight · δ²``), which is always feasible ("relaxed"); if the solver
still fails, the agents brake ("braked"). A barrier that is already
negative at the observation is counted as "barrier_violations".

Solver: DAQP (dual active set), called directly.

Deadlock resolution (``deadlock_resolution=True``, the default)
---------------------------------------------------------------
Wang et al. give no rule for deadlocks, and the barrier QP does stall: in
the antipodal swap every robot stops on the boundary of the safe set
(Grover, Liu, Sycara, "Deadlock Analysis and Resolution for Multi-Robot
Systems", WAFR 2020, arXiv:1911.09146, show that CBF-QP deadlocks are
such force equilibria). We use the smallest standard remedy, a right-hand
tie-break of the desired velocity with a small seeded perturbation
(:meth:`CBFPolicyBase.resolve_velocity`)::

    w_ij = max(0, ê_ijᵀ ĝ_i) · clip((D_ij + L − d_ij) / L, 0, 1),     W_i = max_j w_ij
    v̂_i ← ‖v̂_i‖ · unit(ĝ_i + β W_i right(ĝ_i) + ε ξ_i)

over the sensed neighbours (``ê_ij`` towards j at distance ``d_ij``,
``ĝ_i = unit(v̂_i)``, ``right(ĝ) = ĝ × e_z``: 2D ``ĝ`` turned by −90°, so
two robots that meet head on both keep right), ``ξ_i`` a fresh random
direction of length uniform in [0, 1] at every step, drawn from a stream
seeded by the task (:func:`~policies.baselines._common.task_rng`; no
global RNG). Only the desired input changes: the barrier rows and the QP
are the paper's, so the safety argument is untouched. The right-hand bias
alone does not free the *decentralized* QP from the perfectly symmetric
ring (each robot's half-row blocks its sideways step); the perturbation
does. Order 2: the turned velocity is tracked, ``â = k_v (v̂ − v)``.
``deadlock_resolution=False`` is the literal method
(also untuned), bit for bit (tests/test_baselines.py, recorded actions).

Tuning (``tuned``, default: the value of ``deadlock_resolution``)
------------------------------------------------------------------
A rule on the task, not per seed: the desired velocity arrives by
``0.7 t_c`` (``t_c`` read from the task; the shared rule of
:class:`~policies.baselines._common.BaselinePolicy`), up to the action
bound; right-hand range ``L = 3 D_ij = 3 (2ρ + margin)``, gain
``β = right_hand_gain = 2`` (turns by at most atan 2 = 63°), perturbation
``ε = perturbation = 0.1`` of the desired speed. ``γ``, ``margin`` and
``brake_fraction`` keep their literal values: with the resolution they
meet the targets. Chosen on seeds 5000–5019 (random_swap 2D nominal, n = 5
and 10). Tried and dropped: ``β = 1, L = D`` without perturbation (RA-CBF
n = 10: 0 of 8 seeds 5000–5007 succeed); ``β = 2, L = 3D, ε = 0``
(SBC-decentralized n = 10: 0 of 16 seeds 5000–5015).

Figures (random_swap nominal, strict success at n = 5 / 10, all runs
collision-free in 2D): comparison seeds 1000–1024, 2D: 100 % / 100 % (literal:
0 % / 0 %); held-out seeds 6000–6024, 2D: 100 % / 100 %; 3D, seeds 6000–6009:
100 % / 100 %. Commands and the full tables: ``docs/results/baselines.md``.
"""

from __future__ import annotations

import numpy as np

from ._common import EXIT_OPTIMAL, INF, BaselinePolicy, require_daqp, right_hand, solve_qp, unit

_EPS = 1e-9


# --- barrier rows (pure functions, shared with RA-CBF) ------------------------
def si_rows(dp: np.ndarray, D: np.ndarray, gamma: float):
    """Single-integrator rows ``a·(u_i − u_j) ≤ b`` for ``dp = p_i − p_j`` (..., d).

    Returns ``(a, b, h)`` with ``a = −2 dp``, ``b = γ h³``, ``h = ‖dp‖² − D²``."""
    h = np.einsum("...i,...i->...", dp, dp) - D * D
    return -2.0 * dp, gamma * h ** 3, h


def di_rows(dp: np.ndarray, dv: np.ndarray, D: np.ndarray, A: np.ndarray, gamma: float):
    """Double-integrator rows ``a·(a_i − a_j) ≤ b`` (Wang et al. 2017, §IV).

    ``dp = p_i − p_j``, ``dv = v_i − v_j``, ``A = α_i + α_j`` (braking).
    Returns ``(a, b, h)`` with ``a = −dp``."""
    d = np.sqrt(np.einsum("...i,...i->...", dp, dp))
    d = np.maximum(d, _EPS)
    root = np.sqrt(2.0 * A * np.maximum(d - D, 0.0))
    pv = np.einsum("...i,...i->...", dp, dv)
    h = root + pv / d
    vv = np.einsum("...i,...i->...", dv, dv)
    b = gamma * h ** 3 * d + A * pv / np.maximum(root, 1e-6) + vv - pv * pv / (d * d)
    # a barrier already crossed (d <= D) gives h from pv/d alone; keep b finite
    return -dp, b, np.where(d > D, h, np.minimum(h, d - D))


def prune(a: np.ndarray, b: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Mask of rows that can be active: ``b < Σ_c |a_c| · reach_c``, the largest
    value of ``aᵀu`` over a symmetric box of half-width ``reach``."""
    return b < np.einsum("...i,...i->...", np.abs(a), reach)


def solve_barrier_qp(u_hat: np.ndarray, A: np.ndarray, b: np.ndarray, lo: np.ndarray,
                     hi: np.ndarray, slack_weight: float = 1e4):
    """``min ‖u − û‖²`` s.t. ``A u ≤ b``, ``lo ≤ u ≤ hi`` (flat vectors).

    Returns ``(u, status)`` with status ``"ok"``, ``"relaxed"`` (infeasible:
    solved with one slack ``δ ≥ 0`` on every row, ``A u ≤ b + δ``) or
    ``"failed"`` (u is then None)."""
    nv = u_hat.shape[0]
    if A.shape[0] == 0:
        return np.clip(u_hat, lo, hi), "ok"
    H = 2.0 * np.eye(nv)
    f = -2.0 * u_hat
    x, flag = solve_qp(H, f, A, b, np.full(b.shape, -INF), lo, hi)
    if flag in EXIT_OPTIMAL:
        return x, "ok"
    Hs = np.zeros((nv + 1, nv + 1))
    Hs[:nv, :nv] = H
    Hs[nv, nv] = 2.0 * slack_weight
    As = np.hstack([A, -np.ones((A.shape[0], 1))])
    x, flag = solve_qp(Hs, np.append(f, 0.0), As, b, np.full(b.shape, -INF),
                       np.append(lo, 0.0), np.append(hi, INF))
    if flag in EXIT_OPTIMAL:
        return x[:nv], "relaxed"
    return None, "failed"


def centralized_pair_rows(pos, vel, rho, reach, order, gamma, margin, alpha, prune_rows=True):
    """All agent pairs' barrier rows of the centralized QP over ``u = (u_1, ..., u_n)``.

    ``pos, vel (n, d)``, ``rho (n,)`` body radii, ``reach (n, d)`` action-box
    half-widths (for pruning), ``alpha (n,)`` braking accelerations (order 2).
    Returns ``(A (P, n d), b (P,), h (all pairs,))``: row ``p`` for pair
    ``(i, j)`` holds ``a`` in the columns of ``u_i`` and ``−a`` in those of ``u_j``."""
    n, d = pos.shape
    iu, ju = np.triu_indices(n, 1)
    dp = pos[iu] - pos[ju]
    D = rho[iu] + rho[ju] + margin
    if order == 1:
        a, b, h = si_rows(dp, D, gamma)
    else:
        a, b, h = di_rows(dp, vel[iu] - vel[ju], D, alpha[iu] + alpha[ju], gamma)
    if prune_rows:
        keep = prune(a, b, reach[iu] + reach[ju])
        iu, ju, a, b = iu[keep], ju[keep], a[keep], b[keep]
    P = a.shape[0]
    A = np.zeros((P, n * d))
    r = np.arange(P)[:, None]
    cols = np.arange(d)
    A[r, iu[:, None] * d + cols] = a
    A[r, ju[:, None] * d + cols] = -a
    return A, b, h


class CBFPolicyBase(BaselinePolicy):
    """Decentralized barrier QP per agent; subclasses choose the pairwise share."""
    COUNTERS = ("steps", "qp_solves", "relaxed", "braked", "barrier_violations")

    def __init__(self, env, gamma: float | None = None, margin: float = 0.1,
                 brake_fraction: float = 0.5, slack_weight: float = 1e4,
                 right_hand_gain: float = 2.0, right_hand_range: float | None = None,
                 perturbation: float = 0.1, **kw):
        super().__init__(env, margin=margin, **kw)
        require_daqp()
        if not 0.0 < brake_fraction <= 1.0:
            raise ValueError("brake_fraction must lie in (0, 1]")
        if right_hand_gain < 0:
            raise ValueError(f"right_hand_gain must be >= 0, got {right_hand_gain}")
        if right_hand_range is not None and right_hand_range <= 0:
            raise ValueError(f"right_hand_range must be > 0, got {right_hand_range}")
        if perturbation < 0:
            raise ValueError(f"perturbation must be >= 0, got {perturbation}")
        self.perturbation = float(perturbation)
        self.right_hand_gain = float(right_hand_gain)
        self.right_hand_range = right_hand_range
        self.gamma_user = gamma
        self.brake_fraction = float(brake_fraction)
        self.slack_weight = float(slack_weight)
        self.last_rows: list | None = None  # per agent (A, b) of the last step, for tests

    def reset(self, obs, infos):
        super().reset(obs, infos)
        self.gamma = float(self.gamma_user if self.gamma_user is not None
                           else (10.0 if self.order == 1 else 1.0))

    def resolve_velocity(self, v, views, arrays):
        """Right-hand tie-break of the desired velocity (see the card)::

            w_ij = max(0, ê_ijᵀ ĝ_i) · clip((D_ij + L − d_ij) / L, 0, 1),   W_i = max_j w_ij
            v_i ← ‖v_i‖ · unit(ĝ_i + β W_i right(ĝ_i))

        over the sensed neighbours j (``ê_ij`` unit towards j, ``d_ij`` its
        distance, ``D_ij = 2ρ_i + margin``); ``β = right_hand_gain``,
        ``L = right_hand_range`` (default ``D_ij``). Only the direction turns
        (to the right, by at most ``atan β``), never the speed."""
        g, speed = unit(v)
        e, d = unit(views["nbr_rel_pos"].astype(np.float64))  # p_j − p_i
        D = (2.0 * arrays["rho"] + self.margin)[:, None]
        L = 3.0 * D if self.right_hand_range is None else self.right_hand_range
        ahead = np.maximum(np.einsum("bki,bi->bk", e, g), 0.0)
        near = np.clip((D + L - d) / L, 0.0, 1.0)
        W = (ahead * near * (views["nbr_mask"] > 0.5)).max(axis=1, initial=0.0)
        turned, _ = unit(g + (self.right_hand_gain * W)[:, None] * right_hand(g)
                         + self.perturbation * self.agent_directions(arrays))
        return turned * speed[:, None]

    @staticmethod
    def pair_shares(s_i: np.ndarray, s_j: np.ndarray) -> np.ndarray:
        """Agent i's share of the pairwise right-hand side (its allowance): 1/2, no
        social index."""
        return np.full(np.broadcast(np.asarray(s_i), np.asarray(s_j)).shape, 0.5)

    @classmethod
    def yield_share_rule(cls, s_k, s_l):
        """k's share of the pair's avoidance: what it gives up of the pairwise
        budget, 1 - its allowance (``pair_shares``)."""
        return 1.0 - cls.pair_shares(np.asarray(s_k, float), np.asarray(s_l, float))

    # rows of every agent against its sensed neighbours and obstacles
    def agent_rows(self, views, arrays):
        """Per agent ``(A_i (R, d), b_i (R,))`` plus barrier values, vectorized
        over the batch (B, K) / (B, M) and split per agent at the end."""
        rho, bound = arrays["rho"], arrays["bound"]
        alpha = self.brake_fraction * bound
        nm = views["nbr_mask"] > 0.5
        om = views["obs_mask"] > 0.5
        dp_n = -views["nbr_rel_pos"]  # p_i − p_j
        D_n = (2.0 * rho + self.margin)[:, None] * np.ones(nm.shape)  # ρ_j := ρ_i (not observed)
        share = self.pair_shares(views["social"], views["nbr_social"])
        dp_o = -views["obs_rel_pos"]
        D_o = views["obs_radius"] + (rho + self.margin)[:, None]
        if self.order == 1:
            a_n, b_n, h_n = si_rows(dp_n, D_n, self.gamma)
            a_o, b_o, h_o = si_rows(dp_o, D_o, self.gamma)
            v_o = views["vel"][:, None, :] + views["obs_rel_vel"]  # obstacle velocity (drift)
            b_o = b_o + np.einsum("bmi,bmi->bm", a_o, v_o)  # −2Δpᵀu ≤ γh³ − 2Δpᵀ v_o
        else:
            A_n = (2.0 * alpha)[:, None] * np.ones(nm.shape)  # α_j := α_i
            a_n, b_n, h_n = di_rows(dp_n, -views["nbr_rel_vel"], D_n, A_n, self.gamma)
            A_o = alpha[:, None] * np.ones(om.shape)  # obstacles do not brake
            a_o, b_o, h_o = di_rows(dp_o, -views["obs_rel_vel"], D_o, A_o, self.gamma)
        b_n = share * b_n
        reach = arrays["hi"]
        keep_n = nm & prune(a_n, b_n, reach[:, None, :])
        keep_o = om & prune(a_o, b_o, reach[:, None, :])
        self.counts["barrier_violations"] += int(((h_n < 0) & nm).sum() + ((h_o < 0) & om).sum())
        rows = []
        for k in range(nm.shape[0]):
            A = np.concatenate([a_n[k][keep_n[k]], a_o[k][keep_o[k]]])
            b = np.concatenate([b_n[k][keep_n[k]], b_o[k][keep_o[k]]])
            rows.append((A, b))
        return rows

    def act(self, obs: dict) -> dict:
        agents, views, arrays = self.batch(obs)
        u_hat = self.desired_input(obs, agents, views, arrays)
        rows = self.agent_rows(views, arrays)
        u = np.empty_like(u_hat)
        self.counts["steps"] += 1
        for k, (A, b) in enumerate(rows):
            x, status = solve_barrier_qp(u_hat[k], A, b, arrays["lo"][k], arrays["hi"][k],
                                         self.slack_weight)
            self.counts["qp_solves"] += int(A.shape[0] > 0)
            if status != "ok":
                self.counts["relaxed" if status == "relaxed" else "braked"] += 1
            u[k] = x if x is not None else self.brake(views, arrays, [k])[0]
        self.last_rows = rows
        return self.to_dict(agents, u, arrays)


class SBCPolicy(CBFPolicyBase):
    """Safety barrier certificates; ``mode="centralized"`` (default) or ``"decentralized"``.

    See the module docstring (the card) for equations and parameters."""

    name = "sbc"

    def __init__(self, env, mode: str = "centralized", **kw):
        if mode not in ("centralized", "decentralized"):
            raise ValueError(f"mode must be 'centralized' or 'decentralized', got {mode!r}")
        super().__init__(env, **kw)
        self.mode = mode
        self.last_qp = None  # centralized: (A, b) of the last step, for tests

    def act(self, obs: dict) -> dict:
        if self.mode == "decentralized":
            return super().act(obs)
        agents, views, arrays = self.batch(obs)
        u_hat = self.desired_input(obs, agents, views, arrays)
        rho, bound, hi = arrays["rho"], arrays["bound"], arrays["hi"]
        B, d = u_hat.shape
        self.counts["steps"] += 1
        # agent pairs from every agent's own state (central computer); true radii
        A_pairs, b_pairs, h = centralized_pair_rows(
            views["pos"], views["vel"], rho, hi, self.order, self.gamma, self.margin,
            self.brake_fraction * bound)
        self.counts["barrier_violations"] += int((h < 0).sum())
        rows_A, rows_b = [A_pairs], [b_pairs]
        # obstacle rows: each agent's own sensed obstacles, whole RHS to the agent
        self.obstacle_rows(views, arrays, rows_A, rows_b, B, d)
        A = np.concatenate(rows_A)
        bb = np.concatenate(rows_b)
        x, status = solve_barrier_qp(u_hat.ravel(), A, bb, arrays["lo"].ravel(), hi.ravel(),
                                     self.slack_weight)
        self.counts["qp_solves"] += int(A.shape[0] > 0)
        if status != "ok":
            self.counts["relaxed" if status == "relaxed" else "braked"] += 1
        u = x.reshape(B, d) if x is not None else self.brake(views, arrays, np.arange(B))
        self.last_qp = (A, bb)
        return self.to_dict(agents, u, arrays)

    def obstacle_rows(self, views, arrays, rows_A, rows_b, B, d):
        om = views["obs_mask"] > 0.5
        if not om.any():
            return
        rho = arrays["rho"]
        dp_o = -views["obs_rel_pos"]
        D_o = views["obs_radius"] + (rho + self.margin)[:, None]
        if self.order == 1:
            a_o, b_o, h_o = si_rows(dp_o, D_o, self.gamma)
            v_o = views["vel"][:, None, :] + views["obs_rel_vel"]
            b_o = b_o + np.einsum("bmi,bmi->bm", a_o, v_o)
        else:
            alpha = self.brake_fraction * arrays["bound"]
            a_o, b_o, h_o = di_rows(dp_o, -views["obs_rel_vel"], D_o,
                                    alpha[:, None] * np.ones(om.shape), self.gamma)
        self.counts["barrier_violations"] += int(((h_o < 0) & om).sum())
        keep = om & prune(a_o, b_o, arrays["hi"][:, None, :])
        k_idx, m_idx = np.nonzero(keep)
        Ao = np.zeros((k_idx.size, B * d))
        Ao[np.arange(k_idx.size)[:, None], k_idx[:, None] * d + np.arange(d)] = a_o[k_idx, m_idx]
        rows_A.append(Ao)
        rows_b.append(b_o[k_idx, m_idx])
