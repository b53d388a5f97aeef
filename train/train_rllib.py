"""Multi-agent PPO with RLlib on an stt_env env: one policy shared by all agents.

    pip install -e ".[rllib]"
    python -m train.train_rllib --scenario random_swap --n-agents 5 --iterations 2
    python -m train.train_rllib --address auto            # an existing Ray cluster
    python -m train.train_rllib --address ray://HEAD:10001

The env goes in through RLlib's own ``ParallelPettingZooEnv`` (no adapter of
ours); every agent maps to the one module ``"shared"``, so the agents' samples
train one parameter-shared network (RLlib's new API stack, ``RLModule``).
``--address`` is passed to ``ray.init(address=...)``: ``"auto"`` joins the
cluster this machine belongs to, ``ray://HOST:10001`` a remote one (Ray Client);
without it Ray starts a local instance. ``--env-runners`` sets how many
sampling workers the cluster runs (0: sample in the driver).

Writes ``--out``/``train.json`` (configuration and per iteration the env
steps sampled and the mean episode return) and the algorithm checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from train.common import task_parser
from stt_apps.jsonio import dumps as strict_dumps

ENV_NAME = "stt_env_parallel"


def env_creator(config: dict):
    """RLlib env factory: ``config`` holds ``dim`` (2 or 3) and the env keywords."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from stt_env import nav2d_v0, nav3d_v0

    kw = dict(config)
    dim = int(kw.pop("dim", 2))
    mod = {2: nav2d_v0, 3: nav3d_v0}.get(dim)
    if mod is None:
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    return ParallelPettingZooEnv(mod.parallel_env(**kw))


def ppo_config(scenario: str = "random_swap", n_agents: int = 5, dim: int = 2, *,
               train_batch_size: int = 800, minibatch_size: int = 200, num_epochs: int = 2,
               env_runners: int = 0, lr: float = 3e-4, seed: int = 0, **env_kw):
    """The PPOConfig: the registered env, one shared policy, small batches."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    register_env(ENV_NAME, env_creator)
    env_config = dict(scenario=scenario, n_agents=n_agents, dim=dim, **env_kw)
    return (PPOConfig()
            .environment(ENV_NAME, env_config=env_config)
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *a, **k: "shared")
            .env_runners(num_env_runners=env_runners)
            .training(train_batch_size=train_batch_size, minibatch_size=minibatch_size,
                      num_epochs=num_epochs, lr=lr)
            .debugging(seed=seed))


def train(config, iterations: int = 2, out: str | Path | None = None) -> dict:
    """Build the algorithm from ``config`` and run ``iterations`` training steps
    (Ray must be initialised); returns (and writes) the record."""
    if int(iterations) < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    algo = config.build_algo()
    history = []
    try:
        for it in range(int(iterations)):
            result = algo.train()
            runners = result.get("env_runners", {})
            history.append({"iteration": it,
                            "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
                            "episode_return_mean": runners.get("episode_return_mean")})
            print(strict_dumps(history[-1]), flush=True)
        record = {"config": config.env_config, "history": history}
        if out is not None:
            out = Path(out)
            out.mkdir(parents=True, exist_ok=True)
            algo.save_to_path(str((out / "checkpoint").resolve()))
            (out / "train.json").write_text(strict_dumps(record, indent=2, default=str))
    finally:
        algo.stop()
    return record


def main(argv=None) -> dict:
    p = task_parser(__doc__.split("\n\n")[0], iterations=2, out="out/rllib")
    p.add_argument("--train-batch-size", type=int, default=800)
    p.add_argument("--env-runners", type=int, default=0)
    p.add_argument("--address", default=None,
                   help="Ray cluster for ray.init(address=...): 'auto' or 'ray://HOST:10001'")
    a = p.parse_args(argv)
    import ray

    ray.init(address=a.address, include_dashboard=False)
    try:
        config = ppo_config(a.scenario, a.n_agents, a.dim, train_batch_size=a.train_batch_size,
                            minibatch_size=min(200, a.train_batch_size),
                            env_runners=a.env_runners, seed=a.seed)
        return train(config, a.iterations, a.out)
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
