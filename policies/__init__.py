"""Policies that run in the stt_env environments, behind one factory.

>>> from policies import make_policy
>>> pol = make_policy("nominal", env)
"""

from __future__ import annotations

from .base import Policy, TaskPolicy, task_source
from .basic import NominalPolicy, RandomPolicy

_REGISTRY: dict[str, str] = {
    "random": "policies.basic:RandomPolicy",
    "nominal": "policies.basic:NominalPolicy",
    "stt": "policies.stt:STTPolicy",
    "sbc": "policies.baselines.sbc:SBCPolicy",
    "ra_cbf": "policies.baselines.ra_cbf:RACBFPolicy",
    "wbvc": "policies.baselines.wbvc:WBVCPolicy",
    "orca": "policies.baselines.orca:ORCAPolicy",
    "ppo": "policies.ppo:PPOPolicy",
}


def names() -> list[str]:
    return sorted(_REGISTRY)


def policy_class(name: str) -> type:
    """The class registered as ``name`` (``ValueError`` when unknown or when its
    dependencies are missing), e.g. to read its ``yield_share_rule`` without an env."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; valid: {names()}")
    import importlib

    module, cls = _REGISTRY[name].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"policy {name!r} is not available: {err}") from err


def make_policy(name: str, env, **kwargs) -> Policy:
    """Build policy ``name`` for ``env`` (extra keywords go to its constructor).

    The policy keeps ``env.unwrapped`` as its ``task_source`` and reads each
    agent's spec from it at ``reset`` (``task_source.task_spec(agent)``)."""
    policy = policy_class(name)(env, **kwargs)
    if getattr(policy, "task_source", None) is None:  # a policy that does not keep the env
        policy.task_source = task_source(env)
    return policy


__all__ = ["Policy", "TaskPolicy", "NominalPolicy", "RandomPolicy", "make_policy", "names", "policy_class"]
