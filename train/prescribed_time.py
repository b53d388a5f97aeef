"""Training over a spread of prescribed times, so that a learned policy does not
depend on one rule for the env's default ``t_c``.

:func:`time_optimal` is the shortest time an agent can cover its start-to-target
distance ``L`` with its action bound ``u`` and nothing in the way: ``L / u`` with
velocity actions (order 1), ``2 sqrt(L / u)`` with acceleration actions (order 2,
bang-bang from rest to rest). :class:`PrescribedTimeSpread` draws, at every
reset, a factor ``k`` uniformly in ``factors`` and gives the episode the common
prescribed time ``t_c = k * max_agents time_optimal`` (the horizon follows:
``t_c + 3`` s, as for any given ``t_c``). The agent observes ``t_c - t`` in its
own block, so the policy learns to read it.
"""

from __future__ import annotations

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper


def time_optimal(order, distance, u_max) -> np.ndarray:
    """Free-space minimum time to cover ``distance`` with bound ``u_max``: order 1
    (speed bound) ``L / u``; order 2 (acceleration bound, from rest to rest) ``2 sqrt(L / u)``."""
    order, distance, u_max = np.asarray(order), np.asarray(distance, float), np.asarray(u_max, float)
    return np.where(order == 1, distance / u_max, 2.0 * np.sqrt(distance / u_max))


def check_factors(factors) -> tuple[float, float]:
    """``(lo, hi)`` with ``0 < lo <= hi``, or ``ValueError`` naming ``tc_factor``."""
    try:
        lo, hi = (float(f) for f in factors)
    except (TypeError, ValueError):
        raise ValueError(f"tc_factor must be two numbers LO,HI, got {factors!r}") from None
    if not (0.0 < lo <= hi < np.inf):
        raise ValueError(f"tc_factor must satisfy 0 < LO <= HI (finite), got {lo}, {hi}")
    return lo, hi


class PrescribedTimeSpread(BaseParallelWrapper):
    """Each episode's common ``t_c`` is ``k`` times its time-optimal manoeuvre,
    ``k ~ U(factors)``.

    The layout comes first: ``reset(seed)`` resets the env once to draw the
    episode's starts and targets, sets the scenario keyword ``t_c`` from them and
    resets again with the same seed (the layout does not depend on ``t_c``, which
    is checked). A reset without a seed draws the episode's seed from the
    wrapper's generator, which ``reset(seed)`` seeds, so runs stay a function of
    their seeds. The last factor drawn is ``self.factor``.
    """

    def __init__(self, env, factors=(1.5, 5.0)):
        super().__init__(env)
        base = env.unwrapped
        if base.scenario_kw.get("t_c") is not None:
            raise ValueError("PrescribedTimeSpread draws t_c itself; do not also pass t_c to the env")
        self.factors = check_factors(factors)
        self.factor = None
        self.rng = np.random.default_rng()

    def reset(self, seed=None, options=None):
        base = self.env.unwrapped
        if seed is not None:
            self.rng = np.random.default_rng([int(seed), 0x7C])
        else:
            seed = int(self.rng.integers(2 ** 62))
        base.scenario_kw.pop("t_c", None)
        self.env.reset(seed=seed, options=options)
        task = base.task
        start, target = task.start.copy(), task.target.copy()
        best = time_optimal(task.order, np.linalg.norm(task.target - task.start, axis=1), task.action_bound)
        self.factor = float(self.rng.uniform(*self.factors))
        base.scenario_kw["t_c"] = self.factor * float(np.max(best))
        out = self.env.reset(seed=seed, options=options)
        if not (np.array_equal(base.task.start, start) and np.array_equal(base.task.target, target)):
            raise RuntimeError(f"scenario {base.scenario_name!r} drew another layout for the same seed "
                               "once t_c was given; PrescribedTimeSpread cannot be used with it")
        return out
