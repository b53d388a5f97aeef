"""Multi-agent PPO (MAPPO or IPPO) with TorchRL on an stt_env env, end to end.

    pip install -e ".[torchrl]"
    python -m train.train_torchrl --scenario random_swap --n-agents 5 --iterations 5 --out out/torchrl

The env goes in through TorchRL's own ``PettingZooWrapper`` (no adapter of
ours): one group ``"agent"`` holding all agents, per-agent observation,
action, reward, done flags and the flat per-agent infos (``("agent", "info",
"cost")`` is the safe-RL cost). The actor is one parameter-shared MLP per agent
(``MultiAgentMLP``, ``share_params=True``) giving a TanhNormal inside the action
box; the critic sees every agent's observation (``--critic central``, MAPPO) or
only its own (``--critic local``, IPPO). Advantages are GAE, the loss is
TorchRL's ``ClipPPOLoss``; the structure follows TorchRL's multi-agent PPO
tutorial.

Writes to ``--out``: ``policy.pt`` (the actor's and critic's state dicts) and
``train.json`` (the configuration, versions, and per iteration the mean reward
and mean cost per agent-step of the collected batch).
"""

from __future__ import annotations

import time
from pathlib import Path
from train.common import task_parser
from stt_apps.jsonio import dumps as strict_dumps


def make_env(scenario: str = "random_swap", n_agents: int = 5, dim: int = 2, seed: int = 0, **kw):
    """The stt_env ParallelEnv wrapped by TorchRL's PettingZooWrapper."""
    from torchrl.envs import PettingZooWrapper

    from stt_env import nav2d_v0, nav3d_v0

    mod = {2: nav2d_v0, 3: nav3d_v0}.get(int(dim))
    if mod is None:
        raise ValueError(f"dim must be 2 or 3, got {dim}")
    return PettingZooWrapper(env=mod.parallel_env(scenario=scenario, n_agents=n_agents, **kw),
                             seed=seed)


def make_modules(env, critic: str = "central", hidden: int = 64):
    """``(actor, critic)``: a shared-parameter stochastic actor and a value net."""
    import torch
    from tensordict.nn import TensorDictModule
    from tensordict.nn.distributions import NormalParamExtractor
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal

    if critic not in ("central", "local"):
        raise ValueError(f"critic must be 'central' (MAPPO) or 'local' (IPPO), got {critic!r}")
    n = len(env.group_map["agent"])
    obs_dim = env.observation_spec["agent", "observation"].shape[-1]
    action_spec = env.full_action_spec["agent", "action"]
    act_dim = action_spec.shape[-1]
    net = torch.nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * act_dim, n_agents=n,
                      centralised=False, share_params=True, depth=2, num_cells=hidden,
                      activation_class=torch.nn.Tanh),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=[("agent", "observation")],
                         out_keys=[("agent", "loc"), ("agent", "scale")]),
        spec=action_spec, in_keys=[("agent", "loc"), ("agent", "scale")],
        out_keys=[("agent", "action")], distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=True, log_prob_key=("agent", "sample_log_prob"))
    value = TensorDictModule(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=n,
                      centralised=critic == "central", share_params=True, depth=2,
                      num_cells=hidden, activation_class=torch.nn.Tanh),
        in_keys=[("agent", "observation")], out_keys=[("agent", "state_value")])
    return actor, value


def train(scenario: str = "random_swap", n_agents: int = 5, dim: int = 2, *, iterations: int = 5,
          frames_per_batch: int = 2000, epochs: int = 4, minibatch: int = 400, lr: float = 3e-4,
          gamma: float = 0.99, lmbda: float = 0.95, clip: float = 0.2, entropy: float = 1e-3,
          critic: str = "central", hidden: int = 64, seed: int = 0, out: str | Path | None = None,
          env_kw: dict | None = None) -> dict:
    """Run ``iterations`` collect-and-update rounds; returns (and writes) the record."""
    import torch
    import torchrl
    from tensordict.nn import set_composite_lp_aggregate
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    for name, value in (("iterations", iterations), ("frames_per_batch", frames_per_batch),
                        ("epochs", epochs), ("minibatch", minibatch)):
        if int(value) < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    set_composite_lp_aggregate(False).set()  # one log-prob per agent (multi-agent PPO)
    torch.manual_seed(seed)
    env = make_env(scenario, n_agents, dim, seed=seed, **(env_kw or {}))
    actor, value = make_modules(env, critic, hidden)
    collector = Collector(env, actor, frames_per_batch=frames_per_batch,
                                  total_frames=frames_per_batch * iterations, device="cpu")
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch),
                          sampler=SamplerWithoutReplacement(), batch_size=minibatch)
    loss = ClipPPOLoss(actor_network=actor, critic_network=value, clip_epsilon=clip,
                       entropy_coeff=entropy, normalize_advantage=False)
    loss.set_keys(reward=env.reward_key, action=env.action_key, value=("agent", "state_value"),
                  done=("agent", "done"), terminated=("agent", "terminated"),
                  sample_log_prob=("agent", "sample_log_prob"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=lmbda)
    optim = torch.optim.Adam(loss.parameters(), lr)
    config = dict(scenario=scenario, n_agents=n_agents, dim=dim, iterations=iterations,
                  frames_per_batch=frames_per_batch, epochs=epochs, minibatch=minibatch, lr=lr,
                  gamma=gamma, lmbda=lmbda, clip=clip, entropy=entropy, critic=critic,
                  hidden=hidden, seed=seed, env_kw=env_kw or {})
    history, start = [], time.perf_counter()
    for it, batch in enumerate(collector):
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.extend(batch.reshape(-1))
        for _ in range(epochs):
            for _ in range(max(frames_per_batch // minibatch, 1)):
                terms = loss(buffer.sample())
                total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optim.step()
        collector.update_policy_weights_()
        history.append({"iteration": it, "frames": (it + 1) * frames_per_batch,
                        "mean_reward": float(batch["next", "agent", "reward"].mean()),
                        "mean_cost": float(batch["next", "agent", "info", "cost"].mean()),
                        "wall_s": round(time.perf_counter() - start, 2)})
        print(strict_dumps(history[-1]), flush=True)
    collector.shutdown()
    record = {"config": config, "history": history,
              "versions": {"torch": torch.__version__, "torchrl": torchrl.__version__}}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        torch.save({"actor": actor.state_dict(), "critic": value.state_dict(), "config": config},
                   out / "policy.pt")
        (out / "train.json").write_text(strict_dumps(record, indent=2))
    return record


def main(argv=None) -> dict:
    p = task_parser(__doc__.split("\n\n")[0], iterations=5, out="out/torchrl")
    p.add_argument("--frames-per-batch", type=int, default=2000)
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatch", type=int, default=400)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--critic", choices=("central", "local"), default="central",
                   help="central: MAPPO; local: IPPO")
    a = p.parse_args(argv)
    return train(a.scenario, a.n_agents, a.dim, iterations=a.iterations,
                 frames_per_batch=a.frames_per_batch, epochs=a.epochs, minibatch=a.minibatch,
                 lr=a.lr, critic=a.critic, seed=a.seed, out=a.out)


if __name__ == "__main__":
    main()
