"""Physics backends. A world moves agent bodies with given velocities for one
physics sub-step, places the obstacles where their closed-form motion says, and
reports the contacts of that sub-step.

* :class:`Pymunk2DWorld` – agents are dynamic pymunk circles, obstacles kinematic
  circles, optional static arena walls. Contacts come from pymunk collision
  handlers; the world then separates the bodies in contact (agents cannot
  drive through obstacles, walls or each other; see :meth:`Pymunk2DWorld.move`).
* :class:`PointMass3DWorld` – numpy point masses with spherical bodies; contacts
  are detected geometrically (overlap of bodies) and not resolved.

Both read and write all bodies at once through arrays (pymunk's batch API for
the 2D world), so the per-step Python work does not grow with per-body calls.
Worlds never import rendering, sensing or policies. Both implement :class:`World`,
the interface the env drives (docs/architecture.md: adding a world).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import pymunk
import pymunk.batch as batch

from .fused import _separate_sweeps, move
from .spatial import pairs_within
from .task import Task

AGENT, OBSTACLE, WALL = 1, 2, 3


@runtime_checkable
class World(Protocol):
    """What :class:`~stt_env.env.NavEnv` needs of a physics backend.

    ``contacts``: the :class:`ContactLog` of the sub-steps since the env last
    cleared it (agent pairs, agent-obstacle pairs, agents on walls).
    ``reset(pos, obstacle_pos, obstacle_vel)``: place every body (the start of an
    episode).  ``move(pos, vel, obstacle_pos, obstacle_vel, dt)``: move agents at
    ``vel (n, d)`` from ``pos (n, d)`` and obstacles at their closed-form state for
    one sub-step ``dt``, record its contacts, and return ``(new positions, the
    velocities actually made)``, both ``(n, d)`` (a world that resolves contacts
    returns the motion after resolution)."""

    contacts: "ContactLog"

    def reset(self, pos: np.ndarray, obstacle_pos: np.ndarray, obstacle_vel: np.ndarray) -> None: ...

    def move(self, pos: np.ndarray, vel: np.ndarray, obstacle_pos: np.ndarray,
             obstacle_vel: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]: ...


class ContactLog:
    """Contacts seen during one env step (over all its physics sub-steps)."""

    def __init__(self, n: int):
        self.n = n
        self.clear()

    def clear(self) -> None:
        self.agent_agent: set[tuple[int, int]] = set()
        self.agent_obstacle: set[tuple[int, int]] = set()
        self.agent_wall: set[int] = set()

    def add(self, rows: np.ndarray) -> None:
        """Record contact rows ``(kind, i, j)`` of :mod:`stt_env.fused` (kind 0: agents
        i < j, 1: agent i on obstacle j, 2: agent i on a wall)."""
        for kind, i, j in rows.tolist():
            if kind == 0:
                self.agent_agent.add((i, j))
            elif kind == 1:
                self.agent_obstacle.add((i, j))
            else:
                self.agent_wall.add(i)

    def agents_in_contact(self) -> np.ndarray:
        hit = np.zeros(self.n, dtype=bool)
        for i, j in self.agent_agent:
            hit[i] = hit[j] = True
        for i, _ in self.agent_obstacle:
            hit[i] = True
        for i in self.agent_wall:
            hit[i] = True
        return hit

    def count(self) -> int:
        return len(self.agent_agent) + len(self.agent_obstacle) + len(self.agent_wall)


class Pymunk2DWorld:
    """2D pymunk world. Agent velocities are set each sub-step (the dynamics
    module turns inputs into velocities); pymunk integrates positions and
    resolves contacts."""

    dim = 2

    def __init__(self, task: Task):
        self._task = task  # kept to rebuild the space in __setstate__
        self.n, self.m = task.n_agents, task.obstacles.m
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        # No cached arbiters between steps: with persistence, the order in which
        # chipmunk solves simultaneous contacts depends on memory addresses and a
        # run is not bit-reproducible across processes (a known chipmunk behaviour).
        self.space.collision_persistence = 0
        self.contacts = ContactLog(self.n)
        self.agent_bodies: list[pymunk.Body] = []
        obstacle_bodies: list[pymunk.Body] = []
        # Every body is added where it starts: chipmunk pairs up the overlapping
        # bounding boxes at insertion and pools that memory for good, so n bodies
        # added at one point would hold n^2/2 pairs (2.9 GB at n = 10000).
        obstacle_start, _ = task.obstacles.state(0.0)
        for k in range(self.n):
            rho = float(task.body_radius[k])
            mass = 1.0
            body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0.0, rho))
            body.position = tuple(map(float, task.start[k]))
            shape = pymunk.Circle(body, rho)
            shape.collision_type = AGENT
            shape.elasticity, shape.friction = 0.0, 0.0
            shape.index = k
            self.space.add(body, shape)
            self.agent_bodies.append(body)
        for j in range(self.m):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = tuple(map(float, obstacle_start[j]))
            shape = pymunk.Circle(body, float(task.obstacles.radius[j]))
            shape.collision_type = OBSTACLE
            shape.elasticity, shape.friction = 0.0, 0.0
            shape.index = j
            self.space.add(body, shape)
            obstacle_bodies.append(body)
        if task.walls:
            (x0, y0), (x1, y1) = task.bounds
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            for a, b in zip(corners, corners[1:] + corners[:1]):
                seg = pymunk.Segment(self.space.static_body, a, b, 0.01)
                seg.collision_type = WALL
                seg.elasticity, seg.friction = 0.0, 0.0
                self.space.add(seg)
        self.space.on_collision(AGENT, AGENT, pre_solve=self._on_agent_agent)
        self.space.on_collision(AGENT, OBSTACLE, pre_solve=self._on_agent_obstacle)
        self.space.on_collision(AGENT, WALL, pre_solve=self._on_agent_wall)
        # Batch buffers: one record [x, y, vx, vy] per body in pymunk's native
        # iteration order, which is agents, then obstacles, then the static body
        # once the walls hang on it. set_space_bodies writes a record to *every*
        # body it iterates, so the buffer must hold one for the static body too:
        # sized n + m, it read past its end and moved the walls to whatever lay
        # there. The static body's record keeps its own (fixed) state.
        self._fields = batch.BodyFields.POSITION | batch.BodyFields.VELOCITY
        order = self._body_order()
        expected = [b.id for b in self.agent_bodies + obstacle_bodies]
        if order[: self.n + self.m] != expected:
            raise RuntimeError("pymunk iterates bodies in an unexpected order; "
                               "the batch records would not match the bodies")
        self._get_buf = batch.Buffer()
        batch.get_space_bodies(self.space, self._fields, self._get_buf)
        # Rows past n + m (the static body) keep their state: only read, never written.
        self._records = np.frombuffer(self._get_buf.float_buf()).reshape(-1, 4).copy()
        self._set_buf = batch.Buffer()
        self._set_buf.set_float_buf(self._records)
        self.body_radius = task.body_radius.astype(np.float64)
        self.obstacle_radius = task.obstacles.radius.astype(np.float64)
        # Where agent centres may be inside the walls (fixed per task).
        if task.walls:
            bounds = np.asarray(task.bounds, np.float64)
            self._lo = bounds[0] + self.body_radius[:, None]
            self._hi = bounds[1] - self.body_radius[:, None]
        else:
            self._lo = self._hi = None
        self._touched = False  # a contact was reported in the current sub-step

    # copy.deepcopy and pickle: the pymunk space (cffi pointers, handlers bound to
    # this world) is rebuilt from the task, then every body's record is restored.
    # That is exact: between sub-steps the space holds nothing else (no cached
    # arbiters, collision_persistence = 0) and move() rewrites every agent's and
    # obstacle's position and velocity before it steps.
    def __getstate__(self) -> dict:
        self._get_buf.clear()
        batch.get_space_bodies(self.space, self._fields, self._get_buf)
        records = np.frombuffer(self._get_buf.float_buf(), dtype=np.float64).reshape(-1, 4).copy()
        return {"task": self._task, "records": records, "contacts": self.contacts,
                "touched": self._touched}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["task"])
        self._records[:] = state["records"]
        batch.set_space_bodies(self.space, self._fields, self._set_buf)
        self.contacts, self._touched = state["contacts"], state["touched"]

    def _body_order(self) -> list[int]:
        ids = batch.Buffer()
        batch.get_space_bodies(self.space, batch.BodyFields.BODY_ID, ids)
        return np.frombuffer(ids.int_buf(), dtype=np.uintp).tolist()

    # pymunk calls these while two shapes touch (every sub-step of the contact)
    def _on_agent_agent(self, arbiter, space, data):
        a, b = arbiter.shapes
        self.contacts.agent_agent.add((min(a.index, b.index), max(a.index, b.index)))
        self._touched = True

    def _on_agent_obstacle(self, arbiter, space, data):
        a, b = arbiter.shapes
        if a.collision_type != AGENT:
            a, b = b, a
        self.contacts.agent_obstacle.add((a.index, b.index))
        self._touched = True

    def _on_agent_wall(self, arbiter, space, data):
        a, b = arbiter.shapes
        self.contacts.agent_wall.add(a.index if a.collision_type == AGENT else b.index)
        self._touched = True

    def _separate(self, pos: np.ndarray, obstacle_pos: np.ndarray, sweeps: int = 32,
                  tol: float = 1e-9, margin: float = 0.25) -> None:
        """Push overlapping bodies apart, in place, after a sub-step in which
        pymunk reported a contact: an agent leaves an obstacle (or a wall) along
        the normal by the full overlap, two agents split it. Gauss-Seidel sweeps
        until no overlap exceeds ``tol`` (at most ``sweeps``) over every pair
        closer than its contact distance plus ``margin`` (found once with the
        grid), so a push into a body that was not touching yet is met in the
        same sub-step. Agent pairs come first in a sweep and obstacles and walls
        last: a robot wedged between another robot and a wall ends outside the
        wall, and two robots cannot pass each other in a gap narrower than
        their two bodies. The tangential part of the motion is kept, so agents
        slide along what they touch. The sweeps run compiled
        (:func:`_separate_sweeps`): a robot pushing into a channel of
        overlapping wall balls is in contact every sub-step."""
        rho, r_obs = self.body_radius, self.obstacle_radius
        rho_max = float(rho.max())
        # (empty first entries: a lone agent without obstacles still gets the wall clip)
        pi, pj = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        contact, agent_pair = [np.zeros(0)], [np.zeros(0, np.bool_)]
        if self.n > 1:
            rows, index, _ = pairs_within(pos, pos, 2.0 * rho_max + margin, unique=True)
            pi.append(rows), pj.append(index), contact.append(rho[rows] + rho[index])
            agent_pair.append(np.ones(rows.size, np.bool_))
        if self.m:
            rows, index, _ = pairs_within(pos, obstacle_pos, rho_max + float(r_obs.max()) + margin)
            pi.append(rows), pj.append(index), contact.append(rho[rows] + r_obs[index])
            agent_pair.append(np.zeros(rows.size, np.bool_))
        clip = self._lo is not None
        lo, hi = (self._lo, self._hi) if clip else (pos, pos)  # unused without walls
        _separate_sweeps(pos, np.ascontiguousarray(obstacle_pos), np.concatenate(pi), np.concatenate(pj),
                         np.concatenate(contact), np.concatenate(agent_pair), lo, hi, clip,
                         int(sweeps), float(tol))

    def reset(self, pos: np.ndarray, obstacle_pos: np.ndarray, obstacle_vel: np.ndarray) -> None:
        self._write(pos, np.zeros_like(pos), obstacle_pos, obstacle_vel)

    def _write(self, pos, vel, obstacle_pos, obstacle_vel) -> None:
        rec = self._records
        rec[: self.n, 0:2] = pos
        rec[: self.n, 2:4] = vel
        rec[self.n : self.n + self.m, 0:2] = obstacle_pos
        rec[self.n : self.n + self.m, 2:4] = obstacle_vel
        batch.set_space_bodies(self.space, self._fields, self._set_buf)

    def move(self, pos, vel, obstacle_pos, obstacle_vel, dt: float):
        """Set agents moving at ``vel`` from ``pos`` and obstacles at their
        closed-form state, step ``dt``; return agent positions and velocities.

        Agents are velocity-commanded: their velocity is set anew every
        sub-step, so chipmunk's own contact solve (an impulse on the velocity,
        applied after the positions were integrated) would never act on them,
        and with no cached arbiters it does not run at all. The contacts pymunk
        reports are therefore resolved here, on the positions
        (:meth:`_separate`), and the velocity returned is the motion actually
        made, ``(new - pos) / dt``. Without contacts nothing changes: the
        position is pymunk's ``pos + dt * vel``."""
        self._touched = False
        self._write(pos, vel, obstacle_pos, obstacle_vel)
        self.space.step(dt)
        self._get_buf.clear()
        batch.get_space_bodies(self.space, self._fields, self._get_buf)
        out = np.frombuffer(self._get_buf.float_buf(), dtype=np.float64).reshape(-1, 4)
        new, new_vel = out[: self.n, 0:2].copy(), out[: self.n, 2:4].copy()
        if self._touched:
            self._separate(new, out[self.n : self.n + self.m, 0:2])
            new_vel = (new - pos) / dt
        return new, new_vel


class PointMass3DWorld:
    """Point masses in ``dim`` dimensions (3 by default) integrated with numpy;
    spherical bodies; contacts detected geometrically at every sub-step."""

    def __init__(self, task: Task):
        self._task = task
        self.dim = task.dim
        self.n, self.m = task.n_agents, task.obstacles.m
        self.body_radius = task.body_radius.copy()
        self.obstacle_radius = task.obstacles.radius.copy()
        self.bounds = task.bounds if task.walls else None
        self.contacts = ContactLog(self.n)
        rho_max = float(self.body_radius.max())
        self._reach_aa = 2.0 * rho_max
        self._reach_ao = rho_max + (float(self.obstacle_radius.max()) if self.m else 0.0)

    def reset(self, pos, obstacle_pos, obstacle_vel) -> None:
        pass

    def move(self, pos, vel, obstacle_pos, obstacle_vel, dt: float):
        new = np.ascontiguousarray(pos + dt * vel)  # position update with the sub-step velocity
        if self.bounds is not None:
            lo = self.bounds[0] + self.body_radius[:, None]
            hi = self.bounds[1] - self.body_radius[:, None]
            out = (new < lo) | (new > hi)
            if np.any(out):
                for k in np.nonzero(out.any(axis=1))[0]:
                    self.contacts.agent_wall.add(int(k))
                new = np.clip(new, lo, hi)
        # Geometric contacts through the grid: only pairs closer than the largest
        # possible contact distance are examined.
        if self.n > 1:
            rows, index, dist = pairs_within(new, new, self._reach_aa, unique=True)
            hit = dist < self.body_radius[rows] + self.body_radius[index]
            for i, j in zip(rows[hit].tolist(), index[hit].tolist()):
                self.contacts.agent_agent.add((i, j))
        if self.m:
            obs_new = np.ascontiguousarray(obstacle_pos + dt * obstacle_vel)
            rows, index, dist = pairs_within(new, obs_new, self._reach_ao)
            hit = dist < self.body_radius[rows] + self.obstacle_radius[index]
            for i, j in zip(rows[hit].tolist(), index[hit].tolist()):
                self.contacts.agent_obstacle.add((i, j))
        return new, (new - pos) / dt


class Compiled2DWorld:
    """The 2D world compiled (:func:`stt_env.fused.move_2d`): what
    :class:`Pymunk2DWorld` computes for velocity-commanded circles, without
    pymunk. Bodies move to ``p + (v + 0) h`` (chipmunk's position update), the
    contacts are chipmunk's tests (bounding boxes, then circle-circle
    ``d^2 < (r_1 + r_2)^2`` and circle-segment for the walls) and are resolved by
    the same position projection (:func:`_separate_sweeps`). Bit-identical to
    pymunk in every compared episode (docs/decisions.md, tests/test_fused.py)
    but where chipmunk's own solver would act: a body penetrating deeper than
    its collision slop (0.1 m) in one sub-step gets a bias velocity there."""

    dim = 2
    WALL_RADIUS = 0.01   # the arena's wall segments (as Pymunk2DWorld builds them)

    def __init__(self, task: Task):
        self._task = task
        self.n, self.m = task.n_agents, task.obstacles.m
        self.contacts = ContactLog(self.n)
        self.body_radius = np.ascontiguousarray(task.body_radius, dtype=np.float64)
        self.obstacle_radius = np.ascontiguousarray(task.obstacles.radius, dtype=np.float64)
        self.walls, self.lo, self.hi = wall_arrays(task, self.body_radius)
        self.buffer = np.empty((4 * self.n + 16, 3), dtype=np.int64)

    def reset(self, pos, obstacle_pos, obstacle_vel) -> None:
        pass

    def move(self, pos, vel, obstacle_pos, obstacle_vel, dt: float):
        collided = np.zeros(self.n, dtype=np.bool_)
        new, moved, self.buffer, count = move(
            2, np.ascontiguousarray(pos, dtype=np.float64), np.ascontiguousarray(vel, dtype=np.float64),
            np.ascontiguousarray(obstacle_pos, dtype=np.float64),
            np.ascontiguousarray(obstacle_vel, dtype=np.float64), float(dt), self.body_radius,
            self.obstacle_radius, self.walls, self.WALL_RADIUS, self.lo, self.hi, collided, self.buffer, 0)
        self.contacts.add(self.buffer[:count])
        return new, moved


def wall_arrays(task: Task, body_radius: np.ndarray):
    """The arena's wall segments ``(k, 4)`` (none without walls) and the box
    ``lo``, ``hi`` ``(n, dim)`` that agent centres stay in (2D: the four sides of
    ``task.bounds``, corner to corner, as :class:`Pymunk2DWorld` builds them)."""
    n, d = task.n_agents, task.dim
    if not task.walls:
        return np.zeros((0, 4)), np.zeros((n, d)), np.zeros((n, d))
    bounds = np.asarray(task.bounds, np.float64)
    lo = np.ascontiguousarray(bounds[0] + body_radius[:, None])
    hi = np.ascontiguousarray(bounds[1] - body_radius[:, None])
    if d != 2:
        return np.zeros((1, 4)), lo, hi   # one row: "has walls" (3D clips on the box)
    (x0, y0), (x1, y1) = task.bounds
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    segments = [(*a, *b) for a, b in zip(corners, corners[1:] + corners[:1])]
    return np.asarray(segments, dtype=np.float64), lo, hi


PHYSICS = ("compiled", "pymunk")


def _same_geometry(a: Task, b: Task) -> bool:
    """Whether two tasks build the same bodies (so one world serves both)."""
    def same(x, y):
        return (x is None and y is None) or (x is not None and y is not None
                                             and np.array_equal(np.asarray(x), np.asarray(y)))
    return (a.dim == b.dim and a.n_agents == b.n_agents and a.obstacles.m == b.obstacles.m
            and same(a.body_radius, b.body_radius) and same(a.obstacles.radius, b.obstacles.radius)
            and bool(a.walls) == bool(b.walls) and same(a.bounds if a.walls else None, b.bounds if b.walls else None))


def make_world(task: Task, reuse=None, physics: str = "compiled"):
    """The physics backend of a task: in 2D the compiled circles
    (:class:`Compiled2DWorld`) or, with ``physics="pymunk"``, pymunk itself
    (:class:`Pymunk2DWorld`); point masses otherwise.

    ``reuse``: the previous episode's world, returned (for the new task) when
    the task has the same bodies (agent and obstacle radii, walls). Every
    reset used to build a new pymunk space, and pymunk 7 does not give back all
    of a space's native memory (about 5 kB per reset, measured by
    benchmarks/soak.py): a long run of short episodes grew without bound. A
    reused world is exact: world.reset and every move rewrite all positions
    and velocities, and nothing else persists between sub-steps."""
    kind = (Pymunk2DWorld if physics == "pymunk" else Compiled2DWorld) if task.dim == 2 else PointMass3DWorld
    if type(reuse) is kind and _same_geometry(reuse._task, task):
        reuse._task = task
        reuse.contacts.clear()
        return reuse
    return kind(task)
