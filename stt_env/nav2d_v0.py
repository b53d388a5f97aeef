"""nav2d_v0: socially aware reach-avoid-stay navigation in 2D, on pymunk physics.

This environment is part of stt-env. Agents are pymunk circles with velocity
(order 1) or acceleration (order 2) inputs, unknown dynamics and a bounded
disturbance on request; each must reach its target ball by its prescribed time
t_c, stay there, and never touch another body, an obstacle or a wall.

| | |
|---|---|
| Import | ``from stt_env import nav2d_v0`` (or ``pettingzoo.make("parallel", "stt_env/nav2d_v0")``) |
| API | Parallel (``parallel_env``); AEC through PettingZoo's converter (``env``) |
| Actions | Continuous, ``Box(-u_max, u_max, (2,), float32)`` per agent (velocity for order 1, acceleration for order 2; ``u_max`` per scenario) |
| Agents | ``agent_0 ... agent_{n-1}``; n per scenario (``swap_circle`` 8, ``random_swap`` ``n_agents``) |
| Observation | ``Box(-inf, inf, (8 + 6 K + 6 M,), float32)``: own block (position, velocity, target offset, time to go, social index), K neighbour and M obstacle tokens nearest first (``env.unwrapped.obs_layout`` names them) |
| State | ``Box(-inf, inf, (1 + 8 n + 5 m,), float32)``: t, per agent position, velocity, target, t_c, social index, per obstacle position, velocity, radius |
| Rewards | ``stt_env.rewards``: progress, reach, collision, late (defaults), proximity, obstacle proximity, detour, urgency, team (weight 0 by default); a safe-RL ``cost`` in the infos |
| Episode | truncated at ``max_cycles`` (default: the scenario's horizon / dt); with ``terminate_on_collision`` an agent ends at its first contact |
| Default scenario | ``swap_circle`` (the paper's 2D study): 8 robots, obs (44,), state (65,), 750 steps |

Arguments: ``parallel_env(scenario="swap_circle", **kwargs)`` with the keywords
of :class:`stt_env.env.NavEnv` (``dt``, ``substeps``, ``max_cycles``,
``dynamics`` and ``g_min``/``g_span``/``g_skew``/``f_max``, ``disturbance``,
``obs_neighbors``/``obs_obstacles``, ``reward_weights``, ``comfort_distance``,
``cost_weights``, ``safety_margin``, ``terminate_on_collision``,
``step_infos``, ``render_mode``/``render_size``) and those of the scenario
(:mod:`stt_env.scenarios`). Every value is checked (a ``ValueError`` names it).

Version history:

* v0: initial release (2026-12). Per-agent infos are flat numbers
  (``stt_env.env.INFO_KEYS``); the static task is ``env.unwrapped.task_spec(agent)``.
"""
from pettingzoo.utils.conversions import parallel_to_aec

from .env import NavEnv


class raw_env(NavEnv):  # noqa: N801 - PettingZoo's naming convention
    """The 2D ParallelEnv (agents are circles; see ``physics``)."""

    def __init__(self, scenario: str = "swap_circle", **kwargs):
        super().__init__(scenario, dim=2, **kwargs)


def parallel_env(**kwargs) -> raw_env:
    return raw_env(**kwargs)


def env(**kwargs):
    """AEC form through PettingZoo's converter."""
    return parallel_to_aec(parallel_env(**kwargs))




def vector_env(num_envs: int, scenario: str = "swap_circle", **kwargs):
    """``num_envs`` envs of this world stepped in one compiled call
    (:class:`stt_env.batched.BatchedNavEnv`: arrays ``(num_envs, n, ...)``, Gymnasium's
    vector conventions; copy e is bit-identical to ``parallel_env(**kwargs)`` reset
    with seed + e)."""
    from .batched import BatchedNavEnv

    return BatchedNavEnv(num_envs, 2, scenario=scenario, **kwargs)
