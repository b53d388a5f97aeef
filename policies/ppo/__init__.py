"""SAMARL-style parameter-shared PPO for the stt_env worlds.

Acting needs no torch: :class:`~policies.ppo.policy.PPOPolicy` runs the
shipped checkpoints' exported actors (:mod:`~policies.ppo.network`,
:mod:`~policies.ppo.kernels`). Training and SB3 checkpoints need the ``rl``
extra (torch, stable-baselines3); these pieces import it when first used:

* :class:`~policies.ppo.vec_env.ParallelEnvVec` – one SB3 ``VecEnv`` row per agent
  (seeding, truncation bootstrapping, no agent-death hack);
* :class:`~policies.ppo.extractor.SocialAttentionExtractor` – own-token query,
  masked multi-head attention over neighbour (with social index) and obstacle tokens;
* :mod:`~policies.ppo.export` – a checkpoint's actor to the torch-free ``.npz``.

:class:`~policies.ppo.policy.PPOPolicy` is a checkpoint as a ``make_policy("ppo", env)``
policy, at any number of agents and observation layout of its world
(:func:`~policies.ppo.repack.repack`).

Training: ``python -m train.train_ppo --help``; docs in ``docs/ppo/README.md``.
"""

from .network import ActorNetwork
from .policy import DEFAULT_CHECKPOINT, SHIPPED, PPOPolicy, default_checkpoint, load_config
from .repack import repack

_TORCH = {"SocialAttentionExtractor": "extractor", "extractor_kwargs": "extractor",
          "ParallelEnvVec": "vec_env"}


def __getattr__(name: str):
    """The torch / SB3 pieces, imported on first use (acting needs neither)."""
    if name in _TORCH:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_TORCH[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ActorNetwork", "ParallelEnvVec", "SocialAttentionExtractor", "extractor_kwargs", "PPOPolicy",
           "DEFAULT_CHECKPOINT", "SHIPPED", "default_checkpoint", "load_config", "repack"]
