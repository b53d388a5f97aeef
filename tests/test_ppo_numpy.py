"""The torch-free PPO actor (policies/ppo/network.py, kernels.py, export.py): the
compiled forward pass agrees with the SB3/torch network, ignores masked slots,
attends to the null key alone when nothing is sensed, gives the same bits for
a row whatever batch it is in, and `policies.ppo` acts with torch absent."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.ppo import SHIPPED, ActorNetwork, PPOPolicy, kernels
from stt_env import nav2d_v0, nav3d_v0
from stt_env.sensing import ObsLayout

ROOT = Path(__file__).resolve().parents[1]
MODULES = {2: nav2d_v0, 3: nav3d_v0}
# |numpy - torch| on the mean action (units of the normalised action, |a| ~ 1): float32 layers
# summed in another order, and tanh within 4e-7 of the exact one (torch: 3e-8)
ATOL = 2e-5


def _observations(dim: int, n: int, seed: int, env_kw=None, steps: int = 30) -> tuple:
    """Real observations of ``random_swap`` after ``steps`` nominal steps: (env, obs)."""
    from policies import make_policy

    env = MODULES[dim].parallel_env(scenario="random_swap", n_agents=n, **(env_kw or {}))
    obs, infos = env.reset(seed=seed)
    nominal = make_policy("nominal", env)
    nominal.reset(obs, infos)
    for _ in range(steps):
        obs, *_ = env.step(nominal.act(obs))
    return env, obs


def _batch(net: ActorNetwork, env, obs) -> np.ndarray:
    from policies.ppo.repack import repack

    stacked = np.stack([obs[a] for a in env.agents]).astype(np.float64)
    return repack(stacked, env.unwrapped.obs_layout, net.layout)


def _random_attention_network(d=2, K=3, M=2, E=8, H=2, hidden=(8,), seed=0) -> ActorNetwork:
    """An attention actor with random weights (no torch): every term matters."""
    rng = np.random.default_rng(seed)
    tok, own = 2 * d + 2, 3 * d + 2
    a = {"own_scale": rng.uniform(0.1, 1.0, own), "null_key": rng.normal(size=(1, 1, E)),
         "attn.in_proj_weight": rng.normal(size=(3 * E, E)), "attn.in_proj_bias": rng.normal(size=3 * E),
         "attn.out_proj.weight": rng.normal(size=(E, E)), "attn.out_proj.bias": rng.normal(size=E),
         "log_std": np.full(d, -1.0)}
    for name, width in (("own_net", own), ("nbr_net", tok), ("obs_net", tok)):
        a[f"{name}.0.weight"], a[f"{name}.0.bias"] = rng.normal(size=(E, width)), rng.normal(size=E)
        a[f"{name}.2.weight"], a[f"{name}.2.bias"] = rng.normal(size=(E, E)), rng.normal(size=E)
    sizes = [2 * E, *hidden]
    for i in range(len(hidden)):
        a[f"pi.{i}.weight"], a[f"pi.{i}.bias"] = rng.normal(size=(sizes[i + 1], sizes[i])), rng.normal(size=sizes[i + 1])
    a["action.weight"], a["action.bias"] = rng.normal(size=(d, sizes[-1])), rng.normal(size=d)
    meta = {"kind": "attention", "dim": d, "n_neighbors": K, "n_obstacles": M, "embed_dim": E, "n_heads": H,
            "pos_scale": 5.0, "vel_scale": 3.0, "activation": "tanh"}
    return ActorNetwork({k: np.asarray(v, np.float32) for k, v in a.items()}, meta)


def _garbage_in_masked_slots(layout: ObsLayout, obs: np.ndarray, rng) -> np.ndarray:
    out = obs.copy()
    view = layout.unpack(out)
    for kind in ("nbr", "obs"):
        tokens = view[f"{kind}_tokens"]
        masked = view[f"{kind}_mask"] < 0.5
        tokens[..., :-1][masked] = rng.normal(scale=50.0, size=tokens[..., :-1][masked].shape)
    return out


# --- elementary functions ------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(st.floats(-740.0, 700.0))
def test_exp_is_within_a_few_ulp_of_the_exact_one(x):
    assert math.isclose(kernels.exp(x), math.exp(x), rel_tol=1e-15, abs_tol=0.0) or \
        abs(kernels.exp(x) - math.exp(x)) <= 4 * math.ulp(math.exp(x))


def test_tanh_approximations_stay_within_their_stated_error():
    x = np.linspace(-12.0, 12.0, 200_001)
    exact = np.tanh(x)
    approx32 = np.array([kernels.tanh32(np.float32(v)) for v in x[::50]], np.float64)
    assert np.abs(approx32 - exact[::50]).max() < 4e-7
    approx64 = np.array([kernels.tanh(v) for v in x[::50]])
    assert np.abs(approx64 - exact[::50]).max() < 1e-14
    assert kernels.tanh(-3.0) == -kernels.tanh(3.0) and kernels.tanh(0.0) == 0.0


def test_folded_output_projection_is_the_product():
    rng = np.random.default_rng(1)
    E, H1 = 6, 5
    w1, b1, wo, bo = rng.normal(size=(H1, 2 * E)), rng.normal(size=H1), rng.normal(size=(E, E)), rng.normal(size=E)
    w, b = kernels.fold_output_projection(w1, b1, wo, bo, E)
    q, o = rng.normal(size=E), rng.normal(size=E)
    np.testing.assert_allclose(w @ np.concatenate([q, o]) + b, w1 @ np.concatenate([q, wo @ o + bo]) + b1,
                               rtol=1e-12, atol=1e-12)


# --- masks, null key, batches (no torch) ---------------------------------

@pytest.mark.parametrize("dim", sorted(SHIPPED))
def test_masked_slots_are_ignored_and_live_ones_matter(dim):
    net = ActorNetwork.load(SHIPPED[dim])
    env, obs = _observations(dim, 8, seed=5, env_kw={"sensing_range": 4.0})
    batch = _batch(net, env, obs)
    view = net.layout.unpack(batch)
    assert view["nbr_mask"].sum() > 0 and (view["nbr_mask"] < 0.5).sum() > 0  # both kinds present
    rng = np.random.default_rng(0)
    base = net.mean(batch)
    assert np.array_equal(net.mean(_garbage_in_masked_slots(net.layout, batch, rng)), base)
    live = np.argwhere(view["nbr_mask"] > 0.5)[0]
    moved = batch.copy()
    net.layout.unpack(moved)["nbr_rel_pos"][live[0], live[1]] += 1.0
    assert not np.array_equal(net.mean(moved)[live[0]], base[live[0]])


def test_nothing_sensed_attends_to_the_null_key_alone():
    """All slots masked: the attention output is W_v null + b_v whatever the slots
    hold (finite, no NaN), and a network whose null key differs acts differently."""
    net = _random_attention_network()
    lay = net.layout
    rng = np.random.default_rng(2)
    obs = rng.normal(size=(4, lay.size))
    view = lay.unpack(obs)
    view["nbr_mask"][:] = 0.0
    view["obs_mask"][:] = 0.0
    out = net.mean(obs)
    assert np.isfinite(out).all()
    assert np.array_equal(net.mean(_garbage_in_masked_slots(lay, obs, rng)), out)
    # by hand: features [q, W_o (W_v null + b_v) + b_o], then the actor MLP
    a = {k: np.asarray(v, np.float64) for k, v in net.arrays.items()}
    E = net.meta["embed_dim"]
    own = obs[:, : lay.own_size] * a["own_scale"]
    q = np.maximum(np.maximum(own @ a["own_net.0.weight"].T + a["own_net.0.bias"], 0) @ a["own_net.2.weight"].T
                   + a["own_net.2.bias"], 0)
    v = a["attn.in_proj_weight"][2 * E:] @ a["null_key"].ravel() + a["attn.in_proj_bias"][2 * E:]
    att = a["attn.out_proj.weight"] @ v + a["attn.out_proj.bias"]
    h = np.tanh(np.concatenate([q, np.broadcast_to(att, q.shape)], axis=1) @ a["pi.0.weight"].T + a["pi.0.bias"])
    np.testing.assert_allclose(out, h @ a["action.weight"].T + a["action.bias"], atol=1e-4, rtol=1e-4)
    other = _random_attention_network()
    other.arrays["null_key"] = other.arrays["null_key"] + 1.0
    assert not np.allclose(ActorNetwork(other.arrays, other.meta).mean(obs), out)


@pytest.mark.parametrize("dim", sorted(SHIPPED))
def test_a_row_gives_the_same_bits_in_any_batch(dim):
    net = ActorNetwork.load(SHIPPED[dim])
    env, obs = _observations(dim, 20, seed=7, env_kw={"n_obstacles": 3})
    batch = _batch(net, env, obs)
    whole = net.mean(batch)
    for k in (0, 7, 19):
        assert np.array_equal(net.mean(batch[k: k + 1])[0], whole[k])
    assert np.array_equal(net.mean(batch[::-1]), whole[::-1])
    assert np.array_equal(net.mean(batch), whole)  # and the same twice


def test_exported_file_round_trips_and_bad_files_are_named(tmp_path):
    net = _random_attention_network(seed=3)
    path = net.save(tmp_path / "actor.npz")
    again = ActorNetwork.load(path)
    obs = np.random.default_rng(4).normal(size=(3, net.obs_size))
    assert again.meta == net.meta and np.array_equal(again.mean(obs), net.mean(obs))
    bad = dict(net.meta, kind="transformer")
    with pytest.raises(ValueError, match="kind 'transformer'"):
        ActorNetwork(net.arrays, bad)
    missing = {k: v for k, v in net.arrays.items() if k != "null_key"}
    with pytest.raises(ValueError, match="lacks the array 'null_key'"):
        ActorNetwork(missing, net.meta)
    np.savez(tmp_path / "plain.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match=r"plain\.npz has no meta"):
        ActorNetwork.load(tmp_path / "plain.npz")


def test_policy_imports_and_acts_with_torch_absent():
    """A fresh interpreter where importing torch (or SB3) fails: make_policy("ppo")
    runs the shipped checkpoints of both worlds, and neither module is loaded."""
    code = """
import sys
sys.modules["torch"] = None
sys.modules["stable_baselines3"] = None
import numpy as np
from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0
for mod in (nav2d_v0, nav3d_v0):
    env = mod.parallel_env(scenario="random_swap", n_agents=6)
    pol = make_policy("ppo", env)
    obs, infos = env.reset(seed=2000)
    pol.reset(obs, infos)
    for _ in range(12):
        acts = pol.act(obs)
        assert all(np.all(np.abs(u) <= env.action_space(a).high) for a, u in acts.items())
        obs, *_ = env.step(acts)
    print(pol.backend, env.unwrapped.pos[0].tolist())
assert sys.modules["torch"] is None and sys.modules["stable_baselines3"] is None
"""
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr
    assert run.stdout.count("numpy") == 2


def test_an_sb3_zip_without_torch_says_what_to_do(tmp_path):
    code = f"""
import sys
sys.modules["torch"] = None
sys.modules["stable_baselines3"] = None
from policies import make_policy
from stt_env import nav2d_v0
try:
    make_policy("ppo", nav2d_v0.parallel_env(scenario="random_swap", n_agents=3), path={str(SHIPPED[2].with_suffix('.zip'))!r})
except ValueError as err:
    print(err)
"""
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert "needs torch and stable-baselines3" in run.stdout and "policies.ppo.export" in run.stdout, run.stderr


# --- against torch ---------------------------------------------------------

@pytest.mark.parametrize("dim", sorted(SHIPPED))
def test_shipped_export_matches_the_torch_network(dim):
    th = pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from policies.ppo.files import load_checkpoint

    model = load_checkpoint(SHIPPED[dim].with_suffix(".zip"))
    net = ActorNetwork.load(SHIPPED[dim])
    rows = []
    for seed, kw in ((3, {}), (4, {"n_obstacles": 4, "obs_obstacles": 8}), (5, {"sensing_range": 30.0})):
        env, obs = _observations(dim, 12, seed, kw)
        rows.append(_batch(net, env, obs))
    batch = np.concatenate(rows)
    with th.no_grad():
        ref = model.policy.get_distribution(th.as_tensor(batch, dtype=th.float32)).distribution.mean.numpy()
    np.testing.assert_allclose(net.mean(batch), ref, atol=ATOL, rtol=0)
    np.testing.assert_allclose(net.log_std, model.policy.log_std.detach().numpy(), rtol=0, atol=0)


def test_tiny_sb3_model_with_obstacle_tokens_matches_after_export(tmp_path):
    """A fresh (random) SB3 model with neighbour and obstacle slots, exported with
    ``python -m policies.ppo.export``: the same actions through both backends,
    and the .npz acts as the .zip it came from, bit for bit."""
    th = pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from train.train_ppo import build_model, build_parser, config_from_args, make_env

    from policies.ppo import ParallelEnvVec

    argv = ["--dim", "2", "--n-agents", "4", "--embed-dim", "16", "--n-heads", "2", "--net-arch", "16,16",
            "--n-steps", "8", "--batch-size", "32", "--seed", "0", "--action-repeat", "1",
            "--env-kw", "obs_neighbors=3", "--env-kw", "obs_obstacles=2", "--env-kw", "n_obstacles=2"]
    cfg = config_from_args(build_parser().parse_args(argv))
    venv = ParallelEnvVec(lambda: make_env(cfg), n_envs=1, seed=0)
    model = build_model(cfg, venv, venv.envs[0].unwrapped.obs_layout)
    with th.no_grad():  # random weights everywhere, so the obstacle branch and log_std matter
        for p in model.policy.parameters():
            p.add_(0.3 * th.randn_like(p))
    zip_path = tmp_path / "tiny.zip"
    model.save(zip_path)
    zip_path.with_suffix(".json").write_text(json.dumps(
        {"obs_layout": {"dim": 2, "n_neighbors": 3, "n_obstacles": 2}, "order": 1, "action_repeat": 1,
         "frame": "target", "obstacle_mix": [2]}))
    run = subprocess.run([sys.executable, "-m", "policies.ppo.export", str(zip_path), str(tmp_path / "out.npz")],
                         cwd=ROOT, capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr
    assert json.loads((tmp_path / "out.json").read_text())["frame"] == "target"
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=5, n_obstacles=3, obs_obstacles=4,
                                sensing_range=6.0, max_cycles=25)
    pols = {"npz": PPOPolicy(env, path=tmp_path / "out.npz"), "zip": PPOPolicy(env, path=zip_path),
            "torch": PPOPolicy(env, path=zip_path, backend="torch")}
    obs, infos = env.reset(seed=9)
    for pol in pols.values():
        pol.reset(obs, infos)
    worst = 0.0
    while env.agents:
        acts = {name: pol.act(obs) for name, pol in pols.items()}
        for a in acts["npz"]:
            assert np.array_equal(acts["npz"][a], acts["zip"][a])
            worst = max(worst, float(np.abs(acts["npz"][a] - acts["torch"][a]).max()))
        obs, *_ = env.step(acts["torch"])
    assert worst <= ATOL * float(env.unwrapped.task.action_bound.max())


def test_numpy_backend_samples_from_the_same_gaussian(tmp_path):
    """deterministic=False: mean + exp(log_std) * N(0, 1), seeded; the torch mean is its centre."""
    net = _random_attention_network(seed=6)
    path = net.save(tmp_path / "actor.npz")
    path.with_suffix(".json").write_text(json.dumps({"order": 1, "action_repeat": 1, "frame": "world",
                                                     "normalize_actions": False}))
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, action_bound=1e6)
    obs, infos = env.reset(seed=1)
    draws = []
    for seed in (0, 0, 1):
        pol = PPOPolicy(env, path=path, deterministic=False, seed=seed)
        pol.reset(obs, infos)
        draws.append(np.stack(list(pol.act(obs).values())))
    mean = PPOPolicy(env, path=path)
    mean.reset(obs, infos)
    centre = np.stack(list(mean.act(obs).values()))
    assert np.array_equal(draws[0], draws[1]) and not np.array_equal(draws[0], draws[2])
    z = (draws[0] - centre) / np.exp(net.log_std)
    assert np.all(np.abs(z) < 6) and np.any(np.abs(z) > 1e-3)


# --- never silently unsafe ---------------------------------------------------

def _saved(tmp_path, net: ActorNetwork, name: str, config: dict) -> Path:
    path = net.save(tmp_path / f"{name}.npz")
    path.with_suffix(".json").write_text(json.dumps({"order": 1, "action_repeat": 1, **config}))
    return path


@pytest.mark.parametrize("scenario, kw", [("random_swap", {"n_obstacles": 2}), ("arena", {}),
                                          ("narrow_passage", {})])
def test_a_checkpoint_blind_to_obstacles_is_refused_where_there_are_some(tmp_path, scenario, kw):
    env = nav2d_v0.parallel_env(scenario=scenario, **kw)
    blind = _saved(tmp_path, _random_attention_network(M=0), "blind", {})
    for path in (blind, None):  # None: the shipped checkpoint, when trained with obs_obstacles=0
        if path is None and ActorNetwork.load(SHIPPED[2]).layout.n_obstacles > 0:
            continue
        with pytest.raises(ValueError, match="cannot see obstacles.*no obstacle tokens.*allow_unseen_obstacles=True"):
            PPOPolicy(env, path=path)
        pol = PPOPolicy(env, path=path, allow_unseen_obstacles=True)  # on request it runs
        obs, infos = env.reset(seed=0)
        pol.reset(obs, infos)
        assert set(pol.act(obs)) == set(env.agents)
    # the same checkpoint where there is nothing to see
    PPOPolicy(nav2d_v0.parallel_env(scenario="random_swap", n_agents=3), path=blind)


def test_the_shipped_checkpoints_see_obstacles_in_2d_and_are_refused_among_them_in_3d():
    """The shipped 2D checkpoint was retrained with obstacle tokens and runs among
    obstacles as it is; the 3D one never saw an obstacle and is refused there."""
    from stt_env import nav3d_v0

    assert ActorNetwork.load(SHIPPED[2]).layout.n_obstacles == 8
    env2 = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, n_obstacles=2)
    pol = PPOPolicy(env2)
    obs, infos = env2.reset(seed=0)
    pol.reset(obs, infos)
    assert set(pol.act(obs)) == set(env2.agents)
    assert ActorNetwork.load(SHIPPED[3]).layout.n_obstacles == 0
    with pytest.raises(ValueError, match="cannot see obstacles"):
        PPOPolicy(nav3d_v0.parallel_env(scenario="random_swap", n_agents=3, n_obstacles=2))


def test_obstacle_tokens_without_obstacles_in_training_are_refused_too(tmp_path):
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=4, n_obstacles=2)
    net = _random_attention_network(K=3, M=2)
    never = _saved(tmp_path, net, "never", {"obstacle_mix": [0]})
    with pytest.raises(ValueError, match="its training episodes had no obstacles"):
        PPOPolicy(env, path=never)
    record = _saved(tmp_path, net, "record", {"dim": 2, "env_kwargs": {"scenario": "random_swap", "n_agents": 4}})
    with pytest.raises(ValueError, match="its training episodes had no obstacles"):
        PPOPolicy(env, path=record)
    for name, config in (("mix", {"obstacle_mix": [0, 4]}),
                         ("passage", {"dim": 2, "env_kwargs": {"scenario": "narrow_passage"}}),
                         ("unknown", {})):  # no record: the tokens are all there is to go by
        assert PPOPolicy(env, path=_saved(tmp_path, net, name, config)).net_layout.n_obstacles == 2


def test_the_comparison_measures_ppo_where_it_is_refused_by_default():
    """stt-env compare runs its PPO rows with obstacles (the table shows what it does
    there); a plain make_policy still refuses (test above)."""
    from stt_apps.compare import Job, run_job

    if ActorNetwork.load(SHIPPED[2]).layout.n_obstacles > 0:
        pytest.skip("the shipped 2D checkpoint sees obstacles")
    rec = run_job(Job("ppo", 2, 3, "nominal", 0, obstacles=2))
    assert rec["steps"] > 0 and rec["min_clearance_obstacles"] is not None


@pytest.mark.parametrize("dim", sorted(SHIPPED))
def test_agents_that_left_do_not_change_the_others_actions(dim):
    """A decision for a subset of the agents (the others' episodes ended) gives each of
    them the bits it gets among all, and holds them as the full set does."""
    env, obs = _observations(dim, 8, seed=11, env_kw={"sensing_range": 6.0})
    full, part = PPOPolicy(env, action_repeat=3), PPOPolicy(env, action_repeat=3)
    o0, infos = env.reset(seed=11)
    full.reset(o0, infos)
    part.reset(o0, infos)
    keep = [a for k, a in enumerate(env.agents) if k % 3 != 1]
    for step in range(4):
        a_full = full.act(obs)
        a_part = part.act({a: obs[a] for a in reversed(keep)})
        assert list(a_part) == list(reversed(keep))
        for a in keep:
            assert np.array_equal(a_part[a], a_full[a]), (step, a)
        a_part[keep[0]][:] = 99.0  # the caller's copy: the held action is not touched
    assert not np.any(part.act({a: obs[a] for a in keep})[keep[0]] == 99.0)
