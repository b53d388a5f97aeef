"""TorchRL and RLlib checkpoints in make_policy("ppo", env, path=...): a tiny one
trained here, loaded directly and through `python -m policies.ppo.export`,
acts as the library's own deterministic actor on the same observations."""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from policies import make_policy
from stt_env import nav2d_v0

ROOT = Path(__file__).resolve().parents[1]
ATOL = 2e-5  # float32 layers summed in another order, tanh within 4e-7 (tests/test_ppo_numpy.py)


def _export(src: Path, out: Path) -> None:
    run = subprocess.run([sys.executable, "-m", "policies.ppo.export", str(src), str(out)], cwd=ROOT,
                         capture_output=True, text=True, timeout=900, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr


def _ours(path: Path, obs: np.ndarray, n: int) -> np.ndarray:
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=n)
    pol = make_policy("ppo", env, path=path)
    assert pol.backend == "numpy" and pol.frame == "world" and pol.action_repeat == 1
    o, infos = env.reset(seed=0)
    pol.reset(o, infos)
    acts = pol.act({f"agent_{k}": obs[k].astype(np.float32) for k in range(n)})
    return np.stack([acts[f"agent_{k}"] for k in range(n)])


@pytest.mark.slow
def test_torchrl_checkpoint_acts_as_its_deterministic_actor(tmp_path):
    torch = pytest.importorskip("torch")
    pytest.importorskip("torchrl")
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from train.train_torchrl import make_env, make_modules, train

    n = 3
    train("random_swap", n, iterations=1, frames_per_batch=30, epochs=1, minibatch=30, hidden=16, out=tmp_path)
    saved = torch.load(tmp_path / "policy.pt", weights_only=False)
    env = make_env("random_swap", n, seed=4)
    actor, _ = make_modules(env, hidden=16)
    actor.load_state_dict(saved["actor"])
    with torch.no_grad():  # weights away from zero, so that tanh's saturation and every layer matter
        for p in actor.parameters():
            p.mul_(3.0)
    torch.save({**saved, "actor": actor.state_dict()}, tmp_path / "policy.pt")
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        ref = actor(td)["agent", "action"].numpy()
    obs = td["agent", "observation"].numpy()
    direct = _ours(tmp_path / "policy.pt", obs, n)
    _export(tmp_path / "policy.pt", tmp_path / "torchrl.npz")
    assert json.loads((tmp_path / "torchrl.json").read_text())["source"] == "torchrl"
    exported = _ours(tmp_path / "torchrl.npz", obs, n)
    assert np.array_equal(direct, exported)
    np.testing.assert_allclose(direct, ref, atol=ATOL * 3.0, rtol=0)  # bound 3 m/s
    assert np.abs(ref).max() > 0.5  # it moves: the comparison is not between zeros


@pytest.mark.slow
def test_rllib_checkpoint_acts_as_its_deterministic_module(tmp_path):
    pytest.importorskip("ray.rllib")
    torch = pytest.importorskip("torch")
    import ray
    from ray.rllib.core.rl_module.rl_module import RLModule

    from train.train_rllib import ppo_config, train

    n = 3
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            train(ppo_config("random_swap", n, train_batch_size=60, minibatch_size=60, num_epochs=1),
                  iterations=1, out=tmp_path)
    finally:
        ray.shutdown()
    ckpt = tmp_path / "checkpoint"
    module = RLModule.from_checkpoint(str(ckpt / "learner_group" / "learner" / "rl_module" / "shared"))
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=n)
    o, _ = env.reset(seed=4)
    obs = np.stack([o[f"agent_{k}"] for k in range(n)])
    with torch.no_grad():
        out = module.forward_inference({"obs": torch.as_tensor(obs)})
        dist = module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
        mean = dist.to_deterministic().sample().numpy()
    high = env.action_space("agent_0").high
    ref = np.clip(-high + (mean + 1.0) * high, -high, high)  # RLlib's unsquash_action on [-high, high]
    direct = _ours(ckpt, obs, n)
    _export(ckpt, tmp_path / "rllib.npz")
    exported = _ours(tmp_path / "rllib.npz", obs, n)
    assert np.array_equal(direct, exported)
    np.testing.assert_allclose(direct, ref, atol=ATOL * 3.0, rtol=0)
    assert np.abs(ref).max() > 1e-3  # not a comparison of zeros
    with pytest.raises(ValueError, match="not an RLlib algorithm checkpoint"):
        make_policy("ppo", env, path=tmp_path)
