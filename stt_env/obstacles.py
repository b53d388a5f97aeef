"""Ball obstacles with closed-form motion (the paper's unsafe set U(t), a union of balls).

Motion is a function of continuous time, not of the step size: the same
obstacle is at the same place at the same time whatever ``dt`` or the number
of physics sub-steps. Three models, mixed freely in one set:

* ``STATIC``: o(t) = p0.
* ``LINEAR``: constant velocity, reflected off the walls of a box (a
  triangle wave per axis, so the ball never leaves the box).
* ``ORBIT``: a circle of radius R about a centre in the plane spanned by two
  orthonormal vectors e1, e2, at angular speed omega.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ObstacleSet:
    """``m`` ball obstacles in ``dim`` dimensions; arrays over obstacles."""

    STATIC = 0
    LINEAR = 1
    ORBIT = 2

    kind: np.ndarray  # (m,) int
    radius: np.ndarray  # (m,)
    p0: np.ndarray  # (m, dim) position at t=0 (static, linear) or orbit centre
    velocity: np.ndarray  # (m, dim) linear velocity
    box_lo: np.ndarray  # (m, dim) box a linear obstacle bounces in
    box_hi: np.ndarray  # (m, dim)
    orbit_radius: np.ndarray  # (m,)
    omega: np.ndarray  # (m,) angular speed, rad/s
    phase: np.ndarray  # (m,)
    e1: np.ndarray  # (m, dim) orbit plane
    e2: np.ndarray  # (m, dim)

    def __post_init__(self):
        self.moving = bool(np.any(self.kind != self.STATIC))
        self._static_state = None

    @property
    def m(self) -> int:
        return int(self.radius.shape[0])

    @property
    def dim(self) -> int:
        return int(self.p0.shape[1])

    @property
    def max_speed(self) -> float:
        """The largest speed any obstacle ever has (0 with none): |v| of linear
        obstacles (a bounce only turns v), |omega| R of orbiting ones."""
        speed = np.where(self.kind == self.LINEAR, np.linalg.norm(self.velocity, axis=1),
                         np.where(self.kind == self.ORBIT, np.abs(self.omega) * self.orbit_radius, 0.0))
        return float(speed.max()) if speed.size else 0.0

    @property
    def max_radius(self) -> float:
        """The largest obstacle radius (0 with none)."""
        return float(self.radius.max()) if self.radius.size else 0.0

    def narrowest_static_gap(self, wider_than: float, up_to: float) -> float:
        """The narrowest surface-to-surface gap between two static obstacles that is
        wider than ``wider_than`` (narrower gaps, touching and overlapping balls are
        walls nothing passes), at most ``up_to`` (wider ones constrain nobody) and
        open (its middle lies in no other static obstacle); inf when there is none.
        Pairs come from a uniform grid: O(m) for walls."""
        from .spatial import pairs_within

        static = np.nonzero(self.kind == self.STATIC)[0]
        if static.size < 2:
            return float("inf")
        pts = np.ascontiguousarray(self.p0[static], dtype=float)
        rad = self.radius[static]
        rows, idx, dist = pairs_within(pts, pts, 2.0 * float(rad.max()) + up_to, unique=True)
        gaps = dist - rad[rows] - rad[idx]
        keep = (gaps > wider_than) & (gaps <= up_to)
        rows, idx, dist, gaps = rows[keep], idx[keep], dist[keep], gaps[keep]
        if not gaps.size:
            return float("inf")
        # a passage is open: the middle of the gap lies in no other static obstacle
        # (two balls of a wall with one between them are no passage)
        unit = (pts[idx] - pts[rows]) / dist[:, None]
        middle = pts[rows] + (rad[rows] + 0.5 * gaps)[:, None] * unit
        m_rows, m_idx, m_dist = pairs_within(np.ascontiguousarray(middle), pts, float(rad.max()))
        blocked = np.zeros(gaps.size, dtype=bool)
        blocked[m_rows[m_dist < rad[m_idx]]] = True
        gaps = gaps[~blocked]
        return float(gaps.min()) if gaps.size else float("inf")

    @classmethod
    def empty(cls, dim: int) -> "ObstacleSet":
        return cls.build(dim, [])

    @classmethod
    def build(cls, dim: int, specs: list[dict]) -> "ObstacleSet":
        """Make a set from dicts, e.g. ``{"kind": "orbit", "centre": c, "orbit_radius": R,
        "omega": w, "phase": p, "radius": r}``, ``{"kind": "linear", "position": p,
        "velocity": v, "box": (lo, hi), "radius": r}`` or ``{"kind": "static",
        "position": p, "radius": r}``."""
        m = len(specs)
        z = np.zeros((m, dim))
        out = cls(
            kind=np.zeros(m, dtype=np.int64),
            radius=np.zeros(m),
            p0=z.copy(),
            velocity=z.copy(),
            box_lo=np.full((m, dim), -np.inf),
            box_hi=np.full((m, dim), np.inf),
            orbit_radius=np.zeros(m),
            omega=np.zeros(m),
            phase=np.zeros(m),
            e1=np.tile(np.eye(dim)[0], (m, 1)),
            e2=np.tile(np.eye(dim)[1], (m, 1)),
        )
        kinds = {"static": cls.STATIC, "linear": cls.LINEAR, "orbit": cls.ORBIT}
        for j, spec in enumerate(specs):
            spec = dict(spec)
            kind = spec.pop("kind")
            if kind not in kinds:
                raise ValueError(f"unknown obstacle kind {kind!r}; valid: {sorted(kinds)}")
            out.kind[j] = kinds[kind]
            out.radius[j] = float(spec.pop("radius"))
            if out.radius[j] <= 0:
                raise ValueError("obstacle radius must be > 0")
            if kind == "orbit":
                out.p0[j] = spec.pop("centre")
                out.orbit_radius[j] = spec.pop("orbit_radius")
                out.omega[j] = spec.pop("omega")
                out.phase[j] = spec.pop("phase", 0.0)
                if "e1" in spec:
                    e1 = np.asarray(spec.pop("e1"), float)
                    e2 = np.asarray(spec.pop("e2"), float)
                    e1 = e1 / np.linalg.norm(e1)
                    e2 = e2 - e1 * (e1 @ e2)
                    out.e1[j], out.e2[j] = e1, e2 / np.linalg.norm(e2)
            else:
                out.p0[j] = spec.pop("position")
                if kind == "linear":
                    out.velocity[j] = spec.pop("velocity")
                    lo, hi = spec.pop("box")
                    out.box_lo[j], out.box_hi[j] = lo, hi
                    inner = np.asarray(hi) - np.asarray(lo) - 2 * out.radius[j]
                    if np.any(inner <= 0):
                        raise ValueError("a linear obstacle's box must be wider than its diameter")
            if spec:
                raise ValueError(f"unknown obstacle keys {sorted(spec)}")
        out.__post_init__()  # kinds are known only now
        return out

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities ``(m, dim)`` of all obstacles at time ``t``."""
        if not self.moving:  # static sets: the same (read-only) arrays every call
            if self._static_state is None:
                pos, vel = self.p0.copy(), np.zeros_like(self.p0)
                pos.flags.writeable = vel.flags.writeable = False
                self._static_state = (pos, vel)
            return self._static_state
        pos = self.p0.copy()
        vel = np.zeros_like(self.p0)
        lin = self.kind == self.LINEAR
        if np.any(lin):
            r = self.radius[lin, None]
            lo = self.box_lo[lin] + r
            span = self.box_hi[lin] - r - lo
            v = self.velocity[lin]
            # Unfold the reflections: travel along a line, fold into [0, span].
            u = np.mod(self.p0[lin] - lo + v * t, 2.0 * span)
            back = u > span
            pos[lin] = lo + np.where(back, 2.0 * span - u, u)
            vel[lin] = np.where(back, -v, v)
        orb = self.kind == self.ORBIT
        if np.any(orb):
            ang = (self.omega[orb] * t + self.phase[orb])[:, None]
            R = self.orbit_radius[orb, None]
            e1, e2 = self.e1[orb], self.e2[orb]
            pos[orb] = self.p0[orb] + R * (np.cos(ang) * e1 + np.sin(ang) * e2)
            vel[orb] = R * self.omega[orb, None] * (-np.sin(ang) * e1 + np.cos(ang) * e2)
        return pos, vel

    def summary(self) -> list[dict]:
        names = {self.STATIC: "static", self.LINEAR: "linear", self.ORBIT: "orbit"}
        return [{"kind": names[int(k)], "radius": float(r)} for k, r in zip(self.kind, self.radius)]
