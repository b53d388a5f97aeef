"""3D point-mass (UAV) world: ``parallel_env``, ``env`` (AEC) and ``raw_env``."""

from pettingzoo.utils.conversions import parallel_to_aec

from .env import NavEnv


class raw_env(NavEnv):  # noqa: N801 - PettingZoo's naming convention
    """The 3D ParallelEnv (point masses, spherical bodies)."""

    def __init__(self, scenario: str = "swap_cube", **kwargs):
        super().__init__(scenario, dim=3, **kwargs)


def parallel_env(**kwargs) -> raw_env:
    return raw_env(**kwargs)


def env(**kwargs):
    """AEC form through PettingZoo's converter."""
    return parallel_to_aec(parallel_env(**kwargs))


