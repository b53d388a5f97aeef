"""Any layout, one checkpoint (issue 14): a checkpoint runs on every env of its
world whatever n_agents, obs_neighbors and obs_obstacles; the tokens it did not
train on are masked; the wrong world or order of dynamics is a ValueError.
Tiny untrained models, so this runs in seconds."""

import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from policies.ppo import PPOPolicy, repack  # noqa: E402
from stt_env import nav2d_v0, nav3d_v0  # noqa: E402
from stt_env.sensing import ObsLayout  # noqa: E402


def _tiny_checkpoint(tmp_path, dim=2, K=3, M=1, extra=None):
    """An untrained model with layout (dim, K, M), saved with its config like train_ppo does."""
    from policies.ppo import ParallelEnvVec
    from train.train_ppo import build_model, build_parser, config_from_args, make_env

    argv = ["--dim", str(dim), "--n-agents", "3", "--embed-dim", "8", "--net-arch", "8", "--n-steps", "8",
            "--batch-size", "24", "--seed", "0", "--action-repeat", "1",
            "--env-kw", f"obs_neighbors={K}", "--env-kw", f"obs_obstacles={M}"]
    cfg = config_from_args(build_parser().parse_args(argv))
    venv = ParallelEnvVec(lambda: make_env(cfg), n_envs=1, seed=0)
    model = build_model(cfg, venv, venv.envs[0].unwrapped.obs_layout)
    path = tmp_path / f"tiny_{dim}d.zip"
    model.save(path)
    config = {"obs_layout": {"dim": dim, "n_neighbors": K, "n_obstacles": M}, "order": {2: 1, 3: 2}[dim],
              "action_repeat": 1, "frame": "world", **(extra or {})}
    path.with_suffix(".json").write_text(json.dumps(config))
    return path


def test_repack_keeps_the_nearest_tokens_and_masks_the_rest():
    kw = dict(scenario="random_swap", n_agents=8, n_obstacles=2, sensing_range=30.0)  # all in range
    small = nav2d_v0.parallel_env(obs_neighbors=3, obs_obstacles=1, **kw)
    big = nav2d_v0.parallel_env(obs_neighbors=7, obs_obstacles=2, **kw)
    o_small, _ = small.reset(seed=3)
    o_big, _ = big.reset(seed=3)
    ls, lb = small.unwrapped.obs_layout, big.unwrapped.obs_layout
    A = np.stack([o_small[a] for a in small.agents])
    B = np.stack([o_big[a] for a in big.agents])
    assert lb.unpack(B)["nbr_mask"].sum() > ls.unpack(A)["nbr_mask"].sum()  # the big one sees more
    np.testing.assert_array_equal(repack(B, lb, ls), A)  # down: exactly the env's own smaller layout
    up = repack(A, ls, lb)  # up: padded slots are zero, mask 0
    view = lb.unpack(up)
    np.testing.assert_array_equal(view["nbr_tokens"][:, :3], ls.unpack(A)["nbr_tokens"])
    assert not view["nbr_tokens"][:, 3:].any() and not view["obs_tokens"][:, 1:].any()
    with pytest.raises(ValueError, match="different worlds"):
        repack(A, ls, ObsLayout(3, 3, 1))


def test_attention_ignores_masked_tokens():
    import torch as th

    from policies.ppo import SocialAttentionExtractor

    lay = ObsLayout(2, 4, 2)
    import gymnasium

    fx = SocialAttentionExtractor(gymnasium.spaces.Box(-np.inf, np.inf, (lay.size,)), 2, 4, 2, embed_dim=8,
                                  n_heads=2)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(3, lay.size)).astype(np.float32)
    view = lay.unpack(obs)
    view["nbr_mask"][:] = [1, 1, 0, 0]
    view["obs_mask"][:] = [1, 0]
    garbage = obs.copy()
    gview = lay.unpack(garbage)
    gview["nbr_tokens"][:, 2:, :-1] = 99.0  # masked slots: any content
    gview["obs_tokens"][:, 1:, :-1] = -7.0
    with th.no_grad():
        a, b = fx(th.as_tensor(obs)), fx(th.as_tensor(garbage))
    th.testing.assert_close(a, b)
    gview["nbr_tokens"][:, 1, 0] += 1.0  # a live token does matter
    with th.no_grad():
        assert not th.allclose(fx(th.as_tensor(garbage)), a)


@pytest.mark.parametrize("n_agents, env_kw", [(2, {}), (8, {}), (8, {"obs_neighbors": 10}),
                                              (5, {"n_obstacles": 2, "obs_obstacles": 4})])
def test_one_checkpoint_runs_at_any_layout_of_its_world(tmp_path, n_agents, env_kw):
    path = _tiny_checkpoint(tmp_path, K=3, M=1)
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=n_agents, max_cycles=12, **env_kw)
    pol = PPOPolicy(env, path=path)
    assert pol.net_layout == ObsLayout(2, 3, 1) and pol.layout == env.unwrapped.obs_layout
    obs, infos = env.reset(seed=1)
    pol.reset(obs, infos)
    while env.agents:
        acts = pol.act(obs)
        assert set(acts) == set(env.agents)
        for a, u in acts.items():
            assert u.shape == (2,) and np.all(np.abs(u) <= env.action_space(a).high)
        obs, *_ = env.step(acts)


def test_repacked_policy_acts_as_on_the_training_layout(tmp_path):
    """Same state, env with more slots: the same actions as on the training layout."""
    path = _tiny_checkpoint(tmp_path, K=3, M=0)
    kw = dict(scenario="random_swap", n_agents=8, sensing_range=30.0)  # every slot filled
    envs = [nav2d_v0.parallel_env(obs_neighbors=k, obs_obstacles=0, **kw) for k in (3, 7)]
    acts = []
    for env in envs:
        pol = PPOPolicy(env, path=path)
        obs, infos = env.reset(seed=4)
        pol.reset(obs, infos)
        acts.append(pol.act(obs))
    for a in acts[0]:
        np.testing.assert_array_equal(acts[0][a], acts[1][a])
    # without the re-packing the extra tokens would change the actions: the K = 3
    # network on the K = 7 observation's first tokens, with the 4 more sensed, differs
    env = envs[1]
    pol = PPOPolicy(env, path=path)
    obs, infos = env.reset(seed=4)
    far = {a: o.copy() for a, o in obs.items()}
    lay = env.unwrapped.obs_layout
    for o in far.values():
        lay.unpack(o)["nbr_rel_pos"][:3] *= 2.0  # the 3 nearest moved: the network must see it
    pol.reset(obs, infos)
    moved = pol.act(far)
    assert any(not np.array_equal(moved[a], acts[1][a]) for a in moved)


def test_wrong_world_or_order_is_an_error(tmp_path):
    p2 = _tiny_checkpoint(tmp_path, dim=2, K=2, M=0)
    with pytest.raises(ValueError, match="trained in the 2D world, env is 3D"):
        PPOPolicy(nav3d_v0.parallel_env(scenario="random_swap", n_agents=3), path=p2)
    with pytest.raises(ValueError, match="order 1 .velocity actions.*order \\[2\\]"):
        PPOPolicy(nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, order=2), path=p2)
    p3 = _tiny_checkpoint(tmp_path, dim=3, K=2, M=0)
    env3 = nav3d_v0.parallel_env(scenario="random_swap", n_agents=4)
    assert PPOPolicy(env3, path=p3).net_layout.dim == 3  # order 2, the 3D default
    with pytest.raises(ValueError, match="order 2 .acceleration actions"):
        PPOPolicy(nav3d_v0.parallel_env(scenario="random_swap", n_agents=4, order=1), path=p3)


def test_act_is_one_batched_forward_pass_for_all_agents(tmp_path, monkeypatch):
    """Both backends: one call of the network for all 20 agents per decision."""
    from policies.ppo import network

    path = _tiny_checkpoint(tmp_path, K=3, M=0)
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=20)
    obs, infos = env.reset(seed=0)
    torch_pol = PPOPolicy(env, path=path, backend="torch")
    batches = []
    torch_pol.model.policy.features_extractor.register_forward_hook(
        lambda m, inp, out: batches.append(inp[0].shape))
    torch_pol.reset(obs, infos)
    torch_pol.act(obs)
    assert batches == [(20, torch_pol.net_layout.size)]
    calls = []
    kernel = network.kernels.policy_act
    monkeypatch.setattr(network.kernels, "policy_act", lambda o, *a: calls.append(o.shape) or kernel(o, *a))
    pol = PPOPolicy(env, path=path)
    pol.reset(obs, infos)
    pol.act(obs)
    assert pol.backend == "numpy" and calls == [(20, env.unwrapped.obs_layout.size)]
