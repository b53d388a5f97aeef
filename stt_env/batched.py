"""E envs of one scenario family stepped in one compiled call (``nav2d_v0.vector_env``).

:class:`BatchedNavEnv` holds ``num_envs`` copies of :class:`stt_env.env.NavEnv`
with the same keywords. Each copy draws its own episodes (``reset(seed=s)``
seeds copy ``e`` with ``s + e``), and their state is stacked into ``(E, n, ...)``
arrays that :func:`stt_env.fused.batch_step` advances together: per copy the
same kernels as the single env's step (:func:`stt_env.fused.advance`,
:func:`stt_env.fused.post_step`), so copy ``e`` is bit-identical to a single
``NavEnv`` reset with seed ``s + e`` under the same actions (tests/test_batched.py).

Gymnasium's vector conventions, same-step autoreset: ``step(actions (E, n, d))``
returns observations ``(E, n, obs_dim)`` float32, rewards, terminations and
truncations ``(E, n)`` and ``infos``, a dict of ``(E, n)`` arrays (the keys of
:data:`stt_env.env.INFO_KEYS` but ``t``, ``cost`` among them) plus
``final_observation`` ``(E, n, obs_dim)`` and its mask ``_final_observation``
``(E,)``: an env whose episode ended (time limit, or with
``terminate_on_collision`` any agent's contact: the whole env ends there, its
other agents truncated) is reset in the same call, and its row of the
observations is then the first of the new episode.

Scope: nominal dynamics without disturbance and static obstacles (or none), in
either world's compiled physics; other settings raise ``ValueError`` (the
single env runs them). The per-env monitors keep their arrays (contact steps,
reach times, clearances), not the sets of contact pairs.
"""
from __future__ import annotations

import numpy as np

from . import fused
from .env import _INFO_COLUMNS, NavEnv


class BatchedNavEnv:
    """``num_envs`` envs of one scenario family, stepped in one compiled call."""

    def __init__(self, num_envs: int, dim: int, **kwargs):
        from . import validation as check

        self.num_envs = check.integer("num_envs", num_envs, 1, 1 << 20)
        kwargs = {**kwargs, "step_infos": "arrays", "dim": dim}
        self.envs = [NavEnv(**kwargs) for _ in range(self.num_envs)]
        first = self.envs[0]
        if first.dynamics_kind != "nominal" or first.w_max != 0.0:
            raise ValueError("vector_env runs nominal dynamics without disturbance; the single env "
                             f"runs dynamics={first.dynamics_kind!r}, disturbance={first.w_max}")
        if first.physics == "pymunk" and dim == 2:
            raise ValueError("vector_env runs the compiled physics; physics='pymunk' is the single env's")
        if first.task.obstacles.moving:
            raise ValueError("vector_env runs static obstacles (or none); this scenario's obstacles move")
        self.possible_agents = list(first.possible_agents)
        self.n_agents, self.dim = len(self.possible_agents), first.dim
        self.obs_layout = first.obs_layout
        self.observation_space = first.observation_space(self.possible_agents[0])
        self.action_spaces = first.action_spaces
        self._next_seeds: list[int | None] = [None] * self.num_envs
        self._ready = False

    # --- state -----------------------------------------------------------------
    def _allocate(self) -> None:
        E, n, d = self.num_envs, self.n_agents, self.dim
        env = self.envs[0]
        m = env.task.obstacles.m
        z = np.zeros
        self.pos, self.x2, self.prev_pos, self.target = (z((E, n, d)) for _ in range(4))
        self.prev_dist, self.t_c, self.social, self.rho, self.target_radius, self.bound = (z((E, n)) for _ in range(6))
        self.entered, self.alive = z((E, n), bool), np.ones((E, n), bool)
        self.last_outside, self.min_aa, self.min_ao = (z((E, n)) for _ in range(3))
        self.ever_outside = z((E, n), bool)
        self.contact_steps, self.clipped_steps = z((E, n), np.int64), z((E, n), np.int64)
        self.steps, self.max_cycles = z(E, np.int64), z(E, np.int64)
        self.params = z((E, fused.N_PARAMS))
        self.obstacle_pos, self.obstacle_vel = z((E, m, d)), z((E, m, d))
        self.obstacle_radius = z((E, m))
        S = env.substeps
        self.obstacle_sub, self.obstacle_vel_sub = z((E, S, m, d)), z((E, S, m, d))
        self.lo, self.hi = z((E, n, d)), z((E, n, d))
        self.obs = z((E, n, env.obs_layout.size), np.float32)
        self._buffer = np.empty((4 * n + 16, 3), dtype=np.int64)
        self._ready = True

    def _load(self, e: int, seed) -> np.ndarray:
        """Reset copy ``e`` and stack its episode; returns its first observations."""
        env = self.envs[e]
        obs, _ = env.reset(seed=seed)
        self.pos[e], self.x2[e], self.prev_pos[e] = env.pos, env.x2, env.pos
        self.target[e], self.t_c[e], self.social[e], self.rho[e] = env._target, env._t_c, env._social, env._rho
        self.target_radius[e], self.bound[e], self.prev_dist[e] = env._target_radius, env._bound, env._dist
        self.entered[e], self.alive[e] = env.entered, True
        mon = env.monitor
        self.last_outside[e], self.ever_outside[e] = mon.last_outside, mon.ever_outside_after_tc
        self.min_aa[e], self.min_ao[e], self.contact_steps[e] = mon.min_clearance_aa, mon.min_clearance_ao, 0
        self.clipped_steps[e], self.steps[e], self.max_cycles[e] = 0, 0, env.max_cycles
        self.params[e] = env._params
        self.obstacle_pos[e], self.obstacle_vel[e] = env.obstacle_pos, env.obstacle_vel
        self.obstacle_sub[e], self.obstacle_vel_sub[e] = env._static_obstacles
        self.obstacle_radius[e] = env._obstacle_radius
        self.lo[e], self.hi[e] = env._lo, env._hi
        self._walls = env._walls
        return env._geom0.obs

    # --- API ---------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Reset every env (copy ``e`` with ``seed + e``); returns observations
        ``(E, n, obs_dim)`` and infos (arrays ``(E, n)``: in_target and clearances)."""
        if not self._ready:
            self._allocate()
        for e in range(self.num_envs):
            self.obs[e] = self._load(e, None if seed is None else int(seed) + e)
        infos = {"in_target": self.entered.copy()}
        return self.obs.copy(), infos

    def step(self, actions, envs=None):
        """Step every env with ``actions (E, n, dim)``; see the module docstring.
        ``envs``: an optional ``(E,)`` bool mask of the envs to step (an adapter
        that holds actions for several steps stops the envs whose episode ended);
        the others keep their state, and their rows of the returned arrays are
        their last observations and zeros."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        E, n, d = self.num_envs, self.n_agents, self.dim
        u = np.asarray(actions)
        if u.shape != (E, n, d) or u.dtype.kind not in "fiub":
            raise ValueError(f"actions must be real numbers of shape (num_envs, n_agents, dim) = ({E}, {n}, {d}), "
                             f"got {u.shape} {u.dtype}; state left unchanged")
        u = np.ascontiguousarray(u, dtype=np.float64)
        env = self.envs[0]
        layout = self.obs_layout
        active = np.ones(E, bool) if envs is None else np.asarray(envs, bool)
        if active.shape != (E,):
            raise ValueError(f"envs must be a bool mask of shape ({E},), got {active.shape}")
        obs = self.obs.copy()
        out = np.zeros((E, n, fused.N_COLUMNS))
        bad = fused.batch_step(
            env._world_kind, u, self.bound, env.task.order, env.substeps, env.dt / env.substeps, self.steps,
            self.params, layout.n_neighbors, layout.n_obstacles, layout.token_size, self.pos, self.x2,
            self.prev_pos, self.prev_dist, self.entered, self.alive, self.target, self.t_c, self.social,
            self.rho, self.target_radius, self.obstacle_sub, self.obstacle_vel_sub, self.obstacle_pos,
            self.obstacle_vel, self.obstacle_radius, self._walls, env.world_wall_radius, self.lo, self.hi,
            self.clipped_steps, obs, out, self.last_outside, self.ever_outside, self.min_aa, self.min_ao,
            self.contact_steps, self._buffer, active)
        if bad >= 0:
            e, i = divmod(bad, n)
            raise ValueError(f"action of env {e}, {self.possible_agents[i]} is not finite: {u[e, i]} "
                             f"(state left unchanged)")
        rewards = out[:, :, fused.C_REWARD_SUM].copy()
        collided = out[:, :, fused.C_COLLIDED] != 0.0
        terminations = collided if env.terminate_on_collision else np.zeros((E, n), bool)
        ended = ((self.steps >= self.max_cycles) | terminations.any(axis=1)) & active
        truncations = np.broadcast_to((ended)[:, None], (E, n)) & ~terminations
        infos = {key: out[:, :, c] for c, key in enumerate(_INFO_COLUMNS)}
        for key in ("collided", "in_target", "action_clipped"):
            infos[key] = infos[key] != 0.0
        infos["_final_observation"] = ended
        if ended.any():
            infos["final_observation"] = obs.copy()
            for e in np.nonzero(ended)[0]:
                obs[e] = self._load(e, self._next_seeds[e])
        self.obs = obs
        return obs.copy(), rewards, terminations, truncations, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()


def vector_env(num_envs: int, dim: int, **kwargs) -> BatchedNavEnv:
    """``num_envs`` envs of ``NavEnv(dim=dim, **kwargs)`` stepped together (:class:`BatchedNavEnv`)."""
    return BatchedNavEnv(num_envs, dim, **kwargs)
