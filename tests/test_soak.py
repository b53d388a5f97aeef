"""Long runs stay clean: no memory growth beyond a bound, no non-finite value
(benchmarks/soak.py), and the world reuse that keeps 2D resets from leaking is exact."""

import sys
from pathlib import Path

import numpy as np
import pytest

from stt_env import nav2d_v0, nav3d_v0

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def _episode(env, seed, steps=120):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [env.unwrapped.pos.copy()]
    for _ in range(steps):
        if not env.agents:
            break
        env.step({a: rng.uniform(-2, 2, env.unwrapped.dim) for a in env.agents})
        out.append(env.unwrapped.pos.copy())
    return np.array(out), env.unwrapped.monitor.summary()


@pytest.mark.parametrize("mod,kw", [(nav2d_v0, dict(scenario="arena")),
                                    (nav2d_v0, dict(scenario="random_swap", n_agents=6, n_obstacles=3)),
                                    (nav3d_v0, dict(scenario="random_swap", n_agents=6, n_obstacles=3))])
def test_reset_reuses_the_world_and_runs_as_a_fresh_env(mod, kw):
    kw = dict(kw, dynamics="randomized", disturbance=0.3)
    env = mod.parallel_env(**kw)
    _episode(env, 0)
    world = env.unwrapped.world
    again, summary = _episode(env, 1)
    assert env.unwrapped.world is world  # same bodies: the world was reused
    assert sum(summary["contact_steps"]) > 0 or kw["scenario"] != "arena"
    fresh, fresh_summary = _episode(mod.parallel_env(**kw), 1)
    assert np.array_equal(again, fresh) and summary == fresh_summary


def test_world_is_rebuilt_when_the_bodies_change():
    from stt_env import scenarios
    from stt_env.worlds import make_world

    a = scenarios.make("random_swap", n_agents=4, rng=0)
    world = make_world(a)
    assert make_world(scenarios.make("random_swap", n_agents=4, rng=1), reuse=world) is world
    for other in (scenarios.make("random_swap", n_agents=5, rng=0),
                  scenarios.make("random_swap", n_agents=4, rng=0, body_radius=0.2),
                  scenarios.make("random_swap", n_agents=4, n_obstacles=1, rng=0)):
        assert make_world(other, reuse=world) is not world


def test_soak_runs_exactly_the_steps_asked_for():
    """The drivers share the steps and the remainder: 10^6 over 6 drivers once ran
    999 996 steps and failed the long soak's own count."""
    import soak

    results = soak.soak(41, samples=1, warmup_steps=0, drivers=soak.DRIVERS[:2] + soak.DRIVERS[3:5])
    assert [r["steps"] for r in results] == [11, 10, 10, 10]


@pytest.mark.long
@pytest.mark.slow
def test_soak_a_million_steps_no_growth_no_nonfinite():
    """10^6 env steps (random, nominal and STT drivers, 2D and 3D, episodes of at
    most 250 steps): every driver's RSS growth after its warm-up stays within
    soak.BOUND_MB and no observation or reward is ever non-finite."""
    import soak

    results = soak.soak(1_000_000, samples=20)
    assert sum(r["steps"] for r in results) >= 1_000_000
    for r in results:
        assert r["nonfinite_steps"] == 0, r
        assert r["episodes"] > 100, r
        assert r["growth_mb"] <= soak.BOUND_MB, (r["policy"], r["dim"], r["curve"])
