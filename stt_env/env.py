"""The generic socially aware navigation ParallelEnv (layers: README, "Layout").

One env class; 2D vs 3D is the world backend (pymunk circles or numpy point
masses). Data flows one way: scenario -> task -> world + dynamics -> sensing
-> observations; monitor -> infos; renderer reads a snapshot and never steps
physics.
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Sequence

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from . import scenarios
from . import validation as check
from .dynamics import Disturbance, Dynamics, check_disturbance, check_dynamics, disturbance_rate_bound
from . import fused
from .monitor import TRASMonitor
from .sensing import Geometry, ObsLayout, sense
from .rewards import DEFAULT_COST_WEIGHTS, DEFAULT_REWARD_WEIGHTS
from .worlds import PHYSICS, make_world, wall_arrays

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



class StepInfos(dict):
    """The infos of ``reset`` and ``step``: ``{agent: flat info dict}`` (keys
    :data:`INFO_KEYS`, Python numbers), every agent's dict filled from the step's
    matrix the first time the mapping is read (any method: ``[]``, ``get``,
    ``items``, ``values``, iteration, ``==``, copies), so a loop that never reads
    its infos builds none. The dicts are plain dicts; copies and pickles of the
    mapping are plain dicts of them."""

    __slots__ = ("_pending",)

    def __init__(self, agents, out, live, t):
        super().__init__(zip(agents, [{} for _ in agents]))
        self._pending = (out, live, t)

    def _fill(self) -> None:
        out, live, t = self._pending
        self._pending = None
        for info, row in zip(dict.values(self), out[live, :fused.N_INFO].tolist()):
            row[0] = row[0] != 0.0
            row[1] = row[1] != 0.0
            row[4] = row[4] != 0.0
            row.append(t)
            info.update(zip(INFO_KEYS, row))

    def __reduce__(self):
        if self._pending is not None:
            self._fill()
        return dict, (dict(dict.items(self)),)

    def __repr__(self):
        if self._pending is not None:
            self._fill()
        return dict.__repr__(self)


def _filled_first(name):
    method = getattr(dict, name)

    def read(self, *args, **kwargs):
        if self._pending is not None:
            self._fill()
        for other in args:   # == and | read the other operand at C level
            if isinstance(other, StepInfos) and other._pending is not None:
                other._fill()
        return method(self, *args, **kwargs)

    read.__name__ = name
    return read


for _name in ("__getitem__", "get", "items", "values", "__iter__", "__eq__", "__ne__", "copy",
              "pop", "popitem", "setdefault", "update", "__or__", "__ror__", "__ior__"):
    setattr(StepInfos, _name, _filled_first(_name))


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
    physics: the 2D world, ``"compiled"`` (circles stepped by :mod:`stt_env.fused`,
    what pymunk computes for these bodies) or ``"pymunk"`` (pymunk itself); the 3D
    point masses are always compiled.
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
                 step_infos: str = "full", physics: str = "compiled",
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
        self.physics = check.choice("physics", physics, PHYSICS)
        self._step_out: np.ndarray | None = None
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
        """Start an episode: ``seed`` (an integer >= 0, numpy integers too; ``None``
        keeps the env's stream) redraws the task, dynamics and disturbance.
        ``options`` takes no keys: ``None`` or a dict, whose keys are named in a
        ``UserWarning`` (not an error: PettingZoo's own API tests reset with
        ``options={"options": 1}``; docs/decisions.md). A bad seed or a non-dict
        ``options`` raises and leaves the env as it was."""
        if seed is not None:
            seed = check.integer("seed", seed, 0)
        if options is not None:
            if not isinstance(options, dict):
                raise check.KeywordTypeError(f"options must be a dict or None, got {options!r} "
                                             f"({type(options).__name__})")
            if options:
                warnings.warn(f"reset(options=...) ignores the unknown keys {sorted(map(str, options))}: "
                              f"it accepts none (episode settings are env keywords)", UserWarning,
                              stacklevel=2)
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
        self.world = make_world(task, reuse=getattr(self, "world", None), physics=self.physics)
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
        self._prepare_fused(task)
        self._geom0 = self._sense()
        self._step_out = None
        self.monitor.observe_start(self.pos, self._geom0)
        self._dist = np.linalg.norm(self.pos - task.target, axis=1)
        self._prev_pos = self.pos
        self.entered = self._dist <= task.target_radius
        self.overlays = {}
        obs = self._observe(self._geom0.obs)
        if self.step_infos == "full":
            # the keys of every step (TorchRL builds its info spec from these): the
            # time-0 target flags and clearances, zeros for what only a step makes
            out = np.zeros((n, fused.N_COLUMNS))
            out[:, fused.C_IN_TARGET] = self.entered
            out[:, fused.C_CLEAR_AA] = self._geom0.clearance_aa
            out[:, fused.C_CLEAR_AO] = self._geom0.clearance_ao
            infos = self._full_infos(self.agents, slice(None), out)
        else:
            infos = {a: {} for a in self.agents}
        return obs, infos

    def _prepare_fused(self, task) -> None:
        """The arrays of the compiled step (:mod:`stt_env.fused`) for this episode."""
        f64 = np.float64
        self._target = np.ascontiguousarray(task.target, dtype=f64)
        self._t_c = np.ascontiguousarray(task.t_c, dtype=f64)
        self._social = np.ascontiguousarray(task.social, dtype=f64)
        self._rho = np.ascontiguousarray(task.body_radius, dtype=f64)
        self._target_radius = np.ascontiguousarray(task.target_radius, dtype=f64)
        self._bound = np.ascontiguousarray(task.action_bound, dtype=f64)
        self._obstacle_radius = np.ascontiguousarray(task.obstacles.radius, dtype=f64)
        self._walls, self._lo, self._hi = wall_arrays(task, self._rho)
        # the compiled worlds step inside the kernels; pymunk goes through world.move
        self._world_kind = 0 if self.physics == "pymunk" and self.dim == 2 else (2 if self.dim == 2 else 3)
        self._nominal = self.dynamics.nominal and self.w_max == 0.0 and self._world_kind
        self._contacts = np.empty((4 * task.n_agents + 16, 3), dtype=np.int64)
        self._touched_last = True   # the world's contact log is cleared at the first step
        layout = self.obs_layout
        self._layout_ints = (layout.n_neighbors, layout.n_obstacles, layout.token_size, layout.size)
        if not task.obstacles.moving:   # the obstacles of every sub-step of advance
            op, ov = task.obstacles.state(0.0)
            self._static_obstacles = (np.repeat(op[None], self.substeps, axis=0),
                                      np.repeat(ov[None], self.substeps, axis=0))
        params = np.zeros(fused.N_PARAMS)
        params[fused.P_DT] = self.dt
        params[fused.P_SENSING] = task.sensing_range
        params[fused.P_CONTACT_RANGE] = 2.0 * float(self._rho.max()) + float(self.comfort_distance)
        params[fused.P_COMFORT] = self.comfort_distance
        params[fused.P_MARGIN] = self.safety_margin
        params[fused.P_W_REWARD:fused.P_W_REWARD + 9] = list(self.reward_weights.values())
        params[fused.P_W_COST:fused.P_W_COST + 3] = list(self.cost_weights.values())
        self._params = params

    @property
    def step_arrays(self) -> dict[str, np.ndarray]:
        """Every per-agent quantity of the last step, ``(n,)`` arrays over
        ``possible_agents`` keyed by :data:`INFO_KEYS` but ``t`` (``{}`` before the
        first step of an episode): views of one matrix, built when read."""
        out = self._step_out
        if out is None:
            return {}
        arrays = {key: out[:, c] for c, key in enumerate(_INFO_COLUMNS)}
        for key in ("collided", "in_target", "action_clipped"):
            arrays[key] = arrays[key] != 0.0
        return arrays

    @property
    def _geom(self) -> Geometry:
        """The geometry of the current instant (:class:`stt_env.sensing.Geometry`)."""
        out = self._step_out
        if out is None:
            return self._geom0
        return Geometry(out[:, fused.C_CLEAR_AA], out[:, fused.C_CLEAR_AO], self._obs_array,
                        out[:, fused.C_DISCOMFORT], out[:, fused.C_OBSTACLE_DISCOMFORT])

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
        ``f_max`` (sup ||f||; 0 when nominal), ``w_max`` (sup ||w_z(t)||) and
        ``w_rate_max`` (sup ||dw_z/dt||, :func:`stt_env.dynamics.disturbance_rate_bound`).
        The randomized drift bounds each component by the f_max keyword, so its
        norm bound is f_max sqrt(dim)."""
        randomized = self.dynamics_kind == "randomized"
        f_norm = float(self.dynamics_params["f_max"]) * math.sqrt(self.dim)
        return {"g_min": float(self.dynamics_params["g_min"]) if randomized else 1.0,
                "f_max": f_norm if randomized else 0.0,
                "w_max": self.w_max,
                "w_rate_max": disturbance_rate_bound(self.w_max, self.dim)}

    def _action_array(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """Stack, check and clip the actions; raises before any state changes.

        ``actions``: a dict ``{agent: (dim,)}`` over the live agents, or an array
        ``(n_possible_agents, dim)`` in ``possible_agents`` order (the rows of
        agents whose episode ended are ignored). Keys must be live agents: an
        action for an unknown name or for an agent whose episode ended is refused
        (a silently ignored action usually means the caller's agent list is out of
        step with the env's)."""
        n, d = len(self.possible_agents), self.dim
        all_alive = len(self.agents) == n
        if isinstance(actions, np.ndarray):
            if actions.dtype.kind not in "fiub":
                raise check.KeywordTypeError(f"an action array must hold real numbers, got dtype {actions.dtype}; "
                                             f"env state left unchanged")
            if actions.shape != (n, d):
                raise ValueError(f"an action array must have shape (n_agents, dim) = ({n}, {d}) in "
                                 f"possible_agents order, got {actions.shape}; env state left unchanged")
            u = np.array(actions, dtype=np.float64)   # a copy: dead rows are zeroed below
            if not all_alive:
                u[~self.alive] = 0.0
        elif isinstance(actions, dict):
            if not self._live.issuperset(actions):
                for a in actions:
                    if a not in self._live:
                        why = ("its episode ended" if a in self._index else
                               f"not an agent of this env; possible agents: {self.possible_agents[0]} .. "
                               f"{self.possible_agents[-1]}")
                        raise ValueError(f"action for {a!r}, which is not alive ({why}); "
                                         f"env state left unchanged")
            try:
                live = np.asarray([actions[a] for a in self.agents])
            except KeyError as err:
                raise ValueError(f"no action for live agent {err.args[0]}") from None
            except ValueError as err:  # ragged shapes (or an odd object among the actions)
                raise self._not_numeric(actions, f"actions must all have shape ({d},): {err}") from None
            if live.dtype.kind not in "fiub":  # a string "0.5", a complex or an object is refused
                raise self._not_numeric(actions)
            live = live.astype(np.float64, copy=False)
            if live.shape != (len(self.agents), d):
                raise ValueError(f"actions must have shape ({d},) per agent, got {live.shape[1:]}")
            if all_alive:
                u = live
            else:
                u = np.zeros((n, d))
                u[[self._index[a] for a in self.agents]] = live
        else:
            raise check.KeywordTypeError(f"actions must be a dict {{agent: action}} or an array "
                                         f"({n}, {d}) in possible_agents order, got {type(actions).__name__}")
        out, clipped = np.empty((n, d)), np.zeros(n, dtype=np.bool_)
        bad = fused.clip_actions(u, self._bound, out, clipped)
        if bad >= 0:
            agent = self.possible_agents[bad]
            given = actions[agent] if isinstance(actions, dict) else actions[bad]
            raise ValueError(f"action of {agent} is not finite: {given} (env state left unchanged)")
        return out, clipped

    def _not_numeric(self, actions: dict, otherwise: str | None = None) -> Exception:
        """The refusal of the first live agent's action that is not real numbers (a
        ``TypeError`` that is also a ``ValueError``), else ``ValueError(otherwise)``."""
        for a in self.agents:
            try:
                dtype = np.asarray(actions[a]).dtype
            except (ValueError, TypeError):  # a ragged value: a shape problem
                continue
            if dtype.kind not in "fiub":
                return check.KeywordTypeError(
                    f"action of {a} must be real numbers (float or int) of shape ({self.dim},), "
                    f"got {actions[a]!r} ({dtype}); env state left unchanged")
        return ValueError(otherwise or "actions must be real numbers; env state left unchanged")

    def step(self, actions):
        """One env step. ``actions``: ``{agent: action}`` over the live agents, or an
        array ``(n_agents, dim)`` in ``possible_agents`` order."""
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        u, clipped = self._action_array(actions)
        task = self.task
        self.clipped_steps += clipped  # (dead agents' rows of u are zero: _action_array)
        h = self.dt / self.substeps
        contacts = self.world.contacts
        if self._touched_last or not self._world_kind:
            contacts.clear()
        collided = np.zeros(len(self.possible_agents), dtype=np.bool_)
        count = 0
        if self._nominal:   # the whole physics in one compiled call
            if task.obstacles.moving:
                states = [task.obstacles.state(self.t + s * h) for s in range(self.substeps)]
                op, ov = np.stack([p for p, _ in states]), np.stack([v for _, v in states])
            else:
                op, ov = self._static_obstacles
            self.pos, self.x2, self._contacts, count = fused.advance(
                self._world_kind, u, task.order, self.substeps, h, self.pos, self.x2, self.alive, op, ov,
                self._rho, self._obstacle_radius, self._walls, self.world_wall_radius, self._lo, self._hi,
                collided, self._contacts, 0)
        else:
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
                if self._world_kind:
                    self.pos, moved, self._contacts, count = fused.move(
                        self._world_kind, self.pos, np.ascontiguousarray(vel), op, ov, h, self._rho,
                        self._obstacle_radius, self._walls, self.world_wall_radius, self._lo, self._hi,
                        collided, self._contacts, count)
                else:
                    self.pos, moved = self.world.move(self.pos, vel, op, ov, h)
                # Contacts change velocities in the 2D world: carry that into x2.
                self.x2 = moved if task.order == 1 else self.x2 + (moved - vel)
            if not self.alive.all():
                # A terminated body is stopped: zero velocity state, whatever the
                # disturbance (without this, order 2 kept drifting x2 under w2).
                self.x2[~self.alive] = 0.0
        if count:
            contacts.add(self._contacts[:count])
        self._touched_last = count > 0
        if not self._world_kind:
            collided = contacts.agents_in_contact()
        self.steps += 1
        self.t = self.steps * self.dt  # no accumulated rounding
        self.obstacle_pos, self.obstacle_vel = task.obstacles.state(self.t)
        n = len(self.possible_agents)
        K, M, token, size = self._layout_ints
        self._obs_array = obs_arr = np.empty((n, size), dtype=np.float32)
        self._step_out = out = np.empty((n, fused.N_COLUMNS))
        monitor = self.monitor
        self._params[fused.P_T] = self.t
        touched = fused.post_step(
            self._params, K, M, token, self.pos, self.x2,
            self._prev_pos, self._dist, self.entered, self._target, self._t_c, self._social, self._rho,
            self._target_radius, self.obstacle_pos, self.obstacle_vel, self._obstacle_radius, collided,
            clipped, obs_arr, out, monitor.last_outside, monitor.ever_outside_after_tc,
            monitor.min_clearance_aa, monitor.min_clearance_ao, monitor.contact_steps)
        monitor.steps += 1
        monitor.t = self.t
        if touched:
            monitor.note_contacts(self.t, contacts)
        self._dist, self._prev_pos = out[:, fused.C_DIST], self.pos
        obs = self._observe(obs_arr)

        truncate = self.steps >= self.max_cycles
        agents = self.agents
        all_alive = len(agents) == n
        live = slice(None) if all_alive else [self._index[a] for a in agents]
        rewards = dict(zip(agents, out[live, fused.C_REWARD_SUM].tolist()))
        if self.terminate_on_collision and touched:
            done_now = collided & self.alive
            dones = done_now[live].tolist()
        else:
            done_now, dones = None, [False] * len(agents)
        terminations = dict(zip(agents, dones))
        truncations = dict.fromkeys(agents, truncate)
        if self.step_infos == "full":
            infos = self._full_infos(agents, live, out)
        else:
            infos = {a: {} for a in agents}
        if truncate:
            self.agents = []
            self._live = set()
        if done_now is not None and done_now.any():
            self.alive &= ~done_now
            if not truncate:
                self.agents = [a for a, done in zip(agents, dones) if not done]
                self._live = set(self.agents)
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    world_wall_radius = 0.01   # the 2D arena's wall segments (worlds.Compiled2DWorld.WALL_RADIUS)

    def _full_infos(self, agents, live, out) -> dict:
        """Flat per-agent info dicts (keys :data:`INFO_KEYS`, Python numbers only, so
        that TorchRL and RLlib turn them into fixed-shape tensors), from the step's
        matrix (:mod:`stt_env.fused` columns), filled when first read
        (:class:`StepInfos`)."""
        return StepInfos(agents, out, live, self.t)

    def _sense(self):
        task = self.task
        return sense(self.obs_layout, self.t, self.pos, self.x2, task.target, task.t_c, task.social,
                     task.body_radius, self.obstacle_pos, self.obstacle_vel, task.obstacles.radius,
                     task.sensing_range, self.comfort_distance)

    def _observe(self, arr: np.ndarray) -> Observations:
        if len(self.agents) == arr.shape[0]:
            return Observations(zip(self.agents, arr), arr)  # row views, in agent order
        return Observations({a: arr[self._index[a]] for a in self.agents})

    def state(self) -> np.ndarray:
        if not hasattr(self, "pos"):
            raise RuntimeError("call reset() before state()")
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
