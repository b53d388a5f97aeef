"""Soak: many env steps over many episodes; resident memory (RSS) and non-finite values.

    python benchmarks/soak.py [--steps 1000000] [--samples 40] [--out DIR]

Six drivers run one after another in one process, ``steps / 6`` env steps each:
random actions, the nominal policy and the STT policy, in the 2D (pymunk) and
the 3D world (``--policies`` picks some of them).
Every driver plays ``random_swap`` with n = 5, two orbiting obstacles,
randomized dynamics and a disturbance (w_max = 0.3), episodes of at most 250
steps, a fresh seed per episode (so a new task, world, dynamics and
disturbance are built at every reset); the random driver also ends agents at
their first contact (``terminate_on_collision``), so agents leave mid-episode.
Every step checks that every observation and reward is finite. Each driver
first runs 2000 unmeasured steps (kernels load at their first call).

RSS (``/proc/self/statm``, Linux) is sampled ``samples`` times per driver. A
driver's growth is the largest RSS after its warm-up (its first 5 % of steps)
minus the RSS at the end of the warm-up; ``BOUND_MB`` is the bound the slow
test (tests/test_soak.py) holds each driver to. Prints the RSS curve and
writes it, with the growths, to ``soak.md`` in ``--out DIR`` (default
``out/benchmarks``; ``--out docs/benchmarks`` for the shipped table).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

import report

from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0

BOUND_MB = 16.0  # allowed RSS growth per driver after its warm-up
WARMUP = 0.05  # share of a driver's steps before its baseline RSS is taken
DRIVERS = (("random", 2), ("nominal", 2), ("stt", 2), ("random", 3), ("nominal", 3), ("stt", 3))
ENV_KW = dict(scenario="random_swap", n_agents=5, n_obstacles=2, dynamics="randomized",
              disturbance=0.3, max_cycles=250)


def rss_mb() -> float:
    """Resident set size of this process in MB (Linux: /proc/self/statm)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def drive(policy: str, dim: int, steps: int, samples: int = 40) -> dict:
    """``steps`` env steps of ``policy`` in ``dim``; the RSS curve and the checks."""
    mod = nav3d_v0 if dim == 3 else nav2d_v0
    env = mod.parallel_env(**ENV_KW, terminate_on_collision=policy == "random")
    base = env.unwrapped
    # the soak is about memory and finite values: STT's feasibility warning is not
    pol = make_policy(policy, env, **({"on_infeasible": "ignore"} if policy == "stt" else {}))
    every = max(1, steps // samples)
    warm = max(1, int(WARMUP * steps))
    curve, episodes, done, nonfinite, t0 = [], 0, 0, 0, time.perf_counter()
    baseline = None
    while done < steps:
        obs, infos = env.reset(seed=episodes)
        pol.reset(obs, infos)
        episodes += 1
        while env.agents and done < steps:
            if len(obs) != len(env.agents):  # agents that just ended keep a final observation
                obs = {a: obs[a] for a in env.agents}
            obs, rewards, _, _, _ = env.step(pol.act(obs))
            done += 1
            if not (np.isfinite(base._geom.obs).all() and np.isfinite(list(rewards.values())).all()):
                nonfinite += 1
            if done == warm:
                baseline = rss_mb()
            if done % every == 0 or done == steps:
                curve.append((done, rss_mb()))
    after = [mb for k, mb in curve if k > warm]
    return {"policy": policy, "dim": dim, "steps": done, "episodes": episodes, "nonfinite_steps": nonfinite,
            "curve": curve, "baseline_mb": baseline, "growth_mb": max(after) - baseline if after else 0.0,
            "seconds": time.perf_counter() - t0}


def soak(steps: int, samples: int = 40, warmup_steps: int = 2000, drivers=DRIVERS) -> list[dict]:
    """Every driver of ``drivers`` (default :data:`DRIVERS`), ``steps / len(drivers)``
    steps each (the remainder one each to the first drivers, so the total is
    ``steps``), after ``warmup_steps`` unmeasured steps of every driver (kernels
    compile or load at their first call, some only at the first contact: one-off,
    not growth)."""
    for policy, dim in drivers:
        drive(policy, dim, warmup_steps, samples=1)
    share, extra = divmod(steps, len(drivers))
    return [drive(policy, dim, share + (k < extra), samples)
            for k, (policy, dim) in enumerate(drivers)]


def _commit() -> str:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def render(results: list[dict], command: str) -> str:
    total = sum(r["steps"] for r in results)
    lines = [
        "# Soak: env steps over many episodes, RSS and non-finite values",
        "",
        f"Regenerate: `{command}` ({platform.python_version()}, {platform.machine()}, "
        f"commit {_commit()}).",
        "",
        f"* {total:,} env steps; `random_swap` n = 5, two orbiting obstacles, randomized dynamics, "
        "disturbance 0.3, episodes of at most 250 steps, a fresh seed (task, world, dynamics, "
        "disturbance) per episode; the random driver ends agents at their first contact.",
        f"* Growth = largest RSS after a driver's warm-up ({100 * WARMUP:.0f} % of its steps) minus the "
        f"RSS at the end of it; the slow test (`tests/test_soak.py`) holds each driver to "
        f"{BOUND_MB:g} MB and to zero non-finite observations or rewards.",
        "* Before the env reused its world across resets, every 2D reset built a new pymunk space, "
        "and pymunk kept ~5 kB of native memory of each: RSS grew without bound over many short "
        "episodes (docs/decisions.md, \"One world per env\").",
        "",
        "| driver | world | steps | episodes | non-finite steps | RSS after warm-up (MB) | growth (MB) | s |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        lines.append(f"| {r['policy']} | {r['dim']}D | {r['steps']:,} | {r['episodes']:,} | "
                     f"{r['nonfinite_steps']} | {r['baseline_mb']:.1f} | {r['growth_mb']:+.2f} | "
                     f"{r['seconds']:.0f} |")
    lines += ["", "RSS curve (MB) at each sample of each driver's steps:", "",
              "| driver | " + " | ".join(f"{k:,}" for k, _ in results[0]["curve"][:: max(1, len(results[0]['curve']) // 10)])
              + " |", "|---|" + "---:|" * len(results[0]["curve"][:: max(1, len(results[0]['curve']) // 10)])]
    for r in results:
        pick = r["curve"][:: max(1, len(r["curve"]) // 10)]
        lines.append(f"| {r['policy']} {r['dim']}D | " + " | ".join(f"{mb:.1f}" for _, mb in pick) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000, help="env steps in all (split over the drivers)")
    ap.add_argument("--samples", type=int, default=40, help="RSS samples per driver")
    report.add_out_argument(ap, "soak.md")
    ap.add_argument("--policies", default=",".join(sorted({p for p, _ in DRIVERS})),
                    help="comma list of the drivers' policies to run (random, nominal, stt)")
    args = ap.parse_args()
    chosen = set(args.policies.split(","))
    results = soak(args.steps, args.samples, drivers=tuple(d for d in DRIVERS if d[0] in chosen))
    for r in results:
        print(f"{r['policy']:>8} {r['dim']}D: {r['steps']:,} steps, {r['episodes']:,} episodes, "
              f"{r['nonfinite_steps']} non-finite, RSS growth {r['growth_mb']:+.2f} MB, {r['seconds']:.0f} s")
        print("   RSS curve (steps: MB): " + ", ".join(f"{k}: {mb:.1f}" for k, mb in r["curve"]))
    command = f"python benchmarks/soak.py --steps {args.steps} --samples {args.samples}"
    report.write(args.out, "soak.md", render(results, command))


if __name__ == "__main__":
    main()
