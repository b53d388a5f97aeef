"""Hostile keywords: every keyword of the env and of every scenario, in 2D and 3D.

The property: an env built with one to three keywords set to hostile values
(0, negative, NaN, +-inf, wrong type, wrong shape, huge) either runs (reset and
a few steps, finite observations) or raises ValueError / TypeError whose message
names one of the keywords set. Never OverflowError, IndexError, ZeroDivisionError
or numpy internals, and never a hang: huge values fail in validation (caps), and
hypothesis' deadline (tests/conftest.py profiles) bounds every example.
"""

import inspect
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stt_env import nav2d_v0, nav3d_v0, scenarios, validation
from stt_env.env import DEFAULT_REWARD_WEIGHTS, NavEnv

COMBOS = [(name, dim) for name in scenarios.names() for dim in scenarios.dims(name)]
ENV_KEYWORDS = [p for p in inspect.signature(NavEnv.__init__).parameters
                if p not in ("self", "scenario", "dim", "scenario_kw")]

NUMBERS = [0, 1, 2, 3, -1, 0.0, -0.5, 0.5, 2.5, 1e-9, 1e9, 10 ** 9, 10 ** 30, 1e300, -1e300,
           math.nan, math.inf, -math.inf, np.int64(3), np.float64(2.0), np.float32(0.25)]
WRONG_TYPES = ["x", "", b"1", [1, 2, 3], [], (0.5,), {}, {"a": 1}, object(), True, False,
               np.zeros(3), np.zeros((2, 2)), np.array([math.nan, 1.0]), 1j, [math.nan, 1.0]]
PAIRS = [(0.2, 0.6), (0.6, 0.2), (0.0, 1.0), (-1.0, 2.0), (math.nan, 1.0), (1.0, math.inf),
         (1e300, 1e300), (0.5,), (1, 2, 3), "ab", 3.0, None]


def _hostile():
    plausible = st.one_of(st.integers(-3, 12), st.floats(-5.0, 50.0, allow_nan=False), st.none())
    return st.one_of(plausible, st.sampled_from(NUMBERS), plausible, st.sampled_from(WRONG_TYPES),
                     st.sampled_from(PAIRS))


def _value(key):
    """The hostile strategy of one keyword (a few keywords need their own)."""
    if key == "render_mode":  # valid modes open windows: only invalid ones here
        return st.sampled_from(["x", "", 3, "rgb", ["human"]])
    if key == "reward_weights":
        name = st.sampled_from(sorted(DEFAULT_REWARD_WEIGHTS) + ["bogus"])
        return st.one_of(st.dictionaries(name, _hostile(), max_size=3), st.sampled_from(WRONG_TYPES))
    if key in ("dynamics", "step_infos", "layout", "swap"):
        return st.one_of(st.sampled_from(["nominal", "randomized", "full", "arrays", "ring", "disc",
                                          "antipodal", "pairs", "x", ""]), _hostile())
    return _hostile()


def _keywords(name):
    return sorted(set(ENV_KEYWORDS) | set(scenarios.valid_kwargs(name)))


def _run(mod, name, kw, steps=3):
    env = mod.parallel_env(scenario=name, **kw)
    obs, _ = env.reset(seed=0)
    for o in obs.values():
        assert np.isfinite(o).all()
    rng = np.random.default_rng(0)
    for _ in range(steps):
        if not env.agents:
            break
        obs, rewards, *_ = env.step({a: rng.uniform(-1, 1, env.unwrapped.dim).astype(np.float32)
                                     for a in env.agents})
        for a, o in obs.items():
            assert np.isfinite(o).all(), f"non-finite observation of {a} with {kw}"
            assert math.isfinite(rewards[a]), f"non-finite reward of {a} with {kw}"


OUTCOMES = {"ran": 0, "raised": 0}


def _check(mod, name, kw):
    try:
        _run(mod, name, kw)
        OUTCOMES["ran"] += 1
    except (ValueError, TypeError) as err:
        OUTCOMES["raised"] += 1
        message = str(err)
        named = [k for k in kw if k in message]
        assert named, f"{type(err).__name__} names none of {sorted(kw)}: {message}"


@pytest.fixture(scope="module", autouse=True)
def _warm():
    """Compile the env's kernels before any example runs under a deadline."""
    for name, dim in COMBOS:
        _run(nav3d_v0 if dim == 3 else nav2d_v0, name, {}, steps=1)
    _run(nav2d_v0, "arena", dict(obstacle_radius=2.0), steps=2)  # contacts: the 2D contact solver


def _property(name, dim):
    @given(data=st.data())
    def prop(data):
        keys = data.draw(st.lists(st.sampled_from(_keywords(name)), min_size=1, max_size=3, unique=True))
        kw = {k: data.draw(_value(k), label=k) for k in keys}
        _check(nav3d_v0 if dim == 3 else nav2d_v0, name, kw)
    return prop


@pytest.mark.parametrize("name,dim", COMBOS)
def test_hostile_keywords_run_or_raise_naming_the_keyword(name, dim):
    _property(name, dim)()


def test_hostile_keywords_both_run_and_raise():
    """The draws above are not all refused (nor all accepted): the property saw both."""
    if not OUTCOMES["ran"] or not OUTCOMES["raised"]:
        pytest.skip("run together with test_hostile_keywords_run_or_raise_naming_the_keyword")
    assert OUTCOMES["ran"] >= 0.15 * sum(OUTCOMES.values()), OUTCOMES


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("name,dim", COMBOS)
def test_hostile_keywords_many_examples(name, dim):
    settings(max_examples=1000, derandomize=False)(_property(name, dim))()


# --- the cases the fuzz of issue 17 found, pinned -----------------------------
@pytest.mark.parametrize("kw,named", [
    (dict(obs_obstacles=math.inf), "obs_obstacles"), (dict(horizon=math.inf), "horizon"),
    (dict(n_obstacles=math.inf), "n_obstacles"), (dict(n_agents=-math.inf), "n_agents"),
    (dict(n_agents=0), "n_agents"), (dict(n_agents=2.5), "n_agents"), (dict(n_agents=2.0), "n_agents"),
    (dict(n_agents=True), "n_agents"), (dict(n_agents=10 ** 12), "n_agents"),
    (dict(obs_neighbors=10 ** 9), "obs_neighbors"), (dict(substeps=10 ** 9), "substeps"),
    (dict(max_cycles=math.inf), "max_cycles"), (dict(dt=math.nan), "dt"), (dict(order=1.5), "order"),
    (dict(social=[0.5, 0.5]), "social"), (dict(t_c=math.inf), "t_c"), (dict(g_min=-1.0), "g_min"),
    (dict(disturbance=math.inf), "disturbance"), (dict(terminate_on_collision="yes"), "terminate_on_collision"),
    (dict(reward_weights={"reach": math.nan}), "reach"), (dict(radius_range=(5.0, 1.0)), "radius_range"),
    # the long fuzz (2026-12-15): pymunk asserted "moment > 0" deep in step, the
    # moment mass r^2 / 2 of a 1e-263 m body having underflowed to 0
    (dict(body_radius=1.3550285116828686e-263), "body_radius"), (dict(body_radius=0.0), "body_radius"),
    # and a horizon of the wrong type met float() in the feasible default before its check
    (dict(horizon=(0.2, 0.6)), "horizon"), (dict(horizon=[1, 2, 3]), "horizon"),
])
def test_issue_cases_raise_naming_the_keyword(kw, named):
    with pytest.raises((ValueError, TypeError), match=named):
        nav2d_v0.parallel_env(scenario="random_swap", **kw).reset(seed=0)


def test_integers_are_integers_numpy_integers_too():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=np.int64(3), n_obstacles=np.int32(1))
    assert len(env.possible_agents) == 3
    with pytest.raises(TypeError, match=r"n_agents must be an integer in \[1, 10000\], got 2.5 \(float\)"):
        scenarios.make("random_swap", n_agents=2.5)
    with pytest.raises(ValueError):  # the wrong-type error is a ValueError as well
        scenarios.make("random_swap", n_agents="3")


def test_an_env_step_is_not_an_overflow_for_large_finite_keywords():
    _run(nav3d_v0, "random_swap", dict(action_bound=validation.LARGE, g_span=validation.LARGE,
                                       dynamics="randomized", disturbance=validation.LARGE), steps=5)


@pytest.mark.parametrize("name,kw", [
    ("random_swap", dict(layout="disc", n_agents=200, radius_range=(1.0, 1.0))),    # cannot fit
    ("random_swap", dict(layout="disc", n_agents=60, radius_range=(4.0, 4.0))),     # fits, jams
    ("random_swap", dict(dim=3, n_agents=300, side_range=(7.0, 7.0))),
    ("random_swap", dict(n_agents=4, n_obstacles=2, radius_range=(1.0, 1.0))),     # no room, 50 redraws
    ("crowd", dict(field=1.0)), ("crowd", dict(dim=3, field=5e4)), ("crowd", dict(n_agents=5000)),
    ("narrow_passage", dict(wall_extent=1e6, wall_radius=1e-3)),
])
def test_impossible_layouts_raise_after_bounded_tries(name, kw):
    kw = dict(kw)
    dim = kw.pop("dim", 2)
    with pytest.raises(ValueError, match="enlarge|lower|shrink|narrower|shorten"):
        scenarios.make(name, dim=dim, rng=0, **kw)


def test_random_swap_3d_with_obstacles_builds_for_every_seed():
    for seed in range(40):  # 16 of these 40 seeds had no room for the obstacles before the redraw
        task = scenarios.make("random_swap", dim=3, n_agents=6, n_obstacles=3, rng=seed)
        assert task.obstacles.m == 3


@pytest.mark.parametrize("mod,name", [(nav3d_v0, "swap_cube"), (nav2d_v0, "swap_circle")])
def test_the_smallest_body_radius_runs(mod, name):
    """validation.MIN_BODY_RADIUS runs (below it: a ValueError naming body_radius,
    pinned above)."""
    _run(mod, name, dict(body_radius=validation.MIN_BODY_RADIUS), steps=3)


def test_the_neighbour_grid_takes_a_tiny_cell():
    """Found by the slow profile with a body radius of 5.6e-145 m: a grid cell that
    small overflowed the cell count (int64) of the neighbour grid to a negative
    size.  The grid coarsens instead, and finds what all pairs find."""
    from stt_env import spatial
    points = np.random.default_rng(0).uniform(-5.0, 5.0, (20, 3))
    origin, cell, shape, start, order = spatial.build_grid(points, 5.6e-145)
    assert cell > 1e-3 and np.all(shape >= 1) and np.prod(shape) <= 10 ** 6
    rows, idx, dist = spatial.pairs_within(points, points, 5.6e-145)
    assert np.array_equal(rows, np.arange(20)) and np.array_equal(idx, np.arange(20))
    assert np.all(dist == 0.0)
