"""Training with obstacles and over a spread of prescribed times (train/train_ppo.py
--obstacle-mix, --tc-factor; train/prescribed_time.py), and a start from a
checkpoint without an obstacle branch."""

import numpy as np
import pytest

from stt_env import nav2d_v0, nav3d_v0
from train.prescribed_time import PrescribedTimeSpread, check_factors, time_optimal


def test_time_optimal_manoeuvre_of_each_order():
    np.testing.assert_allclose(time_optimal(1, 6.0, 3.0), 2.0)            # L / u
    np.testing.assert_allclose(time_optimal(2, 12.0, 3.0), 4.0)           # 2 sqrt(L / u)
    np.testing.assert_allclose(time_optimal([1, 2], [3.0, 3.0], 3.0), [1.0, 2.0])


@pytest.mark.parametrize("mod", [nav2d_v0, nav3d_v0])
def test_each_episode_gets_k_times_its_time_optimal_manoeuvre(mod):
    base = mod.parallel_env(scenario="random_swap", n_agents=4, n_obstacles=2)
    env = PrescribedTimeSpread(mod.parallel_env(scenario="random_swap", n_agents=4, n_obstacles=2), (1.5, 5.0))
    factors = []
    for seed in (3, 4, None, None):
        env.reset(seed=seed)
        task = env.unwrapped.task
        best = time_optimal(task.order, np.linalg.norm(task.target - task.start, axis=1), task.action_bound).max()
        np.testing.assert_allclose(task.t_c, env.factor * best)
        assert 1.5 <= env.factor <= 5.0 and task.horizon == pytest.approx(task.t_c.max() + 3.0)
        assert env.unwrapped.max_cycles == int(np.ceil(task.horizon / env.unwrapped.dt - 1e-9))
        factors.append(env.factor)
        if seed is not None:  # the layout of the seed, as without the spread
            base.reset(seed=seed)
            np.testing.assert_array_equal(task.start, base.unwrapped.task.start)
    assert len(set(factors)) == 4
    again = PrescribedTimeSpread(mod.parallel_env(scenario="random_swap", n_agents=4, n_obstacles=2), (1.5, 5.0))
    assert [again.reset(seed=s) and again.factor for s in (3, 4, None, None)] == factors  # a function of the seeds


def test_bad_spreads_are_refused():
    with pytest.raises(ValueError, match="0 < LO <= HI"):
        check_factors((2.0, 1.0))
    with pytest.raises(ValueError, match="two numbers"):
        check_factors(("a",))
    with pytest.raises(ValueError, match="do not also pass t_c"):
        PrescribedTimeSpread(nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, t_c=9.0))


def test_obstacle_mix_is_cycled_over_copies_and_validation_seeds():
    from train.train_ppo import build_parser, config_from_args, env_kwargs, make_env, validation_envs

    cfg = config_from_args(build_parser().parse_args(
        ["--n-agents", "3", "--obstacle-mix", "0,4,8", "--tc-factor", "1.5,3", "--eval-seeds", "500-505"]))
    assert [env_kwargs(cfg, e)["n_obstacles"] for e in range(5)] == [0, 4, 8, 0, 4]
    assert env_kwargs(cfg, 0)["obs_obstacles"] == 8  # the largest, so every copy has the same spaces
    envs = validation_envs(cfg)
    assert [e.unwrapped.task.obstacles.m for e in envs] == [0, 4, 8]
    assert all(isinstance(e, PrescribedTimeSpread) and e.factors == (1.5, 3.0) for e in envs)
    assert make_env(cfg, 2).unwrapped.observation_space("agent_0") == envs[0].unwrapped.observation_space("agent_0")
    for bad, match in ((["--obstacle-mix", "0,-1"], "at least one count >= 0"),
                       (["--obstacle-mix", "4", "--env-kw", "n_obstacles=2"], "drop --env-kw n_obstacles"),
                       (["--tc-factor", "2", "--env-kw", "t_c=9"], "two numbers"),
                       (["--tc-factor", "1,2", "--env-kw", "t_c=9"], "drop --env-kw t_c")):
        with pytest.raises(ValueError, match=match):
            config_from_args(build_parser().parse_args(["--n-agents", "3", *bad]))


def test_a_start_without_obstacle_branch_gets_the_neighbour_mlp_there(tmp_path):
    th = pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from policies.ppo import ParallelEnvVec
    from train.train_ppo import build_model, build_parser, config_from_args, load_policy_weights, make_env

    def model(M, extra=()):
        argv = ["--n-agents", "3", "--embed-dim", "8", "--n-heads", "2", "--net-arch", "8", "--n-steps", "8",
                "--batch-size", "24", "--env-kw", "obs_neighbors=2", "--env-kw", f"obs_obstacles={M}", *extra]
        cfg = config_from_args(build_parser().parse_args(argv))
        venv = ParallelEnvVec(lambda: make_env(cfg), n_envs=1, seed=0)
        return build_model(cfg, venv, venv.envs[0].unwrapped.obs_layout), cfg

    blind, _ = model(0)
    path = tmp_path / "blind.zip"
    blind.save(path)
    seeing, cfg = model(2, ["--init-from", str(path)])
    assert cfg["init_obstacle_branch"].startswith("obs_net from nbr_net")
    fx, src = seeing.policy.features_extractor, blind.policy.features_extractor
    for name, p in fx.obs_net.state_dict().items():
        assert th.equal(p, src.nbr_net.state_dict()[name])
    for name, p in src.state_dict().items():  # the rest as saved
        assert th.equal(p, fx.state_dict()[name])
    other, _ = model(2, ["--embed-dim", "16"])
    with pytest.raises(ValueError, match="network does not match"):
        load_policy_weights(other.policy, blind.policy.state_dict())
