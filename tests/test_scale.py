"""Crowds: the envs at n = 1000 and among >= 100 moving obstacles, and STT at n = 1000."""

import warnings

import numpy as np
import pytest

from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0
from stt_apps.evaluation import run_episode

CROWD_2D = dict(scenario="random_swap", n_agents=1000, layout="disc", swap="pairs")
CROWD_3D = dict(scenario="random_swap", n_agents=1000, swap="pairs")


@pytest.mark.parametrize("mod,kw", [(nav2d_v0, CROWD_2D), (nav3d_v0, CROWD_3D),
                                    (nav2d_v0, dict(scenario="crowd")), (nav3d_v0, dict(scenario="crowd"))])
def test_envs_run_crowds(mod, kw):
    env = mod.parallel_env(max_cycles=20, **kw)
    obs, infos = env.reset(seed=0)
    base = env.unwrapped
    if kw["scenario"] == "crowd":
        assert base.task.obstacles.m >= 100 and base.task.obstacles.moving
    else:
        assert len(env.possible_agents) == 1000
    pol = make_policy("random", env)
    pol.reset(obs, infos)
    while env.agents:
        obs, *_ = env.step(pol.act(obs))
    assert base.steps == 20 and np.all(np.isfinite(base.pos))


def test_crowd_layout_keeps_density():
    """Starts of the disc layout are as dense at n = 1000 as at n = 100."""
    from stt_env import scenarios

    def nearest_median(n):
        start = scenarios.make("random_swap", n_agents=n, layout="disc", swap="pairs", rng=0).start
        d = np.linalg.norm(start[:, None] - start[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        return np.median(d.min(axis=1))

    small, large = nearest_median(100), nearest_median(1000)
    assert 0.7 < large / small < 1.4


@pytest.mark.slow
def test_stt_at_n_1000_is_safe_and_on_time():
    env = nav2d_v0.parallel_env(**CROWD_2D)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_episode(env, make_policy("stt", env), seed=0)  # capped at max_cycles
    s = res.summary
    assert s["collision_free"] and s["n_contact_pairs"] == 0
    assert s["all_reached_by_tc"] and s["success"]
    assert res.certificate["holds"], res.certificate
