"""2D world on pymunk physics: ``parallel_env``, ``env`` (AEC) and ``raw_env``."""


from pettingzoo.utils.conversions import parallel_to_aec

from .env import NavEnv


class raw_env(NavEnv):  # noqa: N801 - PettingZoo's naming convention
    """The 2D ParallelEnv (agents are pymunk circles)."""

    def __init__(self, scenario: str = "swap_circle", **kwargs):
        super().__init__(scenario, dim=2, **kwargs)


def parallel_env(**kwargs) -> raw_env:
    return raw_env(**kwargs)


def env(**kwargs):
    """AEC form through PettingZoo's converter."""
    return parallel_to_aec(parallel_env(**kwargs))


