"""``stt-env`` command line.

    stt-env run --scenario swap_circle --policy stt --out out/swap_circle

runs one episode and writes ``snapshot.png`` (paper-style panels),
``episode.mp4`` or ``episode.gif`` (tubes drawn when the policy has them)
and ``summary.json``, then prints a short table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _scalar(text: str):
    """Parse a --set value: int, float, bool, None or string."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False, "none": None}.get(text.lower(), text)


def _run(args) -> int:
    from policies import make_policy
    from stt_env import nav2d_v0, nav3d_v0, scenarios

    from .compare import policy_spec
    from .evaluation import run_episode
    from .plotting import snapshot_figure, write_video

    dim = args.dim or scenarios.dims(args.scenario)[0]
    mod = nav3d_v0 if dim == 3 else nav2d_v0
    kw = dict(scenario=args.scenario, dynamics=args.dynamics, disturbance=args.disturbance)
    if args.n_agents is not None:
        kw["n_agents"] = args.n_agents
    for item in args.set or []:
        key, _, value = item.partition("=")
        kw[key] = _scalar(value)
    env = mod.parallel_env(**kw)
    name, policy_kw = policy_spec(args.policy)  # "sbc_literal": sbc without deadlock resolution
    policy = make_policy(name, env, **policy_kw)
    result = run_episode(env, policy, seed=args.seed, max_steps=args.max_steps, policy_name=args.policy)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    snapshot_figure(result, out / "snapshot.png")
    written = [out / "snapshot.png"]
    if not args.no_video:
        written.append(write_video(result, out / f"episode.{args.video_format}", fps=args.fps))
    with open(out / "summary.json", "w") as fh:
        json.dump(result.to_json(), fh, indent=2)
    written.append(out / "summary.json")
    print(result.table())
    print("wrote: " + ", ".join(str(p) for p in written))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="stt-env", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one episode and write figure, video and summary")
    run.add_argument("--scenario", default="swap_circle")
    run.add_argument("--policy", default="stt",
                     help="a policy name, or <baseline>_literal (e.g. sbc_literal)")
    run.add_argument("--out", default="out")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--dim", type=int, choices=(2, 3), default=None)
    run.add_argument("--n-agents", type=int, default=None)
    run.add_argument("--dynamics", default="nominal", choices=("nominal", "randomized"))
    run.add_argument("--disturbance", type=float, default=0.0, help="bound w_max on ||w(t)||")
    run.add_argument("--max-steps", type=int, default=None)
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="extra env/scenario keyword, e.g. --set social=0.5 (repeatable)")
    run.add_argument("--no-video", action="store_true")
    run.add_argument("--video-format", choices=("mp4", "gif"), default="mp4")
    run.add_argument("--fps", type=int, default=20)
    cmp = sub.add_parser("compare", help="run the comparison study and write docs/results")
    cmp.add_argument("--quick", action="store_true", help="CI-sized sweep (2D, n=5, 2 seeds)")
    cmp.add_argument("--executor", choices=("serial", "process", "ray"), default="serial")
    cmp.add_argument("--address", default=None, help="address of an existing Ray cluster")
    cmp.add_argument("--workers", type=int, default=2, help="process/Ray workers")
    cmp.add_argument("--methods", nargs="+", default=None)
    cmp.add_argument("--dims", nargs="+", type=int, choices=(2, 3), default=None)
    cmp.add_argument("--ns", nargs="+", type=int, default=None, help="numbers of agents")
    cmp.add_argument("--conditions", nargs="+", default=None,
                     help="nominal, disturbance, unknown_dynamics, both")
    cmp.add_argument("--seeds", type=int, default=None, help="number of seeds (default 25)")
    cmp.add_argument("--seed-base", type=int, default=None,
                     help="first seed (default 1000, the comparison seeds; use >= 5000 for tuning)")
    cmp.add_argument("--out", default="docs/results")
    cmp.add_argument("--no-progress", action="store_true")
    cmp.add_argument("--no-narrow", action="store_true", help="skip the narrow passage study (Part 1)")
    args = parser.parse_args(argv)
    try:
        if args.command == "compare":
            from .compare import compare_main

            return compare_main(args)
        return _run(args)
    except ValueError as err:
        print(f"stt-env: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
