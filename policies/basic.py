"""Lower-bound policies: ``random`` and ``nominal`` (straight to the target, no avoidance)."""

from __future__ import annotations

import numpy as np

from .base import TaskPolicy, task_rng


class RandomPolicy(TaskPolicy):
    """Uniform random actions inside each agent's action box.

    ``seed`` (an integer, or ``None`` for fresh entropy): every episode's stream is
    seeded from it and the episode's task (:func:`~policies.base.task_rng`), so a
    policy reused for many episodes acts as a fresh one would. Every step draws a
    row for every possible agent, in the env's order, and hands them out by name:
    the actions depend neither on the dict's order nor on who else is alive."""

    def __init__(self, env, seed: int | None = 0):
        super().__init__(env)
        self.seed = seed

    def set_tasks(self, tasks: dict[str, dict]) -> None:
        super().set_tasks(tasks)
        self.rng = (task_rng(self.tasks, salt=self.seed) if self.seed is not None
                    else np.random.default_rng())
        self._low = np.array([self.tasks[a]["action_low"] for a in self.agents], float)
        self._high = np.array([self.tasks[a]["action_high"] for a in self.agents], float)

    def act(self, obs: dict) -> dict:
        self.check(obs)
        u = self.rng.uniform(self._low, self._high).astype(np.float32)
        return {a: u[self._rank[a]] for a in obs}


class NominalPolicy(TaskPolicy):
    """Go straight to the target at bounded speed, ignoring everyone else.

    Order 1: velocity ``v = min(speed, gain * dist) * unit(target - pos)``.
    Order 2: acceleration ``a = k_v (v_des - vel)`` tracking that velocity.
    ``speed`` defaults to the distance over ``t_c`` with a 20 % margin, capped
    by the action bound, so the agent arrives near its prescribed time.
    """

    def __init__(self, env, gain: float = 1.0, k_v: float = 2.0, speed: float | None = None):
        super().__init__(env)
        self.gain, self.k_v, self.speed = gain, k_v, speed

    def set_tasks(self, tasks: dict[str, dict]) -> None:
        super().set_tasks(tasks)
        self._speed = {}
        for a, spec in self.tasks.items():
            dist = float(np.linalg.norm(spec["target"] - spec["start"]))
            auto = 1.2 * dist / spec["t_c"]
            self._speed[a] = self.speed if self.speed is not None else auto

    def act(self, obs: dict) -> dict:
        self.check(obs)
        out = {}
        for a, o in obs.items():
            view = self.layout.unpack(o)
            offset = view["target_offset"].astype(np.float64)
            dist = float(np.linalg.norm(offset))
            speed = min(self._speed[a], self.gain * dist)
            v_des = offset / dist * speed if dist > 1e-9 else np.zeros_like(offset)
            lo, hi = self.bounds(a)
            if self.tasks[a]["order"] == 1:
                act = v_des
            else:
                act = self.k_v * (v_des - view["vel"])
            out[a] = np.clip(act, lo, hi).astype(np.float32)
        return out
