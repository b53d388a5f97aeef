"""Train the SAMARL-style parameter-shared PPO baseline (stable-baselines3).

    python -m train.train_ppo --scenario random_swap --n-agents 5 --dim 2 \\
        --timesteps 1000000 --seed 0 --out out/ppo --device cpu --n-envs 8

Every agent of every env copy is one row of a :class:`policies.ppo.ParallelEnvVec`
driven by one shared policy (``SocialAttentionExtractor`` + MLP heads).
"Timesteps" are SB3's: agent-decisions (rows x vec steps); each decision is held
for ``--action-repeat`` env steps of ``dt``.

Reward (``stt_env.env`` ``_rewards``, per agent and env step, summed over the
held steps): progress (metres gained towards the target) + reach bonus (once)
- collision (per step in contact) - late (per second outside the target after
t_c) - proximity ``w * dt * discomfort_k`` with the social discomfort
``discomfort_k = sum_l s_k/(s_k+s_l) * max(0, comfort - gap_kl)``: the closeness
of a pair is split by social share as in the paper's SIF, so the more altruistic
agent of a pair bears most of it and is meant to learn to give way -
obstacle_proximity ``w_o * dt * sum_obstacles max(0, comfort - gap)``.
``--proximity-weight`` (w) and ``--comfort-distance`` set them; w_o is w unless
``--reward obstacle_proximity=W_O`` says otherwise (so the runs made before the
two were split keep their reward); all are recorded in the JSON config.

Writes to ``--out``: ``<name>.zip`` (the kept model: best held-out evaluation by
default), ``<name>_final.zip``, ``<name>.json`` (config, versions, wall time,
timesteps, final evaluation), ``<name>_curve.csv`` and ``<name>_curve.png``;
``<name>_best.zip`` is updated at every new best evaluation during the run, and
``<name>_best.json`` / ``<name>_final.json`` (the config, written at the start)
let those checkpoints load with their frame and action repeat.

``--frame target`` trains in each agent's target-aligned frame
(``policies.ppo.frames``); ``--init-from ZIP`` starts from a saved model's
weights, for a curriculum stage (same network; optimiser and counts fresh).

A run ends at ``--timesteps``, at ``--max-wall-minutes``, or on Ctrl-C /
SIGTERM: all three write the outputs above (``stopped_early_at`` and
``stopped_by`` in the record say which); a second signal kills the run.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import platform
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from train.common import _kv, _parse_seeds, giveway_stats, path_excess, scenario_kwargs, task_label  # noqa: E402,F401
from stt_apps.jsonio import dumps as strict_dumps

DEFAULT_REWARD = {"progress": 1.0, "reach": 10.0, "collision": 5.0, "late": 1.0, "proximity": 10.0}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="train_ppo", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--scenario", default="random_swap")
    p.add_argument("--n-agents", type=int, default=None,
                   help="agents, for scenarios that take n_agents (default 5); fixed scenarios keep theirs")
    p.add_argument("--dim", type=int, default=2, choices=(2, 3))
    p.add_argument("--timesteps", type=int, default=1_000_000, help="agent-decisions (SB3 timesteps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/ppo", help="output directory")
    p.add_argument("--name", default=None, help="file stem (default ppo_<scenario>_<dim>d_n<n>)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--n-envs", type=int, default=8, help="env copies (rows = n_envs * n_agents)")
    p.add_argument("--batched", action="store_true",
                   help="step the env copies in one compiled call (policies.ppo.batched_vec_env; "
                        "nominal dynamics, no disturbance, static obstacles)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--action-repeat", type=int, default=5, help="env steps per decision")
    p.add_argument("--frame", choices=("world", "target"), default="world",
                   help="observation frame: world, or each agent's target-aligned frame of the episode")
    p.add_argument("--n-steps", type=int, default=128, help="vec steps per rollout")
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--n-epochs", type=int, default=5)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--clip-range", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--log-std-init", type=float, default=-1.0)
    p.add_argument("--embed-dim", type=int, default=64)
    p.add_argument("--n-heads", type=int, default=4)
    p.add_argument("--net-arch", default="64,64", help="hidden sizes of the actor and critic heads")
    p.add_argument("--reward", action="append", default=[], metavar="TERM=W",
                   help=f"reward weight override (defaults {DEFAULT_REWARD})")
    p.add_argument("--proximity-weight", type=float, default=None,
                   help="weight w of the social discomfort term (same as --reward proximity=W; "
                        f"default {DEFAULT_REWARD['proximity']})")
    p.add_argument("--comfort-distance", type=float, default=0.5,
                   help="gap [m] below which the discomfort term acts")
    p.add_argument("--env-kw", action="append", default=[], metavar="KEY=VALUE",
                   help="extra env/scenario keyword (JSON value), e.g. disturbance=0.1")
    p.add_argument("--obstacle-mix", default=None, metavar="M1,M2,...",
                   help="n_obstacles of the env copies, cycled over them (e.g. 0,4,8: copies 0, 3, 6 "
                        "get none, 1, 4, 7 four, ...) and over the validation seeds; obs_obstacles "
                        "defaults to the largest")
    p.add_argument("--tc-factor", default=None, metavar="LO,HI",
                   help="each episode's common t_c = k x its time-optimal manoeuvre, k ~ U(LO, HI) "
                        "(train.prescribed_time); default: the env's own t_c")
    p.add_argument("--eval-every", type=int, default=50_000, help="timesteps between evaluations (0: off)")
    p.add_argument("--eval-seeds", default="500-509", help="held-out validation seeds (not the test seeds)")
    p.add_argument("--keep", choices=("best", "final"), default="best",
                   help="which model becomes <name>.zip")
    p.add_argument("--select-giveway", type=float, default=0.0,
                   help="with --keep best: add this weight x the validation give-way correlation "
                        "(social index vs path excess) to the selection score")
    p.add_argument("--max-wall-minutes", type=float, default=None,
                   help="stop training (and save) after this wall time")
    p.add_argument("--init-from", default=None, metavar="ZIP",
                   help="start from the parameters of a saved model (same network; a curriculum stage)")
    p.add_argument("--curriculum", default=None, metavar="N:T[:MIN],...",
                   help="stages over the number of agents, e.g. 5:1500000:12,10:2000000:15: stage i trains "
                        "N agents for T timesteps (at most MIN minutes), from the kept model of stage i-1")
    p.add_argument("--save-every-minutes", type=float, default=3.0,
                   help="save the whole run state (<name>_last.zip: model, optimiser, counts; "
                        "<name>_state.json: curve, best) this often")
    p.add_argument("--resume", action="store_true",
                   help="continue from <name>_last.zip in --out if it exists (a curriculum skips its "
                        "finished stages); otherwise start afresh")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def env_kwargs(cfg: dict, copy: int = 0) -> dict:
    """The env keywords of env copy ``copy`` (its ``n_obstacles`` from ``obstacle_mix``)."""
    kw = {**scenario_kwargs(cfg["scenario"], cfg["n_agents"]),
          "reward_weights": cfg["reward_weights"], "comfort_distance": cfg["comfort_distance"],
          **cfg["env_kw"]}
    mix = cfg.get("obstacle_mix")
    if mix:
        kw["n_obstacles"] = int(mix[copy % len(mix)])
        kw.setdefault("obs_obstacles", max(mix))
    return kw


def make_env(cfg: dict, copy: int = 0):
    """Env copy ``copy`` of the run (``--obstacle-mix``), with the t_c spread of
    ``--tc-factor`` when given."""
    from stt_env import nav2d_v0, nav3d_v0

    module = nav2d_v0 if cfg["dim"] == 2 else nav3d_v0
    env = module.parallel_env(**env_kwargs(cfg, copy))
    if cfg.get("tc_factor"):
        from train.prescribed_time import PrescribedTimeSpread

        env = PrescribedTimeSpread(env, cfg["tc_factor"])
    return env


def validation_envs(cfg: dict) -> list:
    """One env per entry of ``obstacle_mix`` (one env without it): validation
    seed ``i`` of the list runs in env ``i mod len``."""
    return [make_env(cfg, copy) for copy in range(max(1, len(cfg.get("obstacle_mix") or ())))]


def parse_ints(text: str | None, what: str) -> list[int] | None:
    """``"0,4,8"`` -> ``[0, 4, 8]`` (``None`` stays ``None``); ``ValueError`` naming ``what``."""
    if text is None:
        return None
    try:
        values = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{what} must be comma-separated integers, got {text!r}") from None
    if not values or min(values) < 0:
        raise ValueError(f"{what} must name at least one count >= 0, got {text!r}")
    return values


def parse_curriculum(text: str) -> list[dict]:
    """``"5:1500000:12,10:2e6"`` -> ``[{"n_agents": 5, "timesteps": 1500000,
    "max_wall_minutes": 12.0}, {"n_agents": 10, "timesteps": 2000000, "max_wall_minutes": None}]``."""
    stages = []
    for part in str(text).split(","):
        fields = part.strip().split(":")
        if not part.strip():
            continue
        if len(fields) not in (2, 3):
            raise ValueError(f"curriculum stage {part!r} is not N:TIMESTEPS[:MINUTES]")
        try:
            stage = {"n_agents": int(fields[0]), "timesteps": int(float(fields[1])),
                     "max_wall_minutes": float(fields[2]) if len(fields) == 3 else None}
        except ValueError:
            raise ValueError(f"curriculum stage {part!r} is not N:TIMESTEPS[:MINUTES]") from None
        if stage["n_agents"] < 1 or stage["timesteps"] < 1:
            raise ValueError(f"curriculum stage {part!r}: agents and timesteps must be >= 1")
        stages.append(stage)
    if not stages:
        raise ValueError("--curriculum names no stage")
    return stages


def config_from_args(args: argparse.Namespace) -> dict:
    rewards = {**DEFAULT_REWARD, **{k: float(v) for k, v in _kv(args.reward).items()}}
    if args.proximity_weight is not None:
        rewards["proximity"] = float(args.proximity_weight)
    # obstacles were part of the proximity term until the two were split: same weight by default
    rewards.setdefault("obstacle_proximity", rewards["proximity"])
    stages = parse_curriculum(args.curriculum) if args.curriculum else None
    if stages and args.n_agents is not None:
        raise ValueError("--curriculum sets the number of agents of each stage; drop --n-agents")
    n_agents = scenario_kwargs(args.scenario, stages[0]["n_agents"] if stages else args.n_agents).get("n_agents")
    name = args.name or "ppo_" + task_label(args.scenario, args.dim, None if stages else n_agents)
    cfg = {k: v for k, v in vars(args).items() if k not in ("reward", "env_kw", "proximity_weight")}
    cfg["n_agents"] = n_agents
    cfg["curriculum"] = stages
    cfg.update(name=name, reward_weights=rewards, proximity_weight=rewards["proximity"], env_kw=_kv(args.env_kw),
               eval_seeds=_parse_seeds(args.eval_seeds),
               net_arch=[int(x) for x in str(args.net_arch).split(",") if x],
               normalize_actions=True, obstacle_mix=parse_ints(args.obstacle_mix, "--obstacle-mix"))
    if args.tc_factor is not None:
        from train.prescribed_time import check_factors

        cfg["tc_factor"] = list(check_factors(str(args.tc_factor).split(",")))
        if "t_c" in cfg["env_kw"]:
            raise ValueError("--tc-factor draws t_c; drop --env-kw t_c=...")
    if cfg["obstacle_mix"] and "n_obstacles" in cfg["env_kw"]:
        raise ValueError("--obstacle-mix sets n_obstacles per env copy; drop --env-kw n_obstacles=...")
    return cfg


def evaluate(model, cfg: dict, seeds: list[int], env=None, action_repeat: int | None = None) -> dict:
    """Deterministic episodes on ``seeds``: means of the quantities of
    :mod:`stt_apps.metrics` (``reach_minus_tc`` over the arrived agents).
    ``env`` is one env or a list (seed ``i`` runs in ``env[i mod len]``;
    default :func:`validation_envs`)."""
    from policies.ppo.policy import PPOPolicy
    from stt_apps.evaluation import run_episode
    from stt_apps.metrics import episode_metrics

    envs = validation_envs(cfg) if env is None else list(env) if isinstance(env, (list, tuple)) else [env]
    pols = [PPOPolicy(e, model=model, action_repeat=action_repeat or cfg["action_repeat"],
                      frame=cfg.get("frame", "world"), config=cfg) for e in envs]
    rows, soc, exc = [], [], []
    for i, s in enumerate(seeds):
        env, pol = envs[i % len(envs)], pols[i % len(pols)]
        res = run_episode(env, pol, seed=int(s))
        task = env.unwrapped.task                     # drawn at this episode's reset
        so, ex = path_excess(res)
        soc.append(so)
        exc.append(ex)
        m = episode_metrics(res, task.target, task.target_radius)
        rows.append({key: float(np.nan if m[key] is None else m[key])
                     for key in ("success", "collision_free", "reached_by_tc", "arrived",
                                 "reach_minus_tc")})
    out = {k: float(np.nanmean([r[k] for r in rows])) if any(np.isfinite(r[k]) for r in rows)
           else float("nan") for k in rows[0]}
    out["giveway_corr"] = giveway_stats(np.concatenate(soc), np.concatenate(exc))["giveway_corr"]
    return out


def _score(ev: dict, giveway_weight: float = 0.0) -> float:
    """Model selection on the validation seeds: success + collision-free + reached by
    t_c, plus ``giveway_weight`` x the give-way correlation (``--select-giveway``)."""
    g = ev.get("giveway_corr", 0.0)
    return ev["success"] + ev["collision_free"] + ev["reached_by_tc"] + giveway_weight * (g if np.isfinite(g) else 0.0)


@contextlib.contextmanager
def _stop_on_signal(got: list[str]):
    """While learning, SIGINT (Ctrl-C) and SIGTERM ask the run to stop after the
    current step instead of killing it: the final model, the curve and the
    record are still written (``stopped_by`` names the signal). The signal's
    name is appended to ``got``; a second signal kills as usual."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be installed from the main thread
        return

    def handler(signum, frame):
        if got:
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)
        got.append(signal.Signals(signum).name)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def build_model(cfg: dict, venv, layout):
    """The PPO model of config ``cfg`` on ``venv``: the shared attention network,
    from scratch or, with ``cfg["init_from"]``, with the weights of a saved model."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from policies.ppo import SocialAttentionExtractor, extractor_kwargs

    policy_kwargs = dict(
        features_extractor_class=SocialAttentionExtractor,
        features_extractor_kwargs=extractor_kwargs(layout, embed_dim=cfg["embed_dim"], n_heads=cfg["n_heads"]),
        net_arch=dict(pi=list(cfg["net_arch"]), vf=list(cfg["net_arch"])),
        log_std_init=cfg["log_std_init"],
    )
    model = PPO("MlpPolicy", venv, n_steps=cfg["n_steps"], batch_size=cfg["batch_size"],
                n_epochs=cfg["n_epochs"], learning_rate=cfg["lr"], gamma=cfg["gamma"],
                gae_lambda=cfg["gae_lambda"], clip_range=cfg["clip_range"], ent_coef=cfg["ent_coef"],
                policy_kwargs=policy_kwargs, seed=cfg["seed"], device=cfg["device"], verbose=0)
    # Our own curve and eval records are the log; SB3's default logger would
    # create an empty /tmp/SB3-<date> folder at every learn() call.
    model.set_logger(Logger(folder=None, output_formats=[]))
    if cfg.get("init_from"):
        # Only the network's weights carry over (a later curriculum stage); the
        # optimiser, the schedule and the timestep count start afresh.
        from stable_baselines3.common.save_util import load_from_zip_file

        _, params, _ = load_from_zip_file(str(cfg["init_from"]), device=cfg["device"], load_data=False)
        filled = load_policy_weights(model.policy, params["policy"])
        if filled:
            cfg["init_obstacle_branch"] = "obs_net from nbr_net (the start had no obstacle tokens)"
    return model


#: the extractor prefixes SB3 keeps in a policy's state dict (one shared extractor)
EXTRACTOR_PREFIXES = ("features_extractor.", "pi_features_extractor.", "vf_features_extractor.")


def load_policy_weights(policy, state: dict) -> bool:
    """Load ``state`` into ``policy``; a start without an obstacle branch (trained
    with ``obs_obstacles=0``) into a network with one gets its obstacle MLP as a
    copy of its neighbour MLP: both read ``(rel_pos, rel_vel, scalar, distance)``,
    so an obstacle starts out as a neighbour of social index ``radius / 5 m``,
    an egoist, which the network already gives way to. Returns whether it did;
    any other mismatch is a ``ValueError``."""
    own = policy.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    obstacle = [k for k in missing if any(k.startswith(p + "obs_net.") for p in EXTRACTOR_PREFIXES)]
    reshaped = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if unexpected or missing != obstacle or reshaped:
        raise ValueError(f"--init-from network does not match: missing {missing}, unexpected {unexpected}, "
                         f"other shapes {reshaped}")
    state = dict(state)
    for key in obstacle:
        source = key.replace(".obs_net.", ".nbr_net.")
        if source not in state or state[source].shape != own[key].shape:
            raise ValueError(f"--init-from has no neighbour MLP {source!r} to start the obstacle branch from")
        state[key] = state[source].clone()
    policy.load_state_dict(state, strict=True)
    return bool(obstacle)


def load_run(path: Path, venv, cfg: dict):
    """A run saved by :func:`train` (``<name>_last.zip``) with its optimiser state and
    timestep count, attached to ``venv``, to continue where it stopped. The env
    copies restart from fresh episodes (their RNG continues from the run's
    seed, not from where the stopped session was), so a resumed run is
    reproducible from its command but not bit-identical to an unstopped one."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    model = PPO.load(path, env=venv, device=cfg["device"])
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def train(cfg: dict, progress: bool = True) -> dict:
    """Train with config ``cfg`` (see :func:`config_from_args`); returns the result record."""
    import stable_baselines3
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor

    from policies.ppo import ParallelEnvVec

    th.set_num_threads(int(cfg["threads"]))
    out = Path(cfg["out"])
    out.mkdir(parents=True, exist_ok=True)
    name = cfg["name"]
    probes = validation_envs(cfg)
    probe = probes[0]
    layout = probe.unwrapped.obs_layout
    cfg["obs_layout"] = {"dim": layout.dim, "n_neighbors": layout.n_neighbors,
                         "n_obstacles": layout.n_obstacles, "size": layout.size}
    cfg["dt"], cfg["max_cycles"] = probe.unwrapped.dt, probe.unwrapped.max_cycles
    cfg["order"] = int(np.atleast_1d(probe.unwrapped.task.order)[0])  # checked by PPOPolicy at load
    if cfg.get("batched"):
        from policies.ppo.batched_vec_env import BatchedVecEnv
        from stt_env import nav2d_v0, nav3d_v0

        if cfg.get("obstacle_mix") or cfg.get("tc_factor"):
            raise ValueError("--batched steps identical copies of one env: it takes neither "
                             "--obstacle-mix nor --tc-factor")
        module = nav2d_v0 if cfg["dim"] == 2 else nav3d_v0
        rows = BatchedVecEnv(module.vector_env(cfg["n_envs"], **env_kwargs(cfg)), seed=cfg["seed"],
                             action_repeat=cfg["action_repeat"], frame=cfg.get("frame", "world"))
    else:
        copies = iter(range(cfg["n_envs"]))
        rows = ParallelEnvVec(lambda: make_env(cfg, next(copies)), n_envs=cfg["n_envs"], seed=cfg["seed"],
                              action_repeat=cfg["action_repeat"], frame=cfg.get("frame", "world"))
    venv = VecMonitor(rows)
    last_zip, state_path = out / f"{name}_last.zip", out / f"{name}_state.json"
    resumed = bool(cfg.get("resume")) and last_zip.exists() and state_path.exists()
    state = json.loads(state_path.read_text()) if resumed else {}
    model = load_run(last_zip, venv, cfg) if resumed else build_model(cfg, venv, layout)
    # The config beside the intermediate checkpoints too, so that a `_best.zip`
    # loaded while the run goes on (or after it was stopped) acts as trained:
    # PPOPolicy reads the frame and the action repeat from it.
    run_cfg = {k: v for k, v in cfg.items() if k != "_cli"}
    run_cfg["env_kwargs"] = env_kwargs(cfg)
    for stem in (f"{name}_best", f"{name}_final"):
        (out / f"{stem}.json").write_text(strict_dumps(run_cfg, indent=2, default=str))

    curve: list[dict] = list(state.get("curve", []))
    stopped_early: dict = {}
    signalled: list[str] = []  # filled by _stop_on_signal
    best = dict(state.get("best", {"score": -np.inf, "timesteps": 0}))
    wall_before = float(state.get("wall_seconds", 0.0))  # of the sessions before a resume
    t_start = time.perf_counter() - wall_before
    saved = {"at": time.perf_counter()}

    def save_state(next_eval) -> None:
        """The whole run so far: model with optimiser and counts, curve, best, next evaluation."""
        model.save(last_zip)
        state_path.write_text(strict_dumps({"timesteps": int(model.num_timesteps), "curve": curve, "best": best,
                                          "next_eval": next_eval,
                                          "wall_seconds": round(time.perf_counter() - t_start, 1)},
                                         default=float))
        saved["at"] = time.perf_counter()
    seeds = list(cfg["eval_seeds"])
    gw = float(cfg.get("select_giveway", 0.0))

    def log_point(timesteps: int, with_eval: bool) -> None:
        eps = list(model.ep_info_buffer) if model.ep_info_buffer is not None else []
        row = {"timesteps": int(timesteps), "wall_s": round(time.perf_counter() - t_start, 2),
               "ep_return_mean": float(np.mean([e["r"] for e in eps])) if eps else float("nan")}
        if with_eval and seeds:
            ev = evaluate(model, cfg, seeds, env=probes)
            row.update({f"eval_{k}": v for k, v in ev.items()})
            if _score(ev, gw) >= best["score"]:
                best.update(score=_score(ev, gw), timesteps=int(timesteps), eval=ev)
                model.save(out / f"{name}_best.zip")
        curve.append(row)
        _write_curve(curve, out / f"{name}_curve.csv", None, name)  # live view of the run
        if not progress:  # one line per rollout for logs (and for the SIGTERM test to wait on)
            ev = "".join(f" {k[5:]}={v:.2f}" for k, v in row.items()
                         if k in ("eval_success", "eval_collision_free", "eval_reached_by_tc"))
            print(f"{name} {row['timesteps']} ts {row['wall_s']:.0f} s return {row['ep_return_mean']:.2f}{ev}",
                  flush=True)

    class Periodic(BaseCallback):
        def __init__(self):
            super().__init__()
            self.bar = None
            self.next_eval = cfg["eval_every"] if cfg["eval_every"] > 0 else None
            if resumed:
                self.next_eval = state.get("next_eval")

        def _on_training_start(self) -> None:
            if progress:
                from tqdm.auto import tqdm

                self.bar = tqdm(total=cfg["timesteps"], initial=int(model.num_timesteps), unit="step",
                                dynamic_ncols=True, desc=name)
            if not resumed:
                log_point(0, with_eval=self.next_eval is not None)

        def _on_step(self) -> bool:
            if self.bar is not None:
                self.bar.update(self.training_env.num_envs)
            limit = cfg.get("max_wall_minutes")
            if limit is not None and time.perf_counter() - t_start - wall_before > 60.0 * float(limit):
                stopped_early.update(at=int(self.num_timesteps), by="max_wall_minutes")
                return False
            return not signalled

        def _on_rollout_end(self) -> None:
            n = self.num_timesteps
            do_eval = self.next_eval is not None and n >= self.next_eval
            if do_eval:
                while self.next_eval <= n:
                    self.next_eval += cfg["eval_every"]
            log_point(n, with_eval=do_eval)
            if time.perf_counter() - saved["at"] > 60.0 * float(cfg.get("save_every_minutes") or 3.0):
                save_state(self.next_eval)
            if self.bar is not None and curve:
                last = curve[-1]
                post = {"ret": f"{last['ep_return_mean']:.2f}"}
                if "eval_collision_free" in last:
                    post.update(cf=f"{last['eval_collision_free']:.2f}", succ=f"{last['eval_success']:.2f}")
                self.bar.set_postfix(post)

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    periodic = Periodic()
    with _stop_on_signal(signalled):
        # a resumed run keeps its count (and optimiser) and trains up to the same total
        model.learn(total_timesteps=max(cfg["timesteps"] - int(model.num_timesteps), 1), callback=periodic,
                    progress_bar=False, reset_num_timesteps=not resumed)
    if signalled:
        stopped_early.update(at=int(model.num_timesteps), by=signalled[0])
    wall = time.perf_counter() - t_start
    save_state(periodic.next_eval)
    model.save(out / f"{name}_final.zip")
    final_eval = evaluate(model, cfg, seeds, env=probes) if seeds else {}
    if seeds and _score(final_eval, gw) >= best["score"]:
        best.update(score=_score(final_eval, gw), timesteps=int(model.num_timesteps), eval=final_eval)
        model.save(out / f"{name}_best.zip")
    keep = out / (f"{name}_best.zip" if cfg["keep"] == "best" and seeds else f"{name}_final.zip")
    (out / f"{name}.zip").write_bytes(keep.read_bytes())

    _write_curve(curve, out / f"{name}_curve.csv", out / f"{name}_curve.png", name)
    record = {
        **cfg,
        "env_kwargs": env_kwargs(cfg),
        "command": "python -m train.train_ppo " + " ".join(sys.argv[1:]) if cfg.get("_cli") else None,
        "timesteps_done": int(model.num_timesteps),
        "env_steps_done": int(model.num_timesteps) * cfg["action_repeat"],
        "wall_seconds": round(wall, 1),
        "resumed_at": state.get("timesteps") if resumed else None,
        "stopped_early_at": stopped_early.get("at"),
        "stopped_by": stopped_early.get("by"),
        "kept": cfg["keep"] if seeds else "final",
        "kept_timesteps": best["timesteps"] if cfg["keep"] == "best" and seeds else int(model.num_timesteps),
        "best_eval": best.get("eval"),
        "final_eval": final_eval,
        "versions": {"python": platform.python_version(), "torch": th.__version__,
                     "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__},
    }
    record.pop("_cli", None)
    (out / f"{name}.json").write_text(strict_dumps(record, indent=2, default=str))
    venv.close()
    return record


def _write_curve(curve: list[dict], csv_path: Path, png_path: Path | None, title: str) -> None:
    keys: list[str] = []
    for row in curve:
        keys += [k for k in row if k not in keys]
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for row in curve:
            w.writerow({k: row.get(k, "") for k in keys})
    if png_path is None:
        return
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        return
    ts = np.array([r["timesteps"] for r in curve], float)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    ret = np.array([r["ep_return_mean"] for r in curve], float)
    a1.plot(ts, ret, color="C0")
    a1.set(xlabel="timesteps (agent-decisions)", ylabel="mean episode return per agent",
           title="training (last 100 agent-episodes)")
    a1.grid(alpha=0.3)
    ev = [r for r in curve if "eval_success" in r]
    if ev:
        te = np.array([r["timesteps"] for r in ev], float)
        for key, lab, c in (("eval_collision_free", "collision-free", "C2"), ("eval_success", "success", "C1"),
                            ("eval_reached_by_tc", "agents reached by t_c", "C4")):
            a2.plot(te, [r[key] for r in ev], marker="o", ms=3, label=lab, color=c)
        a2.set(xlabel="timesteps (agent-decisions)", ylabel="rate", ylim=(-0.05, 1.05),
               title="held-out validation seeds")
        a2.legend(loc="best", fontsize=8)
        a2.grid(alpha=0.3)
    from matplotlib.ticker import FuncFormatter

    starts = [r for i, r in enumerate(curve) if "stage" in r and (i == 0 or curve[i - 1].get("stage") != r["stage"])]
    for r in starts:  # curriculum stages
        for ax in (a1, a2):
            ax.axvline(r["timesteps"], color="0.6", lw=0.8, ls="--")
        a2.text(r["timesteps"], 1.02, f" n={int(r['n_agents'])}", fontsize=7, color="0.4")
    for ax in (a1, a2):  # timesteps in millions: raw counts overlap
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1e6:g} M"))
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


SIGNALS = ("SIGINT", "SIGTERM")


def train_curriculum(cfg: dict, progress: bool = True) -> dict:
    """Train the stages of ``cfg["curriculum"]`` in order, each from the kept model
    of the one before (the first from ``cfg["init_from"]`` if given): stage ``i``
    is an ordinary run named ``<name>_s<i>_n<N>`` in ``--out``. Then ``<name>.zip``
    is the last stage's kept model and ``<name>.json`` its record with a
    ``curriculum`` list (per stage: agents, timesteps, wall time, kept and
    best evaluation) and the totals; ``<name>_curve.csv``/``.png`` join the
    stages' curves on one timestep axis. A stage stopped by a signal ends the
    curriculum; with ``resume`` a finished stage (its record written, not
    stopped by a signal) is skipped and a stopped one continues from its
    ``_last.zip``."""
    out, name = Path(cfg["out"]), cfg["name"]
    init_from, records, curve, offset = cfg.get("init_from"), [], [], 0
    for i, stage in enumerate(cfg["curriculum"]):
        stage_cfg = {**cfg, "curriculum": None, "n_agents": stage["n_agents"], "timesteps": stage["timesteps"],
                     "max_wall_minutes": stage["max_wall_minutes"] or cfg.get("max_wall_minutes"),
                     "name": f"{name}_s{i + 1}_n{stage['n_agents']}", "init_from": init_from}
        rec_path = out / f"{stage_cfg['name']}.json"
        rec = json.loads(rec_path.read_text()) if cfg.get("resume") and rec_path.exists() else None
        if rec is None or rec.get("stopped_by") in SIGNALS or "timesteps_done" not in rec:
            rec = train(stage_cfg, progress=progress)
        records.append(rec)
        with open(out / f"{stage_cfg['name']}_curve.csv") as fh:
            for row in csv.DictReader(fh):
                row = {k: float(v) for k, v in row.items() if v not in ("", None)}
                curve.append({**row, "timesteps": offset + row["timesteps"], "stage": i + 1,
                              "n_agents": stage["n_agents"]})
        offset += rec["timesteps_done"]
        init_from = str(out / f"{stage_cfg['name']}.zip")
        if rec.get("stopped_by") in SIGNALS:
            break
    (out / f"{name}.zip").write_bytes(Path(init_from).read_bytes())
    record = {**records[-1], "name": name, "curriculum": [
        {"n_agents": r["n_agents"], "timesteps_done": r["timesteps_done"], "wall_seconds": r["wall_seconds"],
         "stopped_by": r.get("stopped_by"), "kept_timesteps": r["kept_timesteps"], "best_eval": r["best_eval"],
         "final_eval": r["final_eval"]} for r in records],
        "timesteps_done": int(sum(r["timesteps_done"] for r in records)),
        "wall_seconds": round(sum(r["wall_seconds"] for r in records), 1),
        "command": "python -m train.train_ppo " + " ".join(sys.argv[1:]) if cfg.get("_cli") else None}
    record["env_steps_done"] = record["timesteps_done"] * cfg["action_repeat"]
    record.pop("_cli", None)
    (out / f"{name}.json").write_text(strict_dumps(record, indent=2, default=str))
    _write_curve(curve, out / f"{name}_curve.csv", out / f"{name}_curve.png", name)
    return record


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    cfg = config_from_args(args)
    cfg["_cli"] = argv is None
    run = train_curriculum if cfg["curriculum"] else train
    record = run(cfg, progress=not args.no_progress)
    fe = record.get("final_eval") or {}
    print(f"done: {record['timesteps_done']} timesteps in {record['wall_seconds']} s; "
          f"final eval {fe}; kept {record['kept']} @ {record['kept_timesteps']} -> "
          f"{Path(cfg['out']) / (cfg['name'] + '.zip')}")
    return record


if __name__ == "__main__":
    main()
