"""``stt-env`` command line.

    stt-env run --scenario swap_circle --policy stt --out out/demo
    stt-env compare --quick

``run`` runs one episode and writes ``snapshot.png`` (paper-style panels),
``episode.mp4`` or ``episode.gif`` (tubes drawn when the policy has them) and
``summary.json`` into ``--out DIR`` (default ``out/run``), then prints a short
table. ``compare`` runs the comparison study into ``--out DIR`` (default
``out/compare``; ``--out docs/results`` rewrites the shipped results).
Every argument is checked before anything runs: a bad one exits with status 2
and a message naming it and what it accepts.
"""

from __future__ import annotations

import argparse
import ast
import sys
import tempfile
from pathlib import Path

from .compare import CONDITIONS, DEFAULT_OUT, METHODS
from .firstrun import compile_notice
from .jsonio import dumps

RUN_OUT = Path("out") / "run"


def parse_value(text: str):
    """A ``--set`` value: a Python/JSON literal (int, float, list, tuple, dict,
    True/False/None, also true/false/null/none), else the text as a string."""
    lowered = {"true": True, "false": False, "none": None, "null": None}
    if text.lower() in lowered:
        return lowered[text.lower()]
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text
    return list(value) if isinstance(value, tuple) else value


def _key_value(item: str) -> tuple[str, object]:
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"{item!r} is not KEY=VALUE (e.g. social=[0.1,0.9])")
    return key.strip(), parse_value(value.strip())


def _int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is below {low} (need an integer >= {low})")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value >= 0.0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text} is not a finite number >= 0")
    return value


def check_writable(out: Path) -> None:
    """``ValueError`` unless files can be written into the directory ``out`` (made
    if missing): checked before an episode runs, not after."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-check-"):
            pass
    except OSError as err:
        raise ValueError(f"--out {out}: cannot write there ({err.strerror or err})") from None


def _run(args) -> int:
    from policies import make_policy
    from stt_env import nav2d_v0, nav3d_v0, scenarios

    from .compare import policy_spec
    from .evaluation import run_episode
    from .plotting import snapshot_figure, write_video

    scenarios.check_name(args.scenario)
    valid_dims = scenarios.dims(args.scenario)
    if args.dim is not None and args.dim not in valid_dims:
        raise ValueError(f"--dim {args.dim}: scenario {args.scenario!r} exists in {list(valid_dims)} only")
    dim = args.dim or valid_dims[0]
    mod = nav3d_v0 if dim == 3 else nav2d_v0
    kw = dict(scenario=args.scenario, dynamics=args.dynamics, disturbance=args.disturbance)
    if args.n_agents is not None:
        kw["n_agents"] = args.n_agents
    kw.update(dict(args.set or []))
    out = Path(args.out)
    check_writable(out)
    env = mod.parallel_env(**kw)
    name, policy_kw = policy_spec(args.policy)  # "sbc_literal": sbc without deadlock resolution
    notice = compile_notice((name,))
    if notice:
        print(f"stt-env: {notice}", file=sys.stderr, flush=True)
    policy = make_policy(name, env, **policy_kw)
    result = run_episode(env, policy, seed=args.seed, max_steps=args.max_steps, policy_name=args.policy)
    snapshot_figure(result, out / "snapshot.png")
    written = [out / "snapshot.png"]
    if not args.no_video:
        written.append(write_video(result, out / f"episode.{args.video_format}", fps=args.fps))
    (out / "summary.json").write_text(dumps(result.to_json(), indent=2))
    written.append(out / "summary.json")
    print(result.table())
    print("wrote: " + ", ".join(str(p) for p in written))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from policies import names as policy_names
    from stt_env import scenarios

    scenario_list = ", ".join(scenarios.names())
    methods = sorted({*policy_names(), *METHODS})
    parser = argparse.ArgumentParser(prog="stt-env", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one episode and write figure, video and summary",
                         description="Run one episode; write snapshot.png, the video and summary.json.")
    run.add_argument("--scenario", default="swap_circle", metavar="NAME",
                     help=f"scenario (default swap_circle): {scenario_list}")
    run.add_argument("--policy", default="stt", metavar="NAME",
                     help=f"policy (default stt): {', '.join(methods)}")
    run.add_argument("--out", default=str(RUN_OUT), metavar="DIR",
                     help=f"directory for the outputs (default {RUN_OUT}; made if missing)")
    run.add_argument("--seed", type=_int_at_least(0), default=0, help="episode seed, >= 0 (default 0)")
    run.add_argument("--dim", type=int, choices=(2, 3), default=None,
                     help="world dimension (default: the scenario's first)")
    run.add_argument("--n-agents", type=_int_at_least(1), default=None,
                     help="number of agents, where the scenario takes it (default: the scenario's)")
    run.add_argument("--dynamics", default="nominal", choices=("nominal", "randomized"),
                     help="nominal, or randomized unknown f, g per episode (default nominal)")
    run.add_argument("--disturbance", type=_nonnegative_float, default=0.0, metavar="W",
                     help="bound w_max >= 0 on ||w(t)|| (default 0)")
    run.add_argument("--max-steps", type=_int_at_least(1), default=None,
                     help="cap on the episode's steps, >= 1 (default: the env's max_cycles)")
    run.add_argument("--set", action="append", type=_key_value, metavar="KEY=VALUE",
                     help="extra env/scenario keyword, repeatable; values are Python/JSON literals, "
                          "e.g. --set social=[0.1,0.9] --set t_c=12")
    run.add_argument("--no-video", action="store_true", help="skip the video")
    run.add_argument("--video-format", choices=("mp4", "gif"), default="mp4",
                     help="mp4 (needs ffmpeg, e.g. the video extra; else GIF) or gif")
    run.add_argument("--fps", type=_int_at_least(1), default=20, help="video frames per second, >= 1")

    cmp = sub.add_parser("compare", help="run the comparison study and write its report",
                         description="Run the comparison study (resumable) and write comparison.md, "
                                     "comparison.json and the plots.")
    cmp.add_argument("--quick", action="store_true", help="CI-sized sweep (2D, n=5, 2 seeds)")
    cmp.add_argument("--scenario", default=None, metavar="NAME",
                     help=f"scenario (default random_swap): {scenario_list}; it runs in the dims it "
                          "exists in, n and --obstacles vary where it takes n_agents / n_obstacles")
    cmp.add_argument("--executor", choices=("serial", "process", "ray"), default="serial",
                     help="serial (default), a local process pool, or Ray (the ray extra)")
    cmp.add_argument("--address", default=None, help="address of an existing Ray cluster")
    cmp.add_argument("--workers", type=_int_at_least(1), default=2, help="process/Ray workers (default 2)")
    cmp.add_argument("--methods", nargs="+", default=None, metavar="M",
                     help=f"methods (default all of {', '.join(METHODS)}); valid: {', '.join(methods)}")
    cmp.add_argument("--dims", nargs="+", type=int, choices=(2, 3), default=None,
                     help="world dimensions (default: every one the scenario exists in)")
    cmp.add_argument("--ns", nargs="+", type=_int_at_least(1), default=None, metavar="N",
                     help="numbers of agents (random_swap default 5 10 20)")
    cmp.add_argument("--obstacles", nargs="+", type=_int_at_least(0), default=None, metavar="K",
                     help="numbers of moving obstacles, where the scenario takes n_obstacles "
                          "(random_swap default 0 4 8, orbiting the centre)")
    cmp.add_argument("--conditions", nargs="+", default=None, metavar="C",
                     help=f"conditions (default all): {', '.join(CONDITIONS)}")
    cmp.add_argument("--seeds", type=int, default=None, help="number of seeds, >= 1 (default 25)")
    cmp.add_argument("--seed-base", type=int, default=None,
                     help="first seed, >= 0 (default 1000, the comparison seeds; use >= 5000 for tuning)")
    cmp.add_argument("--set", action="append", type=_key_value, metavar="KEY=VALUE", dest="settings",
                     help="extra env/scenario keyword for every episode, repeatable "
                          "(e.g. --set social_range=[0.05,0.95])")
    cmp.add_argument("--out", default=None, metavar="DIR",
                     help=f"directory for episodes.jsonl (the resumable cache) and the report "
                          f"(default {DEFAULT_OUT}; --out docs/results rewrites the shipped results)")
    cmp.add_argument("--replot", default=None, metavar="JSON",
                     help="only redraw the plots of this comparison.json (into --out, default "
                          "beside the JSON); runs nothing")
    cmp.add_argument("--no-progress", action="store_true", help="no progress bar")
    cmp.add_argument("--no-narrow", action="store_true", help="skip the narrow passage study (Part 1)")
    cmp.add_argument("--tightness", nargs="*", type=float, default=None, metavar="K",
                     help="the success-vs-tightness study instead: every cell at t_c = K t_opt(A) "
                          "for each K (default 1.25 1.5 2 3 4 6 10), the main methods, 2D and 3D, "
                          "n=10, nominal and both; writes tightness.md/.json/.png")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "compare":
            from .compare import compare_main, plan_from_args

            if args.replot:
                if not Path(args.replot).is_file():
                    raise ValueError(f"--replot {args.replot}: no such file")
                check_writable(Path(args.out) if args.out else Path(args.replot).parent)
            else:
                plan = plan_from_args(args)  # every argument checked before anything runs
                check_writable(Path(args.out or DEFAULT_OUT))
                return compare_main(args, plan)
            return compare_main(args)
        return _run(args)
    except ValueError as err:
        print(f"stt-env: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
