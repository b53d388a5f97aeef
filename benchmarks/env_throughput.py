"""Env throughput against peers, in one run: agent-steps per CPU second.

    python benchmarks/env_throughput.py [--ns 2,5,10,20,100,1000] [--seconds 1.0] [--rounds 3]
                                        [--out DIR]

Rows (2D, ``random_swap``, default settings, random actions drawn beforehand):

* *single env*: ``nav2d_v0.parallel_env`` stepped with a dict of actions (the
  PettingZoo loop; infos filled only when read);
* *single env, array*: the same env stepped with an ``(n, 2)`` array;
* *fused reference*: the two compiled passes of a step (``fused.advance``,
  ``fused.post_step``) called on preallocated arrays, nothing else: same
  physics, rewards and observations, the floor the env's Python adds to;
* *batched env*: ``nav2d_v0.vector_env(E)``, E = 1 and 256;
* peers, where installed: MPE ``simple_spread`` (mpe2; dict actions), VMAS
  ``simple_spread`` (torch, CPU) with 1 and 256 envs, JaxMARL
  ``MPE_simple_spread_v3`` (jit, and jit + vmap over 256 envs, CPU).

Each point runs at least ``--seconds`` of CPU time per round (at least 3
steps) and the best of ``--rounds`` interleaved rounds is kept; a point whose
single step takes longer than ``MAX_STEP_S`` is skipped and says so, and peers
are not run above ``PEER_MAX_N`` agents (their n^2 pair terms and JaxMARL's
compile per n would take minutes per point). The table
and the acceptance ratios (batched env, 256 envs, n = 5 and 20: at least 2x VMAS
with 256 envs and at least JaxMARL vmapped) are printed and written with the
figure as ``env.md`` and ``env.png`` into ``--out DIR`` (default
``out/benchmarks``; ``--out docs/benchmarks`` for the shipped table).
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import machine  # noqa: E402
import report  # noqa: E402

from stt_env import fused, nav2d_v0  # noqa: E402

MAX_STEP_S = 2.0   # a point whose single step takes longer is not measured
E_BATCH = 256
# Peers compute every pair of entities per step (n^2) and JaxMARL compiles the
# whole graph per n: above these sizes a point would take minutes, so it is not run.
PEER_MAX_N = {"mpe2": 100, "vmas": 100, "jaxmarl": 100}
PEER_MAX_AGENTS = 25_600   # n x envs of a batched peer


def _timed(step, seconds: float) -> float:
    """CPU seconds per call of ``step`` over at least ``seconds`` (and 3 calls)."""
    step()
    t0 = time.process_time()
    calls = 0
    while True:
        step()
        calls += 1
        spent = time.process_time() - t0
        if spent >= seconds and calls >= 3:
            return spent / calls


def ours_single(n: int, array: bool):
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=n, max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = rng.uniform(-1, 1, (64, n, 2))
    dicts = [{a: pool[k, i] for i, a in enumerate(env.possible_agents)} for k in range(64)]
    i = [0]

    def step():
        i[0] += 1
        env.step(pool[i[0] % 64] if array else dicts[i[0] % 64])
    return step, n


def ours_reference(n: int):
    """The compiled passes of one step on arrays (the floor of the env's step)."""
    env = nav2d_v0.parallel_env(scenario="random_swap", n_agents=n, max_cycles=10**9)
    env.reset(seed=0)
    b = env.unwrapped
    rng = np.random.default_rng(0)
    pool = rng.uniform(-1, 1, (64, n, 2))
    layout = b.obs_layout
    out, obs = np.empty((n, fused.N_COLUMNS)), np.empty((n, layout.size), np.float32)
    uc, clipped, collided = np.empty((n, 2)), np.zeros(n, bool), np.zeros(n, bool)
    op, ov = b._static_obstacles
    state = {"pos": b.pos.copy(), "x2": b.x2.copy(), "dist": b._dist.copy(), "i": 0}
    mon = b.monitor

    def step():
        state["i"] += 1
        fused.clip_actions(pool[state["i"] % 64], b._bound, uc, clipped)
        pos, x2, _, _ = fused.advance(2, uc, 1, 1, b.dt, state["pos"], state["x2"], b.alive, op, ov, b._rho,
                                      b._obstacle_radius, b._walls, 0.01, b._lo, b._hi, collided, b._contacts, 0)
        fused.post_step(b._params, layout.n_neighbors, layout.n_obstacles, layout.token_size, pos, x2,
                        state["pos"], state["dist"], b.entered, b._target, b._t_c, b._social, b._rho,
                        b._target_radius, b.obstacle_pos, b.obstacle_vel, b._obstacle_radius, collided, clipped,
                        obs, out, mon.last_outside, mon.ever_outside_after_tc, mon.min_clearance_aa,
                        mon.min_clearance_ao, mon.contact_steps)
        state["pos"], state["x2"], state["dist"] = pos, x2, out[:, fused.C_DIST].copy()
    return step, n


def ours_batched(n: int, E: int):
    vec = nav2d_v0.vector_env(E, scenario="random_swap", n_agents=n, max_cycles=10**9)
    vec.reset(seed=0)
    pool = np.random.default_rng(0).uniform(-1, 1, (8, E, n, 2))
    i = [0]

    def step():
        i[0] += 1
        vec.step(pool[i[0] % 8])
    return step, n * E


def mpe(n: int):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import scale

    peer, why = scale.mpe_peer()
    if peer is None:
        raise RuntimeError(why)
    env = peer.parallel_env(N=n, max_cycles=10**9)
    env.reset(seed=0)
    for a in env.agents:
        env.action_space(a).seed(0)
    pool = [{a: env.action_space(a).sample() for a in env.agents} for _ in range(16)]
    i = [0]

    def step():
        i[0] += 1
        env.step(pool[i[0] % 16])
    return step, n


def vmas_env(n: int, E: int):
    import torch
    import vmas

    torch.set_num_threads(1)
    env = vmas.make_env("simple_spread", num_envs=E, device="cpu", continuous_actions=True, n_agents=n,
                        max_steps=None, seed=0)
    env.reset()
    acts = [[torch.rand(E, 2) * 2 - 1 for _ in range(n)] for _ in range(8)]
    i = [0]

    def step():
        i[0] += 1
        env.step(acts[i[0] % 8])
    return step, n * E


def jaxmarl_env(n: int, E: int | None):
    import jax
    from jaxmarl import make

    env = make("MPE_simple_spread_v3", num_agents=n, num_landmarks=n)
    key = jax.random.PRNGKey(0)
    if E is None:
        obs, state = env.reset(key)
        step_fn = jax.jit(env.step)
        acts = {a: jax.numpy.asarray(1) for a in env.agents}
    else:
        keys = jax.random.split(key, E)
        obs, state = jax.vmap(env.reset)(keys)
        step_fn = jax.jit(jax.vmap(env.step))
        acts = {a: jax.numpy.ones(E, dtype=jax.numpy.int32) for a in env.agents}
        key = keys
    box = {"state": state}

    def step():
        _, s, r, _, _ = step_fn(key, box["state"], acts)
        jax.block_until_ready(r)
        box["state"] = s
    return step, n * (E or 1)


ROWS = [  # (label, builder, kind, envs): kind "ours" or the peer's package
    ("single env (dict)", lambda n: ours_single(n, False), "ours", 1),
    ("single env (array)", lambda n: ours_single(n, True), "ours", 1),
    ("fused reference", ours_reference, "ours", 1),
    ("batched env, 1", lambda n: ours_batched(n, 1), "ours", 1),
    (f"batched env, {E_BATCH}", lambda n: ours_batched(n, E_BATCH), "ours", E_BATCH),
    ("MPE simple_spread (mpe2)", mpe, "mpe2", 1),
    ("VMAS simple_spread, 1", lambda n: vmas_env(n, 1), "vmas", 1),
    (f"VMAS simple_spread, {E_BATCH}", lambda n: vmas_env(n, E_BATCH), "vmas", E_BATCH),
    ("JaxMARL MPE, jit", lambda n: jaxmarl_env(n, None), "jaxmarl", 1),
    (f"JaxMARL MPE, jit + vmap {E_BATCH}", lambda n: jaxmarl_env(n, E_BATCH), "jaxmarl", E_BATCH),
]


def _too_big(package: str, n: int, envs: int) -> str | None:
    """Why a peer's point is not run (bounded time per point), or None."""
    if package == "ours":
        return None
    if n > PEER_MAX_N[package]:
        return f"not run above n = {PEER_MAX_N[package]}"
    if envs > 1 and n * envs > PEER_MAX_AGENTS:
        return f"not run above {PEER_MAX_AGENTS:,} agents per step"
    return None


def _installed(package: str) -> str | None:
    """None when ``package`` imports, else why not."""
    if package == "ours":
        return None
    try:
        __import__(package)
    except Exception as err:   # noqa: BLE001 - any import failure is a reason to print
        return f"{package} not installed here ({type(err).__name__})"
    return None


def measure(mod, n: int, steps: int, repeats: int, **env_kw) -> float:
    """Env steps per wall second of ``mod.parallel_env(random_swap, n)`` with dict
    actions: median of ``repeats`` runs of ``steps`` (benchmarks/scale.py's column)."""
    import statistics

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


def measure_rows(ns, seconds: float, rounds: int) -> dict:
    """``{(label, n): agent-steps per CPU second or a reason}``, best of interleaved rounds."""
    results: dict = {}
    steppers: dict = {}
    for label, build, package, envs in ROWS:
        installed = _installed(package)
        for n in ns:
            why = installed or _too_big(package, n, envs)
            if why:
                results[(label, n)] = why
                continue
            try:
                step, agent_steps = build(n)
                step()   # compiles (numba specialisations, jax.jit) outside the timing
                t0 = time.process_time()
                step()
                if time.process_time() - t0 > MAX_STEP_S:
                    results[(label, n)] = f"one step > {MAX_STEP_S:g} s"
                    continue
                steppers[(label, n)] = (step, agent_steps)
            except Exception as err:   # noqa: BLE001 - a peer that does not run says why
                results[(label, n)] = f"{type(err).__name__}: {str(err)[:60]}"
    for r in range(rounds):
        for key, (step, agent_steps) in steppers.items():
            rate = agent_steps / _timed(step, seconds)
            best = results.get(key)
            results[key] = rate if not isinstance(best, float) else max(best, rate)
        print(f"round {r + 1}/{rounds} done", flush=True)
    return results


def table(ns, results) -> list[str]:
    lines = ["| row | " + " | ".join(f"n = {n}" for n in ns) + " |",
             "|---|" + "---:|" * len(ns)]
    for label, *_ in ROWS:
        cells = []
        for n in ns:
            v = results.get((label, n))
            cells.append(f"{v:,.0f}" if isinstance(v, float) else f"– ({v})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def acceptance(results) -> list[str]:
    out = []
    for n in (5, 20):
        ours = results.get((f"batched env, {E_BATCH}", n))
        for peer, need in ((f"VMAS simple_spread, {E_BATCH}", 2.0), (f"JaxMARL MPE, jit + vmap {E_BATCH}", 1.0)):
            theirs = results.get((peer, n))
            if isinstance(ours, float) and isinstance(theirs, float):
                ratio = ours / theirs
                out.append(f"* n = {n}: batched env ({E_BATCH} envs) / {peer} = {ratio:.2f}x "
                           f"(target >= {need:g}x: {'met' if ratio >= need else '**not met**'})")
            else:
                out.append(f"* n = {n}: batched env / {peer}: not measured ({theirs if not isinstance(theirs, float) else ours})")
        single, ref = results.get(("single env (dict)", n)), results.get(("fused reference", n))
        if isinstance(single, float) and isinstance(ref, float):
            out.append(f"* n = {n}: fused reference / single env (dict) = {ref / single:.2f}x "
                       f"(target <= 3x: {'met' if ref / single <= 3 else '**not met**'})")
    return out


def plot(ns, results, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    styles = ["o-", "o--", "k-", "s:", "s-", "^-", "v:", "v-", "d:", "d-"]
    for (label, *_), style in zip(ROWS, styles):
        pts = [(n, results[(label, n)]) for n in ns if isinstance(results.get((label, n)), float)]
        if pts:
            ax.loglog(*zip(*pts), style, label=label)
    ax.set_xlabel("agents per env (n)")
    ax.set_ylabel("agent-steps per CPU second")
    ax.set_title("2D env throughput (random actions, CPU)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ns", default="2,5,10,20,100,1000")
    ap.add_argument("--seconds", type=float, default=1.0, help="CPU seconds per point and round")
    ap.add_argument("--rounds", type=int, default=3)
    report.add_out_argument(ap, "env.md and env.png")
    args = ap.parse_args()
    ns = [int(v) for v in args.ns.split(",")]
    ref = machine.reference_seconds()
    results = measure_rows(ns, args.seconds, args.rounds)
    ref_after = machine.reference_seconds()
    versions = []
    for pkg in ("mpe2", "vmas", "torch", "jax", "jaxmarl"):
        try:
            from importlib.metadata import version
            versions.append(f"{pkg} {version(pkg)}")
        except Exception:   # noqa: BLE001
            versions.append(f"{pkg} not installed")
    lines = ["# Environment throughput, with peers", "",
             f"One run of `python benchmarks/env_throughput.py --ns {args.ns} --seconds {args.seconds:g} "
             f"--rounds {args.rounds}`: agent-steps per CPU second (process time, so a loaded machine's "
             f"waiting is not counted), best of {args.rounds} interleaved rounds, 2D, random actions, "
             f"`random_swap` with default settings. Machine {platform.machine()}, Python "
             f"{platform.python_version()}, {', '.join(versions)}; reference (10^7 Python additions) "
             f"{ref:.2f} s before, {ref_after:.2f} s after. Peers run single-threaded on the CPU (torch "
             f"threads 1; JaxMARL with its XLA defaults). Peer scenarios are their own (MPE-style "
             f"`simple_spread`, not ours): the figures compare simulators of the same kind, not the same task.",
             "", *table(ns, results), "", "Acceptance (ratios from this run):", "", *acceptance(results), "",
             "![throughput against n](env.png)", ""]
    print("\n".join(lines))
    path = report.write(args.out, "env.md", "\n".join(lines))
    plot(ns, results, path.with_suffix(".png"))


if __name__ == "__main__":
    main()
