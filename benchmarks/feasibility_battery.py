"""Is `policies.stt.feasibility` sound? A battery of dynamic tasks at their default t_c.

    python benchmarks/feasibility_battery.py [--seeds 6000-6004] [--cases a,b] [--run-refused]
                                             [--out docs/benchmarks]

Each case is a scenario with its keywords; each seed one episode. A task the check
refuses is counted with its rule (and run only with --run-refused); an accepted one
is run with the STT policy and must end in strict TRAS success with the tube
certificate holding. Prints one line per case (accepted, of those failed, refused
and why) and writes feasibility_battery.md into --out (default out/benchmarks). The table of
docs/feasibility.md comes from this script.
"""
from __future__ import annotations

import argparse
import collections
import re
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies import make_policy  # noqa: E402
from policies.stt import feasibility  # noqa: E402
from stt_apps.evaluation import run_episode  # noqa: E402
from stt_env import nav2d_v0, nav3d_v0  # noqa: E402

CASES = {
    "random_swap 2D n=10, 4 obstacles": (2, "random_swap", dict(n_agents=10, n_obstacles=4)),
    "random_swap 2D n=10, 8 obstacles": (2, "random_swap", dict(n_agents=10, n_obstacles=8)),
    "random_swap 2D n=20, 8 obstacles": (2, "random_swap", dict(n_agents=20, n_obstacles=8)),
    "random_swap 3D n=10, 4 obstacles": (3, "random_swap", dict(n_agents=10, n_obstacles=4)),
    "random_swap 3D n=10, 8 obstacles": (3, "random_swap", dict(n_agents=10, n_obstacles=8)),
    "random_swap 3D n=20, 8 obstacles": (3, "random_swap", dict(n_agents=20, n_obstacles=8)),
    "crowd 2D": (2, "crowd", {}),
    "crowd 3D": (3, "crowd", {}),
    "narrow_passage, social (0.05, 0.95), jitter 1, gap (0.7, 1.6)": (
        2, "narrow_passage", dict(social_range=(0.05, 0.95), lateral_jitter=1.0, gap_range=(0.7, 1.6))),
    "narrow_passage, social (0.5, 0.5)": (2, "narrow_passage", dict(social=[0.5, 0.5])),
    "narrow_passage, social (0.48, 0.52)": (2, "narrow_passage", dict(social=[0.48, 0.52])),
    "narrow_passage, gap 0.34 m": (2, "narrow_passage", dict(gap=0.34)),
    "random_swap 2D n=5, order 2": (2, "random_swap", dict(n_agents=5, order=2)),
    "random_swap 2D n=20, order 2": (2, "random_swap", dict(n_agents=20, order=2)),
    "random_swap 3D n=5, disturbance 0.5": (3, "random_swap", dict(n_agents=5, disturbance=0.5)),
    "random_swap 3D n=5, disturbance 1.0 (u_max / 3)": (3, "random_swap", dict(n_agents=5, disturbance=1.0)),
}


def rule_of(reason: str) -> str:
    """The rule a reason names: its text up to the first ':' after an agent prefix."""
    text = re.sub(r"^agent \d+: ", "", reason)
    return re.split(r"[:(]", text, maxsplit=1)[0].strip()


def run_case(dim, scenario, kw, seed, run_refused):
    env = (nav3d_v0 if dim == 3 else nav2d_v0).parallel_env(scenario=scenario, **kw)
    env.reset(seed=seed)
    check = feasibility([env.unwrapped.task_spec(a) for a in env.possible_agents])
    rules = sorted({rule_of(r) for r in check.reasons})
    if not check.feasible and not run_refused:
        return check.feasible, rules, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = make_policy("stt", env, on_infeasible="ignore")
        result = run_episode(env, policy, seed=seed, policy_name="stt")
    ok = bool(result.summary["success"]) and not result.certificate["failed"]
    why = [] if ok else (["not strict success"] if not result.summary["success"] else []) \
        + list(result.certificate["failed"])
    return check.feasible, rules, why


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="6000-6004", help="A-B or a,b,c (default 6000-6004)")
    p.add_argument("--cases", default=None, help="comma-separated case numbers (1-based); default all")
    p.add_argument("--run-refused", action="store_true", help="run refused tasks too (counted apart)")
    p.add_argument("--out", default="out/benchmarks", help="directory for feasibility_battery.md (default out/benchmarks; --out docs/benchmarks rewrites the shipped table)")
    args = p.parse_args(argv)
    if "-" in args.seeds:
        lo, hi = (int(x) for x in args.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(x) for x in args.seeds.split(",")]
    names = list(CASES)
    if args.cases:
        names = [names[int(i) - 1] for i in args.cases.split(",")]
    rows = []
    for name in names:
        dim, scenario, kw = CASES[name]
        accepted = failed = refused = refused_ok = 0
        rules, failures = collections.Counter(), collections.Counter()
        start = time.perf_counter()
        for seed in seeds:
            feasible, why_refused, why_failed = run_case(dim, scenario, kw, seed, args.run_refused)
            if feasible:
                accepted += 1
                failed += bool(why_failed)
                failures.update(why_failed or [])
            else:
                refused += 1
                rules.update(why_refused)
                refused_ok += why_failed == []
        row = (name, len(seeds), accepted, failed, ", ".join(f"{k} ({v})" for k, v in failures.items()) or "–",
               refused, ", ".join(f"{k} ({v})" for k, v in rules.items()) or "–",
               f"{refused_ok}/{refused}" if args.run_refused and refused else "–")
        rows.append(row)
        print(f"{name}: {accepted}/{len(seeds)} accepted, {failed} of them failed {dict(failures)}; "
              f"{refused} refused {dict(rules)}" + (f", {refused_ok} of those would pass" if args.run_refused else "")
              + f"  [{time.perf_counter() - start:.0f} s]", flush=True)
    header = ("| case | episodes | accepted | accepted, then failed | how they failed | refused | "
              "refusing rule | refused, would pass |\n|---|---|---|---|---|---|---|---|\n")
    table = header + "\n".join("| " + " | ".join(str(c) for c in r) + " |" for r in rows) + "\n"
    total_failed = sum(r[3] for r in rows)
    print(f"accepted then failed: {total_failed} of {sum(r[2] for r in rows)} accepted episodes")
    if args.out:
        command = "python benchmarks/feasibility_battery.py " + " ".join(argv or sys.argv[1:])
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "feasibility_battery.md").write_text(
            "# Feasibility battery: STT at the default t_c on dynamic tasks\n\n"
            f"`{command.strip()}`, nominal dynamics unless the case says otherwise; seeds "
            f"{seeds[0]}-{seeds[-1]} (never used by the comparison).\n\n" + table
            + f"\nAccepted, then failed: {total_failed} of {sum(r[2] for r in rows)} accepted episodes.\n")
    return 0 if total_failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
