"""PPO policy compute time per env step for all agents, beside STT's in the same loop.

    python benchmarks/ppo_step.py [--steps 300] [--out DIR]

Runs ``make_policy("ppo", env)`` (the shipped checkpoint of each world,
re-packing the env's observation into its training layout) and
``make_policy("stt", env)`` on real observations of ``random_swap`` (2D
order-1 robots, 3D order-2 UAVs, the env's default arguments) and times every
``policy.act(obs)``; the env is stepped in between (physics is not timed).

* ``decide``: PPO with ``action_repeat=1``, so every call re-packs the
  observations and runs the network: one batched forward pass for all agents
  (the ``passes/act`` column counts the extractor's forward calls per ``act``);
* ``held``: PPO as shipped, deciding every ``action_repeat``-th step and
  holding the action in between (mean over steps: what an env loop pays);
* ``stt``: the STT policy's ``act`` in the same loop.

Medians (us) because the machine is shared (means carry its spikes: compare
the decide mean with its median); the Python reference timing of
:mod:`machine` says how fast it was. Writes ``ppo.md`` into ``--out DIR``
(default ``out/benchmarks``; ``--out docs/benchmarks`` for the shipped table).
"""
from __future__ import annotations

import argparse
import platform
import time
import warnings

import numpy as np

import machine
import report
from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0


def time_act(mod, n: int, name: str, steps: int, warmup: int, seed: int = 0, **policy_kw):
    """(us per act call, forward passes per call) of ``steps`` timed steps after ``warmup``."""
    env = mod.parallel_env(scenario="random_swap", n_agents=n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = make_policy(name, env, **policy_kw)
    passes = [0]
    if name == "ppo":
        pol.model.policy.features_extractor.register_forward_hook(lambda *a: passes.__setitem__(0, passes[0] + 1))
    obs, infos = env.reset(seed=seed)
    pol.reset(obs, infos)
    us = []
    for k in range(warmup + steps):
        if not env.agents:
            obs, infos = env.reset(seed=seed)
            pol.reset(obs, infos)
        if k == warmup:
            passes[0] = 0
        t0 = time.perf_counter()
        acts = pol.act(obs)
        if k >= warmup:
            us.append(1e6 * (time.perf_counter() - t0))
        obs, *_ = env.step(acts)
    return np.array(us), passes[0] / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--ns", default="5,10,20")
    ap.add_argument("--dims", default="2,3")
    report.add_out_argument(ap, "ppo.md")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    import torch as th

    th.set_num_threads(1)
    ref = machine.reference_seconds()
    rows = []
    header = (f"| dim | n | PPO decide med (us) | PPO decide mean (us) | passes/act | PPO held mean (us) | "
              f"action_repeat | STT act med (us) | PPO decide / STT (medians) |")
    lines = [header, "|" + "---|" * 9]
    print(header)
    for d in (int(x) for x in args.dims.split(",")):
        mod = nav2d_v0 if d == 2 else nav3d_v0
        for n in (int(x) for x in args.ns.split(",")):
            dec, passes = time_act(mod, n, "ppo", args.steps, args.warmup, action_repeat=1)
            held, _ = time_act(mod, n, "ppo", args.steps, args.warmup)
            stt, _ = time_act(mod, n, "stt", args.steps, args.warmup)
            env = mod.parallel_env(scenario="random_swap", n_agents=n)
            rep = make_policy("ppo", env).action_repeat
            row = (f"| {d}D | {n} | {np.median(dec):.0f} | {dec.mean():.0f} | {passes:.2f} | {held.mean():.0f} | {rep} | "
                   f"{np.median(stt):.0f} | {np.median(dec) / np.median(stt):.1f} |")
            rows.append(row)
            lines.append(row)
            print(row, flush=True)
    ref_after = machine.reference_seconds()
    text = "\n".join([
        "# PPO policy step time, beside STT",
        "",
        "Compute time of `policy.act(obs)` per env step for **all agents**, on `random_swap` with the",
        "env's default arguments (2D order-1 robots, 3D order-2 UAVs), real observations, env stepped in",
        "between, physics not timed. PPO is the shipped checkpoint of each world (torch, 1 thread, CPU);",
        "*decide* re-packs the observations and runs the network at every call (`action_repeat=1`),",
        "*passes/act* counts the attention extractor's forward calls per call (1: one batched pass for all",
        "agents); *held* is PPO as shipped, deciding every `action_repeat`-th step (mean over steps).",
        "STT is `make_policy(\"stt\", env)` timed in the same loop (its own benchmark, with the compiled",
        "kernel alone, is [stt.md](stt.md)).",
        "",
        f"Command: `python benchmarks/ppo_step.py` ({args.steps} timed steps after {args.warmup} warm-up "
        "steps, medians).",
        "",
        *lines,
        "",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"torch {th.__version__}; reference loop (10^7 additions) {ref:.2f} s before, {ref_after:.2f} s after "
        "(shared 2-core host: other jobs ran meanwhile).",
        "",
    ])
    if not args.no_write:
        report.write(args.out, "ppo.md", text)


if __name__ == "__main__":
    main()
