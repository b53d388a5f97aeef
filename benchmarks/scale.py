"""Speed and scale in one run on one machine: STT step time, env throughput and
the PettingZoo MPE ``simple_spread`` peer, against n.

    python benchmarks/scale.py [--steps 200] [--repeats 3]

* STT: compute time of ``policy.act`` and of the compiled step inside it
  (median µs) for n = 5, 10, 20, 100, 1000 in 2D and 3D (``benchmarks/stt_step.py``).
* Env: agent-steps/s with random actions (median of repeats,
  ``benchmarks/env_throughput.py``).
* Peer: MPE ``simple_spread`` (package ``mpe2``, the ``bench`` extra; whichever
  ``simple_spread_vN`` the installed mpe2 ships, newest first) at n = 5, 10, 20
  in 2D, same protocol; ratio ours / peer. Where the peer does not run, its cells
  say why (not installed, no simple_spread in this mpe2, 3D, n above 20).

* Construction: building the env and its first reset at n = 1000 and 10000 (2D
  and 3D), each in a fresh process after a warm-up at n = 50 (compiled code
  loaded): seconds and peak resident memory (goal: under 10 s and 500 MB at
  n = 10000; pairwise (n, n) arrays or n bodies added at one point took 210-350 s
  and 2.9 GB). ``--construction-only`` runs just this part.

n >= 100 uses the constant-density crowd layout (``layout="disc"`` in 2D,
``swap="pairs"``). Writes ``scale.md`` and ``scale.png`` into ``--out DIR``
(default ``out/benchmarks``; ``--out docs/benchmarks`` for the shipped table).
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import pkgutil
import platform
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import env_throughput  # noqa: E402
import machine  # noqa: E402
import report  # noqa: E402
import stt_step  # noqa: E402

from stt_env import nav2d_v0, nav3d_v0  # noqa: E402

NS = (5, 10, 20, 100, 1000)
PEER_MAX_N = 20  # MPE steps every pair of entities in Python: kept to the paper's sizes
GOALS = ("STT kernel <= 10 µs at n = 20 (2D, 3D), <= 300 µs at n = 1000 (2D); STT act per agent at "
         "n = 1000 no more than at n = 20 (2D, 3D: O(n)); env >= 100k agent-steps/s at n = 20 and "
         ">= 300k at n = 1000 (2D)")
# STT is timed from this step on: past the start, in the crowded middle of the swap, where
# fast tubes with long braking reaches meet slow ones (the case that once made 3D act O(n^2))
STT_WARMUP = 50


def crowd_kw(dim: int, n: int) -> dict:
    if n < 100:
        return {}
    return {"layout": "disc", "swap": "pairs"} if dim == 2 else {"swap": "pairs"}


BUILD_NS = (1000, 10000)
BUILD_GOAL = (10.0, 500.0)  # seconds for build + first reset, MB peak resident, at n = 10000


def build_child(dim: int, n: int) -> dict:
    """In this (fresh) process: warm up at n = 50, then build the env and reset it
    once at n; seconds of each and the peak resident set of the process (MB)."""
    import resource

    mod = nav2d_v0 if dim == 2 else nav3d_v0
    kw = crowd_kw(dim, 100)
    mod.parallel_env(scenario="random_swap", n_agents=50, **kw).reset(seed=0)
    t0 = time.perf_counter()
    env = mod.parallel_env(scenario="random_swap", n_agents=n, **kw)
    t1 = time.perf_counter()
    env.reset(seed=0)
    t2 = time.perf_counter()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # kB on Linux
    return {"dim": dim, "n": n, "build_s": t1 - t0, "reset_s": t2 - t1, "peak_mb": peak}


def build_and_reset(dim: int, n: int) -> dict:
    """:func:`build_child` in a fresh interpreter (a clean peak-memory figure)."""
    out = subprocess.run([sys.executable, __file__, "--construction-child", str(dim), str(n)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def construction_lines(rows) -> list[str]:
    lines = ["## Construction and reset", "",
             "Env construction and its first `reset(seed=0)`, `random_swap` crowd layout, each in a fresh "
             "process after a warm-up at n = 50; peak resident memory of that process. "
             f"Goal at n = 10000: build + reset < {BUILD_GOAL[0]:g} s, < {BUILD_GOAL[1]:g} MB.", "",
             "| dim | n | build (s) | reset (s) | build + reset (s) | peak RSS (MB) | goal met |",
             "|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        total = r["build_s"] + r["reset_s"]
        met = "yes" if total < BUILD_GOAL[0] and r["peak_mb"] < BUILD_GOAL[1] else "**no**"
        lines.append(f"| {r['dim']}D | {r['n']} | {r['build_s']:.2f} | {r['reset_s']:.2f} | {total:.2f} | "
                     f"{r['peak_mb']:.0f} | {met if r['n'] == BUILD_NS[-1] else '–'} |")
    return lines + [""]


def measure_construction() -> list[dict]:
    rows = []
    for dim in (2, 3):
        for n in BUILD_NS:
            rows.append(build_and_reset(dim, n))
            r = rows[-1]
            print(f"{dim}D n={n:6d}: build {r['build_s']:.2f} s, reset {r['reset_s']:.2f} s, "
                  f"peak {r['peak_mb']:.0f} MB", flush=True)
    return rows


def mpe_peer():
    """``(module, name)`` of MPE's simple_spread in the installed mpe2 (the newest
    ``simple_spread_vN`` it ships: v3 in mpe2 1.1, v4 in 1.2), or ``(None, why)``."""
    try:
        import mpe2
    except ImportError:
        return None, 'mpe2 not installed (`pip install -e ".[bench]"`)'
    found = [(int(m.group(1)), info.name) for info in pkgutil.iter_modules(mpe2.__path__)
             if (m := re.fullmatch(r"simple_spread_v(\d+)", info.name))]
    if not found:
        return None, f"mpe2 {getattr(mpe2, '__version__', '?')} has no simple_spread_vN module"
    name = max(found)[1]
    return importlib.import_module(f"mpe2.{name}"), name


def peer_skip_reason(peer, reason: str, dim: int, n: int) -> str | None:
    """Why the peer is not measured at (dim, n), or None when it is."""
    if peer is None:
        return reason
    if dim != 2:
        return "MPE is 2D only"
    if n > PEER_MAX_N:
        return f"not run above n = {PEER_MAX_N}"
    return None


def mpe_rate(peer, n: int, steps: int, repeats: int) -> float:
    env = peer.parallel_env(N=n, max_cycles=10**9)
    env.reset(seed=0)
    for a in env.agents:
        env.action_space(a).seed(0)  # the same pre-drawn actions every run
    pool = [{a: env.action_space(a).sample() for a in env.agents} for _ in range(64)]
    for i in range(100):
        env.step(pool[i % 64])
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(steps):
            env.step(pool[i % 64])
        rates.append(n * steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    report.add_out_argument(ap, "scale.md and scale.png")
    ap.add_argument("--construction-only", action="store_true",
                    help="only the construction and reset figures (printed, nothing written)")
    ap.add_argument("--construction-child", nargs=2, type=int, metavar=("DIM", "N"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.construction_child:
        print(json.dumps(build_child(*args.construction_child)))
        return
    if args.construction_only:
        print("\n".join(construction_lines(measure_construction())))
        return
    ref_before = machine.reference_seconds()
    print(f"machine reference (10^7 Python additions): {ref_before:.2f} s", flush=True)
    peer_module, peer_name = mpe_peer()
    print(f"peer: {peer_name}", flush=True)
    rows = []
    for dim, mod in ((2, nav2d_v0), (3, nav3d_v0)):
        for n in NS:
            kw = crowd_kw(dim, n)
            steps = args.steps if n < 1000 else max(30, args.steps // 4)
            act_us, kernel_us = stt_step.measure(mod, n, steps, STT_WARMUP, **kw)
            rate = env_throughput.measure(mod, n, steps, args.repeats, **kw) * n
            lean = env_throughput.measure(mod, n, steps, args.repeats, step_infos="arrays", **kw) * n
            why = peer_skip_reason(peer_module, peer_name, dim, n)
            peer = None if why else mpe_rate(peer_module, n, args.steps, args.repeats)
            row = dict(dim=dim, n=n, act=float(np.median(act_us)),
                       kernel=float(np.median(kernel_us)) if kernel_us is not None else float("nan"),
                       env=rate, lean=lean, peer=peer, peer_skip=why)
            rows.append(row)
            print(f"{dim}D n={n:5d}: STT act {row['act']:8.1f} µs, kernel {row['kernel']:8.1f} µs; "
                  f"env {rate:10,.0f} agent-steps/s ({lean:10,.0f} with step_infos='arrays')" + (f"; MPE {peer:8,.0f} (x{rate / peer:.0f})" if peer else ""),
                  flush=True)
    built = measure_construction()
    ref_after = machine.reference_seconds()
    lines = ["# Speed and scale", "",
             f"One run of `python benchmarks/scale.py` (steps {args.steps}, repeats {args.repeats}), medians; "
             f"machine {platform.machine()}, Python {platform.python_version()}. Goals: {GOALS}.",
             "n ≥ 100 uses the constant-density crowd layout. *env*: default per-agent info dicts; "
             "*env, arrays*: `step_infos=\"arrays\"` (same quantities as arrays, no per-agent dicts). "
             "*STT kernel*: the compiled step measured inside the env loop (the env stepped between "
             "calls, as a user runs it).",
             f"Machine reference (10^7 Python additions, best of 3): {ref_before:.2f} s before the run, "
             f"{ref_after:.2f} s after (this machine has measured 0.4-1.6 s on the same day).", "",
             f"Peer: MPE `{peer_name if peer_module else 'simple_spread'}`"
             + (f" (mpe2 {_version('mpe2')})" if peer_module else f": {peer_name}") + ".", "",
             f"STT is timed from step {STT_WARMUP} on (the crowded middle of the swap).", "",
             "| dim | n | STT act (µs) | STT act per agent (µs) | STT kernel (µs) | env agent-steps/s | "
             "env, arrays | MPE simple_spread agent-steps/s | ours / MPE |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        peer = f"{r['peer']:,.0f}" if r["peer"] else f"– ({r['peer_skip']})"
        ratio = f"{r['env'] / r['peer']:.0f}×" if r["peer"] else "–"
        lines.append(f"| {r['dim']}D | {r['n']} | {r['act']:.1f} | {r['act'] / r['n']:.2f} | "
                     f"{r['kernel']:.1f} | {r['env']:,.0f} | {r['lean']:,.0f} | {peer} | {ratio} |")
    lines += ["", "STT act per agent, n = 1000 against n = 20 (goal <= 1, O(n)): "
              + "; ".join(per_agent_growth(rows, dim) for dim in (2, 3)) + ".",
              "", "![cost against n](scale.png)", ""]
    lines += construction_lines(built)
    path = report.write(args.out, "scale.md", "\n".join(lines))
    _plot(rows, path.with_suffix(".png"))


def per_agent_growth(rows, dim: int, small: int = 20, large: int = 1000) -> str:
    """'3D 0.62x': STT act per agent at n = ``large`` over n = ``small``."""
    per = {r["n"]: r["act"] / r["n"] for r in rows if r["dim"] == dim}
    if small not in per or large not in per:
        return f"{dim}D not measured"
    return f"{dim}D {per[large] / per[small]:.2f}x"


def _version(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return "?"


def _plot(rows, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for dim in (2, 3):
        rs = [r for r in rows if r["dim"] == dim]
        ns = [r["n"] for r in rs]
        ax1.loglog(ns, [r["kernel"] for r in rs], "o-", label=f"STT kernel {dim}D")
        ax1.loglog(ns, [r["act"] for r in rs], "s--", label=f"STT act {dim}D")
        ax2.loglog(ns, [1e6 * r["n"] / r["env"] for r in rs], "o-", label=f"env step {dim}D")
    peers = [r for r in rows if r["peer"]]
    if peers:
        ax2.loglog([r["n"] for r in peers], [1e6 * r["n"] / r["peer"] for r in peers], "k^-", label="MPE simple_spread")
    ax1.set_xlabel("agents n")
    ax1.set_ylabel("µs per step, all agents")
    ax1.set_title("STT policy")
    ax2.set_xlabel("agents n")
    ax2.set_ylabel("µs per env step (random actions)")
    ax2.set_title("environment")
    for ax in (ax1, ax2):
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)


if __name__ == "__main__":
    main()
