"""Random tube-synthesis cases shared by the vectorised and kernel tests, one
sub-step of the tube advance with the velocity filter's counters, and the filter's
guarantees computed from a sub-step's inputs alone."""

from typing import NamedTuple

import numpy as np

from policies.stt import kernels as K
from policies.stt import tubes as T
from policies.stt import tubes_reference as R


def random_case(rng, n, dim, slots, literal=False, hold=True, crowd=1.5):
    centres = rng.uniform(-crowd, crowd, (n, dim))
    positions = rng.uniform(-2.5, 2.5, (n, slots, dim))
    radii = rng.uniform(0.05, 0.4, (n, slots))
    mask = rng.random((n, slots)) < 0.7
    r_min = rng.uniform(0.2, 0.4, n)
    r_max = r_min + rng.uniform(0.1, 0.4, n)
    params = T.TubeParams(target=rng.uniform(-3, 3, (n, dim)), t_c=rng.uniform(1, 10, n),
                          social=rng.uniform(0.05, 0.95, n), h1=rng.uniform(0.2, 2.0, n),
                          h2=rng.uniform(0.1, 1, n), h3=rng.uniform(0.1, 1, n),
                          hhat2=rng.uniform(0.01, 1, n), hhat3=rng.uniform(0.01, 1, n),
                          r_min=r_min, r_max=r_max, nu=50 / r_max,
                          b=rng.choice([0.0, 0.3, 1.0], n), literal_sif=literal,
                          hold_after_arrival=hold,
                          **{"max_avoid_speed": rng.choice([np.inf, 2.0], n),
                             **documented_caps(rng, n)})
    return centres, T.Obstacles(positions, radii, mask), params


def documented_caps(rng, n):
    """Tube speed / acceleration caps of docs/decisions.md #9 for random known bounds,
    derived here from the rule (not from the policy's config): A = g_min u_max - f_max
    - w_max; order 1: speed 0.8 A; order 2: acceleration 0.75 A and speed 4 L / t_c (here
    L / t_c drawn directly).  Half the cases have no caps (the paper's tubes)."""
    if rng.random() < 0.5:
        return {}
    u_max, g_min = rng.uniform(1.0, 6.0, n), rng.uniform(0.5, 1.0, n)
    f_max, w_max = rng.uniform(0.0, 0.2, n) * u_max, rng.uniform(0.0, 0.1, n) * u_max
    A = g_min * u_max - f_max - w_max
    if rng.random() < 0.5:                                  # order 1
        return {"max_speed": 0.8 * A, "max_avoid_speed": 0.8 * A}
    speed = 4.0 * rng.uniform(0.3, 1.5, n)                  # 4 L / t_c
    return {"max_speed": speed, "max_avoid_speed": speed, "max_accel": 0.75 * A}


def with_velocities(obstacles, rng, scale=1.0):
    """The same obstacles moving at random velocities (docs/decisions.md #3)."""
    vel = rng.normal(scale=scale, size=obstacles.positions.shape)
    return T.Obstacles(obstacles.positions, obstacles.radii, obstacles.mask, vel)


def filter_step(centres, velocities, t, dt, params, obstacles, substeps=1):
    """``tubes.step_tubes`` (kernels.advance_tubes) with what StepReport leaves out:
    the velocity filter's counters.  Returns (centres, velocities, soft, hard, capped):
    soft counts the tube-sub-steps with a pair's part broken, hard those whose ball
    had to grow for an obstacle row (kernels.S_FILTER_SOFT / S_FILTER_HARD)."""
    n, dim = params.n, params.dim
    c = K.pad3(np.array(centres, dtype=float))
    tv = K.pad3(np.array(velocities, dtype=float))
    vel = obstacles.velocities
    vel = np.zeros_like(obstacles.positions, dtype=float) if vel is None else vel
    capped = np.zeros(n, dtype=np.bool_)
    out = K.advance_tubes(
        c, tv, float(t), float(dt), int(substeps), params._packed, params._target3, dim,
        bool(params.literal_sif), bool(params.hold_after_arrival), float(params.gap_fraction),
        K.pad3(obstacles.positions), K.pad3(vel), np.ascontiguousarray(obstacles.radii, float),
        np.ascontiguousarray(obstacles.mask, dtype=np.bool_), np.zeros(n + 1, dtype=np.int64),
        np.zeros(1, dtype=np.int64), c, np.zeros(n), False, 0.5 * float(params.r_max.max()),
        False, True, capped, np.empty(K.scratch_size(n, obstacles.slots)), np.full(n, -1.0),
        np.zeros(n))
    soft, hard = out[9], out[10]
    return c[:, :dim].copy(), tv[:, :dim].copy(), int(soft), int(hard), capped


class Shortfalls(NamedTuple):
    """How far one sub-step falls short of each guarantee of the velocity filter
    (<= 0 where it holds); -inf where a guarantee does not apply."""

    pairs: np.ndarray       # (n, n)
    obstacles: np.ndarray   # (n, M)
    speed: np.ndarray       # (n,)
    accel: np.ndarray       # (n,)


def filter_shortfalls(c0, v0, c1, t, h, params, obstacles) -> Shortfalls:
    """The guarantees of one sub-step c0 -> c1 of length h (tube velocities v0 at its
    start), computed from the inputs alone (docs/decisions.md #3, #9, #15):

    * pairs: the barrier gap g = ||c_k - c_l|| - (r_min,k + r_min,l) becomes at least
      (1 - theta (2 - phi_kl - phi_lk)) g: each tube closes at most its part,
      1 - phi of theta g, and the shares add up to one unless literal; a crossed
      gap (g < 0) so reopens by theta of its depth at least;
    * obstacles: the gap to the obstacle where its velocity takes it, o + v h, becomes
      at least 1 - theta of the gap to its path over the sweep time T (o + s v,
      0 <= s <= T; T = (r_o + r_min) / v_cap, order 2 at least sqrt(2 (r_o + r_min)/a));
      a crossed one reopens by theta of its depth, order 2 by at most h sqrt(2 theta a depth);
    * speed: |Delta| <= min(max_step, v_cap h);
    * accel (order 2): |Delta - v0 h| <= a h^2."""
    theta = params.gap_fraction
    r_min = params.r_min
    dist0 = np.linalg.norm(c0[:, None] - c0[None], axis=-1)
    dist1 = np.linalg.norm(c1[:, None] - c1[None], axis=-1)
    margin = r_min[:, None] + r_min[None, :]
    phi = R.shares_reference(params.social, params.t_c, t, params.b, params.literal_sif)
    keep = 1.0 - theta * (2.0 - phi - phi.T)
    gap0 = dist0 - margin
    pairs = keep * gap0 - (dist1 - margin)
    np.fill_diagonal(pairs, -np.inf)
    vel = obstacles.velocities
    vel = np.zeros_like(obstacles.positions) if vel is None else vel
    rel = c0[:, None, :] - obstacles.positions
    speed2 = np.einsum("kmd,kmd->km", vel, vel)
    # the sweep time of docs/decisions.md #3: r_o + r_min sideways at the speed cap,
    # order 2 at least from rest at the acceleration cap
    side = obstacles.radii + r_min[:, None]
    with np.errstate(divide="ignore"):
        span = np.maximum(side / params.max_speed[:, None],
                          np.sqrt(2.0 * side / params.max_accel[:, None]))
    ahead = np.where(speed2 > 0.0, np.clip(np.einsum("kmd,kmd->km", rel, vel)
                                           / np.where(speed2 > 0.0, speed2, 1.0), 0.0, span), 0.0)
    path_gap = np.linalg.norm(rel - ahead[..., None] * vel, axis=-1) - side
    new_gap = np.linalg.norm(c1[:, None, :] - (obstacles.positions + h * vel), axis=-1) \
        - obstacles.radii - r_min[:, None]
    # a crossed path gap reopens by theta of its depth, for order 2 no faster than the
    # speed sqrt(2 theta a depth) the acceleration cap builds over the depth
    depth = np.maximum(-path_gap, 0.0)
    a = np.where(np.isfinite(params.max_accel), params.max_accel, np.inf)[:, None]
    with np.errstate(invalid="ignore"):
        reopen = np.minimum(theta * depth, h * np.sqrt(2.0 * theta * a * depth))
    reopen = np.where(depth > 0.0, reopen, 0.0)
    required = np.where(path_gap < 0.0, path_gap + reopen, (1.0 - theta) * path_gap)
    obs = np.where(obstacles.mask, required - new_gap, -np.inf)
    delta = c1 - c0
    step = np.minimum(params.max_step, params.max_speed * h)
    speed = np.linalg.norm(delta, axis=1) - step
    finite = np.isfinite(params.max_accel)
    accel = np.where(finite, np.linalg.norm(delta - v0 * h, axis=1)
                     - np.where(finite, params.max_accel, 0.0) * h * h, -np.inf)
    return Shortfalls(pairs, obs, speed, accel)
