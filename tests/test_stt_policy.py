"""STTPolicy end to end: a tiny integrator world (unknown input gain) and, when
available, the real stt_env swap_circle episode."""
from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

from policies.stt import STTConfig, STTPolicy, check_assumptions
from stt_env.scenarios import specs


def swap_circle_tasks(**kw):
    """The paper's 2D study as the env publishes it (one source: stt_env.scenarios)."""
    return specs("swap_circle", **kw)


def swap_cube_tasks():
    return specs("swap_cube")


class FakeLayout:
    """pos, vel, target_offset, time_to_go, social, nbr (K), obs (M)."""
    def __init__(self, dim, K, M):
        self.dim, self.K, self.M = dim, K, M
        d = dim
        self.fields = [("pos", (d,)), ("vel", (d,)), ("target_offset", (d,)), ("time_to_go", (1,)),
                       ("social", (1,)), ("nbr_rel_pos", (K, d)), ("nbr_rel_vel", (K, d)),
                       ("nbr_social", (K,)), ("nbr_mask", (K,)), ("obs_rel_pos", (M, d)),
                       ("obs_rel_vel", (M, d)), ("obs_radius", (M,)), ("obs_mask", (M,))]
        self.size = sum(int(np.prod(s)) for _, s in self.fields)
    def unpack(self, v):
        v = np.asarray(v); lead = v.shape[:-1]; out = {}; i = 0
        for name, shape in self.fields:
            k = int(np.prod(shape)); out[name] = v[..., i:i+k].reshape(lead + shape); i += k
        return out
    def pack(self, **parts):
        n = next(iter(parts.values())).shape[0]
        out = np.zeros((n, self.size), np.float32); i = 0
        for name, shape in self.fields:
            k = int(np.prod(shape))
            if name in parts: out[:, i:i+k] = np.asarray(parts[name]).reshape(n, k)
            i += k
        return out

class FakeEnv:
    """Integrator world: order 1 (x' = g u + w) or order 2 (x'' = g u + w); unknown g to the policy."""
    def __init__(self, tasks, obstacles=None, obstacle_radii=None, M=4, K=4, gain=1.0, sensing=4.0):
        self.tasks = tasks; self.n = len(tasks); self.dim = len(tasks[0]["start"])
        self.possible_agents = [f"agent_{k}" for k in range(self.n)]
        self.obs_layout = FakeLayout(self.dim, K, M); self.unwrapped = self
        self.obstacles = np.zeros((0, self.dim)) if obstacles is None else np.asarray(obstacles, float)
        self.obstacle_radii = np.zeros(0) if obstacle_radii is None else np.asarray(obstacle_radii, float)
        self.M = M; self.gain = gain; self.sensing = sensing
    def reset(self):
        self.t = 0.0
        self.pos = np.array([t["start"] for t in self.tasks], float)
        self.vel = np.zeros_like(self.pos)
        return self._obs(), {a: {"task": t} for a, t in zip(self.possible_agents, self.tasks)}
    def _obs(self):
        n, d, M = self.n, self.dim, self.M
        rel = np.zeros((n, M, d)); rad = np.zeros((n, M)); mask = np.zeros((n, M))
        for k in range(n):
            if len(self.obstacles):
                diff = self.obstacles - self.pos[k]
                surf = np.linalg.norm(diff, axis=1) - self.obstacle_radii
                order = [j for j in np.argsort(surf) if surf[j] <= self.sensing][:M]
                for s, j in enumerate(order):
                    rel[k, s] = diff[j]; rad[k, s] = self.obstacle_radii[j]; mask[k, s] = 1
        t_c = np.array([t["t_c"] for t in self.tasks])
        targets = np.array([t["target"] for t in self.tasks])
        social = np.array([t["social"] for t in self.tasks])
        vec = self.obs_layout.pack(pos=self.pos, vel=self.vel, target_offset=targets - self.pos,
                                   time_to_go=(t_c - self.t)[:, None], social=social[:, None], obs_rel_pos=rel,
                                   obs_radius=rad, obs_mask=mask)
        return {a: vec[k] for k, a in enumerate(self.possible_agents)}
    def step(self, actions):
        dt = self.tasks[0]["dt"]
        u = np.array([actions[a] for a in self.possible_agents], float)
        order = np.array([t["order"] for t in self.tasks])
        lo = np.array([t["action_low"] for t in self.tasks]); hi = np.array([t["action_high"] for t in self.tasks])
        assert np.all(u >= lo - 1e-5) and np.all(u <= hi + 1e-5)
        acc = np.where(order[:, None] == 2, self.gain * u, 0.0)
        vel1 = np.where(order[:, None] == 1, self.gain * u, self.vel + dt * acc)
        self.pos = self.pos + dt * np.where(order[:, None] == 1, vel1, 0.5 * (self.vel + vel1))
        self.vel = vel1
        self.t += dt
        return self._obs()


def _run(env, policy=None, seconds=None):
    obs, infos = env.reset()
    policy = policy or STTPolicy(env)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the paper preset's h1 t_c < 1 warning
        policy.reset(obs, infos)
    horizon = seconds or max(t["t_c"] for t in env.tasks) + 1.0
    min_body_gap = np.inf
    radii = np.array([t["body_radius"] for t in env.tasks])
    reached = np.zeros(env.n, dtype=bool)
    for _ in range(int(round(horizon / env.tasks[0]["dt"]))):
        obs = env.step(policy.act(obs))
        dist = np.linalg.norm(env.pos[:, None] - env.pos[None], axis=-1)
        np.fill_diagonal(dist, np.inf)
        min_body_gap = min(min_body_gap, (dist - radii[:, None] - radii[None]).min())
        if len(env.obstacles):
            surface = np.linalg.norm(env.pos[:, None] - env.obstacles[None], axis=-1)
            min_body_gap = min(min_body_gap, (surface - env.obstacle_radii - radii[:, None]).min())
        t_c = np.array([t["t_c"] for t in env.tasks])
        miss = np.linalg.norm(env.pos - np.array([t["target"] for t in env.tasks]), axis=1)
        late = env.t >= t_c
        reached |= late & (miss <= np.array([t["target_radius"] for t in env.tasks]))
        assert np.all(~late | (miss <= np.array([t["target_radius"] for t in env.tasks])))
    return policy, min_body_gap, reached


def _feasible(tasks, g_min=1.0):
    """The tasks with their known input-gain bound and each t_c raised to the
    minimum feasible one (policies.stt.feasibility): the tests below are about
    the guarantees, which only a feasible task can have."""
    from policies.stt import feasibility
    for tk in tasks:
        tk["g_min"] = g_min
        tk["t_c"] = max(tk["t_c"], feasibility(tk).t_c_min)
    return tasks


@pytest.mark.parametrize("gain", [0.8, 1.6])
def test_swap_circle_order1_unknown_gain(gain):
    policy, gap, reached = _run(FakeEnv(_feasible(swap_circle_tasks(), min(gain, 1.0)), gain=gain))
    d = policy.diagnostics
    assert gap > 0 and reached.all()
    assert d.left_tube_steps == 0 and d.barrier_violations == 0
    assert d.worst_tube_gap > 0 and d.worst_radius > 0 and d.worst_error_ratio < 1
    centres, radii = policy.tubes
    assert centres.shape == (8, 2) and radii.shape == (8,)


def test_swap_cube_order2():
    policy, gap, reached = _run(FakeEnv(_feasible(swap_cube_tasks()), gain=1.0))
    d = policy.diagnostics
    assert gap > 0 and reached.all() and d.left_tube_steps == 0 and d.worst_tube_gap > 0


def test_auto_rule_with_static_obstacles_and_layout_only():
    """Unknown scenario -> auto rule; policy built from layout + agent names only."""
    tasks = swap_circle_tasks(n_agents=4, circle_radius=4.0, ball_radius=1.0, body_radius=0.15)
    for tk in tasks:
        tk["scenario"] = "custom"
        tk["sensing_range"] = 3.0
    # obstacles beside the straight paths (an obstacle dead on a head-on path can trap
    # the centre: the repulsion cancels the goal term -- see the report / narrow passage)
    env = FakeEnv(tasks, obstacles=[[-1.8, -1.2], [1.5, 1.5]], obstacle_radii=[0.4, 0.3],
                  sensing=3.0)
    policy = STTPolicy(obs_layout=env.obs_layout, agents=env.possible_agents)
    policy, gap, reached = _run(env, policy)
    d = policy.diagnostics
    assert gap > 0 and reached.all()
    assert d.worst_obstacle_gap > 0 and d.worst_tube_gap > 0 and d.barrier_violations == 0


def _tasks_layout():
    tasks = swap_circle_tasks()
    env = FakeEnv(tasks)
    obs, infos = env.reset()
    return env, obs, infos


@pytest.mark.parametrize("breaker, rule", [
    (lambda tk: tk[1].update(target=tk[0]["target"] + [0.5, 0.0]), "Assumption 3"),
    (lambda tk: [t.update(target_radius=0.5) for t in tk], "Assumption 3"),
    (lambda tk: [t.update(body_radius=0.7) for t in tk], "body radius"),
    (lambda tk: tk[2].update(social=1.0), "SIF"),
])
def test_assumption_violations_raise(breaker, rule):
    env, obs, infos = _tasks_layout()
    breaker([infos[a]["task"] for a in env.possible_agents])
    obs = env._obs()   # the env observes the broken task (else the policy refuses the mismatch)
    with pytest.raises(ValueError, match=rule), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        STTPolicy(env).reset(obs, infos)


def test_initial_output_outside_tube_raises():
    env, obs, infos = _tasks_layout()
    env.pos[3] += [0.95, 0.0]                              # outside Gamma(0) = B(s, 0.9)
    obs = env._obs()
    with pytest.raises(ValueError, match="Assumption 3"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        STTPolicy(env).reset(obs, infos)


def test_preset_follows_scenario_and_auto_rule_is_admissible():
    tasks = swap_circle_tasks()
    cfg = STTConfig.for_tasks(tasks).resolve(tasks)
    assert np.allclose(cfg.h1, [0.22, 0.15, 0.13, 0.13, 0.12, 0.12, 0.12, 0.12])
    assert np.allclose(cfg.nu, 50 / 0.9) and np.allclose(cfg.hhat2, 0.04)
    cube = STTConfig.for_tasks(swap_cube_tasks()).resolve(swap_cube_tasks())
    assert np.allclose(cube.h1, [0.07] + [0.06] * 7) and np.allclose(cube.hhat3, 0.002)
    custom = copy.deepcopy(tasks)
    for tk in custom:
        tk["scenario"] = "whatever"
    auto = STTConfig.for_tasks(custom).resolve(custom)
    assert np.all(auto.h1 * np.array([t["t_c"] for t in custom]) > 1)
    assert np.all(auto.r_min > np.array([t["body_radius"] for t in custom]))
    check_assumptions(custom, auto)                        # must not raise


def test_real_env_swap_circle_episode():
    nav2d_v0 = pytest.importorskip("stt_env.nav2d_v0")
    from policies import make_policy

    env = nav2d_v0.parallel_env(scenario="swap_circle")
    obs, infos = env.reset(seed=0)
    policy = make_policy("stt", env)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy.reset(obs, infos)
    for _ in range(2000):
        if not env.agents:
            break
        obs, _, _, _, infos = env.step(policy.act(obs))
    summary = env.unwrapped.monitor.summary()
    assert summary["collision_free"] and summary["all_reached_by_tc"]
    assert policy.diagnostics.left_tube_steps == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_deepcopy_and_pickle_of_a_running_policy_continue_identically(dim):
    """A copy (deepcopy or pickle) taken mid-episode acts bit-identically to the
    original on the same observations: tubes, tube velocities, neighbour list, funnels
    and the episode's diagnostics all come along (the workspace views are rebound)."""
    import pickle

    from policies import make_policy
    from stt_env import nav2d_v0, nav3d_v0
    env = (nav2d_v0 if dim == 2 else nav3d_v0).parallel_env(scenario="random_swap", n_agents=6)
    obs, infos = env.reset(seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = make_policy("stt", env)
        policy.reset(obs, infos)
    for _ in range(60):
        obs, *_ = env.step(policy.act(obs))
    copies = [copy.deepcopy(policy), pickle.loads(pickle.dumps(policy))]
    for _ in range(60):
        actions = policy.act(obs)
        for other in copies:
            theirs = other.act(obs)
            assert all(np.array_equal(actions[a], theirs[a]) for a in actions)
            assert np.array_equal(other.tubes[0], policy.tubes[0])
            assert other.diagnostics.summary() == policy.diagnostics.summary()
        obs, *_ = env.step(actions)
    assert copies[0]._k_centres.base is not policy._k_centres.base   # a copy, not a share


def test_every_preset_names_a_real_scenario():
    """STT presets are picked by the task's scenario name: a preset whose key is not a
    scenario (a typo, a renamed scenario) would silently never be used."""
    from policies.stt import PRESETS
    from stt_env import scenarios
    assert PRESETS and set(PRESETS) <= set(scenarios.names())
