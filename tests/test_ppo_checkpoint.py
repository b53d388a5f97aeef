"""The shipped checkpoints (one per world): documented, load through
make_policy("ppo", env) by the env's world (exported actors, no torch), act
within bounds deterministically at any n, and keep their held-out rates (a
floor a few points under the rates measured in docs/ppo/README.md, so a
collapsed checkpoint fails)."""

import numpy as np
import pytest

from policies import make_policy
from policies.ppo import SHIPPED, load_config
from policies.ppo.policy import DEFAULT_CHECKPOINT
from stt_env import nav2d_v0, nav3d_v0
from stt_apps.evaluation import run_episode

MODULES = {2: nav2d_v0, 3: nav3d_v0}
TEST_SEEDS = range(1000, 1010)  # never used in training (episodes: seeds 0-7's streams; validation: 500-509)
# (dim, n): floors of (success, collision-free) on TEST_SEEDS, under the rates measured there
# (python -m train.ppo_results --seeds 1000-1009 --dims 2 --ns 5,10 --conditions nominal, and --dims 3 --ns 5)
# 3D n = 5 re-measured after random_swap's default t_c became the feasible one
# (docs/feasibility.md; the checkpoint was trained on the shorter former t_c): 0.70 / 0.70
FLOORS = {(2, 5): (0.9, 0.9), (2, 10): (0.9, 0.9), (3, 5): (0.8, 0.8)}  # measured: 1.00 / 1.00, 1.00 / 1.00, 0.90 / 0.90


def _env(dim, n, **kw):
    return MODULES[dim].parallel_env(scenario="random_swap", n_agents=n, **kw)


@pytest.mark.parametrize("dim", sorted(SHIPPED))
def test_shipped_checkpoint_is_small_and_documented(dim):
    path = SHIPPED[dim]
    assert path.suffix == ".npz" and path.exists() and path.stat().st_size < 1_000_000
    assert path.with_suffix(".zip").exists()  # the SB3 checkpoint it was exported from
    cfg = load_config(path)
    assert cfg["scenario"] == "random_swap" and cfg["dim"] == dim
    other = {2: 2, 3: 1}[dim]  # trained on the world's default order: the other one is refused
    with pytest.raises(ValueError, match=f"env agents have order \\[{other}\\]"):
        make_policy("ppo", _env(dim, 3, order=other))
    assert cfg["obs_layout"]["dim"] == dim and cfg["reward_weights"]["proximity"] > 0
    assert [st["n_agents"] for st in cfg["curriculum"]][0] == 5 and cfg["timesteps_done"] > 0
    assert not set(cfg["eval_seeds"]) & set(TEST_SEEDS)


@pytest.mark.parametrize("dim, n", [(d, n) for d in sorted(SHIPPED) for n in (3, 12)])
def test_picked_by_world_and_acts_within_bounds_deterministically(dim, n):
    env = _env(dim, n)
    pol = make_policy("ppo", env)
    assert pol.path == SHIPPED[dim] and pol.net_layout.dim == dim
    obs, infos = env.reset(seed=1000)
    pol.reset(obs, infos)
    first = pol.act(obs)
    pol.reset(obs, infos)
    again = pol.act(obs)
    for _ in range(40):
        acts = pol.act(obs)
        assert set(acts) == set(env.agents)
        for a, u in acts.items():
            assert u.dtype == np.float32 and u.shape == (dim,)
            assert np.all(np.abs(u) <= env.action_space(a).high)
        obs, *_ = env.step(acts)
    for a in first:
        np.testing.assert_array_equal(first[a], again[a])
    assert any(np.linalg.norm(u) > 0.05 for u in first.values())  # it moves


@pytest.mark.parametrize("dim, n", sorted(FLOORS))
def test_held_out_rates_stay_near_the_measured_ones(dim, n):
    env = _env(dim, n)
    pol = make_policy("ppo", env)
    runs = [run_episode(env, pol, seed=s, max_steps=env.unwrapped.max_cycles).summary for s in TEST_SEEDS]
    success = np.mean([r["success"] for r in runs])
    collision_free = np.mean([r["collision_free"] for r in runs])
    floor_s, floor_cf = FLOORS[(dim, n)]
    assert success >= floor_s and collision_free >= floor_cf, (success, collision_free)


@pytest.mark.parametrize("suffix", [".zip", ".npz"])
@pytest.mark.parametrize("damage", ["half", "tail", "flip", "config"])
def test_corrupt_checkpoint_raises_naming_the_file(tmp_path, damage, suffix):
    import shutil

    data = DEFAULT_CHECKPOINT.with_suffix(suffix).read_bytes()
    path = tmp_path / f"ckpt{suffix}"
    shutil.copy(DEFAULT_CHECKPOINT.with_suffix(".json"), tmp_path / "ckpt.json")
    if damage == "half":    # killed while saving
        path.write_bytes(data[: len(data) // 2])
    elif damage == "tail":  # the central directory kept, the end of the data lost
        path.write_bytes(data[:-100])
    elif damage == "flip":  # a flipped byte inside the first member's data
        blob = bytearray(data)
        blob[200] ^= 0xFF
        path.write_bytes(bytes(blob))
    else:
        path.write_bytes(data)
        (tmp_path / "ckpt.json").write_text('{"frame": "target", ')
    name = "ckpt.json" if damage == "config" else f"ckpt{suffix}"
    with pytest.raises(ValueError, match=rf"{tmp_path}/{name}"):
        make_policy("ppo", _env(2, 5), path=path)
