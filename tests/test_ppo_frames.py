"""Target-aligned observation frames (policies/ppo/frames.py) and their use in
the vec env and the PPO policy: rotating the world does not change what the
network sees, the two robots of narrow_passage see the same problem, and
actions come back to the world frame."""

import numpy as np
import pytest
from hypothesis import given  # examples and deadline: the profile in tests/conftest.py
from hypothesis import strategies as st

from policies.ppo.frames import action_to_world, check_frame, target_rotations, to_frame
from stt_env import nav2d_v0, nav3d_v0


def _batch(module, seed, steps=3, **kw):
    """Observations of a random_swap episode after a few random steps (neighbours close)."""
    env = module.parallel_env(scenario="random_swap", n_agents=4, **kw)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step({a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
                            for a in env.agents})
    layout = env.unwrapped.obs_layout
    return layout, np.stack([obs[a] for a in env.possible_agents]).astype(np.float64)


def _yaw(angle, dim):
    c, s = np.cos(angle), np.sin(angle)
    Q = np.eye(dim)
    Q[:2, :2] = [[c, -s], [s, c]]
    return Q


def _rotate_world(layout, obs, Q):
    """Every vector of the observation rotated by Q, written out field by field."""
    out = obs.copy()
    d = layout.dim
    for row in out:
        for base in (0, d, 2 * d):
            row[base: base + d] = Q @ row[base: base + d]
        for off, count in ((layout.nbr_offset, layout.n_neighbors), (layout.obs_offset, layout.n_obstacles)):
            for k in range(count):
                b = off + k * layout.token_size
                row[b: b + d] = Q @ row[b: b + d]
                row[b + d: b + 2 * d] = Q @ row[b + d: b + 2 * d]
    return out


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    """Load or compile the env's kernels (sensing, grid, worlds) before any example
    runs under hypothesis' deadline (a cold numba cache compiles them for a minute)."""
    for module in (nav2d_v0, nav3d_v0):
        _batch(module, 0, steps=1)


@given(angle=st.floats(-np.pi, np.pi), seed=st.integers(0, 50), three_d=st.booleans())
def test_rotating_the_world_does_not_change_the_local_observation(angle, seed, three_d):
    layout, obs = _batch(nav3d_v0 if three_d else nav2d_v0, seed)
    Q = _yaw(angle, layout.dim)
    turned = _rotate_world(layout, obs, Q)
    local = to_frame(layout, obs, target_rotations(layout, obs))
    local_turned = to_frame(layout, turned, target_rotations(layout, turned))
    np.testing.assert_allclose(local_turned, local, atol=1e-9)


@given(seed=st.integers(0, 50), three_d=st.booleans())
def test_local_frame_points_at_the_target_and_keeps_lengths_and_scalars(seed, three_d):
    layout, obs = _batch(nav3d_v0 if three_d else nav2d_v0, seed)
    R = target_rotations(layout, obs)
    np.testing.assert_allclose(np.einsum("bij,bkj->bik", R, R), np.broadcast_to(np.eye(layout.dim), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    world, local = layout.unpack(obs), layout.unpack(to_frame(layout, obs, R))
    off_w, off_l = world["target_offset"], local["target_offset"]
    np.testing.assert_allclose(off_l[:, 0], np.linalg.norm(off_w[:, :2], axis=1), atol=1e-9)
    np.testing.assert_allclose(off_l[:, 1], 0.0, atol=1e-9)
    if three_d:  # yaw only: heights are untouched
        np.testing.assert_array_equal(off_l[:, 2], off_w[:, 2])
    for key in ("pos", "vel", "nbr_rel_pos", "nbr_rel_vel", "obs_rel_pos", "obs_rel_vel"):
        np.testing.assert_allclose(np.linalg.norm(local[key], axis=-1), np.linalg.norm(world[key], axis=-1),
                                   atol=1e-9)
    for key in ("time_to_go", "social", "nbr_social", "nbr_mask", "obs_radius", "obs_mask"):
        np.testing.assert_array_equal(local[key], world[key])
    # back to the world: R.T undoes R, for observations and actions alike
    back = to_frame(layout, to_frame(layout, obs, R), np.transpose(R, (0, 2, 1)))
    np.testing.assert_allclose(back, obs, atol=1e-9)
    a = np.random.default_rng(seed).uniform(-1, 1, (obs.shape[0], layout.dim))
    np.testing.assert_allclose(action_to_world(np.einsum("bij,bj->bi", R, a), R), a, atol=1e-12)


def test_both_robots_of_the_passage_see_the_same_problem():
    """The point of the frame (docs/ppo/README.md, runs 10 and 13): heading -x and
    heading +x through the gap are one skill. On the axis, the two robots' local
    observations agree up to their social indices and the order of equidistant
    wall balls (the attention over tokens does not see order)."""
    env = nav2d_v0.parallel_env(scenario="narrow_passage", gap=0.8, sensing_range=8.0)
    obs, _ = env.reset(seed=0)
    layout = env.unwrapped.obs_layout
    world = np.stack([obs[a] for a in env.possible_agents]).astype(np.float64)
    local = [layout.unpack(r) for r in to_frame(layout, world, target_rotations(layout, world))]
    raw = [layout.unpack(r) for r in world]
    assert not np.allclose(raw[0]["target_offset"], raw[1]["target_offset"])  # opposite in the world
    for key in ("pos", "vel", "target_offset", "time_to_go", "nbr_rel_pos", "nbr_rel_vel"):
        np.testing.assert_allclose(local[0][key], local[1][key], atol=1e-6, err_msg=key)
    tokens = [np.array(sorted(map(tuple, np.round(lo["obs_tokens"], 5)))) for lo in local]
    np.testing.assert_allclose(tokens[0], tokens[1], atol=1e-5)


def test_unknown_frame_is_an_error():
    assert check_frame("target") == "target"
    with pytest.raises(ValueError, match="frame must be one of"):
        check_frame("body")


pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")


def _passage(**kw):
    return lambda: nav2d_v0.parallel_env(scenario="narrow_passage", gap=0.8, lateral_jitter=1.0, **kw)


def test_vec_env_in_the_target_frame_fixes_the_frame_per_episode_and_turns_actions_back():
    from policies.ppo import ParallelEnvVec

    venv = ParallelEnvVec(_passage(max_cycles=12), n_envs=1, seed=4, frame="target")
    ref = _passage(max_cycles=12)()  # the same episodes, driven in the world frame by hand
    layout = ref.unwrapped.obs_layout

    def world_obs(obs):
        return np.stack([obs[a] for a in ref.possible_agents])

    got = venv.reset()
    first = world_obs(ref.reset(seed=4)[0])
    R = target_rotations(layout, first)
    np.testing.assert_allclose(got, to_frame(layout, first, R), atol=1e-6)
    forward = np.tile([[1.0, 0.0]], (2, 1)).astype(np.float32)  # "towards my target", for both robots
    high = np.array([ref.action_space(a).high for a in ref.possible_agents])
    u = np.clip(action_to_world(forward * high, R), -high, high).astype(np.float32)
    assert u[0, 0] > 0 > u[1, 0]  # opposite world actions: the robots face each other
    for step in range(12):  # max_cycles = 12: the frame stays the one of the reset throughout
        got, _, dones, infos = venv.step(forward)
        obs, _, _, trunc, _ = ref.step({a: u[k] for k, a in enumerate(ref.possible_agents)})
        now = world_obs(obs)
        if step < 11:
            assert not dones.any()
            np.testing.assert_allclose(got, to_frame(layout, now, R), atol=1e-5)
    assert dones.all() and all(trunc.values())
    gained = np.linalg.norm(layout.unpack(first)["target_offset"], axis=1) - \
        np.linalg.norm(layout.unpack(now)["target_offset"], axis=1)
    assert np.all(gained > 0.3)  # both robots moved towards their own targets
    term = np.stack([i["terminal_observation"] for i in infos])
    np.testing.assert_allclose(term, to_frame(layout, now, R), atol=1e-5)  # the ending episode's frame
    second = world_obs(ref.reset()[0])  # both continue their env's RNG: a new layout, a new frame
    np.testing.assert_allclose(got, to_frame(layout, second, target_rotations(layout, second)), atol=1e-5)
    assert not np.allclose(target_rotations(layout, second), R)


def test_policy_in_the_target_frame_acts_through_the_frame():
    from stable_baselines3 import PPO

    from policies.ppo import ParallelEnvVec, PPOPolicy, SocialAttentionExtractor, extractor_kwargs

    venv = ParallelEnvVec(_passage(), n_envs=1, seed=0, frame="target")
    layout = venv.layout
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu",
                policy_kwargs=dict(features_extractor_class=SocialAttentionExtractor,
                                   features_extractor_kwargs=extractor_kwargs(layout, embed_dim=8, n_heads=2),
                                   net_arch=dict(pi=[8], vf=[8])))
    env = _passage()()
    pol = PPOPolicy(env, model=model, frame="target")
    obs, infos = env.reset(seed=3)
    pol.reset(obs, infos)
    first = np.stack([obs[a] for a in env.possible_agents])
    R = target_rotations(layout, first)
    high = np.array([env.action_space(a).high for a in env.possible_agents])
    for _ in range(2):
        acts = pol.act(obs)
        batch = np.stack([obs[a] for a in env.possible_agents]).astype(np.float32)
        raw, _ = model.predict(to_frame(layout, batch, R), deterministic=True)
        want = np.clip(action_to_world(np.clip(raw, -1, 1) * high, R), -high, high)
        np.testing.assert_allclose(np.stack([acts[a] for a in env.possible_agents]), want, atol=1e-5)
        obs, *_ = env.step(acts)
        pol._count = 0  # re-decide at the next call, to check the frame did not move
    with pytest.raises(ValueError, match="frame must be one of"):
        PPOPolicy(env, model=model, frame="ego")
    with pytest.raises(ValueError, match="frame must be one of"):
        ParallelEnvVec(_passage(), frame="ego")
