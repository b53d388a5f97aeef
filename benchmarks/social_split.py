"""Who gives way in a head-on swap, against the social indices (eq. SIF), per method.

    python benchmarks/social_split.py [--methods stt,sbc,ra_cbf,wbvc,orca] [--seeds 2000-2004]
                                      [--dims 2,3] [--conditions nominal] [--out docs/benchmarks]

Two agents swap (`random_swap`, `n_agents=2`, `social=[s0, s1]`); agent 0's share of
the pair's lateral deviation (`stt_apps.metrics.yield_share`) is compared with the
paper's phi_01 = s0 / (s0 + s1). Prints per method, world, condition and pair: the
mean measured share, its distance from phi, how many seeds inverted the order
(the more altruistic agent deviating less, for unequal indices), and strict success.
It writes social_split.md into --out (default out/benchmarks).
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies import make_policy  # noqa: E402
from stt_apps.compare import CONDITIONS  # noqa: E402
from stt_apps.evaluation import run_episode  # noqa: E402
from stt_apps.metrics import lateral_deviation, yield_share  # noqa: E402
from stt_env import nav2d_v0, nav3d_v0  # noqa: E402

PAIRS = ((0.1, 0.9), (0.3, 0.7), (0.5, 0.5), (0.8, 0.2))
TIE = 0.02      # a share this close to 1/2 is a tie, not an inversion


def episode(method, dim, condition, social, seed):
    env = (nav3d_v0 if dim == 3 else nav2d_v0).parallel_env(
        scenario="random_swap", n_agents=2, social=list(social), **dict(CONDITIONS)[condition])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = make_policy(method, env)
        result = run_episode(env, policy, seed=seed, policy_name=method)
    task = env.unwrapped.task
    # an encounter: the two left their straight paths by more than a body radius together
    share = yield_share(lateral_deviation(result.positions, task.start, task.target), 0, 1,
                        min_total=float(task.body_radius.min()))
    return share, bool(result.summary["success"])


def seeds_of(text):
    if "-" in text:
        lo, hi = (int(x) for x in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(x) for x in text.split(",")]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--methods", default="stt,sbc,ra_cbf,wbvc,orca")
    p.add_argument("--seeds", default="2000-2004")
    p.add_argument("--dims", default="2,3")
    p.add_argument("--conditions", default="nominal")
    p.add_argument("--out", default="out/benchmarks", help="directory for social_split.md (default out/benchmarks; --out docs/benchmarks rewrites the shipped table)")
    args = p.parse_args(argv)
    seeds = seeds_of(args.seeds)
    rows = []
    for method in args.methods.split(","):
        for dim in (int(d) for d in args.dims.split(",")):
            for condition in args.conditions.split(","):
                for s0, s1 in PAIRS:
                    phi = s0 / (s0 + s1)
                    got = [episode(method, dim, condition, (s0, s1), seed) for seed in seeds]
                    shares = np.array([g[0] for g in got if g[0] is not None], float)
                    # the order turned round, beyond a tie (|share - 1/2| <= TIE)
                    inverted = int(np.sum(((shares - 0.5) * (phi - 0.5) < 0.0)
                                          & (np.abs(shares - 0.5) > TIE))) if phi != 0.5 else 0
                    mean = float(shares.mean()) if shares.size else float("nan")
                    row = (method, f"{dim}D", condition, f"({s0}, {s1})", f"{phi:.2f}",
                           f"{mean:.2f}", f"{abs(mean - phi):.2f}", f"{inverted}/{shares.size}",
                           f"{sum(g[1] for g in got)}/{len(got)}")
                    rows.append(row)
                    print(" | ".join(row), flush=True)
    table = ("| method | world | condition | (s0, s1) | phi_01 | agent 0's share | from phi | "
             "inverted | strict success |\n|---|---|---|---|---:|---:|---:|---:|---:|\n"
             + "\n".join("| " + " | ".join(r) + " |" for r in rows) + "\n")
    if args.out:
        command = "python benchmarks/social_split.py " + " ".join(argv if argv is not None else sys.argv[1:])
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "social_split.md").write_text(
            "# Who gives way: measured share of the lateral deviation against phi\n\n"
            f"`{command.strip()}`: head-on swaps of two agents (`random_swap`, `n_agents=2`), "
            f"seeds {seeds[0]}-{seeds[-1]}; agent 0's share dev_0 / (dev_0 + dev_1) of the bodies' "
            "largest distances from their straight paths (`stt_apps.metrics.yield_share`), mean over "
            "the seeds with an encounter (the two left their straight paths by more than a body radius "
            "together: the denominator of *inverted*); *inverted*: encounters where the more "
            "altruistic agent deviated less (beyond a tie of 0.02).\n\n" + table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
