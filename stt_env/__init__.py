"""stt-env: PettingZoo environments for socially aware multi-agent
reach-avoid-stay navigation (the paper's SA-MAS with TRAS tasks).

>>> from stt_env import nav2d_v0
>>> env = nav2d_v0.parallel_env(scenario="swap_circle")
"""

from pathlib import Path as _Path

from .jitcache import guard as _guard

# the jitted functions of these files call each other across files: an edit to any
# of them must reach the cached code of all (stt_env/jitcache.py)
_guard(_Path(__file__).with_name(name) for name in ("spatial.py", "sensing.py", "fused.py"))

from . import nav2d_v0, nav3d_v0, scenarios  # noqa: E402

__version__ = "0.1.0"
__all__ = ["nav2d_v0", "nav3d_v0", "scenarios"]


def _register() -> None:
    """Make ``pettingzoo.make("parallel", "stt_env/nav2d_v0")`` work (PettingZoo >= 1.27
    registry; it stores ids as ``namespace/name-vN``)."""
    try:
        from pettingzoo import aec_registry, parallel_registry, register
    except ImportError:  # older PettingZoo without a registry
        return
    for name in ("nav2d_v0", "nav3d_v0"):
        env_id = "stt_env/" + name.replace("_v", "-v")
        if env_id not in parallel_registry:
            register("parallel", env_id, entry_point=f"stt_env.{name}:parallel_env")
        if env_id not in aec_registry:
            register("aec", env_id, entry_point=f"stt_env.{name}:env")


_register()
