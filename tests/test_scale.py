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


@pytest.mark.parametrize("dim", [2, 3])
def test_building_a_crowd_task_needs_memory_linear_in_n(dim):
    """scenarios.make at n = 3000 (validation included) allocates a few MB: the
    dense (n, n, d) pair checks it replaced took 412-549 MiB per call."""
    import tracemalloc

    from stt_env import scenarios

    kw = {"layout": "disc", "swap": "pairs"} if dim == 2 else {"swap": "pairs"}
    scenarios.make("random_swap", dim=dim, rng=0, n_agents=50, **kw)  # compiled code loaded
    tracemalloc.start()
    try:
        task = scenarios.make("random_swap", dim=dim, rng=0, n_agents=3000, **kw)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert task.n_agents == 3000
    assert peak < 30e6, f"{peak / 1e6:.0f} MB"


def _resident_mb() -> float:
    with open("/proc/self/statm") as f:
        import os

        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


@pytest.mark.skipif(not __import__("os").path.exists("/proc/self/statm"), reason="needs /proc (Linux)")
def test_the_2d_world_holds_no_pair_per_pair_of_bodies():
    """n = 4000 pymunk bodies placed where they start and stepped once: a few MB
    of native memory (added all at one point, chipmunk kept n^2/2 box pairs,
    about 400 MB here)."""
    from stt_env import scenarios
    from stt_env.worlds import Pymunk2DWorld

    task = scenarios.make("random_swap", dim=2, rng=0, n_agents=4000, layout="disc", swap="pairs")
    before = _resident_mb()
    world = Pymunk2DWorld(task)
    op, ov = task.obstacles.state(0.0)
    world.reset(task.start, op, ov)
    world.move(task.start, np.zeros_like(task.start), op, ov, 0.02)
    grown = _resident_mb() - before
    assert grown < 100, f"{grown:.0f} MB"
