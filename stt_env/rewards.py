"""Reward and cost terms of the nav envs, as pure functions of one step.

Experiments change reward terms more than anything else: each term is one line
of :func:`reward_terms`, weighted by ``reward_weights`` (env keyword, defaults
below); a new term is a new key of :data:`DEFAULT_REWARD_WEIGHTS` and a new line
there (docs/architecture.md). The safe-RL cost (Safety-Gymnasium convention: a
non-negative per-step ``cost`` beside the reward, 0 when nothing unsafe
happens) is :func:`cost_terms`, weighted by ``cost_weights``.
"""
from __future__ import annotations

import numpy as np

DEFAULT_REWARD_WEIGHTS = {
    "progress": 1.0,  # per metre of distance to target gained this step
    "reach": 10.0,  # once, when the agent enters its target ball
    "collision": 10.0,  # per step in physical contact
    "late": 1.0,  # per second outside the target after t_c
    # social discomfort per second: sum over neighbours of s_k/(s_k + s_l) *
    # max(0, comfort - gap_kl): the altruist bears most of the closeness of an
    # egoist (as eq. SIF splits effort)
    "proximity": 0.0,
    # per second, sum over obstacles of max(0, comfort - gap): not social, so
    # weighed on its own (a channel's walls are close to whoever goes through)
    "obstacle_proximity": 0.0,
    # per metre of path travelled beyond the distance to target gained this step
    # (>= 0 by the triangle inequality): makes a detour a cost borne by whoever
    # makes it, so yielding is a sacrifice (progress alone telescopes, so a detour
    # would only cost discounting)
    "detour": 0.0,
    # per second outside the target, times (1 - s_k): egoists are in a hurry,
    # altruists can afford to wait (an asymmetric arrival incentive)
    "urgency": 0.0,
    # per metre gained by the *other* agents this step (their mean progress): a
    # team share, so an agent that waits is paid for the gain it lets through
    # (with n = 1 there is nobody else and the term is 0)
    "team": 0.0,
}


# Safe-RL cost (Safety-Gymnasium convention: a non-negative per-step ``cost``
# beside the reward, 0 when nothing unsafe happens); ``cost_weights={...}``
DEFAULT_COST_WEIGHTS = {
    "contact": 1.0,  # per step in physical contact (agent-agent, agent-obstacle, agent-wall)
    # per step, 1 - clearance / safety_margin while the smallest clearance (to an
    # agent or an obstacle; arena walls count by contact only) is inside the
    # margin: 0 at the margin, 1 at contact
    "clearance": 0.0,
    "late": 0.0,  # per step outside the target after t_c (Def. satras' "stay")
}


def reward_terms(weights, dt, t, t_c, social, prev_dist, dist, inside, first_entry, collided,
                 discomfort, obstacle_discomfort, travelled) -> dict[str, np.ndarray]:
    """Weighted reward terms (n,) of one env step; their sum is the reward.

    ``prev_dist``/``dist``: distance to target before/after the step; ``inside``:
    in the target ball now; ``first_entry``: entered it for the first time this
    step; ``collided``: in physical contact; ``discomfort``/``obstacle_discomfort``:
    the social and obstacle proximity sums (stt_env.sensing); ``travelled``: path
    length of the step."""
    late = (~inside) & (t >= t_c)
    gained = prev_dist - dist
    others = len(gained) - 1
    terms = {
        "progress": weights["progress"] * gained,
        "reach": weights["reach"] * first_entry,
        "collision": -weights["collision"] * collided,
        "late": -weights["late"] * dt * late,
        "proximity": -weights["proximity"] * dt * discomfort,
        "obstacle_proximity": -weights["obstacle_proximity"] * dt * obstacle_discomfort,
        "urgency": -weights["urgency"] * dt * (1.0 - social) * ~inside,
    }
    terms["detour"] = -weights["detour"] * np.maximum(travelled - gained, 0.0)
    terms["team"] = weights["team"] * (gained.sum() - gained) / others if others else np.zeros_like(gained)
    return terms


def cost_terms(weights, t, t_c, in_target, collided, clearance, safety_margin) -> dict[str, np.ndarray]:
    """The safe-RL cost of one step: ``cost`` >= 0 per agent, the weighted sum of
    its ``cost_<name>`` components: contact (Def. satras' avoid: a contact breaks
    it), clearance inside ``safety_margin``, outside the target after t_c (Def.
    satras' stay)."""
    late = (~in_target) & (t >= t_c - 1e-9)
    terms = {
        "cost_contact": weights["contact"] * collided,
        "cost_clearance": weights["clearance"] * np.clip(1.0 - clearance / safety_margin, 0.0, 1.0),
        "cost_late": weights["late"] * late,
    }
    return {"cost": sum(terms.values()).astype(np.float64), **terms}
