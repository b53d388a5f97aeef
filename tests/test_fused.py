"""The compiled step (stt_env.fused) against the code it replaces: pymunk for the
2D world, the numpy point masses, numpy's summation, the numpy reward, cost and
monitor functions; the array form of step and the lazily filled infos."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stt_env import fused, nav2d_v0, nav3d_v0
from stt_env.monitor import TRASMonitor
from stt_env.rewards import cost_terms, reward_terms
from stt_env.worlds import ContactLog, PointMass3DWorld


def _contacts(log):
    return sorted(log.agent_agent), sorted(log.agent_obstacle), sorted(log.agent_wall)


@pytest.mark.parametrize("scenario,kw,speed", [
    ("random_swap", dict(n_agents=8), 1.0), ("random_swap", dict(n_agents=10, n_obstacles=3), 3.0),
    ("narrow_passage", {}, 3.0), ("arena", {}, 2.0), ("swap_circle", dict(n_agents=6), 4.0)])
def test_compiled_2d_world_is_pymunk_bit_for_bit(scenario, kw, speed):
    """The same actions (pulled to the centre, so bodies meet, plus noise) in the
    compiled and the pymunk world: the same positions, observations, rewards and
    contacts at every step, contacts included (the case is checked to occur)."""
    envs = [nav2d_v0.parallel_env(scenario=scenario, physics=p, **kw) for p in ("compiled", "pymunk")]
    for env in envs:
        env.reset(seed=4)
    rng = np.random.default_rng(0)
    touching = 0
    for _ in range(250):
        base = envs[0].unwrapped
        pull = -base.pos / np.maximum(np.linalg.norm(base.pos, axis=1, keepdims=True), 1e-9)
        if scenario == "arena":
            pull = rng.normal(size=base.pos.shape)   # into the walls and each other
        act = speed * pull + rng.normal(scale=0.3 * speed, size=base.pos.shape)
        out = [env.step({a: act[k] for k, a in enumerate(env.agents)}) for env in envs]
        a, b = envs[0].unwrapped, envs[1].unwrapped
        np.testing.assert_array_equal(a.pos, b.pos)
        np.testing.assert_array_equal(a.x2, b.x2)
        assert out[0][1] == out[1][1]
        assert _contacts(a.world.contacts) == _contacts(b.world.contacts)
        for agent in envs[0].agents:
            np.testing.assert_array_equal(out[0][0][agent], out[1][0][agent])
        touching += a.world.contacts.count() > 0
        if not envs[0].agents:
            break
    assert touching >= 5, touching
    assert envs[0].unwrapped.monitor.summary() == envs[1].unwrapped.monitor.summary()


@given(st.integers(1, 40), st.integers(0, 6), st.booleans(), st.integers(0, 2**31 - 1))
def test_compiled_point_masses_are_the_numpy_world(n, m, walls, seed):
    """fused.move_3d is PointMass3DWorld.move (numpy) bit for bit, contacts included,
    in crowded boxes where many bodies overlap at once."""
    from stt_env import scenarios
    from stt_env.worlds import wall_arrays

    rng = np.random.default_rng(seed)
    task = scenarios.make("random_swap", dim=3, rng=seed % 7, n_agents=n)
    task.body_radius = rng.uniform(0.1, 0.6, n)
    task.walls, task.bounds = walls, np.array([[-1.5] * 3, [1.5] * 3])
    task.obstacles.radius = rng.uniform(0.1, 0.5, m)
    pos, vel = rng.uniform(-2, 2, (n, 3)), rng.normal(size=(n, 3))
    op, ov = rng.uniform(-2, 2, (m, 3)), rng.normal(size=(m, 3))
    world = PointMass3DWorld(task)
    world.obstacle_radius = task.obstacles.radius
    world.m = m
    world._reach_ao = float(task.body_radius.max()) + (float(task.obstacles.radius.max()) if m else 0.0)
    new, moved = world.move(pos, vel, op, ov, 0.05)
    w, lo, hi = wall_arrays(task, task.body_radius)
    collided = np.zeros(n, dtype=bool)
    got, got_vel, buf, count = fused.move(3, pos, vel, op, ov, 0.05, task.body_radius, task.obstacles.radius,
                                          w, 0.01, lo, hi, collided, np.empty((1, 3), np.int64), 0)
    np.testing.assert_array_equal(got, new)
    np.testing.assert_array_equal(got_vel, moved)
    log = ContactLog(n)
    log.add(buf[:count])
    assert _contacts(log) == _contacts(world.contacts)
    assert collided.tolist() == world.contacts.agents_in_contact().tolist()


@given(st.integers(0, 1200), st.floats(-30, 30), st.integers(0, 2**31 - 1))
def test_pairwise_sum_is_numpys_sum(n, scale, seed):
    a = np.random.default_rng(seed).standard_normal(n) * 10.0 ** np.random.default_rng(seed).uniform(-3, 3, n) * scale
    if seed % 3 == 0:
        a[: n // 2] = -0.0   # signed zeros: numpy's sum of -0.0 is +0.0
    assert np.float64(fused.pairwise_sum(a, 0, n)).tobytes() == a.sum().tobytes()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(4))
def test_post_step_is_the_numpy_reward_cost_and_monitor(dim, seed):
    """fused.post_step against rewards.reward_terms, rewards.cost_terms and
    TRASMonitor.record on a random state with every weight non-zero, contacts,
    agents inside and outside their targets, before and after t_c."""
    from stt_env.sensing import ObsLayout, sense

    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 30)), int(rng.integers(0, 6))
    layout = ObsLayout(dim, 3, 2)
    pos, x2, prev = rng.uniform(-3, 3, (n, dim)), rng.normal(size=(n, dim)), rng.uniform(-3, 3, (n, dim))
    target = pos + rng.normal(scale=0.5, size=(n, dim))
    t_c, social, rho = rng.uniform(0.5, 2, n), rng.uniform(0.1, 0.9, n), rng.uniform(0.1, 0.3, n)
    radius = rng.uniform(0.2, 0.8, n)
    op, ov, orad = rng.uniform(-3, 3, (m, dim)), rng.normal(size=(m, dim)), rng.uniform(0.2, 0.5, m)
    t, dt, comfort, margin = 1.0, 0.02, 0.6, 0.3
    rw = dict(zip(("progress", "reach", "collision", "late", "proximity", "obstacle_proximity", "detour",
                   "urgency", "team"), rng.uniform(-2, 5, 9)))
    cw = dict(zip(("contact", "clearance", "late"), rng.uniform(0, 3, 3)))
    prev_dist = np.linalg.norm(prev - target, axis=1)
    entered = rng.random(n) < 0.3
    collided, clipped = rng.random(n) < 0.4, rng.random(n) < 0.5
    monitor = TRASMonitor(t_c, target, radius, dt)
    monitor.last_outside[:] = rng.uniform(0, 1, n)
    log = ContactLog(n)
    for i in np.nonzero(collided)[0]:
        log.agent_wall.add(int(i))
    geom = sense(layout, t, pos, x2, target, t_c, social, rho, op, ov, orad, 2.0, comfort)
    per = monitor.record(t, pos, geom, log)
    first = per["in_target"] & ~entered
    terms = reward_terms(rw, dt, t, t_c, social, prev_dist, per["dist_to_target"], per["in_target"], first,
                         per["collided"], geom.discomfort, geom.obstacle_discomfort,
                         np.linalg.norm(pos - prev, axis=1))
    costs = cost_terms(cw, t, t_c, per["in_target"], per["collided"],
                       np.minimum(geom.clearance_aa, geom.clearance_ao), margin)
    params = np.zeros(fused.N_PARAMS)
    params[[fused.P_T, fused.P_DT, fused.P_SENSING, fused.P_CONTACT_RANGE, fused.P_COMFORT, fused.P_MARGIN]] = \
        t, dt, 2.0, 2 * rho.max() + comfort, comfort, margin
    params[fused.P_W_REWARD:fused.P_W_REWARD + 9] = list(rw.values())
    params[fused.P_W_COST:fused.P_W_COST + 3] = list(cw.values())
    mine = TRASMonitor(t_c, target, radius, dt)
    mine.last_outside[:] = monitor.last_outside
    mine.last_outside[~per["in_target"]] = rng.uniform(0, 1, (~per["in_target"]).sum())  # overwritten: t
    obs, out = np.empty((n, layout.size), np.float32), np.empty((n, fused.N_COLUMNS))
    got_entered = entered.copy()
    touched = fused.post_step(params, 3, 2, layout.token_size, pos, x2, prev, prev_dist, got_entered, target,
                              t_c, social, rho, radius, op, ov, orad, collided, clipped, obs, out,
                              mine.last_outside, mine.ever_outside_after_tc, mine.min_clearance_aa,
                              mine.min_clearance_ao, mine.contact_steps)
    assert touched == collided.any()
    np.testing.assert_array_equal(obs, geom.obs)
    names = ("progress", "reach", "collision", "late", "proximity", "obstacle_proximity", "detour", "urgency",
             "team")
    for k, name in enumerate(names):
        assert out[:, fused.C_REWARD + k].tobytes() == terms[name].astype(float).tobytes(), name
    assert out[:, fused.C_REWARD_SUM].tobytes() == sum(terms.values()).tobytes()
    for k, key in enumerate(("cost", "cost_contact", "cost_clearance", "cost_late")):
        assert out[:, fused.C_COST + k].tobytes() == np.asarray(costs[key], float).tobytes(), key
    assert (out[:, fused.C_COLLIDED] != 0).tolist() == collided.tolist()
    assert (out[:, fused.C_IN_TARGET] != 0).tolist() == per["in_target"].tolist()
    assert got_entered.tolist() == (entered | per["in_target"]).tolist()
    for key in ("last_outside", "ever_outside_after_tc", "min_clearance_aa", "min_clearance_ao", "contact_steps"):
        assert getattr(mine, key).tolist() == getattr(monitor, key).tolist(), key


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_array_actions_are_the_dict_actions(mod):
    """step(array (n, d) in possible_agents order) is step(dict), also after agents
    ended (their rows are ignored, even NaN); a wrong shape or a non-finite live row
    is refused naming it, with the state unchanged."""
    kw = dict(scenario="swap_circle" if mod is nav2d_v0 else "swap_cube", terminate_on_collision=True)
    a, b = mod.parallel_env(**kw), mod.parallel_env(**kw)
    a.reset(seed=1)
    b.reset(seed=1)
    rng = np.random.default_rng(0)
    ended = False
    for _ in range(300):
        if not a.agents:
            break
        act = -a.unwrapped.pos + rng.normal(size=a.unwrapped.pos.shape)   # to the centre: they meet
        act[~a.unwrapped.alive] = np.nan
        ra = a.step(act)
        rb = b.step({ag: act[k] for k, ag in enumerate(b.possible_agents) if ag in b.agents})
        assert ra[1] == rb[1] and ra[2] == rb[2] and ra[4] == rb[4]
        np.testing.assert_array_equal(a.unwrapped.pos, b.unwrapped.pos)
        ended |= len(a.agents) < len(a.possible_agents)
    assert ended
    a.reset(seed=2)
    pos = a.unwrapped.pos.copy()
    bad = np.zeros((len(a.possible_agents), a.unwrapped.dim))
    bad[3, 1] = np.inf
    with pytest.raises(ValueError, match="action of agent_3 is not finite"):
        a.step(bad)
    with pytest.raises(ValueError, match=r"shape \(n_agents, dim\)"):
        a.step(bad[:2])
    np.testing.assert_array_equal(a.unwrapped.pos, pos)
    assert a.unwrapped.steps == 0


def test_infos_are_filled_when_first_read():
    """The default infos hold, at their first read by any route, the values of the
    step they came from (not of a later step), as plain dicts of plain numbers."""
    import copy
    import json
    import pickle

    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=4, cost_weights={"clearance": 1.0},
                                safety_margin=50.0, comfort_distance=20.0)
    env.reset(seed=0)
    act = {a: np.ones(2) for a in env.agents}
    first = env.step(act)[4]
    arrays = {k: v.copy() for k, v in env.unwrapped.step_arrays.items()}
    second = env.step(act)[4]
    for read in (lambda i: dict(i), lambda i: {**i}, lambda i: dict(i.items()), copy.deepcopy,
                 lambda i: pickle.loads(pickle.dumps(i)), lambda i: json.loads(json.dumps(i))):
        infos = read(first if read is not copy.deepcopy else env.step(act)[4] and first)
        assert set(infos) == set(env.possible_agents)
        for k, a in enumerate(env.possible_agents):
            assert infos[a]["t"] == pytest.approx(0.02)
            assert infos[a]["cost_clearance"] == arrays["cost_clearance"][k] != 0.0
            assert type(infos[a]["collided"]) is bool
    assert second["agent_0"]["t"] == pytest.approx(0.04) and type(second["agent_0"]) is dict
