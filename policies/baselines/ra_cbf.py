"""RA-CBF – responsibility-allocated control barrier functions (Lyu, Luo,
Dolan, "Responsibility-associated Multi-agent Collision Avoidance with Social
Preferences", ITSC 2022, arXiv:2206.09030; and the 2023 follow-up).

Card
----
**Assumes known dynamics**: single integrator for order-1 agents, double
integrator for order-2 agents (the same barrier functions as
:mod:`policies.baselines.sbc`, Wang et al. 2017). Decentralized: one small
QP per agent over its own input (``d`` variables, one row per sensed
neighbour or obstacle)::

    min_{u_i} ‖u_i − û_i‖²   s.t.  a_ijᵀ u_i ≤ ω_i^j b_ij   (each sensed neighbour j)
                                   a_ioᵀ u_i ≤ b_io          (each sensed obstacle o)
                                   u_i ∈ [action_low, action_high]

with the SBC rows ``a, b`` (order 1: ``a = −2Δp``, ``b = γ h³``,
``h = ‖Δp‖² − D²``; order 2: the braking-distance barrier) and the
responsibility shares from the social awareness indices::

    ω_i^j = cos²( (π/2) · s_i / (s_i + s_j) ),      ω_i^j + ω_j^i = 1.

``ω_i^j`` is agent i's *allowance*: its share of the pairwise budget
``b_ij`` (the two constraints add up to the full pairwise barrier condition
``ḣ_ij ≥ −γ h_ij³``). An altruistic agent (large ``s_i``) gets a small
allowance and so yields more; an egoistic one (small ``s_i``) keeps most
of the budget and deviates less — the same direction as the STT social
interaction function. Obstacles take no responsibility: the agent keeps
the whole right-hand side, with the obstacle's observed velocity as drift.

Information used: only the agent's observation (its own state, the
neighbours' relative position/velocity and social index) and its task
spec. Neighbour body radii are not observed: **a neighbour is assumed to
have the agent's own body radius** (and its braking acceleration).

Parameters: ``gamma`` (10 for order 1, 1 for order 2), ``margin`` (0.1 m),
``brake_fraction`` (0.5), ``slack_weight`` (1e4).

Infeasible QP: the same documented fallback as SBC (one slack on all
barrier rows, counted "relaxed"; solver failure → brake, counted "braked").
Solver: DAQP.

Deadlock resolution and tuning: Lyu et al. give no deadlock
rule; RA-CBF shares SBC's (:mod:`policies.baselines.sbc`, its card): the
right-hand tie-break of the desired velocity with a small perturbation
seeded by the task (``right_hand_gain = 2``, range ``3 D_ij``,
``perturbation = 0.1``), and the desired velocity that arrives by
``0.7 t_c``. The unequal responsibility shares break the symmetry a little
by themselves, not enough: the literal method reaches no target in the
antipodal swap. ``deadlock_resolution=False`` is the literal method, bit for bit.

Figures (random_swap nominal, strict success at n = 5 / 10, all runs
collision-free in 2D): comparison seeds 1000–1024, 2D: 100 % / 92 % (literal:
0 % / 0 %); held-out seeds 6000–6024, 2D: 100 % / 100 %; 3D, seeds 6000–6009:
100 % / 100 %. Commands and the full tables: ``docs/results/baselines.md``.
"""

from __future__ import annotations

import numpy as np

from .sbc import CBFPolicyBase


def responsibility_shares(s_i, s_j) -> np.ndarray:
    """``ω_i^j = cos²((π/2) s_i/(s_i + s_j))`` (broadcasts); ``ω_i^j + ω_j^i = 1``."""
    s_i, s_j = np.asarray(s_i, float), np.asarray(s_j, float)
    return np.cos(0.5 * np.pi * s_i / (s_i + s_j)) ** 2


class RACBFPolicy(CBFPolicyBase):
    """Decentralized CBF-QP per agent with social responsibility shares (see the card)."""

    name = "ra_cbf"

    @staticmethod
    def pair_shares(s_i, s_j):
        # views["social"] is (B, 1), views["nbr_social"] is (B, K); empty slots have s_j = 0
        s_j = np.where(s_j > 0, s_j, 1.0)
        return responsibility_shares(s_i, s_j)
