"""TRAS monitor (paper Def. satras: success = no contact and every agent in its target from t_c on).

Per step it records physical contacts, agent-agent and agent-obstacle
clearances (distance minus radii) and whether each agent's output is in its
target ball. ``summary()`` reports

* ``success``: no contact at any step *and* every agent inside its target at
  every step from its ``t_c`` to the end (the episode must reach every ``t_c``);
* ``collision_free``: the paper's weaker rate (no contact, arrival ignored);
* per agent: ``reach_time`` (from when on it stayed in its target), ``t_c`` and
  ``reached_by_tc``; minimum clearances; contact counts.
"""

from __future__ import annotations

import numpy as np


class TRASMonitor:
    def __init__(self, t_c: np.ndarray, target: np.ndarray, target_radius: np.ndarray, dt: float):
        self.t_c = np.asarray(t_c, float)
        self.target = np.asarray(target, float)
        self.target_radius = np.asarray(target_radius, float)
        self.dt = float(dt)
        self.n = self.t_c.shape[0]
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.steps = 0
        self.t = 0.0
        self.contact_steps = np.zeros(n, dtype=np.int64)  # steps an agent was in contact
        self.contact_pairs: set[tuple] = set()  # distinct (kind, i, j) ever touching
        self.last_outside = np.full(n, -np.inf)  # last time the agent was outside its target
        self.ever_outside_after_tc = np.zeros(n, dtype=bool)
        self.min_clearance_aa = np.full(n, np.inf)
        self.min_clearance_ao = np.full(n, np.inf)
        self.first_contact_time = np.inf

    def target_distance(self, pos: np.ndarray) -> np.ndarray:
        return np.linalg.norm(pos - self.target, axis=1)

    def observe_start(self, pos: np.ndarray, geom) -> None:
        """Record the initial state (time 0) without counting a step."""
        inside = self.target_distance(pos) <= self.target_radius
        self.last_outside[~inside] = 0.0
        self._clearances(geom)

    def _clearances(self, geom) -> None:
        np.minimum(self.min_clearance_aa, geom.clearance_aa, out=self.min_clearance_aa)
        np.minimum(self.min_clearance_ao, geom.clearance_ao, out=self.min_clearance_ao)

    def record(self, t: float, pos: np.ndarray, geom, contacts) -> dict[str, np.ndarray]:
        """Record the state at time ``t`` after a step; return the per-agent arrays
        ``collided``, ``in_target`` and ``dist_to_target`` (the env's rewards and
        infos use them; clearances are in ``geom``)."""
        self.steps += 1
        self.t = t
        dist = self.target_distance(pos)
        inside = dist <= self.target_radius
        collided = contacts.agents_in_contact()
        if collided.any():
            self.contact_steps += collided
            self.note_contacts(t, contacts)
        self.last_outside[~inside] = t
        # Small tolerance: the step grid may put t a rounding error below t_c.
        self.ever_outside_after_tc |= (~inside) & (t >= self.t_c - 1e-9)
        self._clearances(geom)
        return {"collided": collided, "in_target": inside, "dist_to_target": dist}

    def note_contacts(self, t: float, contacts) -> None:
        """The contacts of a step at time ``t`` (a ``worlds.ContactLog``): the first
        contact time and the distinct pairs (the per-agent counts are the caller's:
        :meth:`record`, or the env's compiled step)."""
        self.first_contact_time = min(self.first_contact_time, t)
        self.contact_pairs.update(("agent", i, j) for i, j in contacts.agent_agent)
        self.contact_pairs.update(("obstacle", i, j) for i, j in contacts.agent_obstacle)
        self.contact_pairs.update(("wall", i, -1) for i in contacts.agent_wall)

    def summary(self) -> dict:
        reach = np.where(np.isfinite(self.last_outside), self.last_outside + self.dt, 0.0)
        stayed = self.last_outside < self.t  # inside at the final step
        reach = np.where(stayed, reach, np.inf)
        # never outside from t_c on, and the episode got to t_c: so .all() also
        # requires the episode to reach every t_c
        reached_by_tc = (~self.ever_outside_after_tc) & (self.t >= self.t_c - 1e-9)
        collision_free = bool(self.contact_steps.sum() == 0)
        return {
            "success": bool(collision_free and reached_by_tc.all()),
            "collision_free": collision_free,
            "all_reached_by_tc": bool(reached_by_tc.all()),
            "steps": int(self.steps),
            "t_end": float(self.t),
            "n_contact_pairs": len(self.contact_pairs),
            "contact_pairs": sorted(self.contact_pairs),
            "contact_steps": self.contact_steps.tolist(),
            "first_contact_time": float(self.first_contact_time),
            "reach_time": reach.tolist(),
            "t_c": self.t_c.tolist(),
            "reached_by_tc": reached_by_tc.tolist(),
            "min_clearance_agents": float(self.min_clearance_aa.min()),
            "min_clearance_obstacles": float(self.min_clearance_ao.min()),
            "min_clearance_agents_per_agent": self.min_clearance_aa.tolist(),
            "min_clearance_obstacles_per_agent": self.min_clearance_ao.tolist(),
        }
