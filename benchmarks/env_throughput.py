"""Env throughput with random actions: env steps/s and agent-steps/s.

    python benchmarks/env_throughput.py [--steps 2000] [--repeats 5]

Scenario ``random_swap`` (2D pymunk world, 3D point-mass world), default env
settings (dt = 0.02 s, 1 physics sub-step), n = 5, 10, 20, 100. Actions are
pre-drawn so that the policy costs nothing; each figure is the median over
``repeats`` timed runs after a warm-up. Writes ``env.md`` into ``--out DIR``
(default ``out/benchmarks``; ``--out docs/benchmarks`` for the shipped table).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

import machine
import report
from stt_env import nav2d_v0, nav3d_v0

GOAL = 100_000  # agent-steps/s at n = 20 in 2D (issue: environment)


def measure(mod, n: int, steps: int, repeats: int, **env_kw) -> float:
    env = mod.parallel_env(scenario="random_swap", n_agents=n, max_cycles=10**9, **env_kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    d = env.unwrapped.dim
    pool = [{a: rng.uniform(-1, 1, d).astype(np.float32) for a in env.possible_agents} for _ in range(64)]
    for i in range(200):
        env.step(pool[i % 64])
    rates = []
    for _ in range(repeats):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for i in range(steps):
            env.step(pool[i % 64])
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    report.add_out_argument(ap, "env.md")
    args = ap.parse_args()
    ref = machine.reference_seconds()
    rows = []
    for dim, mod in ((2, nav2d_v0), (3, nav3d_v0)):
        for n in (5, 10, 20, 100):
            sps = measure(mod, n, args.steps, args.repeats)
            rows.append((dim, n, sps, sps * n))
            print(f"{dim}D n={n:4d}: {sps:9.0f} env steps/s  {sps * n:10.0f} agent-steps/s", flush=True)
    goal_row = next(r for r in rows if r[0] == 2 and r[1] == 20)
    lines = [
        "# Environment throughput",
        "",
        "Random actions, `random_swap`, default settings (dt = 0.02 s, 1 physics sub-step).",
        f"Median of {args.repeats} runs of {args.steps} steps each, after a warm-up.",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}; "
        f"reference (10^7 Python additions, best of 3) {ref:.2f} s.",
        "Regenerate with `python benchmarks/env_throughput.py`.",
        "",
        "| world | n | env steps/s | agent-steps/s |",
        "|---|---:|---:|---:|",
    ]
    lines += [f"| {d}D | {n} | {sps:,.0f} | {aps:,.0f} |" for d, n, sps, aps in rows]
    lines += ["", f"Goal: ≥ {GOAL:,} agent-steps/s at n = 20 in 2D; measured {goal_row[3]:,.0f} "
              f"({goal_row[3] / GOAL:.2f}× the goal).", ""]
    report.write(args.out, "env.md", "\n".join(lines))


if __name__ == "__main__":
    main()
