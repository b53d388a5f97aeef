"""STT policy compute time per env step for all agents (tube synthesis + control).

    python benchmarks/stt_step.py [--steps 300] [--scale] [--out DIR]

Runs the real policy (``make_policy("stt", env)``) on real observations of
``random_swap`` (2D: ``nav2d_v0``, order-1 robots; 3D: ``nav3d_v0``, order-2
UAVs) and times every ``policy.act(obs)`` call; the env is stepped in between
(physics is not timed). n = 5, 10, 20 (and 100, 1000 with ``--scale``).

Two figures per row:

* ``act``: the whole ``policy.act(obs)`` -- PettingZoo dict of observations in,
  dict of actions out (unpacking, obstacle extraction, tube synthesis, control,
  diagnostics);
* ``kernel``: only the compiled step (radii, control, tube advance with its
  sub-steps, diagnostics) inside ``act`` -- the quantity the paper's Table 2
  reports (their MATLAB loop over the agents).

The first ``--warmup`` steps (JIT load) are not timed. Medians are quoted
because the machine is shared; mean +- std are printed too. Writes ``stt.md``
into ``--out DIR`` (default ``out/benchmarks``; ``--out docs/benchmarks`` for the
shipped table).
"""
from __future__ import annotations

import argparse
import platform
import time
import warnings
from contextlib import contextmanager

import numpy as np

import machine
import report
from policies import make_policy
from stt_env import nav2d_v0, nav3d_v0

# Paper Table 2 (MATLAB, their machine), ms per step for all agents.
PAPER_MS = {2: {5: 0.06, 10: 0.18, 20: 0.86}, 3: {5: 0.06, 10: 0.16, 20: 0.64}}
GOALS_US = {20: 10.0, 1000: 300.0}       # targets: <= 10 us at n = 20, <= 0.3 ms at n = 1000 (2D)

# Pure-numpy STTPolicy.act (the implementation before the numba kernels), measured
# on the development machine with this script (median us of act; 200 steps for
# n <= 100, 8 steps for n = 1000). The numpy path no longer exists (one
# implementation + the oracle), so these figures are quoted, not re-measured.
NUMPY_BEFORE_US: dict[tuple[int, int], float] = {
    (2, 5): 1459.0, (2, 10): 1884.0, (2, 20): 1792.0, (2, 100): 11977.0, (2, 1000): 976908.0,
    (3, 5): 1894.0, (3, 10): 1915.0, (3, 20): 2219.0, (3, 100): 17269.0, (3, 1000): 2298554.0,
}


@contextmanager
def kernel_hook(hook):
    """Route every ``kernels.policy_step(*args)`` through ``hook(step, *args)``,
    ``step`` being the function in place before (the policy looks the kernel up
    at call time); hooks nest."""
    from policies.stt import kernels
    step = kernels.policy_step
    kernels.policy_step = lambda *args: hook(step, *args)
    try:
        yield
    finally:
        kernels.policy_step = step


class InLoop:
    """The real policy on real observations of ``random_swap``, the env stepped
    between calls; ``run(k)`` times k more steps (``policy.act`` and, inside it,
    the compiled ``kernels.policy_step``) and keeps the samples (us)."""

    def __init__(self, mod, n: int, seed: int = 0, **env_kw):
        self.env = mod.parallel_env(scenario="random_swap", n_agents=n, **env_kw)
        self.seed = seed
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.policy = make_policy("stt", self.env)
            self.obs, infos = self.env.reset(seed=seed)
            self.policy.reset(self.obs, infos)
        self.act_us: list[float] = []
        self.kernel_us: list[float] = []
        self.env_us: list[float] = []

    def run(self, steps: int, record: bool = True) -> None:
        kernel: list[float] = []

        def timed(step, *args):
            t0 = time.perf_counter()
            out = step(*args)
            kernel.append(time.perf_counter() - t0)
            return out

        act: list[float] = []
        stepped: list[float] = []
        env, policy = self.env, self.policy
        with kernel_hook(timed):
            for _ in range(steps):
                if not env.agents:
                    self.obs, infos = env.reset(seed=self.seed)
                    policy.reset(self.obs, infos)
                t0 = time.perf_counter()
                actions = policy.act(self.obs)
                act.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                self.obs, _, _, _, _ = env.step(actions)
                stepped.append(time.perf_counter() - t0)
        if record:
            self.act_us += [1e6 * x for x in act]
            self.env_us += [1e6 * x for x in stepped]
            self.kernel_us += [1e6 * x for x in kernel]


def measure(mod, n: int, steps: int, warmup: int, seed: int = 0, **env_kw):
    """(act us, kernel us) arrays of ``steps`` timed steps after ``warmup`` untimed ones."""
    loop = InLoop(mod, n, seed, **env_kw)
    loop.run(warmup, record=False)
    loop.run(steps)
    return np.array(loop.act_us), np.array(loop.kernel_us)


class TightLoop:
    """The compiled step replayed, warm, on the states the in-loop run passes
    through: the same seeded episode is run for ``warmup + steps`` steps and every
    ``stride``-th step's inputs (observations, workspaces, neighbour list) are
    saved; ``run(reps)`` restores each saved state and calls the step ``reps``
    times in a row (caches and branch predictors warm, as a micro-benchmark sees
    it). Same work as the in-loop figure, so the two differ only by the cost of
    running cold -- for comparison with it, never a substitute for it."""

    def __init__(self, mod, n: int, warmup: int = 20, steps: int = 300, stride: int = 10,
                 seed: int = 0, **env_kw):
        loop = InLoop(mod, n, seed, **env_kw)
        loop.run(warmup, record=False)
        self.states: list[tuple] = []
        calls = [0]

        def capture(step, *args):
            if calls[0] % stride == 0:
                self.states.append(tuple(a.copy() for a in args))
            calls[0] += 1
            return step(*args)

        with kernel_hook(capture):
            loop.run(steps, record=False)
        self.work = [tuple(a.copy() for a in st) for st in self.states]
        self.us: list[list[float]] = [[] for _ in self.states]

    def run(self, reps: int) -> None:
        from policies.stt import kernels
        step = kernels.policy_step
        for saved, work, out in zip(self.states, self.work, self.us):
            batch, fws, iws, idx, flags, actions = work
            for _ in range(reps):
                fws[:] = saved[1]
                iws[:] = saved[2]
                idx[:] = saved[3]
                t0 = time.perf_counter()
                step(batch, fws, iws, idx, flags, actions)
                out.append(1e6 * (time.perf_counter() - t0))

    def per_state(self) -> np.ndarray:
        """Each saved state's median time (us), in episode order."""
        return np.array([np.median(u) for u in self.us if u])

    def median(self) -> float:
        """Median over the saved states of each state's median time (us)."""
        return float(np.median(self.per_state()))


def whole_episode(mod, n: int, seed: int = 0, **env_kw) -> np.ndarray:
    """Kernel us of every step of one whole episode (from its second step, the
    first loads the JIT cache), as the paper's Table 2 averages over a run."""
    loop = InLoop(mod, n, seed, **env_kw)
    loop.run(loop.env.unwrapped.max_cycles)
    return np.array(loop.kernel_us[1:])


def _steps(steps: int, n: int) -> int:
    """Timed steps of configuration n (fewer at n = 1000, where a step is slow)."""
    return steps if n <= 100 else max(50, steps // 3)


def _fmt(us):
    return f"{us.mean() / 1e3:.4f} ± {us.std() / 1e3:.4f}", float(np.median(us))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="timed steps per (dim, n)")
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds over the configurations")
    ap.add_argument("--scale", action="store_true", help="also n = 100 and 1000")
    ap.add_argument("--dims", default="2,3")
    ap.add_argument("--ns", default=None, help="comma list overriding the n values")
    report.add_out_argument(ap, "stt.md")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    ns = [5, 10, 20] + ([100, 1000] if args.scale else [])
    if args.ns:
        ns = [int(x) for x in args.ns.split(",")]
    dims = [int(x) for x in args.dims.split(",")]

    header = (f"{'dim':>3} {'n':>5} | {'act mean ± std (ms)':>22} {'act med (us)':>12} | "
              f"{'kernel med (us)':>15} {'tight (us)':>10} {'states min-max':>14} {'episode med/mean':>15} | {'paper (ms)':>10} {'paper/act':>9} "
              f"{'paper/kernel':>12} | {'numpy before (us)':>17}")
    ref_before = machine.reference_seconds()
    print(f"machine reference (10^7 Python additions): {ref_before:.2f} s")
    print(header)
    print("-" * len(header))
    # Rounds over all (dim, n): every configuration is measured in each round, so a
    # slow spell of the (shared) machine hits all of them alike.
    configs = [(dim, n) for dim in dims for n in ns]
    loops, tights = {}, {}
    for dim, n in configs:
        mod = nav2d_v0 if dim == 2 else nav3d_v0
        loops[dim, n] = InLoop(mod, n)
        loops[dim, n].run(args.warmup, record=False)
        tights[dim, n] = TightLoop(mod, n, warmup=args.warmup, steps=_steps(args.steps, n))
    for _ in range(args.rounds):
        for dim, n in configs:
            loops[dim, n].run(max(1, _steps(args.steps, n) // args.rounds))
            tights[dim, n].run(max(1, (200 if n <= 100 else 20) // args.rounds))
    rows = []
    for dim, n in configs:
        act_us, kernel_us = np.array(loops[dim, n].act_us), np.array(loops[dim, n].kernel_us)
        mean_std, act_med = _fmt(act_us)
        kern_med = float(np.median(kernel_us)) if len(kernel_us) else float("nan")
        tight = tights[dim, n].median()
        states = tights[dim, n].per_state()
        paper = PAPER_MS[dim].get(n)
        before = NUMPY_BEFORE_US.get((dim, n))
        whole = whole_episode(nav2d_v0 if dim == 2 else nav3d_v0, n) if n <= 100 else None
        env_med = float(np.median(loops[dim, n].env_us))
        row = dict(dim=dim, n=n, mean_std=mean_std, act_med=act_med, kern_med=kern_med,
                   env_med=env_med,
                   ep_med=float(np.median(whole)) if whole is not None else None,
                   ep_mean=float(whole.mean()) if whole is not None else None,
                   tight=tight, tight_lo=float(states.min()), tight_hi=float(states.max()),
                   paper=paper, before=before)
        rows.append(row)
        paper_s = f"{paper:10.2f}" if paper else f"{'-':>10}"
        r_act = f"{paper * 1e3 / act_med:9.1f}" if paper else f"{'-':>9}"
        r_ker = f"{paper * 1e3 / kern_med:12.1f}" if paper else f"{'-':>12}"
        before_s = f"{before:17.0f}" if before else f"{'-':>17}"
        span = f"{row['tight_lo']:.1f}-{row['tight_hi']:.1f}"
        ep = f"{row['ep_med']:.1f} / {row['ep_mean']:.1f}" if whole is not None else "-"
        print(f"{dim:>3} {n:>5} | {mean_std:>22} {act_med:12.1f} | {kern_med:15.1f} {tight:10.1f} {span:>14} "
              f"{ep:>15} | "
              f"{paper_s} {r_act} {r_ker} | {before_s} | env.step {env_med:.1f} us, "
              f"env.step / act {env_med / act_med:.1f}x", flush=True)

    ref_after = machine.reference_seconds()
    if args.no_write:
        return
    lines = [
        "# STT policy step time",
        "",
        "Compute time of the analytic STT policy per env step for **all agents** (tube",
        "synthesis: radii, centre dynamics with 4 sub-steps, neighbour search; plus",
        "closed-form control and diagnostics), excluding physics, on `random_swap`",
        "(2D order-1 robots, 3D order-2 UAVs), real observations, env stepped in between.",
        "",
        "* **act**: the whole `policy.act(obs)` (PettingZoo dicts in and out);",
        "* **kernel**: the compiled step inside it (`policies.stt.kernels.policy_step`),",
        "  the quantity comparable with the paper's Table 2 (MATLAB, their machine).",
        "* **tight**: the same compiled step replayed on every 10th state of the same",
        "  timed episode steps, each state called 200 times (20 at n = 1000) in a row",
        "  (warm caches and branch predictors: what a micro-benchmark would report);",
        "  median over the states of each state's median. Same work as *kernel* (the",
        "  replayed outputs are bitwise those of the loop): the ratio kernel / tight is",
        "  the cost of running cold, with the env stepped in between. The spread over",
        "  the states is the spread of the work: agents far apart (only the goal flow",
        "  and the limiter's checks) against the crowded middle of the swap.",
        "* **whole episode**: the kernel in the env loop over every step of one whole",
        "  episode (seed 0, n <= 100), as the paper's Table 2 averages over a run. The",
        "  timed window above (steps 20-320) is mostly the crowded crossing; a whole",
        "  episode also holds the cheap approach and the time at the targets.",
        "* ratios are paper / ours (> 1: we are faster).",
        "* The shared machine has fast and slow spells that the Python reference",
        "  timing below does not always show, at n = 1000 most: the same code has",
        "  measured 270-300 us and 420-450 us there within one hour.",
        "",
        f"Command: `python benchmarks/stt_step.py{' --scale' if args.scale else ''}` "
        f"({args.steps} timed steps after {args.warmup} warm-up steps, in {args.rounds} rounds over all "
        f"configurations so that a slow spell of the shared machine hits them alike; medians).",
        "",
        "| dim | n | act mean ± std (ms) | act median (µs) | kernel median (µs) | tight (µs) "
        "| tight, fastest–slowest state (µs) | kernel, whole episode: median / mean (µs) "
        "| paper (ms) | paper / act | paper / kernel | numpy before (µs) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        paper = r["paper"]
        r_act = f"{paper * 1e3 / r['act_med']:.1f}×" if paper else "–"
        r_ker = f"{paper * 1e3 / r['kern_med']:.1f}×" if paper else "–"
        before = f"{r['before']:.0f}" if r["before"] else "–"
        lines.append(
            f"| {r['dim']}D | {r['n']} | {r['mean_std']} | {r['act_med']:.1f} | {r['kern_med']:.1f} | "
            f"{r['tight']:.1f} | {r['tight_lo']:.1f}–{r['tight_hi']:.1f} | "
            + (f"{r['ep_med']:.1f} / {r['ep_mean']:.1f} | " if r["ep_med"] is not None else "– | ") +
            f"{paper if paper else '–'} | {r_act} | {r_ker} | {before} |")
    lines += [
        "",
        "## The policy against the env step it drives",
        "",
        "Medians of the same timed steps: `env.step(actions)` (physics, sensing, monitor,",
        "rewards, infos) and `policy.act(obs)` measured side by side in one loop.",
        "",
        "| dim | n | env.step median (µs) | act median (µs) | env.step / act |",
        "|---:|---:|---:|---:|---:|",
    ]
    lines += [f"| {r['dim']}D | {r['n']} | {r['env_med']:.1f} | {r['act_med']:.1f} | "
              f"{r['env_med'] / r['act_med']:.1f}× |" for r in rows]
    lines += [
        "",
        f"Goals: kernel ≤ {GOALS_US[20]:.0f} µs at n = 20 (2D and 3D), ≤ "
        f"{GOALS_US[1000] / 1e3:.1f} ms at n = 1000 in 2D. \"numpy before\" is the pure-numpy",
        "`STTPolicy.act` that preceded the kernels (same script, same machine, quoted).",
        "The gap between *act* and *kernel* is Python around the compiled step: the",
        "PettingZoo dicts (stacking n observation vectors, building the dict of n actions,",
        "about 0.4 µs per agent) and a fixed ~20 µs (diagnostics, bookkeeping).",
        "",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}" + _numba_version() + f"; reference (10^7 Python additions, best of 3) "
        f"{ref_before:.2f} s before the run, {ref_after:.2f} s after.",
        "",
    ]
    report.write(args.out, "stt.md", "\n".join(lines))


def _numba_version() -> str:
    try:
        import numba
        return f", numba {numba.__version__}"
    except ImportError:
        return ""


if __name__ == "__main__":
    main()
