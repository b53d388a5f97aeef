"""Scenarios with the paper's parameters (DESIGN §5).

``names()`` lists them; ``make(name, dim=..., rng=..., **kw)`` builds a
validated :class:`~stt_env.task.Task`. Every keyword is checked: an unknown
key raises ``ValueError`` listing the valid ones, and the task is run through
:func:`~stt_env.task.validate_task`.

Keywords every scenario takes (``None`` keeps the scenario's value):
``order`` (1 or 2), ``social`` (scalar or per agent), ``t_c`` (scalar or per
agent), ``body_radius``, ``action_bound``, ``sensing_range``, ``horizon`` (s).
"""

from __future__ import annotations

import numpy as np

from .obstacles import ObstacleSet
from .task import Task, validate_task

COMMON = ("order", "social", "t_c", "body_radius", "action_bound", "sensing_range", "horizon")


def _per_agent(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have one entry per agent ({n}), got shape {arr.shape}")
    return arr.copy()


def _paper_social(n: int) -> np.ndarray:
    """Agents 1 and 5 (indices 0, 4, ...) egoistic s = 0.1, the rest altruistic 0.99."""
    return np.where(np.arange(n) % 4 == 0, 0.1, 0.99)


def _swap_circle(rng, n_agents=8, circle_radius=8.0, ball_radius=1.2):
    """n agents evenly on a circle swap to the antipodes (paper Fig. 2d)."""
    n = int(n_agents)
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
    h = cube_side / 2.0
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
    moving obstacles (paper Fig. hardware)."""
    w, h = ARENA_SIZE
    start = np.array([[0.45, 0.45], [w - 0.45, h - 0.45]])
    return dict(
        dim=2, start=start, target=start[::-1].copy(), ball_radius=0.3,
        t_c=120.0, social=np.array([0.7, 0.3]), body_radius=0.1, order=1, action_bound=0.5,
        obstacles=_arena_obstacles(rng, obstacle_radius, obstacle_speed),
        horizon=125.0, sensing_range=1.0, bounds=np.array([[0.0, 0.0], [w, h]]), walls=True,
    )


def _narrow_passage(rng, gap=1.1, half_length=4.0, wall_radius=0.3, wall_extent=5.0):
    """2 robots swap through a gap in a wall of static balls that fits one tube."""
    start = np.array([[-half_length, 0.0], [half_length, 0.0]])
    ys = []
    y = gap / 2 + wall_radius
    while y <= wall_extent:
        ys += [y, -y]
        y += 2 * wall_radius
    specs = [dict(kind="static", position=(0.0, yy), radius=wall_radius) for yy in ys]
    return dict(
        dim=2, start=start, target=start[::-1].copy(), ball_radius=0.6,
        t_c=16.0, social=np.array([0.1, 0.9]), body_radius=0.15, order=1, action_bound=3.0,
        obstacles=ObstacleSet.build(2, specs), horizon=20.0, sensing_range=2.0,
        bounds=None, walls=False,
    )


def _random_points(rng, n, dim, side, min_sep, tries=200):
    """n points in a cube of the given side with pairwise distance >= min_sep."""
    pts = np.empty((0, dim))
    while pts.shape[0] < n:
        for _ in range(tries):
            p = rng.uniform(-side / 2, side / 2, size=dim)
            if pts.shape[0] == 0 or np.min(np.linalg.norm(pts - p, axis=1)) >= min_sep:
                pts = np.vstack([pts, p])
                break
        else:
            raise ValueError(f"cannot place {n} agents {min_sep} m apart in a cube of side {side}; "
                             "enlarge side_range")
    return pts


def _random_swap(rng, dim=2, n_agents=5, radius_range=None, side_range=None, ball_radius=0.5,
                 speed=1.0, n_obstacles=0, obstacle_radius=0.4):
    """Paper Part 2 protocol: agents start on a circle of random radius (2D) or at
    random points of a cube of random side (3D) and swap to the antipodal point.
    Default prescribed time: common t_c = 2 * R / speed (at least 5 s); default
    social indices uniform in [0.1, 0.9]; optional orbiting obstacles about the
    centre, on orbits that never reach the start or target balls."""
    n = int(n_agents)
    spacing = 2 * ball_radius + 0.6  # centre spacing that keeps balls apart
    if dim == 2:
        lo = max(3.0, n * spacing / (2 * np.pi))
        rlo, rhi = radius_range if radius_range is not None else (lo, 1.5 * lo)
        R = rng.uniform(rlo, rhi)
        ang = 2 * np.pi * np.arange(n) / n + rng.uniform(0, 2 * np.pi)
        start = R * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        extent = R
    else:
        lo = max(6.0, 1.8 * spacing * n ** (1 / 3))
        slo, shi = side_range if side_range is not None else (lo, 1.5 * lo)
        side = rng.uniform(slo, shi)
        start = _random_points(rng, n, dim, side, spacing)
        extent = np.linalg.norm(start, axis=1).max()
    specs = []
    for _ in range(int(n_obstacles)):
        # Orbits strictly inside the inner ring of starts/targets, with clearance.
        inner = np.linalg.norm(start, axis=1).min() - ball_radius - obstacle_radius - 0.5
        if inner <= 0.5:
            raise ValueError("no room for obstacles inside the agents' starts; lower n_obstacles")
        orbit = rng.uniform(0.3, 1.0) * inner
        spec = dict(kind="orbit", centre=np.zeros(dim), orbit_radius=orbit,
                    omega=rng.choice([-1, 1]) * speed * 0.5 / max(orbit, 1e-9),
                    phase=rng.uniform(0, 2 * np.pi), radius=obstacle_radius)
        if dim == 3:
            q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            spec.update(e1=q[:, 0], e2=q[:, 1])
        specs.append(spec)
    t_c = max(5.0, 2.0 * extent / speed)
    return dict(
        dim=dim, start=start, target=-start, ball_radius=ball_radius, t_c=t_c,
        social=rng.uniform(0.1, 0.9, size=n), body_radius=0.15, order=1 if dim == 2 else 2,
        action_bound=3.0 * speed, obstacles=ObstacleSet.build(dim, specs),
        horizon=t_c + 3.0, sensing_range=2.5 * ball_radius + 1.0, bounds=None, walls=False,
    )


_BUILDERS = {
    "swap_circle": (_swap_circle, (2,)),
    "swap_cube": (_swap_cube, (3,)),
    "arena": (_arena, (2,)),
    "narrow_passage": (_narrow_passage, (2,)),
    "random_swap": (_random_swap, (2, 3)),
}


def names() -> list[str]:
    return sorted(_BUILDERS)


def dims(name: str) -> tuple[int, ...]:
    """The dimensions a scenario exists in."""
    return _BUILDERS[_check_name(name)][1]


def _check_name(name: str) -> str:
    if name not in _BUILDERS:
        raise ValueError(f"unknown scenario {name!r}; valid: {names()}")
    return name


def valid_kwargs(name: str) -> list[str]:
    import inspect

    builder, _ = _BUILDERS[_check_name(name)]
    own = [p for p in inspect.signature(builder).parameters if p not in ("rng", "dim")]
    return sorted(own + list(COMMON))


def make(name: str, dim: int | None = None, rng: np.random.Generator | int | None = None, **kw) -> Task:
    """Build the validated task of scenario ``name`` in ``dim`` dimensions.

    ``rng`` is a ``numpy.random.Generator`` or a seed (random layouts and
    obstacle motions are drawn from it; nothing global is touched)."""
    builder, allowed_dims = _BUILDERS[_check_name(name)]
    dim = allowed_dims[0] if dim is None else int(dim)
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
    raw = builder(rng, **own)
    for key in COMMON:
        if kw.get(key) is not None:
            raw[key] = kw[key]
    n = raw["start"].shape[0]
    order = int(raw["order"])
    task = Task(
        name=name, dim=dim, start=np.asarray(raw["start"], float),
        start_radius=_per_agent(raw["ball_radius"], n, "ball_radius"),
        target=np.asarray(raw["target"], float),
        target_radius=_per_agent(raw["ball_radius"], n, "ball_radius"),
        t_c=_per_agent(raw["t_c"], n, "t_c"), social=_per_agent(raw["social"], n, "social"),
        body_radius=_per_agent(raw["body_radius"], n, "body_radius"), order=order,
        action_bound=_per_agent(raw["action_bound"], n, "action_bound"),
        obstacles=raw["obstacles"], horizon=float(raw["horizon"]),
        sensing_range=float(raw["sensing_range"]), bounds=raw["bounds"], walls=bool(raw["walls"]),
        meta={k: v for k, v in own.items()},
    )
    if kw.get("t_c") is not None and kw.get("horizon") is None:
        task.horizon = float(task.t_c.max() + 3.0)
    validate_task(task)
    return task
