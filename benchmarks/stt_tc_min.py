"""STT at its own shortest prescribed time: does the tube budget hold where it says it does?

    python benchmarks/stt_tc_min.py [--seeds 12000-12024] [--dims 2,3] [--ns 5,10,20]
                                    [--conditions nominal,disturbance,unknown_dynamics,both]
                                    [--out docs/benchmarks]

For each random_swap cell and seed the task is posed at STT's own minimum,
``policies.stt.feasibility.feasible_t_c`` (rule 2 of docs/feasibility.md, rounded up
to 0.1 s), and STT runs it; an episode counts when it is a strict TRAS success and
the tube certificate holds at every step. Prints one line per cell with the
median k = t_c / t_opt(A) posed and writes stt_tc_min.md into --out.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from report import add_out_argument, write  # noqa: E402
from social_split import seeds_of  # noqa: E402

from policies import make_policy  # noqa: E402
from policies.stt import feasible_t_c  # noqa: E402
from stt_apps.compare import CONDITIONS, posed_tightness  # noqa: E402
from stt_apps.evaluation import run_episode  # noqa: E402
from stt_env import nav2d_v0, nav3d_v0  # noqa: E402


def episode(dim, n, condition, seed):
    """(k posed, held) of one episode at STT's own t_c_min."""
    mod = nav3d_v0 if dim == 3 else nav2d_v0
    kw = {"scenario": "random_swap", "n_agents": n, **CONDITIONS[condition]}
    probe = mod.parallel_env(**kw, tightness=1.0)      # the layout; its t_c is replaced
    probe.reset(seed=seed)
    t_c = float(feasible_t_c([probe.unwrapped.task_spec(a) for a in probe.possible_agents]).max())
    env = mod.parallel_env(**kw, t_c=t_c)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run_episode(env, make_policy("stt", env), seed=seed, policy_name="stt")
    return posed_tightness(env)[0], bool(res.summary["success"]) and bool(res.certificate["holds"])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="12000-12024", help="A-B or a,b,c (default 12000-12024)")
    p.add_argument("--dims", default="2,3")
    p.add_argument("--ns", default="5,10,20")
    p.add_argument("--conditions", default=",".join(CONDITIONS))
    add_out_argument(p, "stt_tc_min.md")
    args = p.parse_args(argv)
    seeds = seeds_of(args.seeds)
    rows = []
    for dim in (int(d) for d in args.dims.split(",")):
        for condition in args.conditions.split(","):
            for n in (int(x) for x in args.ns.split(",")):
                t0 = time.perf_counter()
                out = [episode(dim, n, condition, s) for s in seeds]
                k = float(np.median([o[0] for o in out]))
                held = sum(o[1] for o in out)
                rows.append((dim, condition, n, k, held, len(seeds)))
                print(f"{dim}D {condition:16s} n={n:<3d} k = {k:.2f}  held {held}/{len(seeds)}  "
                      f"[{time.perf_counter() - t0:.0f} s]", flush=True)
    total = sum(r[4] for r in rows), sum(r[5] for r in rows)
    lines = ["# STT at its own shortest prescribed time", "",
             f"`python benchmarks/stt_tc_min.py --seeds {args.seeds} --out docs/benchmarks`: random_swap, "
             "each task posed at `policies.stt.feasibility.feasible_t_c` (STT's t_c_min, rule 2 of "
             "[feasibility.md](../feasibility.md), rounded up to 0.1 s); *held* = strict TRAS success and "
             "the tube certificate at every step. k = t_c / t_opt(A), median over the seeds.", "",
             "| world | condition | n | k posed | held |", "|---|---|---:|---:|---:|"]
    lines += [f"| {d}D | {c} | {n} | {k:.2f} | {h}/{m} |" for d, c, n, k, h, m in rows]
    lines += ["", f"Held: {total[0]} of {total[1]} episodes.", ""]
    print(f"held {total[0]} of {total[1]}")
    write(args.out, "stt_tc_min.md", "\n".join(lines))
    return 0 if total[0] == total[1] else 1


if __name__ == "__main__":
    sys.exit(main())
