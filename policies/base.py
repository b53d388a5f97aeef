"""The policy protocol every controller in this package follows.

A policy is built from an env (``make_policy(name, env)``), reads only the
public observation layout and each agent's task spec
(``env.unwrapped.task_spec(agent)``, read at ``reset``), and acts for all live
agents at once::

    pol.reset(obs, infos)
    actions = pol.act(obs)   # {agent: np.ndarray action}

Every policy's ``act`` first runs :func:`check_observations`: a non-finite,
non-numeric or wrong-shaped observation raises ``ValueError`` naming the
agent, so no policy turns a bad observation into a NaN action.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Mapping
from typing import Protocol, runtime_checkable

import numpy as np


def check_observations(obs: Mapping, size: int, agents: Iterable[str] | None = None) -> np.ndarray:
    """Check the observations a policy is given and return them stacked ``(B, size)``.

    ``obs`` must map agent names to finite numeric vectors of shape ``(size,)``;
    with ``agents``, every key must be one of them. Otherwise ``ValueError``
    (``TypeError`` when ``obs`` is not a mapping) naming the first bad agent and
    what is wrong. For the env's own dict (``stt_env.env.Observations``) one
    ``isfinite`` over the rows it holds; else one stacking and one ``isfinite``;
    the per-agent search runs only to name the culprit."""
    if not isinstance(obs, Mapping):
        raise TypeError(f"observations must be a dict {{agent: observation}}, got {type(obs).__name__}")
    if not obs:
        raise ValueError("no observations: act(obs) needs {agent: observation} for at least one "
                         "live agent (an episode whose agents have all ended needs no action)")
    if agents is not None:
        known = agents if isinstance(agents, (set, frozenset)) else frozenset(agents)
        if not known.issuperset(obs):
            unknown = next(a for a in obs if a not in known)
            raise ValueError(f"observation for unknown agent {unknown!r}")
    batch = getattr(obs, "batch", None)  # the env's dict: its rows, while unchanged
    if batch is not None and batch.shape == (len(obs), size) and np.isfinite(batch).all():
        return batch
    try:
        batch = np.array(list(obs.values()))
    except Exception:  # noqa: BLE001 - ragged shapes or odd objects: named per agent below
        batch = None
    if (batch is not None and batch.shape == (len(obs), size) and batch.dtype.kind in "fiu"
            and np.isfinite(batch).all()):
        return batch
    for agent, o in obs.items():
        try:
            arr = np.asarray(o)
        except Exception:  # noqa: BLE001 - anything numpy cannot read is refused below
            arr = np.asarray(None)
        if arr.shape != (size,):
            raise ValueError(f"observation of {agent} must have shape ({size},), got {arr.shape}")
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"observation of {agent} must be numbers, got dtype {arr.dtype}")
        bad = np.nonzero(~np.isfinite(arr))[0]
        if bad.size:
            raise ValueError(f"observation of {agent} is not finite at entries {bad[:5].tolist()}: "
                             f"{arr[bad[:5]].tolist()}")
    raise AssertionError("unreachable: every observation passed the per-agent check")


@runtime_checkable
class Policy(Protocol):
    def reset(self, obs: dict, infos: dict) -> None: ...

    def act(self, obs: dict) -> dict: ...


def check_tasks_match(obs: Mapping, tasks: Mapping[str, Mapping], layout) -> None:
    """Check at ``reset`` that the observations come from the env whose task specs
    ``tasks`` ``{agent: spec}`` the policy read: every observed agent has a spec, and
    its observed target (``pos + target_offset``), social index and time
    (``t = t_c - time_to_go >= 0``, the same for every agent) agree with the spec.
    Otherwise ``ValueError`` naming the agent and the mismatch: a policy built on one
    env and reset with another env's observations would act on the wrong tasks."""
    hint = ("a policy reads each agent's task from the env it was built with: build one "
            "for this env (make_policy(name, env))")
    unknown = [a for a in obs if a not in tasks]
    if unknown:
        raise ValueError(f"observation for {unknown[0]!r}, which the policy's env does not have "
                         f"(it has {len(tasks)} agents: {', '.join(list(tasks)[:3])}"
                         f"{' ...' if len(tasks) > 3 else ''}); {hint}")
    agents = list(obs)
    views = layout.unpack(check_observations(obs, layout.size).astype(np.float64))
    target = np.array([np.asarray(tasks[a]["target"], np.float64) for a in agents])
    seen = views["pos"] + views["target_offset"]
    tol = 1e-5 + 4 * np.finfo(np.float32).eps * (np.abs(views["pos"]) + np.abs(views["target_offset"]))
    off = np.abs(seen - target) > tol
    if off.any():
        k = int(np.nonzero(off.any(axis=1))[0][0])
        raise ValueError(f"the observation of {agents[k]} shows its target at {seen[k].tolist()}, its "
                         f"task spec at {target[k].tolist()}: the observations come from another env "
                         f"or episode than the specs; {hint}")
    social = np.array([float(tasks[a]["social"]) for a in agents])
    k = np.nonzero(np.abs(views["social"][:, 0] - social) > 1e-6)[0]
    if k.size:
        raise ValueError(f"the observation of {agents[k[0]]} shows social index "
                         f"{views['social'][k[0], 0]:.6g}, its task spec {social[k[0]]:.6g}; {hint}")
    t = np.array([float(tasks[a]["t_c"]) for a in agents]) - views["time_to_go"][:, 0]
    tol = 1e-4 * (1.0 + np.abs(t))
    if t.min() < -tol.max() or t.max() - t.min() > tol.max():
        k = int(np.argmin(t)) if t.min() < -tol.max() else int(np.argmax(np.abs(t - t[0])))
        raise ValueError(f"the observation of {agents[k]} gives time t = t_c - time_to_go = "
                         f"{t[k]:.6g} s with the t_c of its task spec ({float(tasks[agents[k]]['t_c']):.6g}"
                         f" s), {agents[0]}'s {t[0]:.6g} s: not one clock at or after 0; {hint}")


def task_rng(tasks: dict, salt: int = 0) -> np.random.Generator:
    """A random stream of one episode, seeded from its task (start and target
    positions, as float64 bytes), not from any global state: the same env seed
    gives the same stream in every process, another task another stream."""
    key = b"".join(np.asarray(tasks[a]["start"], np.float64).tobytes()
                   + np.asarray(tasks[a]["target"], np.float64).tobytes() for a in sorted(tasks))
    return np.random.default_rng([int(salt), zlib.crc32(key)])


def task_source(env):
    """``env.unwrapped``, checked to publish ``task_spec(agent)`` (the per-agent
    task of the episode, :meth:`stt_env.env.NavEnv.task_spec`)."""
    base = getattr(env, "unwrapped", env)
    if not callable(getattr(base, "task_spec", None)):
        raise TypeError(f"env must publish task_spec(agent) (a stt_env env), got {type(base).__name__}")
    return base


class TaskPolicy:
    """Base for policies that keep the task specs and the observation layout.

    The specs come from the env the policy was built with, at every ``reset``
    (``env.unwrapped.task_spec(agent)``); subclasses that derive per-episode
    state from them override :meth:`set_tasks`."""

    # The method's own stated rule for who gives way: k's expected share of a pair's
    # avoidance given the social indices (s_k, s_l); None: not socially aware.
    # stt_apps.metrics.encounters measures the same share on the bodies.
    yield_share_rule = None

    def __init__(self, env):
        base = task_source(env)
        self.task_source = base
        self.layout = base.obs_layout
        self.agents = list(base.possible_agents)
        self._agent_set = frozenset(self.agents)
        self._rank = {a: k for k, a in enumerate(self.agents)}
        self.tasks: dict[str, dict] = {}
        self.episode = None

    def reset(self, obs: dict, infos: dict) -> None:
        tasks = {a: self.task_source.task_spec(a) for a in self.agents}
        check_tasks_match(obs, tasks, self.layout)
        self.set_tasks(tasks)

    def set_tasks(self, tasks: dict[str, dict]) -> None:
        """Take the episode's task specs ``{agent: spec}``. Everything a subclass
        derives from them is keyed by ``episode`` (a fresh token per call), so no
        cache outlives the tasks it was made from."""
        self.tasks = dict(tasks)
        self.episode = object()

    def check(self, obs: Mapping) -> np.ndarray:
        """:func:`check_observations` against this policy's layout and agents
        (``RuntimeError`` before the first ``reset``)."""
        if not self.tasks:
            raise RuntimeError(f"call reset(obs, infos) before act(obs): {type(self).__name__} has "
                               f"no task specs yet")
        return check_observations(obs, self.layout.size, self._agent_set)

    def bounds(self, agent: str) -> tuple[np.ndarray, np.ndarray]:
        spec = self.tasks[agent]
        return spec["action_low"], spec["action_high"]
