"""Behaviour of the environment: determinism, contacts, dynamics bounds, validation."""

import numpy as np
import pytest

from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0, scenarios
from stt_env.dynamics import Disturbance, Dynamics


def _random_actions(env, rng):
    return {a: rng.uniform(-1, 1, env.unwrapped.dim).astype(np.float32) for a in env.agents}


@pytest.mark.parametrize("mod,name", [(nav2d_v0, "random_swap"), (nav3d_v0, "random_swap"),
                                      (nav2d_v0, "arena")])
def test_same_seed_same_actions_is_bit_identical_for_1000_steps(mod, name):
    kw = dict(scenario=name, max_cycles=1000, dynamics="randomized", disturbance=0.3)
    runs = []
    for _ in range(2):
        env = mod.parallel_env(**kw)
        obs, _ = env.reset(seed=123)
        rng = np.random.default_rng(7)
        trace = [np.stack([obs[a] for a in env.possible_agents])]
        for _ in range(1000):
            obs, *_ = env.step(_random_actions(env, rng))
            trace.append(np.stack([obs[a] for a in env.possible_agents]))
        assert not env.agents  # truncated exactly at max_cycles
        runs.append(np.stack(trace))
    assert runs[0].shape[0] == 1001
    assert np.array_equal(runs[0], runs[1])


def test_different_seed_changes_layout_and_obstacle_motion():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=6, n_obstacles=2)
    env.reset(seed=1)
    start1 = env.unwrapped.task.start.copy()
    ob1 = env.unwrapped.task.obstacles.state(3.0)[0]
    env.reset(seed=2)
    assert not np.allclose(start1, env.unwrapped.task.start)
    assert not np.allclose(ob1, env.unwrapped.task.obstacles.state(3.0)[0])


def test_no_global_rng_is_touched():
    np.random.seed(5)
    before = np.random.get_state()[1].copy()
    env = nav2d_v0.parallel_env(scenario="random_swap", dynamics="randomized", disturbance=0.1)
    env.reset(seed=0)
    env.step(_random_actions(env, np.random.default_rng(0)))
    assert np.array_equal(before, np.random.get_state()[1])


def _head_on(mod, **kw):
    """Two agents facing each other, driven straight at each other."""
    env = mod.parallel_env(scenario="random_swap", n_agents=2, max_cycles=400, **kw)
    obs, infos = env.reset(seed=0)
    return env, obs, infos


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_head_on_agents_collide_and_are_reported(mod):
    env, obs, infos = _head_on(mod)
    pol = make_policy("nominal", env)
    pol.reset(obs, infos)
    seen = False
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        seen |= any(i["collided"] for i in infos.values())
    summary = env.unwrapped.monitor.summary()
    assert seen
    assert not summary["collision_free"] and not summary["success"]
    assert ("agent", 0, 1) in summary["contact_pairs"]
    assert summary["min_clearance_agents"] <= 0.0


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_agent_driven_into_obstacle_is_reported(mod):
    env = mod.parallel_env(scenario="random_swap", n_agents=2, n_obstacles=1, max_cycles=300)
    obs, infos = env.reset(seed=3)
    base = env.unwrapped
    steps = 0
    while env.agents:
        o = base.obstacle_pos[0]
        act = {}
        for a in env.agents:
            k = base.possible_agents.index(a)
            v = o - base.pos[k]
            bound = env.unwrapped.task_spec(a)["action_high"][0]
            if base.task.order == 1:
                act[a] = np.clip(3.0 * v, -bound, bound)
            else:
                act[a] = np.clip(4.0 * v - 3.0 * base.x2[k], -bound, bound)
        obs, _, _, _, infos = env.step(act)
        steps += 1
        if any(c[0] == "obstacle" for c in base.monitor.contact_pairs):
            break
    assert any(c[0] == "obstacle" for c in base.monitor.contact_pairs), steps
    # 3D bodies overlap; 2D bodies are separated after the contact, so they touch
    assert base.monitor.summary()["min_clearance_obstacles"] <= 1e-3


def test_2d_walls_stay_put_and_every_body_has_its_batch_record():
    """pymunk's batch setter writes a record to every body it iterates, the
    static body holding the walls included: with records for agents and
    obstacles only it read past the buffer and moved the walls to whatever
    memory followed (a CI run failed on garbage obstacle positions)."""
    from pymunk import batch

    env = nav2d_v0.parallel_env(scenario="arena", dynamics="randomized", disturbance=0.3, physics="pymunk")
    env.reset(seed=3)
    world = env.unwrapped.world
    probe = batch.Buffer()
    batch.get_space_bodies(world.space, batch.BodyFields.POSITION, probe)
    assert len(probe.float_buf()) // 16 == world._records.shape[0] > world.n + world.m
    rng = np.random.default_rng(0)
    static = world.space.static_body
    for _ in range(100):
        env.step(_random_actions(env, rng))
        assert tuple(static.position) == (0.0, 0.0) and tuple(static.velocity) == (0.0, 0.0)
    lo, hi = np.asarray(env.unwrapped.task.bounds, float)
    assert np.all(env.unwrapped.pos >= lo - 1e-9) and np.all(env.unwrapped.pos <= hi + 1e-9)


def test_2d_bodies_cannot_drive_through_obstacles_or_each_other():
    """The 2D world resolves contacts: a robot driven at full speed into the
    narrow_passage wall stops at it (and slides along it), two robots driven
    head-on stop at each other; the contacts are still reported."""
    env = nav2d_v0.parallel_env(scenario="narrow_passage", gap=0.8, max_cycles=200)
    env.reset(seed=0)
    base = env.unwrapped
    base.pos[:] = [[-1.0, 1.3], [1.0, -6.0]]  # agent_0 faces a wall ball at (0, 1.3); agent_1 beyond the wall
    hits = 0
    for _ in range(60):
        _, _, _, _, infos = env.step({"agent_0": np.array([3.0, 0.0], np.float32),
                                      "agent_1": np.zeros(2, np.float32)})
        assert base.pos[0, 0] < 0.0  # never past the wall's centre line
        assert base.step_arrays["clearance_obstacles"][0] > -1e-6
        hits += infos["agent_0"]["collided"]
    assert hits > 10
    base.pos[:] = [[-1.0, -6.0], [1.0, -6.0]]
    for _ in range(40):
        _, _, _, _, infos = env.step({"agent_0": np.array([3.0, 0.0], np.float32),
                                      "agent_1": np.array([-3.0, 0.0], np.float32)})
        assert base.pos[0, 0] < base.pos[1, 0]
        assert base.step_arrays["clearance_agents"][0] > -1e-6
    assert infos["agent_0"]["collided"] and infos["agent_1"]["collided"]
    np.testing.assert_allclose(base.pos[:, 0], [-0.15, 0.15], atol=1e-6)


def test_2d_robot_wedged_in_a_gap_is_not_squeezed_into_the_wall():
    """One robot sits in a 0.5 m gap, another drives into it slightly off axis:
    the push presses the first against the wall balls and shoves it out of the
    gap (it is a free body), and no pair may overlap after any step (a
    pair-by-pair push would leave the first robot inside the wall, and robots
    could squeeze through each other)."""
    env = nav2d_v0.parallel_env(scenario="narrow_passage", gap=0.5, max_cycles=100)
    env.reset(seed=0)
    base = env.unwrapped
    base.pos[:] = [[0.0, 0.0], [0.8, 0.05]]
    touched = 0
    for _ in range(60):
        _, _, _, _, infos = env.step({"agent_0": np.zeros(2, np.float32),
                                      "agent_1": np.array([-3.0, 0.0], np.float32)})
        assert base.step_arrays["clearance_agents"].min() > -1e-6
        assert base.step_arrays["clearance_obstacles"].min() > -1e-6
        touched += infos["agent_1"]["collided"]
    assert touched > 5
    assert base.pos[0, 0] < -0.2  # pushed out of the gap

def test_isolated_agents_reaching_targets_succeed():
    """The success flag can be true: nominal agents that never meet all arrive."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=1)
    obs, infos = env.reset(seed=0)
    pol = make_policy("nominal", env)
    pol.reset(obs, infos)
    while env.agents:
        obs, *_ = env.step(pol.act(obs))
    s = env.unwrapped.monitor.summary()
    assert s["success"] and s["collision_free"] and s["all_reached_by_tc"]
    assert s["reach_time"][0] <= s["t_c"][0]


@pytest.mark.parametrize("dim,order", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_randomized_dynamics_respect_g_min_over_1000_draws(dim, order):
    rng = np.random.default_rng(0)
    g_min = 0.4
    worst = np.inf
    for _ in range(1000):
        dyn = Dynamics(3, dim, order, "randomized", rng=rng, g_min=g_min, length_scale=5.0)
        xbar = rng.normal(scale=10.0, size=(3, dim * order))
        _, g = dyn.f_g(xbar)
        sym = 0.5 * (g + np.swapaxes(g, 1, 2))
        worst = min(worst, np.linalg.eigvalsh(sym).min())
        assert np.all(np.isfinite(dyn.input_rate(xbar, np.ones((3, dim)))))
    assert worst >= g_min - 1e-12
    assert worst < g_min + 0.05  # the bound is tight, not loose by construction


def test_randomized_dynamics_are_not_nominal():
    dyn = Dynamics(4, 2, 1, "randomized", rng=np.random.default_rng(1))
    u = np.ones((4, 2))
    assert not np.allclose(dyn.input_rate(np.zeros((4, 2)), u), u)


@pytest.mark.parametrize("order", [1, 2])
def test_disturbance_never_exceeds_its_bound(order):
    dist = Disturbance(10, 3, order, 0.7, rng=np.random.default_rng(0))
    ts = np.linspace(0.0, 200.0, 20001)
    norms = np.array([np.linalg.norm(dist(t), axis=-1).max() for t in ts])
    assert norms.max() <= 0.7 + 1e-12
    assert norms.max() > 0.5  # and it is not trivially small


def test_disturbance_is_independent_of_step_size():
    dist = Disturbance(2, 2, 1, 0.5, rng=np.random.default_rng(3))
    coarse = [dist(t) for t in np.arange(0, 2.0, 0.1)]
    fine = [dist(t) for t in np.arange(0, 2.0, 0.001)][::100]
    assert np.allclose(coarse, fine)


def test_env_disturbance_moves_a_still_agent_by_at_most_its_bound():
    w_max = 0.3
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, disturbance=w_max, max_cycles=200)
    env.reset(seed=0)
    base = env.unwrapped
    for _ in range(200):
        before = base.pos.copy()
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
        step_len = np.linalg.norm(base.pos - before, axis=1)
        assert np.all(step_len <= w_max * base.dt + 1e-9)
    assert np.any(step_len > 0)


def test_nan_action_raises_naming_agent_and_leaves_state_unchanged():
    env = nav2d_v0.parallel_env(scenario="swap_circle")
    env.reset(seed=0)
    env.step({a: np.ones(2, np.float32) for a in env.agents})
    base = env.unwrapped
    pos, x2, t, steps = base.pos.copy(), base.x2.copy(), base.t, base.steps
    state = base.state().copy()
    bad = {a: np.ones(2, np.float32) for a in env.agents}
    bad["agent_3"] = np.array([np.nan, 0.0], np.float32)
    with pytest.raises(ValueError, match="agent_3"):
        env.step(bad)
    bad["agent_3"] = np.array([np.inf, 0.0], np.float32)
    with pytest.raises(ValueError, match="agent_3"):
        env.step(bad)
    assert np.array_equal(pos, base.pos) and np.array_equal(x2, base.x2)
    assert (t, steps) == (base.t, base.steps)
    assert np.array_equal(state, base.state())


def test_out_of_range_actions_are_clipped_and_counted():
    env = nav2d_v0.parallel_env(scenario="swap_circle")
    env.reset(seed=0)
    base = env.unwrapped
    bound = base.task.action_bound[0]
    act = {a: np.zeros(2, np.float32) for a in env.agents}
    act["agent_0"] = np.array([100.0, 0.0], np.float32)
    before = base.pos[0].copy()
    _, _, _, _, infos = env.step(act)
    assert infos["agent_0"]["action_clipped"] and not infos["agent_1"]["action_clipped"]
    assert base.clipped_steps[0] == 1 and base.clipped_steps[1:].sum() == 0
    assert np.linalg.norm(base.pos[0] - before) <= bound * base.dt + 1e-9


def test_task_spec_and_flat_numeric_infos():
    """The static task is env.unwrapped.task_spec(agent); the per-agent infos are
    flat dicts of plain numbers with the same keys for every agent at reset and
    at every step (what TorchRL turns into fixed-shape tensors)."""
    from stt_env.env import DEFAULT_REWARD_WEIGHTS, INFO_KEYS
    env = nav2d_v0.parallel_env(scenario="arena")
    obs, infos = env.reset(seed=0)
    task = env.unwrapped.task_spec("agent_0")
    for key in ("start", "target", "target_radius", "t_c", "social", "body_radius", "order",
                "action_low", "action_high", "dt", "sensing_range", "g_min", "f_max", "w_max"):
        assert key in task
    assert task["t_c"] == 120.0 and task["social"] == 0.7
    task["target"][:] = 99.0  # a copy: the caller cannot change the env's task
    assert not np.allclose(env.unwrapped.task_spec("agent_0")["target"], 99.0)
    with pytest.raises(ValueError, match="unknown agent"):
        env.unwrapped.task_spec("agent_9")
    with pytest.raises(RuntimeError, match="reset"):
        nav2d_v0.parallel_env(scenario="arena").unwrapped.task_spec("agent_0")
    for step in range(3):
        for a in env.agents:
            assert tuple(infos[a]) == INFO_KEYS
            assert all(type(v) in (bool, int, float) for v in infos[a].values()), infos[a]
        if step == 0:  # reset: nothing has happened yet
            assert infos["agent_0"]["cost"] == 0.0 and infos["agent_0"]["reward_progress"] == 0.0
            assert infos["agent_0"]["clearance_obstacles"] == env.unwrapped._geom.clearance_ao[0]
        _, rewards, _, _, infos = env.step({a: np.ones(2, np.float32) for a in env.agents})
        for a in env.agents:
            terms = [infos[a][f"reward_{name}"] for name in DEFAULT_REWARD_WEIGHTS]
            assert infos[a]["reward_progress"] != 0.0  # the agents moved
            assert rewards[a] == pytest.approx(sum(terms))
            assert infos[a]["t"] == env.unwrapped.t


def test_obs_layout_unpack_names_the_fields():
    env = nav2d_v0.parallel_env(scenario="swap_circle", obs_neighbors=3)
    obs, infos = env.reset(seed=0)
    lay = env.unwrapped.obs_layout
    view = lay.unpack(obs["agent_0"])
    spec = env.unwrapped.task_spec("agent_0")
    assert np.allclose(view["pos"], spec["start"], atol=1e-5)
    assert np.allclose(view["target_offset"], spec["target"] - spec["start"], atol=1e-5)
    assert view["time_to_go"][0] == pytest.approx(spec["t_c"])
    assert view["nbr_rel_pos"].shape == (3, 2) and view["obs_mask"].shape == (0,)
    # nearest neighbours first; swap_circle neighbours are 6.1 m apart, beyond the range
    assert np.all(view["nbr_mask"] == 0)
    env2 = nav2d_v0.parallel_env(scenario="swap_circle", obs_neighbors=3, sensing_range=7.0)
    obs2, _ = env2.reset(seed=0)
    v2 = lay.unpack(obs2["agent_0"])
    assert v2["nbr_mask"].tolist() == [1, 1, 0]
    d = np.linalg.norm(v2["nbr_rel_pos"], axis=1)
    assert d[0] <= d[1] and np.allclose(v2["nbr_social"][:2], 0.99)
    batch = np.stack([obs2[a] for a in env2.possible_agents])
    assert lay.unpack(batch)["nbr_mask"].shape == (8, 3)


def test_terminate_on_collision_removes_the_agent():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, terminate_on_collision=True)
    obs, infos = env.reset(seed=0)
    pol = make_policy("nominal", env)
    pol.reset(obs, infos)
    terminated = False
    while env.agents:
        obs, _, term, _, _ = env.step(pol.act(obs))
        terminated |= any(term.values())
    assert terminated and env.unwrapped.steps < env.unwrapped.max_cycles


def test_unknown_scenario_kwarg_lists_valid_ones():
    with pytest.raises(ValueError, match="valid:.*n_agents"):
        nav2d_v0.parallel_env(scenario="swap_circle", n_agnets=3)
    with pytest.raises(ValueError, match="unknown scenario"):
        scenarios.make("nope")
    with pytest.raises(ValueError, match="3D"):
        nav2d_v0.parallel_env(scenario="swap_cube")


@pytest.mark.parametrize("kw,rule", [
    (dict(social=1.0), r"\(0, 1\)"),
    (dict(social=0.0), r"\(0, 1\)"),
    (dict(t_c=0.0), "t_c must be > 0"),
    (dict(t_c=-1.0), "t_c must be > 0"),
    (dict(circle_radius=1.0), "start balls of agents .* overlap"),
    (dict(body_radius=2.0), "body radius"),
])
def test_assumption_violations_raise_naming_the_rule(kw, rule):
    with pytest.raises(ValueError, match=rule):
        scenarios.make("swap_circle", **kw)


def test_static_obstacle_on_a_target_raises():
    with pytest.raises(ValueError, match="static obstacle .* overlaps the start ball"):
        scenarios.make("narrow_passage", half_length=0.8, gap=0.2)


def test_narrow_passage_social_range_redraws_indices_every_reset():
    assert scenarios.make("narrow_passage").social.tolist() == [0.1, 0.9]  # the paper's pair
    draws = np.array([scenarios.make("narrow_passage", rng=s, social_range=(0.2, 0.6)).social
                      for s in range(30)])
    assert np.all((draws >= 0.2) & (draws <= 0.6))
    assert (draws[:, 0] < draws[:, 1]).any() and (draws[:, 0] > draws[:, 1]).any()
    env = nav2d_v0.parallel_env(scenario="narrow_passage", social_range=(0.1, 0.9))
    seen = set()
    for seed in range(3):
        _, infos = env.reset(seed=seed)
        seen.add(round(env.unwrapped.task_spec("agent_0")["social"], 6))
    assert len(seen) == 3
    for bad in ((0.0, 0.5), (0.6, 0.4), (0.5, 1.0)):
        with pytest.raises(ValueError, match="social_range"):
            scenarios.make("narrow_passage", social_range=bad)


def test_narrow_passage_lateral_jitter_moves_starts_and_targets_off_axis():
    plain = scenarios.make("narrow_passage", rng=0)
    assert np.all(plain.start[:, 1] == 0.0) and np.all(plain.target[:, 1] == 0.0)
    ys = np.array([np.r_[t.start[:, 1], t.target[:, 1]] for t in
                   (scenarios.make("narrow_passage", rng=s, lateral_jitter=1.5) for s in range(20))])
    assert np.all(np.abs(ys) <= 1.5) and ys.std() > 0.5
    task = scenarios.make("narrow_passage", rng=1, lateral_jitter=1.5)
    assert np.all(np.abs(task.start[:, 0]) == 4.0) and np.all(task.target[:, 0] == -task.start[:, 0])
    with pytest.raises(ValueError, match="lateral_jitter"):
        scenarios.make("narrow_passage", lateral_jitter=-0.1)


def test_narrow_passage_gap_range_redraws_the_gap_with_a_fixed_obstacle_count():
    fixed = scenarios.make("narrow_passage", gap=0.8)
    inner = np.abs(fixed.obstacles.state(0.0)[0][:, 1]).min() - 0.3
    assert inner == pytest.approx(0.4)  # the gap's half width
    halves = []
    for s in range(30):
        task = scenarios.make("narrow_passage", rng=s, gap_range=(0.8, 2.0))
        pos = task.obstacles.state(0.0)[0]
        assert task.obstacles.m == fixed.obstacles.m  # the layout of the narrowest gap
        halves.append(np.abs(pos[:, 1]).min() - 0.3)
    assert 0.4 <= min(halves) and max(halves) <= 1.0 and np.ptp(halves) > 0.3
    env = nav2d_v0.parallel_env(scenario="narrow_passage", gap_range=(0.8, 2.0))
    widths = set()
    for seed in range(3):
        env.reset(seed=seed)
        widths.add(round(float(np.abs(env.unwrapped.obstacle_pos[:, 1]).min()), 6))
    assert len(widths) == 3
    for bad in (dict(gap_range=(0.0, 1.0)), dict(gap_range=(1.2, 1.0)), dict(gap=1.0, gap_range=(0.8, 1.2))):
        with pytest.raises(ValueError, match="gap"):
            scenarios.make("narrow_passage", **bad)


def test_narrow_passage_wall_columns_make_a_channel_two_robots_cannot_pass_in():
    one = scenarios.make("narrow_passage", gap=0.5)
    five = scenarios.make("narrow_passage", gap=0.5, wall_columns=5)
    pos1, pos5 = one.obstacles.state(0.0)[0], five.obstacles.state(0.0)[0]
    assert five.obstacles.m == 5 * one.obstacles.m
    xs = np.unique(np.round(pos5[:, 0], 9))
    assert np.allclose(xs, [-0.6, -0.3, 0.0, 0.3, 0.6])  # half-overlapping columns, centred
    assert np.allclose(np.sort(pos5[pos5[:, 0] == 0.0, 1]), np.sort(pos1[:, 1]))  # same gap in each column
    rho = float(five.body_radius[0])
    ys = np.linspace(-1.0, 1.0, 4001)
    spans = []
    for x in np.linspace(-0.6, 0.6, 49):  # where a robot centre may be, across the channel
        gaps = np.hypot(pos5[:, 0, None] - x, pos5[:, 1, None] - ys[None]) - 0.3 - rho
        free = ys[gaps.min(axis=0) > 0.0]
        assert free.size and free.min() < 0.0 < free.max()  # the axis is free all along
        spans.append(np.ptp(free))
    # two robots side by side need centres 2 * rho apart: nowhere in the channel
    assert max(spans) < 2 * rho
    # a single column's pinch is a point: beside it there is room to pass staggered
    gaps = np.hypot(pos1[:, 0, None] - 0.3, pos1[:, 1, None] - ys[None]) - 0.3 - rho
    assert np.ptp(ys[gaps.min(axis=0) > 0.0]) > 2 * rho
    for bad in (0, 2.5, -1):
        with pytest.raises(ValueError, match="wall_columns"):
            scenarios.make("narrow_passage", wall_columns=bad)


def test_narrow_passage_approach_range_draws_each_start_distance_clear_of_the_wall():
    default = scenarios.make("narrow_passage", rng=0)
    distances = []
    for seed in range(40):
        task = scenarios.make("narrow_passage", rng=seed, wall_columns=3, approach_range=(1.2, 6.0),
                              lateral_jitter=1.5)  # validated: start balls clear of every wall ball
        assert np.allclose(task.target[:, 0], default.target[:, 0])  # targets stay half_length beyond
        assert task.start[0, 0] < 0.0 < task.start[1, 0]  # each robot on its own side
        distances.append(np.abs(task.start[:, 0]))
    distances = np.array(distances)
    assert distances.min() >= 1.2 and distances.max() <= 6.0
    assert np.abs(distances[:, 0] - distances[:, 1]).max() > 2.0  # drawn independently
    with pytest.raises(ValueError, match="approach_range"):  # 3 columns end 0.6 m out, plus the 0.6 m ball
        scenarios.make("narrow_passage", wall_columns=3, approach_range=(1.1, 6.0))
    with pytest.raises(ValueError, match="approach_range"):
        scenarios.make("narrow_passage", approach_range=(3.0, 2.0))


def test_overlapping_targets_raise():
    from stt_env.obstacles import ObstacleSet
    from stt_env.task import validate_task

    task = scenarios.make("random_swap", n_agents=3, rng=0)
    task.target[1] = task.target[0] + 0.1
    with pytest.raises(ValueError, match="target balls of agents 0 and 1 overlap"):
        validate_task(task)
    assert ObstacleSet.empty(2).m == 0


@pytest.mark.parametrize("mod,name,order", [(nav2d_v0, "swap_circle", 2), (nav3d_v0, "random_swap", 1)])
def test_either_order_in_either_world(mod, name, order):
    env = mod.parallel_env(scenario=name, order=order, max_cycles=20)
    obs, infos = env.reset(seed=0)
    assert env.unwrapped.task_spec("agent_0")["order"] == order
    base = env.unwrapped
    for _ in range(20):
        env.step({a: np.ones(base.dim, np.float32) for a in env.agents})
    if order == 1:  # velocity input: constant speed
        assert np.allclose(base.x2, 1.0)
    else:  # acceleration input: speed grows as a * t
        assert np.allclose(base.x2, 1.0 * base.t)


_TRACE = """
import hashlib, numpy as np
from stt_env import nav2d_v0
env = nav2d_v0.parallel_env(scenario="arena", max_cycles=600, dynamics="randomized", disturbance=0.3)
obs, _ = env.reset(seed=123)
rng = np.random.default_rng(7)
h = hashlib.sha256()
while env.agents:
    obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    h.update(np.stack([obs[a] for a in env.possible_agents]).tobytes())
print(h.hexdigest(), len(env.unwrapped.monitor.contact_pairs))
"""


def test_runs_are_bit_identical_across_processes():
    """Memory layout differs between processes; contacts (random actions hit the
    arena walls and obstacles) must not make the physics depend on it."""
    import subprocess
    import sys

    outputs = {tuple(subprocess.run([sys.executable, "-c", _TRACE], capture_output=True, text=True,
                              check=True).stdout.split()) for _ in range(3)}
    assert len(outputs) == 1
    digest, contacts = outputs.pop()
    assert int(contacts) > 0  # the trace does exercise contacts


def test_proximity_term_splits_discomfort_by_social_share():
    """Two robots closer than the comfort distance: the altruist (s = 0.9) bears
    0.9/(0.9 + 0.1) of the discomfort, the egoist 0.1 of it (eq. SIF's split)."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, social=[0.9, 0.1],
                                reward_weights={"proximity": 1.0}, comfort_distance=50.0)
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    alt, ego = (infos[a]["reward_proximity"] for a in ("agent_0", "agent_1"))
    assert alt < ego < 0.0
    assert alt / ego == pytest.approx(9.0)


def test_obstacle_proximity_is_its_own_term():
    """In a channel of wall balls the walls' closeness goes to obstacle_proximity,
    weighed on its own; the social proximity term only sees the other robot."""
    env = nav2d_v0.parallel_env(scenario="narrow_passage", gap=0.5, wall_columns=3,
                                reward_weights={"proximity": 1.0, "obstacle_proximity": 2.0})
    env.reset(seed=0)
    base = env.unwrapped
    base.pos[0] = (0.0, 0.0)  # robot 0 in the channel, robot 1 far away on its start
    _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    walls = infos["agent_0"]["reward_obstacle_proximity"]
    assert walls == pytest.approx(-2.0 * base.dt * base._geom.obstacle_discomfort[0]) and walls < 0.0
    assert infos["agent_0"]["reward_proximity"] == 0.0  # nobody within comfort
    assert infos["agent_1"]["reward_obstacle_proximity"] == 0.0  # 4 m from the wall


def test_detour_term_charges_path_beyond_progress():
    """Moving straight at the target costs no detour; moving sideways costs the
    whole path, less the (second-order) distance gained."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, reward_weights={"detour": 2.0})
    obs, infos = env.reset(seed=0)
    base = env.unwrapped
    heading = base.task.target - base.pos
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    sideways = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    speed = 0.5 * base.task.action_bound
    straight = {a: (speed * heading[k]).astype(np.float32) for k, a in enumerate(env.agents)}
    _, _, _, _, infos = env.step(straight)
    for a in env.agents:
        assert infos[a]["reward_detour"] == pytest.approx(0.0, abs=1e-6)
    before = base.pos.copy()
    side = {a: (speed * sideways[k]).astype(np.float32) for k, a in enumerate(env.agents)}
    _, _, _, _, infos = env.step(side)
    for k, a in enumerate(env.agents):
        path = np.linalg.norm(base.pos[k] - before[k])
        gained = infos[a]["reward_progress"]
        assert path > 0.0
        assert infos[a]["reward_detour"] == pytest.approx(-2.0 * (path - gained), rel=1e-9)
        assert infos[a]["reward_detour"] < -1.5 * path


def test_step_infos_arrays_hold_what_full_infos_hold():
    """step_infos="arrays": empty per-agent dicts, the same numbers as arrays;
    and it passes PettingZoo's parallel API test."""
    from pettingzoo.test import parallel_api_test
    kw = dict(scenario="random_swap", n_agents=6, n_obstacles=1, reward_weights={"proximity": 2.0},
              cost_weights={"clearance": 2.0}, safety_margin=0.5, terminate_on_collision=True)
    full, lean = nav2d_v0.parallel_env(**kw), nav2d_v0.parallel_env(step_infos="arrays", **kw)
    full.reset(seed=3)
    lean.reset(seed=3)
    rng = np.random.default_rng(0)
    steps = 0
    while full.agents and steps < 200:
        act = {a: rng.uniform(-3, 3, 2).astype(np.float32) for a in full.agents}
        _, r_full, _, _, i_full = full.step(act)
        _, r_lean, _, _, i_lean = lean.step(act)
        assert r_full == r_lean and set(i_lean) == set(i_full)
        arrays = lean.unwrapped.step_arrays
        for a, info in i_full.items():
            k = full.possible_agents.index(a)
            assert i_lean[a] == {}
            for key, value in info.items():
                if key != "t":
                    assert arrays[key][k] == value
            assert set(info) - set(arrays) == {"t"}
        steps += 1
    assert steps > 10
    parallel_api_test(nav2d_v0.parallel_env(step_infos="arrays", scenario="random_swap"),
                      num_cycles=50)
    with pytest.raises(ValueError, match="step_infos"):
        nav2d_v0.parallel_env(step_infos="none")


def test_urgency_term_scales_with_one_minus_social_index():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, social=[0.9, 0.1],
                                reward_weights={"urgency": 3.0})
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    alt, ego = (infos[a]["reward_urgency"] for a in ("agent_0", "agent_1"))
    dt = env.unwrapped.dt
    assert alt == pytest.approx(-3.0 * dt * 0.1) and ego == pytest.approx(-3.0 * dt * 0.9)


def test_team_term_pays_each_agent_the_others_mean_progress():
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, reward_weights={"team": 2.0})
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(5):
        _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        progress = np.array([infos[a]["reward_progress"] for a in env.agents])
        team = np.array([infos[a]["reward_team"] for a in env.agents])
        assert np.abs(progress).max() > 1e-3  # the agents moved, so the check has teeth
        for k in range(3):
            assert team[k] == pytest.approx(2.0 * np.delete(progress, k).mean())
    single = nav2d_v0.parallel_env(scenario="random_swap", n_agents=1, reward_weights={"team": 2.0})
    single.reset(seed=0)
    _, _, _, _, infos = single.step({"agent_0": np.ones(2, np.float32)})
    assert infos["agent_0"]["reward_team"] == 0.0


def test_contact_flag_ends_when_bodies_separate():
    """Two robots pushed together then apart: contact is reported only while they touch."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=2, max_cycles=300)
    env.reset(seed=0)
    base = env.unwrapped
    flags = []
    for step in range(300):
        d = base.pos[1] - base.pos[0]
        u = (2.0 if step < 120 else -2.0) * d / np.linalg.norm(d)
        _, _, _, _, infos = env.step({"agent_0": u.astype(np.float32), "agent_1": (-u).astype(np.float32)})
        flags.append(infos["agent_0"]["collided"])
    flags = np.array(flags)
    assert flags[:120].any() and not flags[140:].any()


@pytest.mark.parametrize("make", [nav2d_v0, nav3d_v0])
def test_task_spec_publishes_known_bounds_never_f_g_w(make):
    """Issue: the env publishes the bounds of the assumptions (g_min, f_max, w_max),
    and the bounds hold for the drawn dynamics; f, g and w themselves never appear."""
    nominal = make.parallel_env(scenario="random_swap", n_agents=3)
    _, infos = nominal.reset(seed=0)
    spec = nominal.unwrapped.task_spec("agent_0")
    assert (spec["g_min"], spec["f_max"], spec["w_max"]) == (1.0, 0.0, 0.0)
    env = make.parallel_env(scenario="random_swap", n_agents=3, dynamics="randomized",
                            disturbance=0.2, g_min=0.4, f_max=0.25)
    _, infos = env.reset(seed=3)
    spec = env.unwrapped.task_spec("agent_1")
    assert spec["g_min"] == 0.4 and spec["w_max"] == 0.2
    dyn = env.unwrapped.dynamics
    rng = np.random.default_rng(0)
    xbar = rng.normal(scale=20.0, size=(3, dyn.dim * dyn.order))
    f, g = dyn.f_g(xbar)
    assert np.linalg.norm(f, axis=1).max() <= spec["f_max"] + 1e-12
    sym = 0.5 * (g + np.swapaxes(g, 1, 2))
    assert np.linalg.eigvalsh(sym).min() >= spec["g_min"] - 1e-12
    for key in spec:
        assert key not in ("f", "g", "w", "A", "P", "S")


def test_default_horizon_follows_each_drawn_task():
    """The default max_cycles is the horizon of the episode's own task: a draw with a
    longer t_c than the construction-time one is not cut before its t_c."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5)
    cycles = set()
    for seed in range(12):
        env.reset(seed=seed)
        task = env.unwrapped.task
        assert env.unwrapped.max_cycles * env.unwrapped.dt >= task.t_c.max() + 3.0 - 1e-9
        cycles.add(env.unwrapped.max_cycles)
    assert len(cycles) > 1
    fixed = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5, max_cycles=7)
    fixed.reset(seed=3)
    assert fixed.unwrapped.max_cycles == 7


def test_both_physics_backends_implement_the_world_interface():
    """stt_env.worlds.World: the 2D worlds (compiled, pymunk) and the 3D point masses
    give the env the same interface, and move returns (positions, velocities) of
    shape (n, d)."""
    from stt_env.worlds import Compiled2DWorld, PointMass3DWorld, Pymunk2DWorld, World
    for make, cls, physics in ((nav2d_v0, Compiled2DWorld, "compiled"), (nav2d_v0, Pymunk2DWorld, "pymunk"),
                               (nav3d_v0, PointMass3DWorld, "compiled")):
        env = make.parallel_env(scenario="random_swap", n_agents=3, physics=physics)
        env.reset(seed=0)
        world = env.unwrapped.world
        assert isinstance(world, cls) and isinstance(world, World)
        base = env.unwrapped
        vel = np.ones_like(base.pos)
        pos, moved = world.move(base.pos.copy(), vel, base.obstacle_pos, base.obstacle_vel, 0.01)
        assert pos.shape == moved.shape == base.pos.shape
        np.testing.assert_allclose(pos, base.pos + 0.01 * vel)     # far apart: no contact


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_the_env_card_states_the_default_spaces(mod):
    """The PettingZoo-style card of each env module names its default scenario's
    observation and state shapes and horizon; they must be the env's."""
    import re
    env = mod.parallel_env()
    env.reset(seed=0)
    card = mod.__doc__
    obs, state, steps = re.search(r"obs \((\d+),\), state \((\d+),\), (\d+) steps", card).groups()
    agent = env.possible_agents[0]
    assert env.observation_space(agent).shape == (int(obs),)
    assert env.state_space.shape == (int(state),) and env.unwrapped.max_cycles == int(steps)
    d, K, M = env.unwrapped.dim, env.unwrapped.obs_layout.n_neighbors, env.unwrapped.obs_layout.n_obstacles
    own, token = 3 * d + 2, 2 * d + 2
    assert f"({own} + {token} K + {token} M,)" in card and int(obs) == own + token * (K + M)


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_the_task_spec_is_the_one_typed_definition(mod):
    """env.unwrapped.task_spec(agent) and scenarios.specs write exactly the keys of
    stt_env.task.TaskSpec, with the declared Python types."""
    import typing

    from stt_env.task import TaskSpec
    env = mod.parallel_env(scenario="random_swap", n_agents=3, dynamics="randomized")
    env.reset(seed=1)
    hints = typing.get_type_hints(TaskSpec)
    for spec in (env.unwrapped.task_spec("agent_1"),
                 scenarios.specs("random_swap", dim=env.unwrapped.dim, n_agents=3)[1]):
        assert set(spec) == set(hints)
        for key, kind in hints.items():
            assert isinstance(spec[key], kind), (key, type(spec[key]), kind)
    assert env.unwrapped.task_spec("agent_1")["g_min"] < 1.0     # the known bounds are written


def test_reset_infos_hold_the_start_state_with_the_step_types():
    """At reset the flat infos carry INFO_KEYS with the start state, typed as at a step:
    collided / action_clipped False (bools), in_target as entered (bool), the
    clearances of the start layout (not zeros), the rewards and costs 0."""
    from stt_env.env import INFO_KEYS
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3)
    _, infos = env.reset(seed=0)
    geom, entered = env.unwrapped._geom, env.unwrapped.entered.copy()
    _, _, _, _, after = env.step({a: np.zeros(2) for a in env.agents})
    for k, a in enumerate(env.possible_agents):
        info = infos[a]
        assert tuple(info) == INFO_KEYS
        assert info["collided"] is False and info["action_clipped"] is False
        assert info["in_target"] is bool(entered[k])
        assert type(info["in_target"]) is type(after[a]["in_target"]) is bool
        assert info["clearance_agents"] == pytest.approx(float(geom.clearance_aa[k])) and \
            info["clearance_agents"] > 0
        assert info["clearance_obstacles"] == float(geom.clearance_ao[k])
        assert info["reward_progress"] == 0.0 and info["cost"] == 0.0 and info["t"] == 0.0
