"""Parameter sharing for SB3: every agent of every env copy is one row of a ``VecEnv``.

SuperSuit's route (``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``)
runs on our env, but (measured in ``tests/test_ppo_vec_env.py``) ``PPO(...,
seed=0)`` crashes on it, it never sets ``TimeLimit.truncated`` (so PPO treats
the time limit as a terminal state and never bootstraps the value there), and
agents that leave early need ``black_death`` (zero observations fed to the
policy until the episode ends). :class:`ParallelEnvVec` fixes the three:

* ``seed(s)`` seeds env copy ``e`` with ``s + e`` at its next reset (SB3's
  convention); later episodes continue each env's own RNG, so a run is a pure
  function of the seed.
* When an env copy's episode ends, every row of that copy reports
  ``done=True`` with ``infos[i]["terminal_observation"]`` (the agent's last
  observation) and ``infos[i]["TimeLimit.truncated"]`` (True unless the agent
  itself terminated), and the copy auto-resets (the row's observation is then
  the first of the new episode, as SB3 expects).
* Agents leaving: with ``terminate_on_collision=True`` an agent's
  ``termination`` ends its row with a true terminal (no bootstrap); the other
  agents of that copy are *interrupted*, not dead: they are reported
  truncated (bootstrapped from their terminal observation) and the copy
  resets. No row ever carries a fake transition, so no death hack is needed.

Actions: with ``normalize_actions=True`` (default) the action space is
``Box(-1, 1, (dim,))`` and row actions are scaled by each agent's own bound, so
agents with different bounds share one policy. ``action_repeat=k`` holds each
action for ``k`` env steps (rewards summed; stops early when the episode ends):
the policy decides at ``1/(k dt)`` Hz while the physics keeps its own step.

Frames: ``frame="target"`` gives every row its observations in the agent's
target-aligned frame of the episode (:mod:`policies.ppo.frames`, fixed at
reset; terminal observations in the frame of the episode they end) and turns
its actions back to the world frame, clipped to the agent's bounds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .frames import action_to_world, check_frame, target_rotations, to_frame


class ParallelEnvVec(VecEnv):
    """SB3 ``VecEnv`` over ``n_envs`` copies of a PettingZoo ``ParallelEnv``, one row per agent.

    Rows are ordered ``env 0: agent_0 .. agent_{n-1}, env 1: ...``.
    """

    def __init__(self, env_fn: Callable[[], Any], n_envs: int = 1, seed: int | None = None,
                 action_repeat: int = 1, normalize_actions: bool = True, frame: str = "world"):
        if int(n_envs) < 1:
            raise ValueError("n_envs must be >= 1")
        if int(action_repeat) < 1:
            raise ValueError("action_repeat must be >= 1")
        self.envs = [env_fn() for _ in range(int(n_envs))]
        self.n_envs = int(n_envs)
        self.action_repeat = int(action_repeat)
        self.normalize_actions = bool(normalize_actions)
        self.frame = check_frame(frame)
        first = self.envs[0]
        self.layout = getattr(getattr(first, "unwrapped", first), "obs_layout", None)
        if self.frame != "world" and self.layout is None:
            raise ValueError(f"frame={frame!r} needs an env with an obs_layout (stt_env worlds)")
        self.possible_agents = list(first.possible_agents)
        self.n_agents = len(self.possible_agents)
        spaces = [first.observation_space(a) for a in self.possible_agents]
        if any(s != spaces[0] for s in spaces):
            raise ValueError("parameter sharing needs identical observation spaces for all agents")
        acts = [first.action_space(a) for a in self.possible_agents]
        if not all(isinstance(s, gymnasium.spaces.Box) for s in acts):
            raise ValueError("ParallelEnvVec supports Box action spaces only")
        if self.normalize_actions:
            if any(not np.allclose(s.low, -s.high) or not np.isfinite(s.high).all() for s in acts):
                raise ValueError("normalize_actions needs finite symmetric action bounds")
            self._scale = np.stack([s.high.astype(np.float64) for s in acts])  # (n_agents, dim)
            act_space = gymnasium.spaces.Box(-1.0, 1.0, acts[0].shape, np.float32)
        else:
            if any(s != acts[0] for s in acts):
                raise ValueError("without normalize_actions all agents need the same action space")
            self._scale = None
            act_space = acts[0]
        super().__init__(self.n_envs * self.n_agents, spaces[0], act_space)
        self.render_mode = None
        self._env_seeds: list[int | None] = [None] * self.n_envs
        self._actions: np.ndarray | None = None
        self._obs = np.zeros((self.num_envs,) + spaces[0].shape, dtype=spaces[0].dtype)
        d = acts[0].shape[0]
        self._R = np.broadcast_to(np.eye(d), (self.num_envs, d, d)).copy()  # per-row frames
        if seed is not None:
            self.seed(seed)

    # --- seeding ----------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed env copy ``e`` with ``seed + e`` at its next reset; returns the seed of every row."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._env_seeds = [int(seed) + e for e in range(self.n_envs)]
        return [s for s in self._env_seeds for _ in range(self.n_agents)]

    # --- core -------------------------------------------------------------
    def _rows(self, e: int) -> slice:
        return slice(e * self.n_agents, (e + 1) * self.n_agents)

    def _reset_env(self, e: int) -> list[dict]:
        env = self.envs[e]
        options = self._options[e * self.n_agents] if self._options else {}
        kwargs = {"options": options} if options else {}
        obs, infos = env.reset(seed=self._env_seeds[e], **kwargs)
        self._env_seeds[e] = None
        if list(env.agents) != self.possible_agents:
            raise RuntimeError("every possible agent must be live after reset()")
        rows = self._rows(e)
        first = np.stack([obs[a] for a in self.possible_agents])
        if self.frame == "target":
            self._R[rows] = target_rotations(self.layout, first)
        self._obs[rows] = self._local(first, rows)
        return [dict(infos.get(a, {})) for a in self.possible_agents]

    def _local(self, obs: np.ndarray, rows: slice) -> np.ndarray:
        """Env observations ``(n_agents, size)`` of ``rows`` in their frames
        (unchanged in the world frame)."""
        if self.frame == "world":
            return obs
        return to_frame(self.layout, obs, self._R[rows])

    def reset(self):
        for e in range(self.n_envs):
            infos = self._reset_env(e)
            self.reset_infos[self._rows(e)] = infos
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        n = self.n_agents
        acts = self._actions.reshape(self.num_envs, -1)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        for e, env in enumerate(self.envs):
            block = acts[self._rows(e)].astype(np.float64)
            if self._scale is not None:
                block = np.clip(block, -1.0, 1.0) * self._scale
            if self.frame == "target":
                block = action_to_world(block, self._R[self._rows(e)])
                if self._scale is not None:
                    block = np.clip(block, -self._scale, self._scale)
            acc = np.zeros(n)
            last_obs: dict = {}
            last_info: dict = {}
            term: dict = {}
            trunc: dict = {}
            for _ in range(self.action_repeat):
                live = list(env.agents)
                action_dict = {a: block[k] for k, a in enumerate(self.possible_agents) if a in live}
                obs, rew, te, tr, inf = env.step(action_dict)
                for k, a in enumerate(self.possible_agents):
                    if a in rew:
                        acc[k] += rew[a]
                last_obs.update(obs)
                last_info.update(inf)
                term.update(te)
                trunc.update(tr)
                if any(te.values()) or any(tr.values()) or not env.agents:
                    break
            rows = self._rows(e)
            rewards[rows] = acc
            over = any(term.values()) or any(trunc.values()) or not env.agents
            for k, a in enumerate(self.possible_agents):
                infos[e * n + k] = last_info.get(a, {})
            # one frame transform per env copy: every agent's last observation
            local = self._local(np.stack([last_obs[a] for a in self.possible_agents]), rows)
            if not over:
                self._obs[rows] = local
            if over:
                for k, a in enumerate(self.possible_agents):
                    i = e * n + k
                    info = dict(infos[i])
                    info["terminal_observation"] = local[k].copy()
                    # Time limit, or interrupted by another agent's termination: bootstrap.
                    info["TimeLimit.truncated"] = not bool(term.get(a, False))
                    infos[i] = info
                    dones[i] = True
                reset_infos = self._reset_env(e)
                self.reset_infos[rows] = reset_infos
        self._actions = None
        return self._obs.copy(), rewards, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    # --- attribute access (per row, mapped to its env copy) -----------------
    def _env_indices(self, indices: VecEnvIndices) -> list[int]:
        return [i // self.n_agents for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.envs[e], attr_name) for e in self._env_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for e in sorted(set(self._env_indices(indices))):
            setattr(self.envs[e], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs):
        return [getattr(self.envs[e], method_name)(*method_args, **method_kwargs)
                for e in self._env_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [env.render() for env in self.envs]
