"""The analytic real-time STT policy (tube synthesis + closed-form control).

Works from observations and ``env.unwrapped.task_spec(agent)`` alone: never from env
internals, never from the true dynamics f, g, w.  The policy object holds the
tubes of all agents (tube centres are what the agents exchange, paper
section "Preliminaries of STT Design"); obstacles enter only through each
agent's own observation (absolute position = pos + obs_rel_pos).

Per env step (``act``), with observations at time t:
 1. obstacles of every agent from its observation;
 2. radii r(t) of all tubes from the current centres (eq. rad_sol);
 3. control of every agent (eq. Control_ras) from y(t), x2(t) and Gamma(t);
 4. all centres advanced to t + dt (eq. cen_dynamic, docs/decisions.md #2-#3).
Steps 2-4 and the diagnostics are one compiled call (``kernels.policy_step``),
with a persistent neighbour list (all pairs for small n, a uniform grid for
large n; the result does not depend on which).  The first ``act`` of a
process loads the kernels from numba's on-disk cache (or compiles them once
per machine, see README).
"""
from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from typing import Any, Mapping, Sequence

import numpy as np

from ..base import check_observations, check_tasks_match
from . import kernels
from .config import STTConfig, known_bounds
from .control import ControlResult, pack_control_params, stage1_velocity
from .feasibility import check_feasible
from .tubes import Obstacles, TubeParams, TubeSystem

__all__ = ["STTPolicy", "STTDiagnostics", "check_assumptions"]


@dataclasses.dataclass
class STTDiagnostics:
    """Latest step values plus episode counters (counts are numbers of steps)."""

    step: int = 0
    max_error_ratio: float = 0.0      # max_k ||y_k - c_k|| / r_k  (this step)
    min_tube_gap: float = math.inf    # min_{k<l} ||c_k - c_l|| - r_k - r_l
    min_obstacle_gap: float = math.inf  # min ||c_k - o_j|| - r_o,j - r_k (sensed obstacles)
    min_radius: float = math.inf
    saturated_steps: int = 0          # steps where some action hit its bounds
    left_tube_steps: int = 0          # steps where some body was not inside its tube
    barrier_violations: int = 0       # crossed barrier margins (docs/decisions.md #3), summed
    capped_steps: int = 0             # steps where a tube displacement was limited
    filter_relaxed: int = 0           # tube sub-steps whose filter broke a pair's part (#15)
    filter_forced: int = 0            # tube sub-steps whose obstacle rows outgrew the caps (#15)
    tube_speed_ratio: float = 0.0     # max_k |dc_k/dt| / speed cap (this step)
    tube_accel_ratio: float = 0.0     # max_k |d2c_k/dt2| / acceleration cap (this step)
    worst_tube_speed_ratio: float = 0.0   # episode maxima of the two (<= 1: followable)
    worst_tube_accel_ratio: float = 0.0
    longest_still: float = 0.0        # s: longest time a tube stood still short of its target
                                      # (moved < 1e-3 r_max a step, and before t_c at under half
                                      # the speed left / (t_c - t) that lands it at t_c)
    worst_error_ratio: float = 0.0    # episode extremes of the values above
    worst_tube_gap: float = math.inf
    worst_obstacle_gap: float = math.inf
    worst_radius: float = math.inf
    left_tube: np.ndarray | None = None   # (n,) this step
    saturated: np.ndarray | None = None   # (n,) this step

    def summary(self) -> dict:
        return {k: v for k, v in dataclasses.asdict(self).items()
                if not isinstance(v, np.ndarray) and v is not None}


def _pairwise_min_separation(points):
    dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    return dist


def check_assumptions(tasks: Sequence[Mapping[str, Any]], cfg: STTConfig,
                      initial_outputs=None, initial_radii=None):
    """Raise ValueError naming the violated rule (paper Assumption 3 etc.)."""
    tol = 1e-9
    starts = np.array([np.asarray(tk["start"], float) for tk in tasks])
    targets = np.array([np.asarray(tk["target"], float) for tk in tasks])
    t_c = np.array([float(tk["t_c"]) for tk in tasks])
    social = np.array([float(tk["social"]) for tk in tasks])
    rho = np.array([float(tk.get("body_radius", 0.0)) for tk in tasks])
    r_max, r_min = cfg.r_max, cfg.r_min
    pair_r_max = r_max[:, None] + r_max[None, :]
    for label, points in (("starts", starts), ("targets", targets)):
        too_close = _pairwise_min_separation(points) < pair_r_max - tol
        if too_close.any():
            k, l = np.argwhere(too_close)[0]
            raise ValueError(f"Assumption 3: {label} of agents {k} and {l} are closer than "
                             f"r_max,k + r_max,l = {pair_r_max[k, l]:.4g}")
    for key, label in (("start_radius", "d_S"), ("target_radius", "d_T")):
        bound = np.array([float(tk.get(key, np.inf)) for tk in tasks])
        bad = r_max > bound + tol
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f"Assumption 3: r_max = {r_max[k]:.4g} exceeds {label} = "
                             f"{bound[k]:.4g} for agent {k} (need r_max <= min(d_S, d_T))")
    if np.any(r_min <= rho):
        k = int(np.argmax(r_min <= rho))
        raise ValueError(f"Assumption 3 / docs/decisions.md #5: r_min = {r_min[k]:.4g} must exceed the "
                         f"body radius {rho[k]:.4g} (agent {k})")
    if np.any(r_min >= r_max):
        raise ValueError("tuning rule: need r_min < r_max (eq. rad_agent divides by their gap)")
    if np.any((social <= 0.0) | (social >= 1.0)):
        raise ValueError("eq. SIF: social awareness index must lie in (0, 1)")
    if np.any(cfg.h1 <= 0.0):
        raise ValueError("eq. goal: h1 must be positive")
    speed_cap, _ = cfg.tube_limits(tasks)
    sharp = (cfg.h1 * t_c <= 1.0) & ~np.isfinite(speed_cap)
    if np.any(sharp):
        # The exact goal flow still lands on eta at t_c for any h1 > 0, but the
        # centre speed ~ (t_c - t)^(h1 t_c - 1) is unbounded (Lemma lemma_c needs
        # h1 > 1/t_c).  The paper's own 2D preset has h1 t_c = 0.9 for agents 2, 3.
        # With a finite tube speed cap (the default, docs/decisions.md #9) the tube
        # cannot speed up: the cap holds it and the goal flow lands it by t_c.
        k = int(np.argmax(sharp))
        warnings.warn(f"eq. goal: h1 > 1/t_c violated (h1 = {cfg.h1[k]:.4g}, t_c = "
                      f"{t_c[k]:.4g}, agent {k}) with no tube speed cap; the tube speeds up "
                      "sharply just before t_c")
    if initial_outputs is not None and initial_radii is not None:
        offset = np.linalg.norm(np.asarray(initial_outputs, float) - starts, axis=1)
        outside = offset > initial_radii
        if outside.any():
            k = int(np.argmax(outside))
            raise ValueError(f"Assumption 3 / Theorem (Control_ras): initial output of agent {k} "
                             f"is outside Gamma(0) (||y - s|| = {offset[k]:.4g} > r(0) = "
                             f"{initial_radii[k]:.4g})")
        if np.any(offset + rho >= initial_radii):
            warnings.warn("docs/decisions.md #5: some body is not fully inside its initial tube; the "
                          "controller will report it as out of the tube until it recovers")


class STTPolicy:
    """Analytic STT policy: ``reset(obs, infos)``, ``act(obs) -> {agent: action}``.

    ``STTPolicy(env)`` reads ``env.unwrapped.obs_layout`` and
    ``env.possible_agents``; alternatively pass ``obs_layout=`` and
    ``agents=``.  ``config=None`` picks the paper preset named by the tasks'
    "scenario" (swap_circle, swap_cube, arena) and the auto rule otherwise.
    """

    name = "stt"

    @staticmethod
    def yield_share_rule(s_k, s_l):
        """k's share of a pair's avoidance: the paper's phi_kl = s_k / (s_k + s_l) (eq. SIF)."""
        s_k, s_l = np.asarray(s_k, float), np.asarray(s_l, float)
        return s_k / (s_k + s_l)

    def __init__(self, env_or_spaces=None, config: STTConfig | None = None, *,
                 obs_layout=None, agents: Sequence[str] | None = None,
                 on_infeasible: str = "warn", tasks: Mapping[str, Mapping] | None = None):
        # tasks=: {agent: spec}, or a source with task_spec(agent) (read at every reset)
        self.task_source = tasks if callable(getattr(tasks, "task_spec", None)) else None
        self.fixed_tasks = None if tasks is None or self.task_source is not None else dict(tasks)
        if env_or_spaces is not None:
            unwrapped = getattr(env_or_spaces, "unwrapped", env_or_spaces)
            if self.task_source is None and hasattr(unwrapped, "task_spec"):
                self.task_source = unwrapped
            obs_layout = obs_layout if obs_layout is not None else getattr(unwrapped, "obs_layout")
            if agents is None:
                agents = getattr(env_or_spaces, "possible_agents", None) or unwrapped.possible_agents
        if obs_layout is None or agents is None:
            raise ValueError("STTPolicy needs an env or obs_layout= and agents=")
        if on_infeasible not in ("warn", "raise", "ignore"):
            raise ValueError(f"on_infeasible must be 'warn', 'raise' or 'ignore', got {on_infeasible!r}")
        self.on_infeasible = on_infeasible
        self.feasibility = None
        self.layout = obs_layout
        self.agents = list(agents)
        self.user_config = config
        self.config: STTConfig | None = None
        self.params: TubeParams | None = None
        self.system: TubeSystem | None = None
        self._k_scalars = None
        self._k_here = None
        self._control_buffers = None
        self._centres_now = None
        self._radii_now = None
        self._k_tv = None

    # ------------------------------------------------------------------
    @property
    def tubes(self):
        """(centres (n, d), radii (n,)) of the tubes at the last observed time."""
        if self._centres_now is None:
            return None, None
        return self._centres_now[:, :self.params.dim].copy(), self._radii_now.copy()

    @property
    def tube_velocities(self):
        """(n, d) tube centre velocities of the last sub-step (zero at reset: tubes
        start at rest, as order-2 robots do)."""
        if self._k_tv is None:
            return None
        return self._k_tv[:, :self.params.dim].copy()

    @property
    def last_control(self) -> ControlResult | None:
        """The controller's output of the last ``act`` (eq. Control_ras)."""
        if self._control_buffers is None:
            return None
        action, r2, ratio, body, flags = self._control_buffers
        dim = self.params.dim
        return ControlResult(
            action=action[:, :dim].copy(), r2=r2[:, :dim].copy(), error_ratio=ratio.copy(),
            body_error=body.copy(), left_tube=flags[:, kernels.F_LEFT_TUBE].copy(),
            left_funnel=flags[:, kernels.F_LEFT_FUNNEL].copy(),
            saturated=flags[:, kernels.F_SATURATED].copy(),
            overshoot_limited=flags[:, kernels.F_OVERSHOOT].copy())

    def _unpack(self, obs: Mapping[str, np.ndarray], present: Sequence[int]):
        batch = np.stack([np.asarray(obs[self.agents[k]], dtype=np.float64) for k in present])
        try:
            views = self.layout.unpack(batch)
        except Exception:  # a layout that only unpacks single vectors
            single = [self.layout.unpack(row) for row in batch]
            views = {key: np.stack([s[key] for s in single]) for key in single[0]}
        return {key: np.asarray(value, dtype=np.float64) for key, value in views.items()}

    def _observed(self, obs):
        """Outputs, x2 and per-agent obstacles of all agents present in obs."""
        present = [k for k, a in enumerate(self.agents) if a in obs]
        n, dim = self.params.n, self.params.dim
        views = self._unpack(obs, present)
        y = self.system.centres.copy()
        x2 = np.zeros((n, dim))
        y[present] = views["pos"]
        x2[present] = views["vel"]
        slots = views["obs_radius"].shape[-1] if "obs_radius" in views else 0
        positions = np.zeros((n, slots, dim))
        radii = np.zeros((n, slots))
        mask = np.zeros((n, slots), dtype=bool)
        if slots:
            positions[present] = views["pos"][:, None, :] + views["obs_rel_pos"]
            radii[present] = views["obs_radius"]
            mask[present] = views["obs_mask"] > 0.5
        return present, views, y, x2, Obstacles(positions, radii, mask)

    def _tasks(self, infos) -> list:
        """Every agent's task spec: from ``tasks=``, else the env's ``task_spec(agent)``,
        else (a layout-only policy in a world without task_spec) ``infos[a]["task"]``."""
        if self.fixed_tasks is not None:
            return [self.fixed_tasks[a] for a in self.agents]
        if self.task_source is not None:
            return [self.task_source.task_spec(a) for a in self.agents]
        try:
            return [infos[a]["task"] for a in self.agents]
        except (KeyError, TypeError):
            raise ValueError("STTPolicy needs the task specs: build it with the env, or pass "
                             "tasks={agent: spec}") from None

    # ------------------------------------------------------------------
    def reset(self, obs, infos):
        tasks = self._tasks(infos)
        # observations of another env than the specs' (or of too many agents): a clear
        # error here, not an Assumption 3 message about tubes the tasks do not have
        check_tasks_match(obs, dict(zip(self.agents, tasks)), self.layout)
        config = self.user_config if self.user_config is not None else STTConfig.for_tasks(tasks)
        self.config = cfg = config.resolve(tasks)
        self.tasks = tasks
        self.params = cfg.tube_params(tasks)
        n, dim = self.params.n, self.params.dim
        self.dt = float(tasks[0].get("dt", 0.02))
        self.order = np.array([int(tk.get("order", 1)) for tk in tasks])
        self.body_radius = np.array([float(tk.get("body_radius", 0.0)) for tk in tasks])
        self.action_low = np.array([np.broadcast_to(np.asarray(tk.get("action_low", -np.inf), float), (dim,)) for tk in tasks])
        self.action_high = np.array([np.broadcast_to(np.asarray(tk.get("action_high", np.inf), float), (dim,)) for tk in tasks])
        starts = np.array([np.asarray(tk["start"], float) for tk in tasks])

        # time: t = t_c - time_to_go, on the env's dt grid
        self.system = TubeSystem(self.params, starts, 0.0, cfg.substeps)
        present, views, y, x2, obstacles = self._observed(obs)
        t0 = 0.0
        if "time_to_go" in views and present:
            t0 = float(tasks[present[0]]["t_c"]) - float(views["time_to_go"][0].reshape(-1)[0])
            t0 = round(t0 / self.dt) * self.dt
        self.system = TubeSystem(self.params, starts, t0, cfg.substeps)
        self.t_start = t0

        radii = self.system.radii(obstacles)
        # feasibility before running (policies.stt.feasibility; docs/feasibility.md)
        self.feasibility = check_feasible(tasks, self.on_infeasible, cfg.r_max)
        check_assumptions(tasks, cfg, initial_outputs=y[present] if len(present) == n else None,
                          initial_radii=radii if len(present) == n else None)
        sensing = np.array([float(tk.get("sensing_range", np.inf)) for tk in tasks])
        if np.any(sensing < 2.0 * cfg.r_max):
            warnings.warn("sensing_range < 2 r_max: a tube may reach an obstacle its agent "
                          "cannot sense (||y - c|| <= r_max)")
        if obstacles.slots:
            gap = obstacles.radii + cfg.r_min[:, None] - np.linalg.norm(
                starts[:, None] - obstacles.positions, axis=-1)
            if np.any(obstacles.mask & (gap >= 0.0)):
                warnings.warn("eq. m_obs: a start lies within r_o + r_min of a sensed obstacle")

        # stage-2 funnel must contain the initial error: |x2(0) - r2(0)| <= p
        r2, _, _ = stage1_velocity(y, starts, radii, self.body_radius, cfg.kappa1, self.dt,
                                    cfg.error_clip)
        p = cfg.p[:, None] * np.ones(dim) if cfg.p.ndim == 1 else cfg.p
        q = cfg.q[:, None] * np.ones(dim) if cfg.q.ndim == 1 else cfg.q
        p = np.maximum(p, 1.25 * np.abs(x2 - r2) + 1e-9)
        self.funnel_p = np.maximum(p, 1.01 * q)
        self.funnel_q = q
        self.velocity_cap = cfg.velocity_caps(tasks)
        self.brake = cfg.correction_brake(tasks)
        self.correction_slack = cfg.correction_slack(tasks)
        first = next(iter(obs.values()))
        self._prepare_kernel_state(starts, radii, int(np.asarray(first).shape[-1]))
        return self

    def _prepare_kernel_state(self, starts, radii, obs_size):
        """Packed parameters, observation columns, output buffers, neighbour list."""
        cfg, params = self.config, self.params
        n, dim = params.n, params.dim
        pad = kernels.pad3
        mu = cfg.mu[:, None] * np.ones(dim) if cfg.mu.ndim == 1 else cfg.mu
        bounds = known_bounds(self.tasks)
        control = pack_control_params(self.order, self.body_radius, cfg.kappa1,
                                      cfg.kappa2, self.velocity_cap, n, bounds["u_max"],
                                      cfg.feedforward, self.brake, self.correction_slack)
        V = np.zeros((kernels.NV, n, 3))
        V[kernels.V_TARGET] = params._target3
        for slot, value in ((kernels.V_P, self.funnel_p), (kernels.V_Q, self.funnel_q),
                            (kernels.V_MU, mu), (kernels.V_LOW, self.action_low),
                            (kernels.V_HIGH, self.action_high)):
            V[slot] = pad(value)
        # columns of pos, vel, obs_rel_pos, obs_radius, obs_mask in an observation
        probe = self._unpack_batch(np.arange(obs_size, dtype=np.float64)[None, :])
        names = ["pos", "vel"] + (["obs_rel_pos", "obs_rel_vel", "obs_radius", "obs_mask"]
                                  if "obs_radius" in probe else [])
        cols = np.concatenate(
            [np.asarray(probe[key][0], dtype=np.float64).reshape(-1) for key in names]
        ).round().astype(np.int64)
        slots = (cols.size - 2 * dim) // (2 * dim + 2)
        # one float and one int workspace (kernels.workspace_layout); the attributes
        # below are views into them, so the compiled step reads and writes them in place
        layout = kernels.workspace_layout(n, slots, cols.size)
        self._k_iws = np.zeros(layout[-1], dtype=np.int64)
        self._k_iws[:kernels.HEADER] = layout
        self._k_fws = np.zeros(layout[kernels.NW])
        self._control_buffers = None
        self._bind_views()
        region, iregion = self._region, self._iregion
        self._k_centres[:] = pad(starts)
        region(kernels.W_V, kernels.NV, n, 3)[:] = V
        region(kernels.W_P, n, kernels.NP)[:] = params._packed
        region(kernels.W_CTRL, n, kernels.NC)[:] = control
        f = self._k_fpar
        f[kernels.F_DT] = self.dt
        f[kernels.F_SUBSTEPS] = self.system.substeps
        f[kernels.F_DIM] = dim
        f[kernels.F_LITERAL] = float(params.literal_sif)
        f[kernels.F_HOLD] = float(params.hold_after_arrival)
        f[kernels.F_THETA] = params.gap_fraction
        f[kernels.F_DELTA] = cfg.error_clip
        f[kernels.F_SKIN] = 0.5 * float(params.r_max.max())
        f[kernels.F_USE_GRID] = float(kernels.use_grid_for(n))
        region(kernels.W_REF, n, 3)[:] = self._k_centres
        region(kernels.W_YIELD, n)[:] = -1.0         # nobody yields (kernels.break_deadlocks)
        self._k_rows[:] = np.arange(n)
        self._k_rows_all = True          # rows hold 0..n-1 (the env's usual dict)
        iregion(kernels.I_COLS)[:] = cols
        self._k_idx = np.zeros(max(8 * n, 1), dtype=np.int64)   # capacity; grown on demand
        # outputs (reused every step; the public views copy them)
        self._k_ov[kernels.O_CENTRES] = self._k_centres
        self._k_osc[kernels.OS_RADII] = radii
        self._k_flags = np.zeros((n, 5), dtype=np.bool_)
        kernels.reset_episode_scalars(self._k_scalars)
        self._k_here = None
        self._k_built = False
        self._all_present = list(range(n))

    # the attributes that are views into the two workspaces (rebound, never copied)
    _VIEWS = ("_k_tv", "_k_centres", "_k_fpar", "_k_rows", "_k_ov", "_k_osc", "_k_scalars",
              "_centres_now", "_radii_now", "_control_buffers")

    def _region(self, w, *shape):
        layout = self._k_iws
        return self._k_fws[layout[w]:layout[w + 1]].reshape(shape)

    def _iregion(self, i):
        layout, base = self._k_iws, kernels.NW + 1
        return self._k_iws[layout[base + i]:layout[base + i + 1]]

    def _bind_views(self):
        """(Re)bind the workspace views the compiled step reads and writes in place."""
        n, region = self.params.n, self._region
        self._k_tv = region(kernels.W_TV, n, 3)
        self._k_centres = region(kernels.W_C, n, 3)
        self._k_fpar = region(kernels.W_FPAR, kernels.NF)
        self._k_rows = self._iregion(kernels.I_ROWS)
        self._k_ov = region(kernels.W_OV, kernels.NO, n, 3)
        self._k_osc = region(kernels.W_OSC, kernels.NOS, n)
        self._k_scalars = region(kernels.W_SCAL, kernels.NS)
        self._centres_now = self._k_ov[kernels.O_CENTRES]
        self._radii_now = self._k_osc[kernels.OS_RADII]
        if getattr(self, "_had_control", False) or self._control_buffers is not None:
            ov, osc = self._k_ov, self._k_osc
            self._control_buffers = (ov[kernels.O_ACTION], ov[kernels.O_R2],
                                     osc[kernels.OS_RATIO], osc[kernels.OS_BODY], self._k_flags)

    def __getstate__(self):
        """Copies and pickles keep the two workspaces and rebind the views into them
        (a plain deepcopy would copy each view apart from its workspace).  The env the
        specs come from is not part of the policy: a pickle leaves it out (give the
        copy ``task_source`` before its next reset), a deepcopy shares it."""
        state = {k: v for k, v in self.__dict__.items()
                 if k not in self._VIEWS and k != "task_source"}
        state["_had_control"] = self._control_buffers is not None
        return state

    def __deepcopy__(self, memo):
        clone = type(self).__new__(type(self))
        memo[id(self)] = clone
        clone.__setstate__(copy.deepcopy(self.__getstate__(), memo))
        clone.task_source = self.task_source
        return clone

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.__dict__.setdefault("task_source", None)
        for name in self._VIEWS:
            self.__dict__.setdefault(name, None)
        if getattr(self, "_k_fws", None) is not None:
            self._bind_views()
        self._had_control = False

    def _unpack_batch(self, batch):
        try:
            return self.layout.unpack(batch)
        except Exception:  # a layout that only unpacks single vectors
            single = [self.layout.unpack(row) for row in batch]
            return {key: np.stack([s[key] for s in single]) for key in single[0]}

    # ------------------------------------------------------------------
    def act(self, obs) -> dict:
        check_observations(obs, self.layout.size)
        if self.system is None:
            raise RuntimeError("call reset(obs, infos) before act(obs)")
        params, system = self.params, self.system
        n = params.n
        rows = self._k_rows
        if len(obs) == n and list(obs) == self.agents:          # the env's usual dict
            present = self._all_present
            batch = np.concatenate(list(obs.values())).reshape(n, -1)
            if not self._k_rows_all:
                rows[:] = np.arange(n)
                self._k_rows_all = True
        else:
            present = [k for k, a in enumerate(self.agents) if a in obs]
            rows[:] = -1
            rows[present] = np.arange(len(present))
            self._k_rows_all = False
            batch = (np.stack([np.asarray(obs[self.agents[k]]) for k in present]) if present
                     else np.zeros((0, 1), dtype=np.float32))
        f = self._k_fpar
        f[kernels.F_T] = system.t
        f[kernels.F_TCTRL] = system.t - self.t_start
        f[kernels.F_BUILT] = 1.0 if self._k_built else 0.0
        # eq. rad_sol -> eq. Control_ras -> eq. cen_dynamic, all agents, one call
        actions = np.empty((n, params.dim), dtype=np.float32)   # fresh: the dict keeps rows
        needed = kernels.policy_step(batch, self._k_fws, self._k_iws, self._k_idx,
                                     self._k_flags, actions)
        if needed:                 # the neighbour list outgrew its buffer: rebuild next step
            self._k_idx = np.zeros(2 * needed, dtype=np.int64)
            self._k_built = False
        else:
            self._k_built = True
        system.centres = self._k_centres[:, :params.dim].copy()
        system.steps += 1
        system.t = system.t0 + system.steps * self.dt
        self._k_here = None if present is self._all_present else rows >= 0
        ov, osc, flags = self._k_ov, self._k_osc, self._k_flags
        self._control_buffers = (ov[kernels.O_ACTION], ov[kernels.O_R2],
                                 osc[kernels.OS_RATIO], osc[kernels.OS_BODY], flags)
        if present is self._all_present:
            return dict(zip(self.agents, actions))
        return {self.agents[k]: actions[k] for k in present}

    @property
    def diagnostics(self) -> STTDiagnostics:
        """This step's values and the episode's counters and extremes, read from the
        compiled step's accumulators (nothing is recorded in Python per step)."""
        scalars = self._k_scalars
        if scalars is None:
            return STTDiagnostics()
        flags, here = self._k_flags, self._k_here
        left = flags[:, kernels.F_LEFT_TUBE].copy()
        saturated = flags[:, kernels.F_SATURATED].copy()
        if here is not None:
            left &= here
            saturated &= here
        steps = int(scalars[kernels.S_STEPS])
        return STTDiagnostics(
            step=steps,
            max_error_ratio=float(scalars[kernels.S_MAX_RATIO]) if steps else 0.0,
            min_tube_gap=float(scalars[kernels.S_MIN_TUBE_GAP]),
            min_obstacle_gap=float(scalars[kernels.S_MIN_OBS_GAP]),
            min_radius=float(scalars[kernels.S_MIN_RADIUS]),
            saturated_steps=int(scalars[kernels.S_SAT_STEPS]),
            left_tube_steps=int(scalars[kernels.S_LEFT_STEPS]),
            barrier_violations=int(scalars[kernels.S_VIOL_TOTAL]),
            capped_steps=int(scalars[kernels.S_CAPPED_STEPS]),
            filter_relaxed=int(scalars[kernels.S_FILTER_SOFT]),
            filter_forced=int(scalars[kernels.S_FILTER_HARD]),
            worst_error_ratio=float(scalars[kernels.S_WORST_RATIO]),
            worst_tube_gap=float(scalars[kernels.S_WORST_TUBE_GAP]),
            worst_obstacle_gap=float(scalars[kernels.S_WORST_OBS_GAP]),
            worst_radius=float(scalars[kernels.S_WORST_RADIUS]),
            tube_speed_ratio=float(scalars[kernels.S_SPEED_RATIO]),
            tube_accel_ratio=float(scalars[kernels.S_ACCEL_RATIO]),
            worst_tube_speed_ratio=float(scalars[kernels.S_WORST_SPEED_RATIO]),
            worst_tube_accel_ratio=float(scalars[kernels.S_WORST_ACCEL_RATIO]),
            longest_still=float(scalars[kernels.S_STILL_MAX]),
            left_tube=left if steps else None, saturated=saturated if steps else None)
