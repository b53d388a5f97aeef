"""The policy protocol every controller in this package follows.

A policy is built from an env (``make_policy(name, env)``), reads only the
public observation layout and each agent's task spec (``infos[a]["task"]``),
and acts for all live agents at once::

    pol.reset(obs, infos)
    actions = pol.act(obs)   # {agent: np.ndarray action}
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    def reset(self, obs: dict, infos: dict) -> None: ...

    def act(self, obs: dict) -> dict: ...


class TaskPolicy:
    """Base for policies that keep the task specs and the observation layout."""

    def __init__(self, env):
        base = env.unwrapped
        self.layout = base.obs_layout
        self.agents = list(base.possible_agents)
        self.tasks: dict[str, dict] = {}

    def reset(self, obs: dict, infos: dict) -> None:
        missing = [a for a in obs if "task" not in infos.get(a, {})]
        if missing:
            raise ValueError(f"infos lack the task spec of {missing}; pass the infos from env.reset()")
        self.tasks = {a: infos[a]["task"] for a in infos}

    def bounds(self, agent: str) -> tuple[np.ndarray, np.ndarray]:
        spec = self.tasks[agent]
        return spec["action_low"], spec["action_high"]
