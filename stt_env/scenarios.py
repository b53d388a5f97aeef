"""Scenarios with the paper's parameters (paper section "Case Studies" and the comparison protocol).

``names()`` lists them; ``make(name, dim=..., rng=..., **kw)`` builds a
validated :class:`~stt_env.task.Task`. Every keyword is checked: an unknown
key raises ``ValueError`` listing the valid ones, and the task is run through
:func:`~stt_env.task.validate_task`.

Keywords every scenario takes (``None`` keeps the scenario's value):
``order`` (1 or 2), ``social`` (scalar or per agent), ``t_c`` (scalar or per
agent), ``body_radius``, ``action_bound``, ``sensing_range``, ``horizon`` (s).

Every keyword is checked where it enters, with :mod:`stt_env.validation`: a
bad value raises ``ValueError`` (or a ``TypeError`` that is also one) naming
the keyword and what it accepts; counts are integers (``n_agents=2.5`` is an
error), sizes finite and capped. A layout that cannot be drawn (agents that do
not fit, start balls that overlap) raises after a bounded number of tries, and
every error from building or validating a task names the keywords given.
"""

from __future__ import annotations

import math
import reprlib

import numpy as np

from . import validation as check
from .dynamics import disturbance_rate_bound
from .timing import default_tightness, lone_time_optimal
from .obstacles import ObstacleSet
from .task import Task, validate_task

COMMON = ("order", "social", "t_c", "tightness", "body_radius", "action_bound", "sensing_range", "horizon")


def _n_agents(value) -> int:
    return check.integer("n_agents", value, 1, check.MAX_AGENTS)


def _paper_social(n: int) -> np.ndarray:
    """Agents 1 and 5 (indices 0, 4, ...) egoistic s = 0.1, the rest altruistic 0.99."""
    return np.where(np.arange(n) % 4 == 0, 0.1, 0.99)


def _swap_circle(rng, n_agents=8, circle_radius=8.0, ball_radius=1.2):
    """n agents evenly on a circle swap to the antipodes (paper Fig. 2d)."""
    n = _n_agents(n_agents)
    circle_radius = check.positive("circle_radius", circle_radius)
    ball_radius = check.positive("ball_radius", ball_radius)
    ang = 2 * np.pi * np.arange(n) / n
    start = circle_radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return dict(
        dim=2, start=start, target=-start, ball_radius=ball_radius,
        t_c=5.0 + np.arange(n), social=_paper_social(n), body_radius=0.3,
        order=1, action_bound=10.0, obstacles=ObstacleSet.empty(2),
        horizon=float(5.0 + n - 1 + 3.0), sensing_range=3.0, bounds=None, walls=False,
    )


def _swap_cube(rng, cube_side=8.0, ball_radius=1.2):
    """8 UAVs at the corners of a cube swap to the diagonally opposite corner."""
    h = check.positive("cube_side", cube_side) / 2.0
    ball_radius = check.positive("ball_radius", ball_radius)
    corners = np.array([[x, y, z] for z in (-h, h) for y in (-h, h) for x in (-h, h)])
    # Every agent's target is the opposite corner (-start); agents 1 and 5 (the
    # egoistic pair of the paper) are each other's opposite corners.
    start = corners[[0, 1, 3, 2, 7, 6, 4, 5]]
    n = 8
    return dict(
        dim=3, start=start, target=-start, ball_radius=ball_radius,
        t_c=np.where(np.arange(n) == 0, 20.0, 25.0), social=_paper_social(n), body_radius=0.25,
        order=2, action_bound=3.0, obstacles=ObstacleSet.empty(3),
        horizon=28.0, sensing_range=3.0, bounds=None, walls=False,
    )


ARENA_SIZE = (2.72, 3.825)


def _arena_obstacles(rng, radius=0.18, speed=0.12, carousel_radius=0.8):
    """Four moving obstacles (projector blobs) on a carousel about the arena centre:
    one orbit, a quarter turn apart, so they never squeeze a tube between two of
    them (surface gap 2 R sin(pi/4) - 2 r_o = 0.77 m > a tube diameter) and never
    come near the robots' start and target corners. Random phase per episode."""
    w, h = ARENA_SIZE
    centre = np.array([w / 2, h / 2])
    phase = rng.uniform(0, 2 * np.pi)
    omega = speed / carousel_radius
    specs = [dict(kind="orbit", centre=centre, orbit_radius=carousel_radius, omega=omega,
                  phase=phase + j * np.pi / 2, radius=radius) for j in range(4)]
    return ObstacleSet.build(2, specs)


def _arena(rng, obstacle_radius=0.18, obstacle_speed=0.12):
    """Hardware replica: 2 robots swap corners of a 2.72 x 3.825 m arena among 4
    moving obstacles (paper Fig. hardware).

    Action bound 2 m/s (the paper gives none): the smallest round bound whose
    guaranteed speed g_min u_max - f_max - w_max leaves the tube faster than the
    0.12 m/s obstacles under every comparison condition (randomized dynamics at the
    env's default g_min = 0.5 and f_max, disturbance 0.1 x the bound;
    docs/feasibility.md). With the former 0.5 m/s the drift alone could beat the
    input and no t_c was feasible."""
    obstacle_radius = check.positive("obstacle_radius", obstacle_radius)
    obstacle_speed = check.nonnegative("obstacle_speed", obstacle_speed)
    w, h = ARENA_SIZE
    start = np.array([[0.45, 0.45], [w - 0.45, h - 0.45]])
    return dict(
        dim=2, start=start, target=start[::-1].copy(), ball_radius=0.3,
        t_c=120.0, social=np.array([0.7, 0.3]), body_radius=0.1, order=1, action_bound=2.0,
        obstacles=_arena_obstacles(rng, obstacle_radius, obstacle_speed),
        horizon=125.0, sensing_range=1.0, bounds=np.array([[0.0, 0.0], [w, h]]), walls=True,
    )


def _narrow_passage(rng, gap=None, half_length=4.0, wall_radius=0.3, wall_extent=5.0,
                    social_range=None, lateral_jitter=0.0, gap_range=None, wall_columns=1,
                    approach_range=None):
    """2 robots swap through a gap in a wall of static balls that fits one tube.

    ``wall_columns=k`` builds the wall from k columns of balls ``wall_radius``
    apart (each ball overlaps its neighbours by half, so the channel's sides
    are nearly flat; touching balls would leave dips wide enough to pass in),
    and the gap becomes a channel ``wall_radius * (k + 1)`` long. With one
    column the pinch is a point, and two robots slip past each other staggered
    even through a gap narrower than their two bodies; in a long channel that
    narrow one of them has to wait outside.

    ``social_range=(lo, hi)`` draws each robot's social index uniformly from it
    at every reset (the default is the paper's fixed pair 0.1 / 0.9), so which
    side is egoistic changes from episode to episode: a learner must read the
    indices to know who goes first. ``lateral_jitter=j`` draws every start and
    target height uniformly in [-j, j] (default 0: both on the gap's axis).
    ``approach_range=(lo, hi)`` draws each robot's start distance from the
    wall's centre line independently from U[lo, hi] (targets stay
    ``half_length`` beyond the wall): the robots then often reach the gap at
    different times, so a learner meets "the gap is taken" as well as the
    simultaneous arrival (default: both start ``half_length`` away)."""
    body_radius, ball_radius = 0.15, 0.6
    half_length = check.positive("half_length", half_length)
    wall_radius = check.positive("wall_radius", wall_radius)
    wall_extent = check.positive("wall_extent", wall_extent)
    wall_columns = check.integer("wall_columns", wall_columns, 1, check.MAX_OBSTACLES)
    j = check.real("lateral_jitter", lateral_jitter, 0.0, wall_extent, high_open=True)
    start = np.array([[-half_length, 0.0], [half_length, 0.0]])
    target = start[::-1].copy()
    if j > 0.0:
        start[:, 1] = rng.uniform(-j, j, size=2)
        target[:, 1] = rng.uniform(-j, j, size=2)
    if social_range is None:
        social = np.array([0.1, 0.9])
    else:
        lo, hi = check.interval("social_range", social_range, 0.0, 1.0, low_open=True, high_open=True)
        social = rng.uniform(lo, hi, size=2)
    if gap_range is None:
        gap = 1.1 if gap is None else check.positive("gap", gap)
        narrowest = gap
    else:
        if gap is not None:
            raise ValueError("give either gap or gap_range, not both")
        lo, hi = check.interval("gap_range", gap_range, 0.0, check.LARGE, low_open=True)
        gap, narrowest = float(rng.uniform(lo, hi)), lo
    if approach_range is not None:
        lo, hi = check.interval("approach_range", approach_range, 0.0, check.LARGE)
        clear_of_wall = wall_radius * (wall_columns + 1) / 2 + ball_radius  # start ball off the wall
        if not clear_of_wall <= lo <= hi:
            raise ValueError(f"approach_range must satisfy {clear_of_wall:.2f} <= lo <= hi "
                             f"(start ball clear of the wall), got {approach_range}")
        start[:, 0] = np.array([-1.0, 1.0]) * rng.uniform(lo, hi, size=2)
    columns = wall_radius * (np.arange(int(wall_columns)) - (wall_columns - 1) / 2.0)
    # balls per side and column: every k with narrowest/2 + wall_radius (1 + 2k) <= wall_extent
    bound = max(0.0, (wall_extent - narrowest / 2 - wall_radius) / (2 * wall_radius)) + 2
    if 2 * bound * wall_columns > check.MAX_OBSTACLES:
        raise ValueError(f"wall_extent / wall_radius / wall_columns ask for about {2 * bound * wall_columns:.3g} "
                         f"wall balls, more than {check.MAX_OBSTACLES}; shorten wall_extent or widen wall_radius")
    per_side = 0
    while per_side < bound and narrowest / 2 + wall_radius * (1 + 2 * per_side) <= wall_extent:
        per_side += 1
    ys = []
    for k in range(per_side):
        y = gap / 2 + wall_radius * (1 + 2 * k)
        ys += [y, -y]
    specs = [dict(kind="static", position=(float(xx), yy), radius=wall_radius) for xx in columns for yy in ys]
    return dict(
        dim=2, start=start, target=target, ball_radius=ball_radius,
        t_c=16.0, social=social, body_radius=body_radius, order=1, action_bound=3.0,
        obstacles=ObstacleSet.build(2, specs), horizon=20.0, sensing_range=2.0,
        bounds=None, walls=False,
    )


MAX_DART_BATCHES = 200  # rejection sampling of _random_points gives up after this many batches


def _random_points(rng, n, dim, extent, min_sep, shape="cube", keyword="the extent"):
    """n points with pairwise distance >= min_sep, uniform in a cube of side
    ``extent`` or a ball of diameter ``extent``, by dart throwing on a grid
    of the kept points (:class:`stt_env.spatial.DartBoard`: O(1) per dart, O(n) memory).

    Bounded: a layout the volume cannot hold (n disjoint balls of radius
    min_sep / 2 inside the region grown by min_sep / 2) raises at once, and any
    other raises after :data:`MAX_DART_BATCHES` batches of darts; the error
    names ``keyword``, the keyword that sized the region."""
    from .spatial import DartBoard

    ball_volume = math.pi ** (dim / 2) / math.gamma(dim / 2 + 1)  # of the unit ball
    region = (extent + min_sep) ** dim if shape == "cube" else ball_volume * ((extent + min_sep) / 2) ** dim
    fail = (f"cannot place {n} agents {min_sep:.3g} m apart in a {shape} of size {extent:.3g}; "
            f"enlarge {keyword} or lower n_agents")
    if n * ball_volume * (min_sep / 2) ** dim > region:
        raise ValueError(fail + " (they do not fit)")
    board = DartBoard(n, dim, -extent / 2, extent / 2, min_sep)
    tries = 0
    while board.count < n:
        batch = rng.uniform(-extent / 2, extent / 2, size=(max(64, 2 * (n - board.count)), dim))
        if shape == "ball":
            batch = batch[np.linalg.norm(batch, axis=1) <= extent / 2]
        board.throw(batch)
        tries += 1
        if tries > MAX_DART_BATCHES and board.count < n:
            raise ValueError(fail + f" ({board.count} placed after {MAX_DART_BATCHES} batches of darts)")
    return board.pts


def _pair_targets(rng, start):
    """Targets that swap nearby agents pairwise (a 3-cycle takes an odd one out):
    the crowd stays spread out, unlike an antipodal swap through one point."""
    from .spatial import nearest_distances, neighbours_within, pair_up

    n = start.shape[0]
    order = rng.permutation(n)
    partner = np.full(n, -1)
    radius = 4.0 * np.median(nearest_distances(start)) if n > 1 else 1.0
    offsets, index, _ = neighbours_within(start, start, radius, radius)
    pair_up(order, offsets, index, partner)
    single = np.nonzero(partner < 0)[0]
    target = start.copy()
    paired = partner >= 0
    target[paired] = start[partner[paired]]
    for k in single:  # join a pair as a 3-cycle k -> a -> b -> k
        d = np.linalg.norm(start[paired] - start[k], axis=1)
        a = np.nonzero(paired)[0][np.argmin(d)]
        b = partner[a]
        target[k], target[a], target[b] = start[a], start[b], start[k]
        paired[[a, b]] = False  # a pair used once
    return target


MAX_LAYOUT_TRIES = 50  # random_swap redraws a layout without room for its obstacles this often


OBSTACLE_SHARE = 1.0 / 16.0   # random_swap: moving obstacles fill this share of their ball


def obstacle_ball(n_obstacles, obstacle_radius, dim):
    """Radius of the central ball random_swap's orbiting obstacles stay in: the
    obstacles' volume is OBSTACLE_SHARE of it, so a tube meets a field of moving
    obstacles, not a wall of them (with 8 obstacles of 0.4 m in 2D: 4.9 m)."""
    if n_obstacles == 0:
        return 0.0
    return obstacle_radius * (1.0 + (n_obstacles / OBSTACLE_SHARE) ** (1.0 / dim))


def _random_swap_starts(rng, n, dim, layout, spacing, radius_range, side_range, clear=0.0):
    """random_swap's start points: a ring of random radius (2D ``ring``), a disc
    (2D ``disc``) or a cube of random side (3D). ``clear`` > 0 keeps them that far
    from the centre: the ring's radius is at least ``clear``, and disc or cube points
    are pushed radially out by it (p -> p + clear p/|p|, which never brings two
    points closer)."""
    if dim == 2 and layout == "ring":
        lo = max(3.0, n * spacing / (2 * np.pi), clear)
        rlo, rhi = radius_range if radius_range is not None else (lo, 1.5 * lo)
        R = rng.uniform(rlo, rhi)
        ang = 2 * np.pi * np.arange(n) / n + rng.uniform(0, 2 * np.pi)
        return R * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    if dim == 2:
        lo = max(3.0, 1.2 * spacing * np.sqrt(n))  # disc radius for ~1/3 packing
        rlo, rhi = radius_range if radius_range is not None else (lo, 1.5 * lo)
        pts = _random_points(rng, n, dim, 2 * rng.uniform(rlo, rhi), spacing, shape="ball",
                             keyword="radius_range")
    else:
        lo = max(6.0, 1.8 * spacing * n ** (1 / 3))
        slo, shi = side_range if side_range is not None else (lo, 1.5 * lo)
        pts = _random_points(rng, n, dim, rng.uniform(slo, shi), spacing, keyword="side_range")
    if clear > 0.0:
        norm = np.linalg.norm(pts, axis=1, keepdims=True)
        pts = pts + clear * pts / np.maximum(norm, 1e-12)
    return pts


def _random_swap(rng, dim=2, n_agents=5, radius_range=None, side_range=None, ball_radius=0.5,
                 speed=1.0, n_obstacles=0, obstacle_radius=0.4, layout="ring", swap="antipodal"):
    """Paper Part 2 protocol: agents start on a circle of random radius (2D) or at
    random points of a cube of random side (3D) and swap to the antipodal point.

    For crowds: ``layout="disc"`` (2D) draws the starts uniformly in a disc whose
    area grows with n (constant density), and ``swap="pairs"`` swaps nearby
    agents pairwise instead of sending everyone through the centre.
    Default prescribed time: common t_c = 2 * travel / speed (at least 5 s);
    default social indices uniform in [0.1, 0.9]; optional orbiting obstacles
    about the centre, on orbits inside a central ball sized so that they fill
    1/16 of it (``obstacle_ball``), which the starts and targets keep clear of
    (unless ``radius_range`` / ``side_range`` fix the layout's size)."""
    n = _n_agents(n_agents)
    check.choice("layout", layout, ("ring", "disc"))
    check.choice("swap", swap, ("antipodal", "pairs"))
    if radius_range is not None:
        radius_range = check.interval("radius_range", radius_range, 0.0, check.LARGE, low_open=True)
    if side_range is not None:
        side_range = check.interval("side_range", side_range, 0.0, check.LARGE, low_open=True)
    ball_radius = check.positive("ball_radius", ball_radius)
    speed = check.positive("speed", speed)
    n_obstacles = check.integer("n_obstacles", n_obstacles, 0, check.MAX_OBSTACLES)
    obstacle_radius = check.positive("obstacle_radius", obstacle_radius)
    spacing = 2 * ball_radius + 0.6  # centre spacing that keeps balls apart
    # Obstacles orbit inside a central ball (obstacle_ball) that the starts keep
    # clear of, with clearance; a layout whose starts still leave no room (given
    # radius_range or side_range) is redrawn at most MAX_LAYOUT_TRIES times.
    ball = obstacle_ball(n_obstacles, obstacle_radius, dim)
    clear = ball + ball_radius + 0.5 if n_obstacles and radius_range is None \
        and side_range is None else 0.0
    for _ in range(MAX_LAYOUT_TRIES):
        start = _random_swap_starts(rng, n, dim, layout, spacing, radius_range, side_range,
                                    clear)
        inner = np.linalg.norm(start, axis=1).min() - ball_radius - obstacle_radius - 0.5
        if n_obstacles == 0 or inner > 0.5:
            break
    else:
        raise ValueError(f"no room for obstacles inside the agents' starts in {MAX_LAYOUT_TRIES} "
                         f"layouts; lower n_obstacles or obstacle_radius, or enlarge "
                         f"{'radius_range' if dim == 2 else 'side_range'}")
    target = -start if swap == "antipodal" else _pair_targets(rng, start)
    specs = []
    reach = min(inner, ball - obstacle_radius) if n_obstacles else 0.0
    for _ in range(n_obstacles):
        orbit = rng.uniform(0.3, 1.0) * reach
        spec = dict(kind="orbit", centre=np.zeros(dim), orbit_radius=orbit,
                    omega=rng.choice([-1, 1]) * speed * 0.5 / max(orbit, 1e-9),
                    phase=rng.uniform(0, 2 * np.pi), radius=obstacle_radius)
        if dim == 3:
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            spec.update(e1=q[:, 0], e2=q[:, 1])
        specs.append(spec)
    travel = np.linalg.norm(target - start, axis=1).max() / 2.0
    t_c = max(5.0, 2.0 * travel / speed)
    return dict(
        dim=dim, start=start, target=target, ball_radius=ball_radius, t_c=t_c,
        social=rng.uniform(0.1, 0.9, size=n), body_radius=0.15, order=1 if dim == 2 else 2,
        action_bound=3.0 * speed, obstacles=ObstacleSet.build(dim, specs),
        horizon=t_c + 3.0, sensing_range=2.5 * ball_radius + 1.0, bounds=None, walls=False,
    )


def _crowd(rng, dim=2, n_agents=40, n_obstacles=120, field=40.0, ball_radius=0.5,
           obstacle_radius=0.3, obstacle_speed=0.3, speed=1.0):
    """Two streams of agents cross a field through many moving obstacles.

    Half the agents start on the left edge and go to the right edge, half the
    other way; ``n_obstacles`` balls bounce at ``obstacle_speed`` inside the
    middle band, which never reaches the start and target strips."""
    n = _n_agents(n_agents)
    n_obstacles = check.integer("n_obstacles", n_obstacles, 0, check.MAX_OBSTACLES)
    field = check.positive("field", field)
    ball_radius = check.positive("ball_radius", ball_radius)
    obstacle_radius = check.positive("obstacle_radius", obstacle_radius)
    obstacle_speed = check.nonnegative("obstacle_speed", obstacle_speed)
    speed = check.positive("speed", speed)
    spacing = 2 * ball_radius + 0.6
    lanes = int(field // spacing)
    if lanes < 1:
        raise ValueError(f"field ({field:g} m) is narrower than one lane ({spacing:g} m = 2 ball_radius + 0.6)")
    if lanes ** (dim - 1) > MAX_CROWD_CELLS:
        raise ValueError(f"field ({field:g} m) has {lanes ** (dim - 1):.3g} lanes per rank, more than "
                         f"{MAX_CROWD_CELLS}; shrink field or widen ball_radius")
    per_side = (n + 1) // 2
    rows = int(np.ceil(per_side / lanes ** (dim - 1)))  # ranks of agents in each strip
    strip = rows * spacing + 1.0
    if strip > field / 4:
        raise ValueError(f"{n} agents do not fit the field's edges; enlarge field")
    cells = np.array(list(np.ndindex(*([rows] + [lanes] * (dim - 1)))), float)
    cells = cells[rng.permutation(len(cells))[:per_side]]
    lateral = (cells[:, 1:] + 0.5) * spacing - lanes * spacing / 2
    depth = field / 2 - 0.5 - (cells[:, 0] + 0.5) * spacing
    start = np.zeros((n, dim))
    left, right = np.arange(0, n, 2), np.arange(1, n, 2)
    start[left, 0], start[left, 1:] = -depth[: len(left)], lateral[: len(left)]
    start[right, 0], start[right, 1:] = depth[: len(right)], lateral[: len(right)]
    target = start.copy()
    target[:, 0] = -start[:, 0]
    band = field / 2 - strip - ball_radius - obstacle_radius - 0.5
    lo = np.full(dim, -field / 2)
    hi = np.full(dim, field / 2)
    lo[0], hi[0] = -band, band
    if n_obstacles and band <= obstacle_radius:
        raise ValueError(f"no middle band for the obstacles (half width {band:.3g} m <= obstacle_radius); "
                         f"enlarge field or lower n_agents, ball_radius, obstacle_radius")
    specs = []
    for _ in range(n_obstacles):
        heading = rng.normal(size=dim)
        specs.append(dict(kind="linear", position=rng.uniform(lo + obstacle_radius, hi - obstacle_radius),
                          velocity=obstacle_speed * heading / np.linalg.norm(heading),
                          box=(lo, hi), radius=obstacle_radius))
    t_c = max(5.0, 1.5 * field / speed)
    return dict(
        dim=dim, start=start, target=target, ball_radius=ball_radius, t_c=t_c,
        social=rng.uniform(0.1, 0.9, size=n), body_radius=0.15, order=1 if dim == 2 else 2,
        action_bound=3.0 * speed, obstacles=ObstacleSet.build(dim, specs), horizon=t_c + 3.0,
        sensing_range=2.5 * ball_radius + 1.0, bounds=None, walls=False,
    )


MAX_CROWD_CELLS = 10 ** 6  # start cells per rank of the crowd layout (memory cap)

_BUILDERS = {
    "swap_circle": (_swap_circle, (2,)),
    "swap_cube": (_swap_cube, (3,)),
    "arena": (_arena, (2,)),
    "narrow_passage": (_narrow_passage, (2,)),
    "random_swap": (_random_swap, (2, 3)),
    "crowd": (_crowd, (2, 3)),
}


def _prescribe(raw: dict, order: int, n: int, bounds: dict, tightness: float | None) -> None:
    """The prescribed times of the policy-neutral rule t_c = k t_opt(A) (in place;
    stt_env.timing).  ``tightness`` None: the scenario's own t_c stays for every
    agent whose value is at least ``DEFAULT_TIGHTNESS`` t_opt(A), the others are
    raised to it (a common t_c stays common).  ``tightness`` k given: t_c = k
    t_opt(A) exactly, common (the longest t_opt of the team) where the scenario's
    t_c is common, per agent where it is staggered.  The horizon moves by as much
    as the latest t_c."""
    bound = check.per_agent("action_bound", raw["action_bound"], n, 0.0, check.LARGE, low_open=True)
    k = default_tightness(order) if tightness is None else tightness
    need = k * lone_time_optimal(order, raw["start"], raw["target"], bound, bounds.get("g_min", 1.0),
                                 bounds.get("f_max", 0.0), bounds.get("w_max", 0.0))
    if not np.all(np.isfinite(need)):
        if tightness is not None:
            raise ValueError(f"tightness={tightness!r}: some agent has no authority (g_min u_max <= "
                             "f_max + w_max), so no t_c is k times its time-optimal manoeuvre")
        return   # no authority: no t_c helps; keep the scenario's (a feasibility check says so)
    old = check.per_agent("t_c", raw["t_c"], n, -check.LARGE, check.LARGE)
    common = np.ndim(raw["t_c"]) == 0
    if tightness is None:
        need = np.ceil(need * 10.0) / 10.0                       # 0.1 s above
        new = np.maximum(old, need.max()) if common else np.maximum(old, need)
    else:
        new = np.full(n, need.max()) if common else need
    if np.any(new != old):
        raw["t_c"] = float(new[0]) if common else new
        raw["horizon"] = float(raw["horizon"]) + float(new.max() - old.max())


def names() -> list[str]:
    return sorted(_BUILDERS)


def dims(name: str) -> tuple[int, ...]:
    """The dimensions a scenario exists in."""
    return _BUILDERS[check_name(name)][1]


def check_name(name: str) -> str:
    """``name`` if it is a scenario's name; else ``ValueError`` listing the valid ones."""
    if not isinstance(name, str):
        raise check.KeywordTypeError(f"scenario must be a name (str), one of {names()}; got {name!r}")
    if name not in _BUILDERS:
        raise ValueError(f"unknown scenario {name!r}; valid: {names()}")
    return name


def valid_kwargs(name: str) -> list[str]:
    import inspect

    builder, _ = _BUILDERS[check_name(name)]
    own = [p for p in inspect.signature(builder).parameters if p not in ("rng", "dim")]
    return sorted(own + list(COMMON))


def make(name: str, dim: int | None = None, rng: np.random.Generator | int | None = None, *,
         known_bounds: dict | None = None, **kw) -> Task:
    """Build the validated task of scenario ``name`` in ``dim`` dimensions.

    ``rng`` is a ``numpy.random.Generator`` or a seed (random layouts and
    obstacle motions are drawn from it; nothing global is touched).

    ``known_bounds`` (``g_min``, ``f_max``, ``w_max``; the env passes its own):
    unless ``t_c`` is given, the prescribed times follow the policy-neutral rule
    t_c = k t_opt(A) of :mod:`stt_env.timing` (A the authority these bounds and
    the action bound leave, t_opt(A) the lone agent's time-optimal manoeuvre):
    with ``tightness=k`` exactly k t_opt(A); without, the scenario's own value
    for every agent where it is at least ``DEFAULT_TIGHTNESS`` t_opt(A), that
    for the others (a common t_c stays common).  The horizon moves with the
    latest t_c (docs/feasibility.md)."""
    builder, allowed_dims = _BUILDERS[check_name(name)]
    dim = allowed_dims[0] if dim is None else check.integer("dim", dim)
    if dim not in allowed_dims:
        where = " and ".join(f"{d}D" for d in allowed_dims)
        raise ValueError(f"scenario {name!r} exists in {where}, not in {dim}D")
    valid = valid_kwargs(name)
    unknown = sorted(set(kw) - set(valid))
    if unknown:
        raise ValueError(f"unknown keyword(s) {unknown} for scenario {name!r}; valid: {valid}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    own = {k: v for k, v in kw.items() if k not in COMMON and v is not None}
    if len(allowed_dims) > 1:
        own["dim"] = dim
    try:
        task = _build(name, dim, builder(rng, **own), own, kw, known_bounds)
        validate_task(task)
    except ValueError as err:  # name the keywords that led here (a TypeError names its own)
        if isinstance(err, TypeError):
            raise
        given = ", ".join(f"{k}={reprlib.repr(v)}" for k, v in kw.items() if v is not None)
        raise ValueError(f"scenario {name!r}{' with ' + given if given else ''}: {err}") from None
    return task


def specs(name: str, dim: int | None = None, rng: np.random.Generator | int | None = 0, *,
          dt: float = 0.02, known_bounds: dict | None = None, **kw) -> list:
    """The per-agent task specs (:class:`stt_env.task.TaskSpec`) of ``make(name, ...)``,
    as the env publishes them: for policies and tests that run without an env.
    ``known_bounds`` (``g_min``, ``f_max``, ``w_max``) are both published and used
    for the default t_c, as the env does."""
    task = make(name, dim, rng, known_bounds=known_bounds, **kw)
    bounds = {key: float(v) for key, v in (known_bounds or {}).items()}
    if "w_rate_max" not in bounds:          # as the env publishes it
        bounds["w_rate_max"] = disturbance_rate_bound(bounds.get("w_max", 0.0), task.dim)
    return [task.agent_spec(k, dt, **bounds) for k in range(task.n_agents)]


def _build(name: str, dim: int, raw: dict, own: dict, kw: dict,
           known_bounds: dict | None = None) -> Task:
    """The task of a builder's output ``raw``, with the common keywords of ``kw``
    (checked here: they enter here) in place of the scenario's values."""
    for key in COMMON:
        if key != "tightness" and kw.get(key) is not None:
            raw[key] = kw[key]
    n = raw["start"].shape[0]
    order = check.integer("order", raw["order"])
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2 (strict-feedback order N), got {order}")
    # type-checked before the prescribed times add to it; its new value is checked below
    raw["horizon"] = check.positive("horizon", raw["horizon"])
    tightness = kw.get("tightness")
    if tightness is not None:
        if kw.get("t_c") is not None:
            raise ValueError("give t_c or tightness, not both (tightness sets t_c = k t_opt(A))")
        tightness = check.positive("tightness", tightness)
    if kw.get("t_c") is None:
        _prescribe(raw, order, n, known_bounds or {}, tightness)
    big = check.LARGE
    task = Task(
        name=name, dim=dim, start=np.asarray(raw["start"], float),
        start_radius=check.per_agent("ball_radius", raw["ball_radius"], n, 0.0, big, low_open=True),
        target=np.asarray(raw["target"], float),
        target_radius=check.per_agent("ball_radius", raw["ball_radius"], n, 0.0, big, low_open=True),
        # t_c > 0 and social in (0, 1) are the paper's rules: validate_task names them
        t_c=check.per_agent("t_c", raw["t_c"], n, -big, big),
        social=check.per_agent("social", raw["social"], n, -big, big),
        body_radius=check.per_agent("body_radius", raw["body_radius"], n, check.MIN_BODY_RADIUS, big),
        order=order,
        action_bound=check.per_agent("action_bound", raw["action_bound"], n, 0.0, big, low_open=True),
        obstacles=raw["obstacles"], horizon=check.positive("horizon", raw["horizon"]),
        sensing_range=check.positive("sensing_range", raw["sensing_range"]), bounds=raw["bounds"],
        walls=bool(raw["walls"]), meta={k: v for k, v in own.items()},
    )
    if kw.get("t_c") is not None and kw.get("horizon") is None:
        task.horizon = float(task.t_c.max() + 3.0)
    return task
