"""SB3 ``VecEnv`` over the batched env (``nav2d_v0.vector_env``): one row per agent
of every env copy, all copies stepped in one compiled call.

The conventions are :class:`policies.ppo.vec_env.ParallelEnvVec`'s, row for row
(``tests/test_ppo_batched_vec_env.py`` checks observations, rewards and dones
against it): rows ``env 0: agent_0 .. agent_{n-1}, env 1: ...``; ``seed(s)``
seeds copy ``e`` with ``s + e`` at its next reset; an ended episode reports
``done`` on every row of its copy with ``terminal_observation`` and
``TimeLimit.truncated`` (True unless the agent itself terminated) and the copy
resets; ``normalize_actions`` scales ``[-1, 1]`` by each agent's bound;
``action_repeat=k`` holds an action for ``k`` env steps (rewards summed, a copy
stops where its episode ends); ``frame="target"`` turns observations into each
agent's target-aligned frame and actions back. What differs: the per-row infos
of a step that does not end an episode are empty (the per-agent quantities are
arrays of the batched env), and the batched env's scope (nominal dynamics, no
disturbance, static obstacles).
"""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .frames import action_to_world, check_frame, target_rotations, to_frame


class BatchedVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a :class:`stt_env.batched.BatchedNavEnv`."""

    def __init__(self, batched, seed: int | None = None, action_repeat: int = 1,
                 normalize_actions: bool = True, frame: str = "world"):
        if int(action_repeat) < 1:
            raise ValueError("action_repeat must be >= 1")
        self.batched = batched
        self.n_envs, self.n_agents, self.dim = batched.num_envs, batched.n_agents, batched.dim
        self.action_repeat = int(action_repeat)
        self.normalize_actions = bool(normalize_actions)
        self.frame = check_frame(frame)
        self.layout = batched.obs_layout
        self.possible_agents = batched.possible_agents
        acts = [batched.action_spaces[a] for a in self.possible_agents]
        if self.normalize_actions:
            self._scale = np.stack([s.high.astype(np.float64) for s in acts])    # (n, dim)
            act_space = gymnasium.spaces.Box(-1.0, 1.0, acts[0].shape, np.float32)
        else:
            if any(s != acts[0] for s in acts):
                raise ValueError("without normalize_actions all agents need the same action space")
            self._scale, act_space = None, acts[0]
        super().__init__(self.n_envs * self.n_agents, batched.observation_space, act_space)
        self.render_mode = None
        self._seed: int | None = None
        self._started = False
        self._actions: np.ndarray | None = None
        d = self.dim
        self._R = np.broadcast_to(np.eye(d), (self.n_envs, self.n_agents, d, d)).copy()
        self._obs = np.zeros((self.n_envs, self.n_agents, self.layout.size), np.float32)
        if seed is not None:
            self.seed(seed)

    def seed(self, seed: int | None = None):
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seed = int(seed)
        return [self._seed + e for e in range(self.n_envs) for _ in range(self.n_agents)]

    def _local(self, obs: np.ndarray, e) -> np.ndarray:
        """Observations ``(..., n, size)`` of copies ``e`` in their agents' frames."""
        if self.frame == "world":
            return obs
        return to_frame(self.layout, obs, self._R[e])

    def _rotations(self, obs: np.ndarray, e) -> None:
        if self.frame == "target":
            self._R[e] = target_rotations(self.layout, obs)

    def reset(self):
        obs, _ = self.batched.reset(seed=self._seed)
        self._seed = None
        self._started = True
        for e in range(self.n_envs):
            self._rotations(obs[e], e)
            self._obs[e] = self._local(obs[e], e)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_options()
        return self._obs.reshape(self.num_envs, -1).copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        E, n = self.n_envs, self.n_agents
        acts = self._actions.reshape(E, n, -1).astype(np.float64)
        if self._scale is not None:
            acts = np.clip(acts, -1.0, 1.0) * self._scale
        if self.frame == "target":
            acts = action_to_world(acts.reshape(E * n, -1), self._R.reshape(E * n, self.dim, self.dim)
                                   ).reshape(E, n, -1)
            if self._scale is not None:
                acts = np.clip(acts, -self._scale, self._scale)
        rewards = np.zeros((E, n))
        active = np.ones(E, bool)
        ended = np.zeros(E, bool)
        final = np.zeros((E, n, self.layout.size), np.float32)
        terminated = np.zeros((E, n), bool)
        for _ in range(self.action_repeat):
            obs, rew, term, _, infos = self.batched.step(acts, envs=active)
            rewards += np.where(active[:, None], rew, 0.0)
            done = infos["_final_observation"]
            if done.any():
                final[done] = infos["final_observation"][done]
                terminated[done] = term[done]
                ended |= done
                active &= ~done
            if not active.any():
                break
        dones = np.repeat(ended, n)
        row_infos: list[dict] = [{} for _ in range(self.num_envs)]
        for e in np.nonzero(ended)[0]:
            local = self._local(final[e], e)
            for k in range(n):
                row_infos[e * n + k] = {"terminal_observation": local[k].copy(),
                                        "TimeLimit.truncated": not bool(terminated[e, k])}
            self._rotations(obs[e], e)
        for e in range(E):
            self._obs[e] = self._local(obs[e], e)
        self._actions = None
        return (self._obs.reshape(self.num_envs, -1).copy(), rewards.reshape(-1).astype(np.float32), dones,
                row_infos)

    def close(self) -> None:
        self.batched.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.batched.envs[i // self.n_agents], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for e in sorted({i // self.n_agents for i in self._get_indices(indices)}):
            setattr(self.batched.envs[e], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs):
        return [getattr(self.batched.envs[i // self.n_agents], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
