"""PPO policy compute time per env step for all agents: the compiled torch-free
forward pass beside the torch one, and STT's, in the same loop.

    python benchmarks/ppo_step.py [--steps 300] [--out DIR]

Runs ``make_policy("ppo", env)`` (the shipped checkpoint of each world: its
exported actor, :mod:`policies.ppo.kernels`), the same checkpoint's SB3 model
through torch (``backend="torch"``, the path every PPO act took before the
export; 1 torch thread) and ``make_policy("stt", env)`` on real observations of
``random_swap`` (2D order-1 robots, 3D order-2 UAVs, the env's default
arguments), and times every ``policy.act(obs)`` of a policy driving the env
(physics is not timed). The policies take turns in rounds of ``--steps /
--rounds`` steps from the same seeds, so a change of load on a shared machine
hits them alike; the ratios are of medians of the same run.

* ``decide``: PPO with ``action_repeat=1``, so every call re-packs the
  observations and runs the network: one batched forward pass for all agents;
* ``held``: the exported PPO as shipped, deciding every ``action_repeat``-th
  step and holding the action in between (mean over steps: what an env loop pays);
* ``stt``: the STT policy's ``act`` in the same loop.

Prints the table and writes it (with the command and the machine) as ``ppo.md`` into
``--out DIR`` (default ``out/benchmarks``; ``--out docs/benchmarks`` for the shipped table).
Needs torch and stable-baselines3 for the torch column (``--no-torch`` leaves it out).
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

MODULES = {2: nav2d_v0, 3: nav3d_v0}


def _policies(mod, n: int, with_torch: bool) -> dict:
    from policies.ppo import SHIPPED

    env = mod.parallel_env(scenario="random_swap", n_agents=n)
    dim = env.unwrapped.obs_layout.dim
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pols = {"numpy": make_policy("ppo", env, action_repeat=1), "held": make_policy("ppo", env),
                "stt": make_policy("stt", env)}
        if with_torch:
            pols["torch"] = make_policy("ppo", env, path=SHIPPED[dim].with_suffix(".zip"), backend="torch",
                                        action_repeat=1)
    return env, pols


def time_policy(env, pol, steps: int, warmup: int, seed: int) -> np.ndarray:
    """Microseconds per ``act`` of ``pol`` driving ``env`` for ``steps`` steps after
    ``warmup`` (an episode that ends restarts from ``seed``)."""
    obs, infos = env.reset(seed=seed)
    pol.reset(obs, infos)
    us = []
    for k in range(warmup + steps):
        if not env.agents:
            obs, infos = env.reset(seed=seed)
            pol.reset(obs, infos)
        t0 = time.perf_counter()
        acts = pol.act(obs)
        if k >= warmup:
            us.append(1e6 * (time.perf_counter() - t0))
        obs, *_ = env.step(acts)
    return np.array(us)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="timed steps per (world, n)")
    ap.add_argument("--rounds", type=int, default=5, help="rounds the steps are split into (the policies take turns)")
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--ns", default="5,10,20")
    ap.add_argument("--dims", default="2,3")
    ap.add_argument("--no-torch", action="store_true", help="leave out the torch column")
    report.add_out_argument(ap, "ppo.md")
    args = ap.parse_args()
    with_torch = not args.no_torch
    if with_torch:
        import torch as th

        th.set_num_threads(1)
    ref = machine.reference_seconds()
    header = ("| dim | n | PPO decide, compiled (us) | PPO decide, torch (us) | torch / compiled | "
              "PPO held mean, compiled (us) | action_repeat | STT act (us) | compiled / STT |")
    lines = [header, "|" + "---|" * 9]
    print(header, flush=True)
    for d in (int(x) for x in args.dims.split(",")):
        for n in (int(x) for x in args.ns.split(",")):
            env, pols = _policies(MODULES[d], n, with_torch)
            per = max(1, args.steps // args.rounds)
            t = {name: [] for name in pols}
            for r in range(args.rounds):  # the policies in turn, each driving the env for a round
                for name, pol in pols.items():
                    t[name].append(time_policy(env, pol, per, args.warmup, seed=2000 + r))
            t = {name: np.concatenate(v) for name, v in t.items()}
            med = {name: float(np.median(v)) for name, v in t.items()}
            torch_cells = (f"{med['torch']:.0f} | {med['torch'] / med['numpy']:.1f}" if with_torch else "– | –")
            row = (f"| {d}D | {n} | {med['numpy']:.0f} | {torch_cells} | {t['held'].mean():.0f} | "
                   f"{pols['held'].action_repeat} | {med['stt']:.0f} | {med['numpy'] / med['stt']:.1f} |")
            lines.append(row)
            print(row, flush=True)
    ref_after = machine.reference_seconds()
    versions = f"numpy {np.__version__}"
    if with_torch:
        versions += f", torch {th.__version__}"
    text = "\n".join([
        "# PPO policy step time: compiled forward pass, torch, STT",
        "",
        "Compute time of `policy.act(obs)` per env step for **all agents**, on `random_swap` with the",
        "env's default arguments (2D order-1 robots, 3D order-2 UAVs), real observations, env stepped in",
        "between, physics not timed. *Compiled*: `make_policy(\"ppo\", env)`, the shipped checkpoint's",
        "exported actor run by `policies/ppo/kernels.py` (numba, no torch); *torch*: the same checkpoint's",
        "SB3 model (`backend=\"torch\"`, 1 thread), the path every PPO act took before the export. *Decide*",
        "re-packs the observations and runs the network at every call (`action_repeat=1`): one batched",
        "pass for all agents; *held* is the compiled PPO as shipped, deciding every `action_repeat`-th",
        "step (mean over steps). STT is `make_policy(\"stt\", env)` timed in the same loop (its own",
        "benchmark, with the compiled kernel alone, is [stt.md](stt.md)). Each policy drives the env; they",
        "take turns in rounds from the same seeds; medians; the ratios are of the same run.",
        "",
        f"Command: `python benchmarks/ppo_step.py --steps {args.steps} --rounds {args.rounds} --out docs/benchmarks` "
        f"({args.warmup} warm-up steps per round).",
        "",
        *lines,
        "",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"{versions}; reference loop (10^7 additions) {ref:.2f} s before, {ref_after:.2f} s after "
        "(shared 2-core host: other jobs ran meanwhile).",
        "",
    ])
    report.write(args.out, "ppo.md", text)


if __name__ == "__main__":
    main()
