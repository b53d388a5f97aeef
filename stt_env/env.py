"""The generic socially aware navigation ParallelEnv (layers: README, "Layout").

One env class; 2D vs 3D is the world backend (pymunk circles or numpy point
masses). Data flows one way: scenario -> task -> world + dynamics -> sensing
-> observations; monitor -> infos; renderer reads a snapshot and never steps
physics.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from . import scenarios
from . import validation as check
from .dynamics import Disturbance, Dynamics, check_disturbance, check_dynamics
from .monitor import TRASMonitor
from .sensing import ObsLayout, sense
from .rewards import DEFAULT_COST_WEIGHTS, DEFAULT_REWARD_WEIGHTS, cost_terms, reward_terms
from .worlds import make_world

class Observations(dict):
    """The observation dict of ``reset`` and ``step``: ``{agent: row view}``, plus
    ``batch``, the ``(n, size)`` array whose rows the values are, while every agent
    is alive and the dict is unchanged (``None`` otherwise). A policy then checks
    all observations with one ``isfinite`` (``policies.base.check_observations``):
    stacking 1000 rows would cost more than the STT step. Any change to the dict
    drops ``batch``; in-place writes into a row show in it (rows are views).
    Copies and pickles are plain dicts."""

    __slots__ = ("batch",)

    def __init__(self, items=(), batch: np.ndarray | None = None):
        super().__init__(items)
        self.batch = batch

    def __reduce__(self):
        return dict, (dict(self),)


def _drops_batch(name):
    method = getattr(dict, name)

    def changed(self, *args, **kwargs):
        self.batch = None
        return method(self, *args, **kwargs)

    changed.__name__ = name
    return changed


for _name in ("__setitem__", "__delitem__", "__ior__", "update", "pop", "popitem", "setdefault", "clear"):
    setattr(Observations, _name, _drops_batch(_name))



class _TaskSpecs(Sequence):
    """The agents' task specs of an episode (:meth:`stt_env.task.Task.agent_spec`),
    each built at its first use: at n = 10^4 building them all took a second of
    every reset."""

    def __init__(self, task, dt: float, bounds: dict):
        self._task, self._dt, self._bounds = task, dt, bounds
        self._specs: list = [None] * task.n_agents

    def __len__(self) -> int:
        return len(self._specs)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(len(self))[k]]
        if self._specs[k] is None:
            self._specs[k] = self._task.agent_spec(range(len(self))[k], self._dt, **self._bounds)
        return self._specs[k]


# The flat per-agent info keys (also the step_arrays keys), in the order
# _full_infos fills them; "t" is the env time, the same for every agent.
_INFO_COLUMNS = ("collided", "in_target", "clearance_agents", "clearance_obstacles",
                 "action_clipped", *(f"reward_{name}" for name in DEFAULT_REWARD_WEIGHTS),
                 "cost", *(f"cost_{name}" for name in DEFAULT_COST_WEIGHTS))
INFO_KEYS = (*_INFO_COLUMNS, "t")


class NavEnv(ParallelEnv):
    """Socially aware reach-avoid-stay navigation (paper Def. satras) for n agents.

    Keyword arguments (everything else goes to the scenario, see
    :mod:`stt_env.scenarios`):

    scenario: scenario name. dim: 2 or 3 (fixed by ``nav2d_v0`` / ``nav3d_v0``).
    dt: env step in seconds (0.02 as in the paper's simulations).
    substeps: physics sub-steps per env step.
    max_cycles: steps before truncation (default: the scenario horizon / dt).
    dynamics: ``"nominal"`` (f = 0, g = I) or ``"randomized"`` (unknown f, g per episode).
    g_min, g_span, g_skew, f_max: the randomized dynamics (see :mod:`stt_env.dynamics`;
    g_min is the Assumption 2 bound).
    disturbance: w_max, bound on ||w_z(t)|| at every instant and stage.
    obs_neighbors, obs_obstacles: K and M token slots in the observation.
    reward_weights: dict overriding :data:`stt_env.rewards.DEFAULT_REWARD_WEIGHTS`.
    comfort_distance: clearance below which the proximity term acts.
    cost_weights: dict overriding :data:`stt_env.rewards.DEFAULT_COST_WEIGHTS` (the safe-RL ``cost``).
    safety_margin: clearance (m) below which the ``clearance`` cost component acts.
    terminate_on_collision: end an agent's episode at its first contact.
    step_infos: ``"full"`` (flat per-agent info dicts with the keys :data:`INFO_KEYS`,
    numbers only, at reset and at every step) or ``"arrays"`` (empty per-agent
    dicts; the same quantities as (n,) arrays in ``env.unwrapped.step_arrays``).
    At n = 1000 the per-agent dicts are ~40 % of a step; with ``"arrays"`` a step
    does no per-agent info work. The static task of each agent is
    ``env.unwrapped.task_spec(agent)``.
    render_mode: ``None``, ``"human"`` or ``"rgb_array"``; render_size: (W, H) pixels.

    Every keyword is checked here (:mod:`stt_env.validation`): a bad value raises
    ``ValueError`` (a wrong type: a ``TypeError`` that is also one) naming it and
    what it accepts. Counts are integers; ``dt`` lies in [1e-6, 1] s; sizes are
    finite and at most ``validation.LARGE``. ``copy.deepcopy`` and ``pickle`` of a
    running env give a copy that continues bit-identically.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "name": "nav_v0",
                "is_parallelizable": True, "render_fps": 25}

    def __init__(self, scenario: str = "swap_circle", dim: int = 2, *, dt: float = 0.02,
                 substeps: int = 1, max_cycles: int | None = None, dynamics: str = "nominal",
                 g_min: float = 0.5, g_span: float = 1.0, g_skew: float = 0.15, f_max: float = 0.3,
                 disturbance: float = 0.0, obs_neighbors: int | None = None,
                 obs_obstacles: int | None = None, reward_weights: dict | None = None,
                 comfort_distance: float = 0.5, cost_weights: dict | None = None,
                 safety_margin: float = 0.1, terminate_on_collision: bool = False,
                 step_infos: str = "full",
                 render_mode: str | None = None, render_size: tuple[int, int] = (480, 480),
                 **scenario_kw):
        # Every keyword is checked where it enters (stt_env.validation): a bad value
        # raises ValueError / TypeError naming it and what it accepts.
        if render_mode is not None:
            check.choice("render_mode", render_mode, self.metadata["render_modes"])
        self.dt = check.real("dt", dt, 1e-6, 1.0)
        self.substeps = check.integer("substeps", substeps, 1, check.MAX_SUBSTEPS)
        self.dynamics_params = check_dynamics(dynamics, g_min, g_span, g_skew, f_max)
        self.w_max = check_disturbance(disturbance)
        self.scenario_name = scenarios.check_name(scenario)
        self.scenario_kw = dict(scenario_kw)
        self.dim = check.choice("dim", check.integer("dim", dim), (2, 3))
        self.dynamics_kind = dynamics
        self.reward_weights = check.weights("reward_weights", reward_weights, DEFAULT_REWARD_WEIGHTS,
                                            -check.LARGE, "term")
        self.comfort_distance = check.nonnegative("comfort_distance", comfort_distance)
        self.cost_weights = check.weights("cost_weights", cost_weights, DEFAULT_COST_WEIGHTS, 0.0,
                                          "component")
        self.safety_margin = check.positive("safety_margin", safety_margin)
        self.terminate_on_collision = check.boolean("terminate_on_collision", terminate_on_collision)
        self.step_infos = check.choice("step_infos", step_infos, ("full", "arrays"))
        self.step_arrays: dict[str, np.ndarray] = {}
        self.render_mode = render_mode
        self.render_size = tuple(int(v) for v in check.array("render_size", render_size, (2,), 1, 8192))
        if max_cycles is not None:
            max_cycles = check.integer("max_cycles", max_cycles, 1)
        self.metadata = {**self.metadata, "name": f"nav{self.dim}d_v0"}

        # A task drawn with a fixed seed fixes the spaces; reset redraws it from the
        # env's RNG (random layouts change, sizes and bounds do not).
        self.task = scenarios.make(scenario, dim=self.dim, rng=0,
                                   known_bounds=self.known_bounds(), **scenario_kw)
        n, m = self.task.n_agents, self.task.obstacles.m
        self.possible_agents = [f"agent_{k}" for k in range(n)]
        self._index = {a: k for k, a in enumerate(self.possible_agents)}
        K = min(6, max(n - 1, 1)) if obs_neighbors is None else \
            check.integer("obs_neighbors", obs_neighbors, 0, check.MAX_TOKENS)
        M = min(m, 8) if obs_obstacles is None else \
            check.integer("obs_obstacles", obs_obstacles, 0, check.MAX_TOKENS)
        self.obs_layout = ObsLayout(self.dim, K, M)
        self._fixed_cycles = max_cycles is not None
        self.max_cycles = (max(1, int(math.ceil(self.task.horizon / self.dt - 1e-9)))
                           if max_cycles is None else max_cycles)
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.obs_layout.size,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        # one Box per agent (each has its own sampling RNG), copied from one per
        # distinct bound: building 10^4 Boxes took seconds
        protos = {float(b): gymnasium.spaces.Box(-float(b), float(b), (self.dim,), np.float32)
                  for b in np.unique(self.task.action_bound)}
        self.action_spaces = {a: copy.copy(protos[float(b)])
                              for a, b in zip(self.possible_agents, self.task.action_bound)}
        self._action_low = -self.task.action_bound[:, None]
        self._action_high = self.task.action_bound[:, None]
        state_size = 1 + n * (3 * self.dim + 2) + m * (2 * self.dim + 1)
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (state_size,), np.float32)
        self._np_random, self._np_random_seed = None, None
        self._renderer = None
        self.overlays: dict = {}
        self.agents: list[str] = []
        self._live: set[str] = set()

    # --- PettingZoo API -------------------------------------------------
    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        rng = self._np_random
        task = scenarios.make(self.scenario_name, dim=self.dim, rng=rng,
                              known_bounds=self.known_bounds(), **self.scenario_kw)
        assert task.n_agents == len(self.possible_agents) and task.obstacles.m == self.task.obstacles.m
        self.task = task
        if not self._fixed_cycles:
            # the horizon follows each drawn task (a random layout's t_c, and hence its
            # horizon, changes with the draw: a fixed one cut long episodes before t_c)
            self.max_cycles = int(math.ceil(task.horizon / self.dt - 1e-9))
        n, d, order = task.n_agents, self.dim, task.order
        scale = float(np.ptp(np.vstack([task.start, task.target]), axis=0).max()) or 1.0
        self.dynamics = Dynamics(n, d, order, self.dynamics_kind, rng=rng,
                                 length_scale=scale, **self.dynamics_params)
        self.disturbance = Disturbance(n, d, order, self.w_max, rng=rng)
        self.world = make_world(task, reuse=getattr(self, "world", None))
        self.steps, self.t = 0, 0.0
        self.pos = task.start.copy()
        self.x2 = np.zeros((n, d))  # order 2: velocity state; order 1: last velocity
        self.obstacle_pos, self.obstacle_vel = task.obstacles.state(0.0)
        self.world.reset(self.pos, self.obstacle_pos, self.obstacle_vel)
        self.monitor = TRASMonitor(task.t_c, task.target, task.target_radius, self.dt)
        self.agents = list(self.possible_agents)
        self._live = set(self.agents)
        self.alive = np.ones(n, dtype=bool)
        self.clipped_steps = np.zeros(n, dtype=np.int64)
        self.specs = _TaskSpecs(task, self.dt, self.known_bounds())
        self._geom = self._sense()
        self.monitor.observe_start(self.pos, self._geom)
        self._dist = np.linalg.norm(self.pos - task.target, axis=1)
        self._prev_pos = self.pos
        self.entered = self._dist <= task.target_radius
        self.overlays = {}
        self.step_arrays = {}
        obs = self._observe()
        if self.step_infos == "full":
            # the keys of every step (TorchRL builds its info spec from these): the
            # time-0 target flags and clearances, zeros for what only a step makes
            zero, no = np.zeros(n), np.zeros(n, dtype=bool)
            infos = self._full_infos(self.agents, slice(None), {
                **{key: zero for key in _INFO_COLUMNS}, "collided": no, "action_clipped": no,
                "in_target": self.entered, "clearance_agents": self._geom.clearance_aa,
                "clearance_obstacles": self._geom.clearance_ao})
        else:
            infos = {a: {} for a in self.agents}
        return obs, infos

    def task_spec(self, agent: str) -> dict:
        """The static task of ``agent`` in this episode (fixed at ``reset``): index,
        scenario, dim, start, start_radius, target, target_radius, t_c, social,
        body_radius, order, action_low/high, dt, sensing_range and the known bounds
        g_min, f_max, w_max (:meth:`known_bounds`). A fresh copy; what a policy may
        read besides the observations (see :meth:`stt_env.task.Task.agent_spec`)."""
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; valid: {self.possible_agents}")
        if not getattr(self, "specs", None):
            raise RuntimeError("call reset() before task_spec()")
        return {key: value.copy() if isinstance(value, np.ndarray) else value
                for key, value in self.specs[self._index[agent]].items()}

    def known_bounds(self) -> dict:
        """The bounds of the dynamics assumptions a policy may know (never f, g, w):
        ``g_min`` (Assumption 2: lambda_min of g's symmetric part; 1 when nominal),
        ``f_max`` (sup ||f||; 0 when nominal) and ``w_max`` (sup ||w_z(t)||).
        The randomized drift bounds each component by the f_max keyword, so its
        norm bound is f_max sqrt(dim)."""
        randomized = self.dynamics_kind == "randomized"
        f_norm = float(self.dynamics_params["f_max"]) * math.sqrt(self.dim)
        return {"g_min": float(self.dynamics_params["g_min"]) if randomized else 1.0,
                "f_max": f_norm if randomized else 0.0,
                "w_max": self.w_max}

    def _action_array(self, actions: dict) -> tuple[np.ndarray, np.ndarray]:
        """Stack, check and clip the actions; raises before any state changes.

        Keys must be live agents: an action for an unknown name or for an agent
        whose episode ended is refused (a silently ignored action usually means
        the caller's agent list is out of step with the env's)."""
        if not isinstance(actions, dict):
            raise check.KeywordTypeError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        if not self._live.issuperset(actions):
            for a in actions:
                if a not in self._live:
                    why = ("its episode ended" if a in self._index else
                           f"not an agent of this env; possible agents: {self.possible_agents[0]} .. "
                           f"{self.possible_agents[-1]}")
                    raise ValueError(f"action for {a!r}, which is not alive ({why}); "
                                     f"env state left unchanged")
        try:
            live = np.asarray([actions[a] for a in self.agents], dtype=np.float64)
        except KeyError as err:
            raise ValueError(f"no action for live agent {err.args[0]}") from None
        except ValueError as err:  # ragged shapes
            raise ValueError(f"actions must all have shape ({self.dim},): {err}") from None
        if live.shape != (len(self.agents), self.dim):
            raise ValueError(f"actions must have shape ({self.dim},) per agent, got {live.shape[1:]}")
        if not np.isfinite(live).all():
            bad = self.agents[int(np.nonzero(~np.isfinite(live).all(axis=1))[0][0])]
            raise ValueError(f"action of {bad} is not finite: {actions[bad]} (env state left unchanged)")
        if len(self.agents) == len(self.possible_agents):
            u = live
        else:
            u = np.zeros((len(self.possible_agents), self.dim))
            u[[self._index[a] for a in self.agents]] = live
        clipped = ((u < self._action_low) | (u > self._action_high)).any(axis=1)
        return np.clip(u, self._action_low, self._action_high), clipped

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        u, clipped = self._action_array(actions)
        task = self.task
        self.clipped_steps += clipped  # (dead agents' rows of u are zero: _action_array)
        h = self.dt / self.substeps
        self.world.contacts.clear()
        for s in range(self.substeps):
            t0 = self.t + s * h
            if task.order == 1:
                vel = self.dynamics.input_rate(self.pos, u)
            else:
                xbar = np.concatenate([self.pos, self.x2], axis=1)
                self.x2 = self.x2 + h * self.dynamics.input_rate(xbar, u)
                vel = self.x2
            if self.w_max > 0.0:
                w = self.disturbance(t0)
                if task.order == 2:
                    self.x2 += h * w[:, 1]
                vel = vel + w[:, 0]
            if not self.alive.all():
                vel[~self.alive] = 0.0
            op, ov = task.obstacles.state(t0)
            self.pos, moved = self.world.move(self.pos, vel, op, ov, h)
            # Contacts change velocities in the 2D world: carry that into x2.
            self.x2 = moved if task.order == 1 else self.x2 + (moved - vel)
        if not self.alive.all():
            # A terminated body is stopped: zero velocity state, whatever the
            # disturbance (without this, order 2 kept drifting x2 under w2).
            self.x2[~self.alive] = 0.0
        self.steps += 1
        self.t = self.steps * self.dt  # no accumulated rounding
        self.obstacle_pos, self.obstacle_vel = task.obstacles.state(self.t)
        self._geom = self._sense()
        per_agent = self.monitor.record(self.t, self.pos, self._geom, self.world.contacts)
        costs = self._costs(per_agent)
        rewards_arr, terms = self._rewards(per_agent)
        obs = self._observe()

        truncate = self.steps >= self.max_cycles
        collided = per_agent["collided"]
        done_now = collided & self.alive if self.terminate_on_collision else np.zeros_like(collided)
        agents = self.agents
        if len(agents) == len(self.possible_agents):   # all alive: rows in agent order
            live = slice(None)
        else:
            live = [self._index[a] for a in agents]
        # every per-agent quantity of this step, (n,) arrays over possible_agents
        self.step_arrays = arrays = {
            "collided": collided, "in_target": per_agent["in_target"],
            "clearance_agents": self._geom.clearance_aa,
            "clearance_obstacles": self._geom.clearance_ao, "action_clipped": clipped,
            **{f"reward_{name}": value for name, value in terms.items()}, **costs}
        rewards = dict(zip(agents, rewards_arr[live].tolist()))
        dones = done_now[live].tolist()
        terminations = dict(zip(agents, dones))
        truncations = dict.fromkeys(agents, truncate)
        if self.step_infos == "full":
            infos = self._full_infos(agents, live, arrays)
        else:
            infos = {a: {} for a in agents}
        self.alive &= ~done_now
        if truncate:
            self.agents = []
        elif any(dones):
            self.agents = [a for a, done in zip(agents, dones) if not done]
        self._live = set(self.agents)
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _full_infos(self, agents, live, arrays) -> dict:
        """Flat per-agent info dicts (keys :data:`INFO_KEYS`, Python numbers only, so
        that TorchRL and RLlib turn them into fixed-shape tensors): columns become
        Python lists once, then one dict per agent (still the largest per-agent cost
        of a step, see ``step_infos``)."""
        cols = [np.asarray(arrays[key])[live].tolist() for key in _INFO_COLUMNS]
        cols.append([self.t] * len(agents))
        return {a: dict(zip(INFO_KEYS, row)) for a, row in zip(agents, zip(*cols))}

    def _sense(self):
        task = self.task
        return sense(self.obs_layout, self.t, self.pos, self.x2, task.target, task.t_c, task.social,
                     task.body_radius, self.obstacle_pos, self.obstacle_vel, task.obstacles.radius,
                     task.sensing_range, self.comfort_distance)

    def _observe(self) -> Observations:
        arr = self._geom.obs
        if len(self.agents) == arr.shape[0]:
            return Observations(zip(self.agents, arr), arr)  # row views, in agent order
        return Observations({a: arr[self._index[a]] for a in self.agents})

    def _costs(self, per_agent) -> dict[str, np.ndarray]:
        """The safe-RL cost of this step (:func:`stt_env.rewards.cost_terms`)."""
        clearance = np.minimum(self._geom.clearance_aa, self._geom.clearance_ao)
        return cost_terms(self.cost_weights, self.t, self.task.t_c, per_agent["in_target"],
                          per_agent["collided"], clearance, self.safety_margin)

    def _rewards(self, per_agent) -> tuple[np.ndarray, dict]:
        """The reward of this step (:func:`stt_env.rewards.reward_terms`); keeps the
        episode state the terms need (entered, last distance, last position)."""
        dist = per_agent["dist_to_target"]
        inside = per_agent["in_target"]
        first_entry = inside & ~self.entered
        self.entered |= inside
        terms = reward_terms(self.reward_weights, self.dt, self.t, self.task.t_c, self.task.social,
                             self._dist, dist, inside, first_entry, per_agent["collided"],
                             self._geom.discomfort, self._geom.obstacle_discomfort,
                             np.linalg.norm(self.pos - self._prev_pos, axis=1))
        self._dist, self._prev_pos = dist, self.pos
        return sum(terms.values()), terms

    def state(self) -> np.ndarray:
        task = self.task
        agents = np.concatenate([self.pos, self.x2, task.target, task.t_c[:, None], task.social[:, None]], axis=1)
        obstacles = np.concatenate([self.obstacle_pos, self.obstacle_vel, task.obstacles.radius[:, None]], axis=1)
        return np.concatenate([[self.t], agents.ravel(), obstacles.ravel()]).astype(np.float32)

    # --- copies ---------------------------------------------------------
    def __getstate__(self) -> dict:
        """``copy.deepcopy(env)`` and ``pickle`` of a running env: everything but
        the renderer (a window or figure; the copy opens its own when it renders).
        The copy continues bit-identically under the same actions: RNG, drawn
        dynamics and disturbance, obstacle motion, monitor and contacts are plain
        state, and the 2D world rebuilds its pymunk space
        (:meth:`~stt_env.worlds.Pymunk2DWorld.__setstate__`)."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    # --- rendering ------------------------------------------------------
    def set_overlay(self, centres, radii, name: str = "tubes", color=None) -> None:
        """Circles (2D) or spheres (3D) drawn by the renderer, e.g. STT tubes."""
        self.overlays[name] = {"centres": np.asarray(centres, float).copy(),
                               "radii": np.asarray(radii, float).copy(), "color": color}

    def snapshot(self) -> dict:
        """A read-only copy of what a renderer needs at this instant."""
        task = self.task
        return {
            "t": self.t, "dim": self.dim, "pos": self.pos.copy(), "body_radius": task.body_radius,
            "target": task.target, "target_radius": task.target_radius, "start": task.start,
            "social": task.social, "obstacle_pos": self.obstacle_pos.copy(),
            "obstacle_radius": task.obstacles.radius, "bounds": task.bounds,
            "overlays": {k: dict(v) for k, v in self.overlays.items()},
        }

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode")
            return None
        if not hasattr(self, "pos"):
            raise RuntimeError("call reset() before render()")
        from .render import Renderer  # rendering is optional at import time

        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, self.render_size, self.task)
        return self._renderer.draw(self.snapshot())

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
