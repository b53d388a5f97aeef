"""Spatiotemporal tube (STT) synthesis, vectorised over all agents.

Implements the paper's section "Designing Spatiotemporal Tubes": tube
``Gamma_k(t) = B(c_k(t), r_k(t))`` with centre dynamics (eq. cen_dynamic,
goal, m_obs, switch_agent, m_agent), the closed-form radius (eq. rad_sol with
eq. rho / rad_agent), neighbourhoods (eq. neighborhood) and the social
interaction function (eq. SIF).  Where the paper is silent the decisions of
docs/decisions.md are implemented and marked ``# docs/decisions.md #x``.

Shapes: ``n`` agents, ``d`` in {2, 3}, ``M`` obstacle slots per agent.  Every
agent senses its own obstacles, so obstacles come as per-agent padded arrays
``(n, M, d)`` with radii ``(n, M)`` and a boolean mask ``(n, M)``.

The mathematics itself lives once, in the compiled kernels of ``kernels/``
(scalar helpers in the paper's notation, loops over agents and neighbour
pairs, a uniform-grid neighbour search for large n).  The functions here are
thin array wrappers over those kernels with the historical signatures (a
``Geometry`` of (n, n) pair arrays, a shares matrix ``phi``...); the stepping
functions (``step_tubes``, ``TubeSystem``) call the whole-step kernels
directly.  ``tubes_reference.py`` is the slow per-agent oracle.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from . import kernels as K

__all__ = [
    "Obstacles",
    "TubeParams",
    "Geometry",
    "StepReport",
    "TubeSystem",
    "sif_log_weights",
    "sif_weights",
    "pairwise_shares",
    "geometry",
    "neighbourhoods",
    "tube_radii",
    "tangential",
    "goal_step_exact",
    "repulsion_velocity",
    "obstacle_slide_sign",
    "centre_shares",
    "step_tubes",
    "safety_gaps",
    "tube_radii_at",
    "agent_distance_shares",
    "SLIDE_TOL",
]

# A centre exactly on top of another point has no direction; use e_x (any
# fixed unit vector keeps the push well defined and deterministic).
_DEFAULT_DIRECTION_AXIS = 0

# An obstacle's tangential push keeps the +90 degree sense while the goal is not
# clearly behind it, and turns to the other sense as the cosine between the two
# goes from -SLIDE_TOL to -3 SLIDE_TOL (a continuous blend: no jump in dc/dt that
# a robot could not follow). A dead-ahead obstacle keeps the +90 degree roundabout.
SLIDE_TOL = K.SLIDE_TOL


# --------------------------------------------------------------------------
# containers
# --------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Obstacles:
    """Per-agent sensed obstacles: balls ``B(o_j, r_o,j)`` (paper Assumption 2).

    positions (n, M, d), radii (n, M), mask (n, M) bool (True = slot used),
    velocities (n, M, d) as observed (None: at rest). The tube filter predicts an
    obstacle's position over the env step from its velocity (docs/decisions.md #3).
    """

    positions: np.ndarray
    radii: np.ndarray
    mask: np.ndarray
    velocities: np.ndarray | None = None

    @classmethod
    def empty(cls, n: int, dim: int) -> "Obstacles":
        return cls(np.zeros((n, 0, dim)), np.zeros((n, 0)), np.zeros((n, 0), dtype=bool))

    @classmethod
    def shared(cls, positions, radii, n: int, velocities=None) -> "Obstacles":
        """The same obstacle list (m, d), (m,) (velocities (m, d)) seen by all ``n`` agents."""
        positions = np.asarray(positions, dtype=float)
        radii = np.asarray(radii, dtype=float).reshape(-1)
        m, dim = positions.shape
        vel = None if velocities is None else np.broadcast_to(
            np.asarray(velocities, dtype=float), (n, m, dim)).copy()
        return cls(
            np.broadcast_to(positions, (n, m, dim)).copy(),
            np.broadcast_to(radii, (n, m)).copy(),
            np.ones((n, m), dtype=bool), vel,
        )

    @property
    def slots(self) -> int:
        return self.radii.shape[1]


@dataclasses.dataclass(frozen=True)
class TubeParams:
    """Per-agent tube parameters, every array shaped (n,) (targets (n, d)).

    ``target`` is eta (eq. goal), ``h1`` > 1/t_c (eq. goal), ``h2, h3``
    obstacle gains (eq. cen_dynamic), ``hhat2, hhat3`` agent gains (the
    paper's hat h^(k,l); agent k uses its own), ``nu`` smooth-min sharpness
    (eq. rad_sol), ``b`` SIF decay (eq. SIF).

    ``hold_after_arrival``: after t_c,k agent k's own agent-avoidance term in
    eq. cen_dynamic is switched off (phi_kl -> 0 at once, the limit b -> 0
    that the paper's proof of Theorem parts (i) and (iii, Case 2) uses), so an
    arrived tube stays on eta; the radius keeps the continuously decaying
    shares (radii stay continuous, Lemma lemma_c) and the travelling
    neighbour, whose share phi_lk >= s_l/(s_k + s_l) > 0, keeps avoiding.

    Discrete-time safety knobs (docs/decisions.md #3):
    ``gap_fraction`` theta: one sub-step may close at most theta of a safety
    gap (agents: theta/2 each, so a pair closes at most theta);
    ``gap_floor`` positive floor used in the 1/gap^3 barriers so a crossed
    margin still pushes outward; ``max_step`` absolute displacement cap per
    sub-step (keeps a stiff barrier from teleporting the tube).
    ``max_speed`` / ``max_accel``: caps on the tube centre's total speed and
    acceleration (inf: none), so that the agent can follow its tube with its
    bounded input (docs/decisions.md #9); ``max_accel`` also sets the braking
    rate the velocity filter allows for (decision 3).
    ``max_avoid_speed``: cap on the norm of the avoidance terms of eq.
    cen_dynamic (everything but the goal term, direction kept), so that a robot
    with bounded inputs can follow its tube (the paper assumes unbounded
    inputs). Safety does not rest on the barriers' size but on the velocity
    filter (docs/decisions.md #3, #15): the displacement closest to the flow that
    keeps every margin and the caps, so a tube held at a margin still slides
    along it (docs/decisions.md #3, #9).
    """

    target: np.ndarray
    t_c: np.ndarray
    social: np.ndarray
    h1: np.ndarray
    h2: np.ndarray
    h3: np.ndarray
    hhat2: np.ndarray
    hhat3: np.ndarray
    r_min: np.ndarray
    r_max: np.ndarray
    nu: np.ndarray
    b: np.ndarray
    literal_sif: bool = False
    hold_after_arrival: bool = True
    gap_fraction: float = 0.5
    gap_floor: np.ndarray | None = None
    max_step: np.ndarray | None = None
    max_avoid_speed: np.ndarray | None = None
    max_speed: np.ndarray | None = None
    max_accel: np.ndarray | None = None

    def __post_init__(self):
        target = np.asarray(self.target, dtype=float)
        n = target.shape[0]
        object.__setattr__(self, "target", target)
        for name in ("t_c", "social", "h1", "h2", "h3", "hhat2", "hhat3",
                     "r_min", "r_max", "nu", "b"):
            value = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (n,)).copy()
            object.__setattr__(self, name, value)
        floor = 1e-3 * self.r_min if self.gap_floor is None else self.gap_floor
        object.__setattr__(self, "gap_floor", np.broadcast_to(np.asarray(floor, float), (n,)).copy())
        cap = 0.5 * self.r_min if self.max_step is None else self.max_step
        object.__setattr__(self, "max_step", np.broadcast_to(np.asarray(cap, float), (n,)).copy())
        for name in ("max_avoid_speed", "max_speed", "max_accel"):
            value = getattr(self, name)
            value = np.inf if value is None else value
            object.__setattr__(self, name, np.broadcast_to(np.asarray(value, float), (n,)).copy())
        if not 0.0 < self.gap_fraction < 1.0:
            raise ValueError("gap_fraction must lie in (0, 1) (docs/decisions.md #3)")
        # kernel inputs, packed once (treat the arrays above as read-only)
        object.__setattr__(self, "_packed", K.pack_tube_params(self))
        object.__setattr__(self, "_target3", K.pad3(target))

    @property
    def n(self) -> int:
        return self.target.shape[0]

    @property
    def dim(self) -> int:
        return self.target.shape[1]


class Geometry(NamedTuple):
    """Pairwise geometry of one instant, computed once for all agents."""

    agent_diff: np.ndarray  # (n, n, d)  c_k - c_l
    agent_dist: np.ndarray  # (n, n)     ||c_k - c_l||
    agent_unit: np.ndarray  # (n, n, d)  unit vector from c_l to c_k
    obs_diff: np.ndarray    # (n, M, d)  c_k - o_j
    obs_dist: np.ndarray    # (n, M)     ||c_k - o_j||
    obs_unit: np.ndarray    # (n, M, d)
    obs_radius: np.ndarray  # (n, M)
    obs_mask: np.ndarray    # (n, M)


class StepReport(NamedTuple):
    """What happened during one ``step_tubes`` call (all sub-steps)."""

    capped: np.ndarray         # (n,) bool: displacement limited (docs/decisions.md #3)
    violations: int            # pair-sub-steps that started with a safety gap <= 0
    min_obstacle_gap: float    # min over sub-steps of ||c-o|| - (r_o + r_min)
    min_agent_gap: float       # min over sub-steps of ||c_k-c_l|| - r_min,kl
    velocities: np.ndarray | None = None   # (n, d) tube velocities at the end of the step


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _f64(a):
    return np.ascontiguousarray(a, dtype=np.float64)


def _vec(a, n):
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), (n,)))


def _obstacle_arrays(obstacles: Obstacles):
    vel = obstacles.velocities
    vel = np.zeros_like(obstacles.positions, dtype=float) if vel is None else vel
    return (K.pad3(obstacles.positions), K.pad3(vel), _f64(obstacles.radii),
            np.ascontiguousarray(obstacles.mask, dtype=np.bool_))


# --------------------------------------------------------------------------
# social interaction function (eq. SIF, docs/decisions.md #1)
# --------------------------------------------------------------------------
def sif_log_weights(social, t_c, t, b):
    """ln w_k(t) = ln s_k + ln decay_k(t)  (docs/decisions.md #1, eq. SIF).

    decay_k = exp(-(t - t_c,k)^2 / b_k^2) after t_c,k, 1 before (b = 0: a step,
    -inf after t_c).  Working in logs keeps the weights exact long after the
    decay would underflow (which would make the shares jump when it does).
    """
    social = np.asarray(social, dtype=float)
    shape = np.broadcast_shapes(social.shape, np.shape(t_c), np.shape(b))
    flat = [np.ascontiguousarray(np.broadcast_to(np.asarray(a, float), shape)).reshape(-1)
            for a in (social, t_c, b)]
    return K.log_weights_kernel(flat[0], flat[1], float(t), flat[2]).reshape(shape)


def sif_weights(social, t_c, t, b):
    """w_k(t) = s_k * decay_k(t)  (docs/decisions.md #1, eq. SIF)."""
    return np.exp(sif_log_weights(social, t_c, t, b))


def pairwise_shares(social, t_c, t, b, literal: bool = False):
    """Pairwise responsibility shares phi_kl, shape (n, n), zero diagonal.

    Default (docs/decisions.md #1): phi_kl = w_k / (w_k + w_l) with w = s * decay, so
    phi_kl + phi_lk = 1 for every pair at every time -- the property the
    disjointness proof needs (d'_kl + d'_lk = ||c_k - c_l||, eq. rad_agent).
    Before either agent's t_c it equals the paper's s_k / (s_k + s_l).
    Computed as w_k / (w_k + w_l), or as 1/2 (1 + tanh((ln w_k - ln w_l)/2))
    when both weights have underflowed (no 0/0); if both weights are exactly
    zero (b = 0 after both t_c) split by s.

    ``literal=True``: the paper's eq. SIF verbatim,
    phi_kl = s_k / (s_k + s_l) * decay_k(t) (shares need not sum to one).
    (kernels.pair_share)
    """
    social = _f64(np.asarray(social, dtype=float).reshape(-1))
    n = social.shape[0]
    return K.shares_kernel(social, _vec(t_c, n), float(t), _vec(b, n), bool(literal))


# --------------------------------------------------------------------------
# geometry and neighbourhoods (eq. neighborhood)
# --------------------------------------------------------------------------
def _safe_unit(diff, dist):
    """diff / dist, with a fixed axis where dist == 0."""
    fallback = np.zeros(diff.shape[-1])
    fallback[_DEFAULT_DIRECTION_AXIS] = 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = diff / dist[..., None]
    return np.where((dist > 0.0)[..., None], unit, fallback)


def geometry(centres, obstacles: Obstacles) -> Geometry:
    """All pairwise geometry of one instant as (n, n) / (n, M) arrays (for analysis
    and the array wrappers; the stepping kernels never build these)."""
    centres = np.asarray(centres, dtype=float)
    agent_diff = centres[:, None, :] - centres[None, :, :]
    agent_dist = np.sqrt(np.einsum("kld,kld->kl", agent_diff, agent_diff))
    obs_diff = centres[:, None, :] - obstacles.positions
    obs_dist = np.sqrt(np.einsum("kmd,kmd->km", obs_diff, obs_diff))
    return Geometry(
        agent_diff, agent_dist, _safe_unit(agent_diff, agent_dist),
        obs_diff, obs_dist, _safe_unit(obs_diff, obs_dist),
        np.asarray(obstacles.radii, dtype=float), np.asarray(obstacles.mask, dtype=bool),
    )


def neighbourhoods(geom: Geometry, r_max):
    """Neighbour masks (eq. neighborhood).

    obstacle j near k:  ||c_k - o_j|| - r_o,j <= r_max,k        -> (n, M)
    agent l near k:     ||c_k - c_l|| <= r_max,k + r_max,l (l != k) -> (n, n)
    """
    n = geom.agent_dist.shape[0]
    return K.neighbourhoods_kernel(_f64(geom.agent_dist), _f64(geom.obs_dist),
                                   _f64(geom.obs_radius),
                                   np.ascontiguousarray(geom.obs_mask, dtype=np.bool_),
                                   _vec(r_max, n))


def safety_gaps(geom: Geometry, r_min):
    """Barrier margins of eq. m_obs / m_agent (docs/decisions.md #3).

    obstacle: ||c_k - o_j|| - (r_o,j + r_min,k)   (n, M), +inf in empty slots
    agents:   ||c_k - c_l|| - (r_min,k + r_min,l) (n, n), +inf on the diagonal
    """
    n = geom.agent_dist.shape[0]
    return K.safety_gaps_kernel(_f64(geom.agent_dist), _f64(geom.obs_dist),
                                _f64(geom.obs_radius),
                                np.ascontiguousarray(geom.obs_mask, dtype=np.bool_),
                                _vec(r_min, n))


# --------------------------------------------------------------------------
# radius (eq. rad_sol)
# --------------------------------------------------------------------------
def agent_distance_shares(geom: Geometry, params: TubeParams, phi):
    """d'^(k,l) of eq. rad_agent, shape (n, n) (diagonal meaningless).

    d'_kl = r_min,k + (D - r_min,kl) W_kl,  lambda = (D - r_min,kl)/(r_max,kl - r_min,kl),
    W_kl = (1 - lambda)(1 - phi_kl) + lambda (r_max,k - r_min,k)/(r_max,kl - r_min,kl).
    With phi_kl + phi_lk = 1:  d'_kl + d'_lk = D exactly (docs/decisions.md #1).
    """
    return K.dprime_kernel(_f64(geom.agent_dist), params.r_min, params.r_max, _f64(phi))


def tube_radii(geom: Geometry, params: TubeParams, phi, near=None):
    """Closed-form radius, one log-sum-exp per agent (eq. rad_sol).

    r_k = -(1/nu) ln( e^{-nu r_max} + sum_{j in N_o} e^{-nu d'_j} + sum_{l in N_a} e^{-nu d'_kl} )

    so r_k <= min(r_max, d'_j, d'_kl) (eq. rad_min_ineq) and a new neighbour
    entering at the edge of the neighbourhood (d' = r_max) lowers r_k by at
    most ln 2 / nu (docs/decisions.md #7).  A positive floor (gap_floor) is applied;
    it can only bind when a barrier margin has already been crossed.
    """
    near_obs, near_agents = neighbourhoods(geom, params.r_max) if near is None else near
    return K.radii_geometry_kernel(
        _f64(geom.agent_dist), _f64(geom.obs_dist), _f64(geom.obs_radius),
        np.ascontiguousarray(near_obs, dtype=np.bool_),
        np.ascontiguousarray(near_agents, dtype=np.bool_), _f64(phi), params._packed)


# --------------------------------------------------------------------------
# centre dynamics (eq. cen_dynamic)
# --------------------------------------------------------------------------
def tangential(m):
    """A vector v with m.v = 0 and |v| = |m| (docs/decisions.md #4).

    2D: m rotated by +90 degrees (same sense for every agent: a consistent
    roundabout; the pair terms v_kl = -v_lk never cancel the avoidance).
    3D: v = m x a for the fixed axis a = e_z, a = e_x when m is parallel to
    e_z, rescaled to |m|.
    """
    m = np.asarray(m, dtype=float)
    dim = m.shape[-1]
    if dim not in (2, 3):
        raise ValueError(f"tangential direction defined for dim 2 or 3, got {dim}")
    rows = K.pad3(m.reshape(-1, dim))
    return K.tangential_kernel(rows, dim)[:, :dim].reshape(m.shape)


def goal_step_exact(centres, t, dt, params: TubeParams):
    """Exact flow of eq. goal over [t, t + dt] (docs/decisions.md #2).

    eta - c(t + dt) = (eta - c(t)) ((t_c - t - dt)/(t_c - t))^{h1 t_c};
    a step that reaches or crosses t_c lands exactly on eta; after t_c the
    goal term is 0.  Explicit Euler on t_c/(t_c - t) would overshoot.
    """
    return K.goal_step_kernel(_f64(centres), float(t), float(dt), params._packed,
                                _f64(params.target))


def obstacle_slide_sign(v_obs, to_goal):
    """Sense factor in [-1, 1] of the obstacle tangential terms v_j, (n, M).

    The paper only asks m_j . v_j = 0 (eq. m_obs), so any sense keeps the
    barrier argument of Theorem 1 (ii) (v_j adds nothing to dJ/dt). We slide
    towards the goal: around a wall of balls, a fixed +90 degree sense can push a
    tube along the wall away from the gap and trap it (narrow passage)."""
    return K.slide_sign_kernel(K.pad3(v_obs), K.pad3(to_goal))


def repulsion_velocity(geom: Geometry, params: TubeParams, phi, to_goal, near=None):
    """Obstacle and agent terms of eq. cen_dynamic, shape (n, d).

    sum_j (h2 m_j + h3 v_j) alpha_j + sum_l (hhat2 m_kl + hhat3 v_kl) beta_kl phi_kl
    with alpha (eq. cen_dynamic's switch), m_j (eq. m_obs), beta (eq.
    switch_agent), m_kl (eq. m_agent), v = tangential(m) (docs/decisions.md #4) for
    agent pairs and tangential(m) with the sense of obstacle_slide_sign for
    obstacles (``to_goal`` = eta - c, (n, d)).
    Barrier gaps are floored at gap_floor > 0 and m is built from the unit
    direction, so a crossed margin still pushes outward (docs/decisions.md #3).
    (kernels.obstacle_term / kernels.agent_term)
    """
    near_obs, near_agents = neighbourhoods(geom, params.r_max) if near is None else near
    dim = params.dim
    out = K.repulsion_geometry_kernel(
        _f64(geom.agent_dist), K.pad3(geom.agent_unit), _f64(geom.obs_dist),
        K.pad3(geom.obs_unit), _f64(geom.obs_radius),
        np.ascontiguousarray(near_obs, dtype=np.bool_),
        np.ascontiguousarray(near_agents, dtype=np.bool_), _f64(phi), K.pad3(to_goal),
        params._packed, dim)
    return out[:, :dim]


def centre_shares(phi, t, params: TubeParams):
    """Shares used in the centre dynamics: phi, with arrived agents' rows zeroed
    when ``hold_after_arrival`` (see TubeParams; in the kernels: ``arrived``)."""
    if not params.hold_after_arrival:
        return phi
    return phi * (t < params.t_c)[:, None]


# --------------------------------------------------------------------------
# discrete-time stepping (docs/decisions.md #2, #3)
# --------------------------------------------------------------------------
def step_tubes(centres, t: float, dt: float, params: TubeParams, obstacles: Obstacles,
               substeps: int = 1, neighbour_search: str = "auto", velocities=None):
    """Advance all tube centres from t to t + dt (obstacles frozen over the step).

    Each of ``substeps`` sub-steps of length h uses Lie operator splitting:
    an explicit step of the repulsion terms of eq. cen_dynamic (evaluated at
    the sub-step start), then the exact goal flow over h (docs/decisions.md #2) -- in
    this order the sub-step that reaches t_c lands exactly on eta (Theorem
    part (i)).  The displacement then meets the tube's acceleration and speed
    caps (``max_accel`` against ``velocities``, the tube velocities at t, zero by
    default: a tube at rest; ``max_speed``; decision 9 of docs/decisions.md) and
    the velocity filter, the displacement closest to the flow that keeps every
    margin (decisions 3 and 15).  A sub-step that starts with a crossed margin is counted
    in ``StepReport.violations``; ``StepReport.velocities`` are the tube
    velocities at t + dt.

    ``neighbour_search``: "auto" (all pairs for small n, a uniform grid for
    large n), "pairs" or "grid"; the result does not depend on it.

    Returns (new centres (n, d), StepReport).  (kernels.advance_tubes)
    """
    c = K.pad3(np.array(centres, dtype=float))
    tv = K.pad3(np.zeros_like(c[:, :params.dim]) if velocities is None
                else np.array(velocities, dtype=float))
    obs_pos, obs_vel, obs_rad, obs_mask = _obstacle_arrays(obstacles)
    capped, violations, min_obs, min_agents = K.step_tubes_kernel(
        c, tv, float(t), float(dt), int(substeps), params._packed, params._target3, params.dim,
        bool(params.literal_sif), bool(params.hold_after_arrival), float(params.gap_fraction),
        obs_pos, obs_vel, obs_rad, obs_mask, _skin(params), _use_grid(neighbour_search, params.n))
    return c[:, :params.dim].copy(), StepReport(capped, int(violations), float(min_obs),
                                                float(min_agents), tv[:, :params.dim].copy())


def tube_radii_at(centres, t: float, params: TubeParams, obstacles: Obstacles,
                  neighbour_search: str = "auto"):
    """Radii r(t) of all tubes for these centres (eq. rad_sol), without a Geometry."""
    obs_pos, _, obs_rad, obs_mask = _obstacle_arrays(obstacles)
    return K.radii_kernel(K.pad3(centres), float(t), params._packed, params.dim,
                          bool(params.literal_sif), obs_pos, obs_rad, obs_mask,
                          _use_grid(neighbour_search, params.n))


def _use_grid(neighbour_search: str, n: int) -> bool:
    if neighbour_search == "auto":
        return K.use_grid_for(n)
    if neighbour_search not in ("pairs", "grid"):
        raise ValueError("neighbour_search must be 'auto', 'pairs' or 'grid'")
    return neighbour_search == "grid"


def _skin(params: TubeParams) -> float:
    """Verlet-list skin: half the largest r_max (see kernels, 'Neighbour search')."""
    return 0.5 * float(params.r_max.max(initial=0.0))


class TubeSystem:
    """State holder for all tubes: centres c(t) (n, d) and the time t.

    Radii are not state: they are the closed form eq. rad_sol of the current
    centres, obstacles and shares, evaluated by ``radii(obstacles)``.
    """

    def __init__(self, params: TubeParams, starts, t0: float = 0.0, substeps: int = 1,
                 neighbour_search: str = "auto"):
        self.params = params
        self.centres = np.array(starts, dtype=float)          # c(0) = s (eq. cen_dynamic)
        if self.centres.shape != params.target.shape:
            raise ValueError("starts and targets must have the same shape (n, d)")
        self.t0 = float(t0)
        self.steps = 0
        self.t = float(t0)
        self.substeps = int(substeps)
        self.neighbour_search = neighbour_search
        self.velocities = np.zeros_like(self.centres)        # tubes start at rest

    def shares(self, t: float | None = None):
        p = self.params
        return pairwise_shares(p.social, p.t_c, self.t if t is None else t, p.b, p.literal_sif)

    def radii(self, obstacles: Obstacles):
        """r(t) for the current centres (eq. rad_sol)."""
        return tube_radii_at(self.centres, self.t, self.params, obstacles, self.neighbour_search)

    def step(self, dt: float, obstacles: Obstacles) -> StepReport:
        self.centres, report = step_tubes(self.centres, self.t, dt, self.params, obstacles,
                                          self.substeps, self.neighbour_search, self.velocities)
        self.velocities = report.velocities
        self.steps += 1
        self.t = self.t0 + self.steps * dt      # no drift from repeated additions
        return report
