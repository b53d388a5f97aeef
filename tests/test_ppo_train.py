"""A tiny end-to-end run of train/train_ppo.py: trains, evaluates on held-out
seeds with the monitor, saves model + config + learning curve; the result loads
through make_policy("ppo", env, path=...)."""

import json

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")


def test_tiny_training_run_end_to_end(tmp_path):
    from policies import make_policy
    from stt_env import nav2d_v0
    from train.train_ppo import main

    rec = main(["--scenario", "random_swap", "--n-agents", "3", "--dim", "2", "--timesteps", "2400",
                "--seed", "1", "--out", str(tmp_path), "--n-envs", "2", "--n-steps", "200",
                "--batch-size", "300", "--n-epochs", "1", "--embed-dim", "16", "--net-arch", "16",
                "--eval-every", "1200", "--eval-seeds", "900", "--env-kw", "max_cycles=100",
                "--frame", "target", "--no-progress"])
    name = "ppo_random_swap_2d_n3"
    for suffix in (".zip", "_final.zip", "_best.zip", ".json", "_best.json", "_final.json",
                   "_curve.csv", "_curve.png"):
        assert (tmp_path / f"{name}{suffix}").exists(), suffix
    cfg = json.loads((tmp_path / f"{name}.json").read_text())
    assert cfg["timesteps_done"] >= 2400 and cfg["seed"] == 1
    assert cfg["env_kwargs"]["reward_weights"]["proximity"] > 0
    assert cfg["obs_layout"]["n_neighbors"] == 2 and cfg["versions"]["torch"]
    assert set(cfg["final_eval"]) >= {"success", "collision_free", "reached_by_tc"}
    lines = (tmp_path / f"{name}_curve.csv").read_text().splitlines()
    assert lines[0].startswith("timesteps,wall_s,ep_return_mean") and "eval_collision_free" in lines[0]
    assert len(lines) >= 3
    assert rec["timesteps_done"] == cfg["timesteps_done"]

    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=3, max_cycles=30)
    pol = make_policy("ppo", env, path=tmp_path / f"{name}.zip")
    assert pol.action_repeat == cfg["action_repeat"] and pol.frame == "target"
    best = make_policy("ppo", env, path=tmp_path / f"{name}_best.zip")  # its config is beside it
    assert (best.action_repeat, best.frame) == (cfg["action_repeat"], cfg["frame"]) == (5, "target")
    obs, infos = env.reset(seed=5)
    pol.reset(obs, infos)
    while env.agents:
        acts = pol.act(obs)
        for a, u in acts.items():
            hi = env.action_space(a).high
            assert u.shape == (2,) and np.all(np.abs(u) <= hi + 1e-6)
        obs, *_ = env.step(acts)


def test_init_from_starts_a_stage_with_the_saved_weights(tmp_path):
    import torch as th
    from stable_baselines3 import PPO

    from policies.ppo import ParallelEnvVec
    from train.train_ppo import build_model, build_parser, config_from_args, make_env

    argv = ["--scenario", "random_swap", "--n-agents", "3", "--embed-dim", "16", "--net-arch", "16",
            "--n-steps", "16", "--batch-size", "48", "--seed", "3"]
    cfg = config_from_args(build_parser().parse_args(argv))
    venv = ParallelEnvVec(lambda: make_env(cfg), n_envs=1, seed=0)
    layout = venv.envs[0].unwrapped.obs_layout
    first = build_model(cfg, venv, layout)
    first.learn(96)  # move the weights away from any initialisation
    first.save(tmp_path / "stage1.zip")
    staged = build_model(config_from_args(build_parser().parse_args(
        argv + ["--seed", "4", "--init-from", str(tmp_path / "stage1.zip")])), venv, layout)
    fresh = build_model({**cfg, "seed": 4}, venv, layout)
    saved = PPO.load(tmp_path / "stage1.zip", device="cpu").policy.state_dict()
    for key, value in saved.items():
        assert th.equal(staged.policy.state_dict()[key], value), key
    assert not all(th.equal(fresh.policy.state_dict()[k], v) for k, v in saved.items())
    assert staged.num_timesteps == 0  # the count (and the optimiser) start afresh
    with pytest.raises(ValueError, match="network does not match.*other shapes"):
        build_model({**cfg, "embed_dim": 8, "init_from": str(tmp_path / "stage1.zip")}, venv, layout)


def test_missing_checkpoint_is_an_error(tmp_path):
    from policies import make_policy
    from stt_env import nav2d_v0

    with pytest.raises(ValueError, match="no PPO checkpoint"):
        make_policy("ppo", nav2d_v0.parallel_env(scenario="random_swap", n_agents=5),
                    path=tmp_path / "missing.zip")


def test_curriculum_chains_stages_and_resume_continues_a_stopped_stage(tmp_path):
    """--curriculum 3:T,4:T trains n = 3 then n = 4 from stage 1's kept model and
    joins the records; --resume skips a finished stage and continues a run from
    its _last.zip (count and curve kept)."""
    from policies import make_policy
    from stt_env import nav2d_v0
    from train.train_ppo import main, parse_curriculum

    assert parse_curriculum("5:1.5e6:12, 10:2000000") == [
        {"n_agents": 5, "timesteps": 1_500_000, "max_wall_minutes": 12.0},
        {"n_agents": 10, "timesteps": 2_000_000, "max_wall_minutes": None}]
    for bad in ("5", "5:x", "0:100", ""):
        with pytest.raises(ValueError, match="curriculum|stage"):
            parse_curriculum(bad)
    base = ["--scenario", "random_swap", "--seed", "2", "--out", str(tmp_path), "--n-envs", "1",
            "--n-steps", "100", "--batch-size", "100", "--n-epochs", "1", "--embed-dim", "8", "--net-arch", "8",
            "--eval-every", "300", "--eval-seeds", "900", "--env-kw", "max_cycles=60",
            "--env-kw", "obs_neighbors=4", "--no-progress"]
    rec = main(base + ["--curriculum", "3:600,4:800"])
    name = "ppo_random_swap_2d"
    s1, s2 = (json.loads((tmp_path / f"{name}_s{i}_n{n}.json").read_text()) for i, n in ((1, 3), (2, 4)))
    assert s1["n_agents"] == 3 and s2["n_agents"] == 4 and s1["init_from"] is None
    assert s2["init_from"] == str(tmp_path / f"{name}_s1_n3.zip")
    assert [st["n_agents"] for st in rec["curriculum"]] == [3, 4]
    assert rec["timesteps_done"] == s1["timesteps_done"] + s2["timesteps_done"] >= 1400
    assert (tmp_path / f"{name}.zip").read_bytes() == (tmp_path / f"{name}_s2_n4.zip").read_bytes()
    assert (tmp_path / f"{name}_curve.png").exists()
    def rows(stem):
        return (tmp_path / f"{stem}_curve.csv").read_text().splitlines()

    joined = rows(name)
    assert "stage" in joined[0]
    assert len(joined) == len(rows(f"{name}_s1_n3")) + len(rows(f"{name}_s2_n4")) - 1 > 3
    # the checkpoint of the curriculum (K = 4 slots) runs at any n
    make_policy("ppo", nav2d_v0.parallel_env(scenario="random_swap", n_agents=7), path=tmp_path / f"{name}.zip")

    # resume: stage 1 is done and skipped (same bytes); stage 2 goes on from its
    # _last.zip to a larger total, keeping its count and curve
    s1_zip = (tmp_path / f"{name}_s1_n3.zip").read_bytes()
    rows_before = len(rows(f"{name}_s2_n4"))
    rec2 = main(base + ["--curriculum", "3:600,4:1600", "--resume"])
    assert (tmp_path / f"{name}_s1_n3.zip").read_bytes() == s1_zip
    s2b = json.loads((tmp_path / f"{name}_s2_n4.json").read_text())
    assert s2b["resumed_at"] is None  # stage 2 had finished too: it is skipped
    assert rec2["timesteps_done"] == rec["timesteps_done"]
    # a run stopped by a signal is continued
    s2b["stopped_by"] = "SIGTERM"
    (tmp_path / f"{name}_s2_n4.json").write_text(json.dumps(s2b))
    rec3 = main(base + ["--curriculum", "3:600,4:1600", "--resume"])
    s2c = json.loads((tmp_path / f"{name}_s2_n4.json").read_text())
    assert s2c["resumed_at"] == s2["timesteps_done"] and s2c["timesteps_done"] >= 1600
    assert len(rows(f"{name}_s2_n4")) > rows_before
    assert rec3["timesteps_done"] == s1["timesteps_done"] + s2c["timesteps_done"]


def test_scenario_kwargs_pass_a_count_only_where_it_is_taken():
    from train.train_ppo import config_from_args, build_parser, scenario_kwargs

    assert scenario_kwargs("random_swap", None) == {"scenario": "random_swap", "n_agents": 5}
    assert scenario_kwargs("random_swap", 3)["n_agents"] == 3
    assert scenario_kwargs("narrow_passage", None) == {"scenario": "narrow_passage"}
    with pytest.raises(ValueError, match="fixed number of agents"):
        scenario_kwargs("narrow_passage", 2)
    cfg = config_from_args(build_parser().parse_args(["--scenario", "narrow_passage"]))
    assert cfg["name"] == "ppo_narrow_passage_2d" and cfg["n_agents"] is None


def test_obstacle_proximity_weight_follows_proximity_unless_given():
    """Runs made before the obstacle term was split off keep their reward."""
    from train.train_ppo import config_from_args, build_parser

    def weights(*argv):
        return config_from_args(build_parser().parse_args(list(argv)))["reward_weights"]

    assert weights()["obstacle_proximity"] == weights()["proximity"]
    assert weights("--proximity-weight", "40")["obstacle_proximity"] == 40.0
    split = weights("--proximity-weight", "40", "--reward", "obstacle_proximity=1")
    assert split["proximity"] == 40.0 and split["obstacle_proximity"] == 1.0


def test_sigterm_stops_the_run_and_keeps_model_curve_and_record(tmp_path):
    """A long run stopped by SIGTERM (or Ctrl-C) ends after the current step and
    still writes the final model, the curve and the record."""
    import os
    import signal
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "train.train_ppo", "--scenario", "random_swap", "--n-agents", "2",
           "--timesteps", "10000000", "--seed", "0", "--out", str(tmp_path), "--n-envs", "1",
           "--n-steps", "64", "--batch-size", "64", "--n-epochs", "1", "--embed-dim", "8",
           "--net-arch", "8", "--eval-every", "0", "--env-kw", "max_cycles=50", "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=os.path.dirname(os.path.dirname(__file__)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # With --no-progress the run prints one line per rollout: wait (blocking read,
    # no wall-clock deadline) until it has logged its start and one rollout.
    lines, rollouts = [], 0
    while rollouts < 2:
        line = proc.stdout.readline()
        assert line, "".join(lines)[-2000:]  # the run ended (or crashed) before learning
        lines.append(line)
        rollouts += line.startswith("ppo_random_swap_2d_n2 ") and " ts " in line
    assert proc.poll() is None, "".join(lines)[-2000:]
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate()
    assert proc.returncode == 0, out[-2000:]
    rec = json.loads((tmp_path / "ppo_random_swap_2d_n2.json").read_text())
    assert rec["stopped_by"] == "SIGTERM"
    assert 0 < rec["stopped_early_at"] == rec["timesteps_done"] < 10_000_000
    for suffix in (".zip", "_final.zip", "_curve.png"):
        assert (tmp_path / f"ppo_random_swap_2d_n2{suffix}").exists(), suffix
