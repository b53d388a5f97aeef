"""Comparison harness: the paper's Part 2 protocol (Table 2 and the success-rate
figure) and more, run in our envs, plus the Part 1 narrow passage.

    stt-env compare [--quick] [--executor serial|process|ray] [--address ADDR]
                    [--methods M ...] [--dims D ...] [--ns N ...] [--conditions C ...]
                    [--seeds N] [--seed-base S]

Methods run in the same env with the same sensing, dynamics and disturbance;
each baseline runs as its authors run it (``sbc``, ...) and as the literal
method (``sbc_literal``, ...; :func:`policy_spec`);
tasks are ``random_swap`` in 2D and 3D for n in {5, 10, 20} with fixed seeds;
conditions are nominal, bounded disturbance (one bound for every method,
independent of dt), unknown dynamics (``dynamics="randomized"``) and both.
Per episode we record the policy's compute time per step, strict TRAS success,
the paper's weaker collision-free flag, arrival time relative to t_c, minimum
clearances and deadlocks (collision-free but not all in their targets at the
end of the horizon). Results go to JSON (plots can be redrawn without
rerunning), a Markdown report and PNG plots.

Finished episodes are appended to ``OUT/episodes.jsonl`` as they complete
(one JSON line each, flushed and fsynced); rerunning the same command resumes
an interrupted sweep. A sweep killed while writing a record leaves a last line
without its newline: it is dropped with a warning and its episode runs again.
A corrupt line anywhere else raises ``ValueError`` naming the file and line.

This module sits above both ``stt_env`` and ``policies`` (like the CLI); the
env itself never imports policies.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

DISTURBANCE = 0.3  # w_max used in the disturbed conditions, for every method
CONDITIONS = {
    "nominal": {},
    "disturbance": {"disturbance": DISTURBANCE},
    "unknown_dynamics": {"dynamics": "randomized"},
    "both": {"dynamics": "randomized", "disturbance": DISTURBANCE},
}
BASELINES = ("sbc", "ra_cbf", "wbvc", "orca")
# Each baseline twice (issue 18): as its authors run it (deadlock resolution and the
# task-rule tuning, the policy's defaults) and "<name>_literal", the literal method
# (deadlock_resolution=False: no resolution, pre-issue-18 nominal and gains).
LITERAL = "_literal"
METHODS = ("stt", *BASELINES, *(b + LITERAL for b in BASELINES), "nominal", "ppo")


def policy_spec(method: str) -> tuple[str, dict]:
    """``(policy name, keywords)`` of a comparison method: ``"sbc_literal"``
    is ``("sbc", {"deadlock_resolution": False})``; any other name is itself."""
    base = method[: -len(LITERAL)] if method.endswith(LITERAL) else None
    if base is not None:
        if base not in BASELINES:
            raise ValueError(f"{method!r}: only the baselines {list(BASELINES)} have a literal variant")
        return base, {"deadlock_resolution": False}
    return method, {}



def supports(method: str, dim: int) -> bool:
    """Whether ``method`` runs in ``dim`` (PPO: needs the RL extra and a shipped
    checkpoint of that world; it runs at every n with the env's default layout)."""
    if method != "ppo":
        return True
    try:
        from policies.ppo.policy import SHIPPED
    except ImportError:
        return False
    return dim in SHIPPED and SHIPPED[dim].exists()


PAPER_TABLE2_MS = {  # paper Table 2 (MATLAB on the authors' machine), mean ms per step
    ("stt", 2): {5: 0.06, 10: 0.18, 20: 0.86}, ("stt", 3): {5: 0.06, 10: 0.16, 20: 0.64},
    ("ra_cbf", 2): {5: 14.7, 10: 75.24, 20: 352.35}, ("ra_cbf", 3): {5: 25.79, 10: 107.14, 20: 476.13},
    ("wbvc", 2): {5: 0.09, 10: 0.37, 20: 2.09}, ("wbvc", 3): {5: 2.13, 10: 5.89, 20: 13.56},
}
SEED_BASE = 1000


@dataclass(frozen=True)
class Job:
    method: str
    dim: int
    n: int
    condition: str
    seed: int


@dataclass(frozen=True)
class Plan:
    methods: tuple[str, ...] = METHODS
    dims: tuple[int, ...] = (2, 3)
    ns: tuple[int, ...] = (5, 10, 20)
    conditions: tuple[str, ...] = tuple(CONDITIONS)
    seeds: tuple[int, ...] = tuple(range(SEED_BASE, SEED_BASE + 25))

    @classmethod
    def quick(cls) -> "Plan":
        """A CI-sized sweep: 2D, n = 5, two seeds, nominal and disturbed."""
        return cls(dims=(2,), ns=(5,), conditions=("nominal", "disturbance"),
                   seeds=(SEED_BASE, SEED_BASE + 1))

    def jobs(self) -> list[Job]:
        return [Job(m, d, n, c, s) for d in self.dims for n in self.ns for c in self.conditions
                for m in self.methods if supports(m, d) for s in self.seeds]


def _make_env(job: Job):
    from stt_env import nav2d_v0, nav3d_v0

    mod = nav3d_v0 if job.dim == 3 else nav2d_v0
    return mod.parallel_env(scenario="random_swap", n_agents=job.n, **CONDITIONS[job.condition])


def _episode(job: Job, env=None):
    """The recorded episode (:class:`~stt_apps.evaluation.EpisodeResult`) of one job."""
    from policies import make_policy

    from .evaluation import run_episode

    env = _make_env(job) if env is None else env
    name, kwargs = policy_spec(job.method)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = make_policy(name, env, **kwargs)
        return run_episode(env, policy, seed=job.seed, policy_name=job.method)


def run_job(job: Job) -> dict:
    """One seeded episode of one method; a plain dict (JSON-ready): the quantities
    of :mod:`stt_apps.metrics` and, for policies with tubes, the certificate."""
    from .metrics import episode_metrics

    env = _make_env(job)
    res = _episode(job, env)
    task = env.unwrapped.task
    m = episode_metrics(res, task.target, task.target_radius)
    cert = res.certificate       # policies with tubes: Theorems 1-2 checked at every step
    return {
        **asdict(job),
        **{key: m[key] for key in ("success", "collision_free", "all_reached_by_tc", "deadlock",
                                   "arrival_over_tc")},
        "fraction_arrived": m["arrived"],
        **{key: m[key] for key in ("min_clearance_agents", "min_clearance_obstacles",
                                   "act_ms_mean", "act_ms_std")},
        "steps": res.summary["steps"],
        "certificate": None if cert is None else bool(cert["holds"]),
        "certificate_failed": None if cert is None else list(cert["failed"]),
    }


def _iter_serial(jobs, workers, address):
    for i, job in enumerate(jobs):
        yield i, run_job(job)


def _iter_process(jobs, workers, address):
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
        for future in as_completed(futures):
            yield futures[future], future.result()


def _iter_ray(jobs, workers, address):
    try:
        import ray
    except ImportError as err:
        raise ValueError("--executor ray needs the 'ray' extra: pip install -e '.[ray]'") from err
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, ignore_reinit_error=True, log_to_driver=False,
                     include_dashboard=False)
    try:
        remote = ray.remote(run_job)
        index = {remote.remote(job): i for i, job in enumerate(jobs)}
        pending = list(index)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield index[ref], ray.get(ref)
    finally:
        if started:
            ray.shutdown()


EXECUTORS = {"serial": _iter_serial, "process": _iter_process, "ray": _iter_ray}


def _job_key(job_or_record) -> tuple:
    get = job_or_record.get if isinstance(job_or_record, dict) else lambda k: getattr(job_or_record, k)
    return tuple(get(k) for k in Job.__annotations__)


def _progress_factory(enabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:
        tqdm = None

    class _Null:
        def __init__(self, it=None, total=None):
            self.it = it

        def __iter__(self):
            return iter(self.it)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def update(self, k):
            pass

    def progress(it=None, total=None):
        if enabled and tqdm is not None:
            return tqdm(it, total=total, desc="episodes", unit="ep", smoothing=0.05)
        return _Null(it, total)

    return progress


def read_cache(path: str | Path) -> dict[tuple, dict]:
    """The finished episodes of a sweep's JSON-lines cache, by job key.

    A last line without its newline is a record the sweep was killed while
    writing: if it does not parse it is dropped (with a warning) and cut from
    the file, so its episode runs again and the next record starts on a line
    of its own. Any other line that is not a JSON record of a job raises
    ``ValueError`` naming the file and the line number."""
    path = Path(path)
    if not path.exists():
        return {}
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    done: dict[tuple, dict] = {}

    def parse(raw: bytes, number: int) -> dict:
        try:
            rec = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}, line {number}: corrupt record ({err}); remove or repair "
                             f"that line to resume") from None
        if not isinstance(rec, dict) or any(k not in rec for k in Job.__annotations__):
            raise ValueError(f"{path}, line {number}: not an episode record (needs the keys "
                             f"{list(Job.__annotations__)})")
        return rec

    for number, raw in enumerate(lines, 1):
        if raw.strip():
            rec = parse(raw, number)
            done[_job_key(rec)] = rec
    if tail.strip():
        try:
            rec = parse(tail, len(lines) + 1)
        except ValueError:
            warnings.warn(f"{path}, line {len(lines) + 1}: dropped a half-written last record "
                          f"(the sweep was killed while writing it); its episode runs again",
                          RuntimeWarning, stacklevel=2)
            with open(path, "r+b") as f:
                f.truncate(len(data) - len(tail))
        else:  # complete but for its newline
            done[_job_key(rec)] = rec
            with open(path, "ab") as f:
                f.write(b"\n")
    return done


def _append(sink, rec: dict) -> None:
    """One record, one line, on disk before the next episode starts."""
    sink.write(json.dumps(rec) + "\n")
    sink.flush()
    os.fsync(sink.fileno())


def run_plan(plan: Plan, executor: str = "serial", workers: int = 2, address: str | None = None,
             progress: bool = True, cache: str | Path | None = None) -> list[dict]:
    """Run every job of ``plan``; records come back in job order for every executor.

    ``cache``: a JSON-lines file; each finished episode is appended as it
    completes, and jobs already in it are not run again, so an interrupted
    sweep resumes where it stopped (:func:`read_cache`)."""
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; valid: {', '.join(EXECUTORS)}")
    jobs = plan.jobs()
    done = read_cache(cache) if cache is not None else {}
    out = [done.get(_job_key(job)) for job in jobs]
    todo = [i for i, rec in enumerate(out) if rec is None]
    if cache is not None:
        Path(cache).parent.mkdir(parents=True, exist_ok=True)
    sink = open(cache, "a") if cache is not None else None  # noqa: SIM115 - closed below
    try:
        with _progress_factory(progress)(total=len(todo)) as bar:
            for pos, rec in EXECUTORS[executor]([jobs[i] for i in todo], workers, address):
                out[todo[pos]] = rec
                if sink is not None:
                    _append(sink, rec)
                bar.update(1)
    finally:
        if sink is not None:
            sink.close()
    return out


# --- aggregation and report -------------------------------------------------
def aggregate(records: list[dict]) -> list[dict]:
    """One row per (method, dim, n, condition)."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["method"], r["dim"], r["n"], r["condition"]), []).append(r)
    rows = []
    for (method, dim, n, cond), rs in sorted(groups.items()):
        arrival = [r["arrival_over_tc"] for r in rs if r["arrival_over_tc"] is not None]
        certs = [r["certificate"] for r in rs if r.get("certificate") is not None]
        rows.append({
            "method": method, "dim": dim, "n": n, "condition": cond, "runs": len(rs),
            "success_rate": float(np.mean([r["success"] for r in rs])),
            "collision_free_rate": float(np.mean([r["collision_free"] for r in rs])),
            "deadlock_rate": float(np.mean([r["deadlock"] for r in rs])),
            "arrival_over_tc": float(np.mean(arrival)) if arrival else None,
            "min_clearance_agents": float(np.min([r["min_clearance_agents"] for r in rs])),
            "act_ms_mean": float(np.mean([r["act_ms_mean"] for r in rs])),
            "act_ms_std": float(np.std([r["act_ms_mean"] for r in rs])),
            "certificate_rate": float(np.mean(certs)) if certs else None,
        })
    return rows


def _fmt_pct(x):
    return f"{100 * x:.0f} %"


def write_report(records: list[dict], plan: Plan, out_dir: Path, wall_seconds: float,
                 narrow: dict | None = None) -> Path:
    rows = aggregate(records)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "comparison.json").write_text(json.dumps(
        {"plan": asdict(plan), "records": records, "rows": rows, "narrow_passage": narrow,
         "wall_seconds": wall_seconds}, indent=1))
    _plots(rows, plan, out_dir)
    lines = [
        "# Comparison: STT against the baselines in the same env",
        "",
        "Regenerate with `stt-env compare` (this file, `comparison.json` and the PNGs);",
        "`stt-env compare --quick` is the CI-sized version.",
        "",
        f"* Task: `random_swap`, {len(plan.seeds)} seeded runs per cell, seeds "
        f"{plan.seeds[0]}–{plan.seeds[-1]}; dims {list(plan.dims)}; n in {list(plan.ns)}.",
        f"* Conditions: {', '.join(plan.conditions)} (disturbance bound w_max = {DISTURBANCE}, "
        "the same for every method, independent of dt).",
        "* PPO: the shipped checkpoint of each world (docs/ppo/README.md), in "
        f"{', '.join(f'{d}D' for d in plan.dims if supports('ppo', d)) or 'no world'} here, at every n with"
        " the env's default observation layout (re-packed into its training layout).",
        "* Baselines run twice: `<name>` as their authors run them (deadlock resolution and the"
        " task-rule tuning of each card, issue 18) and `<name>_literal`, the literal method"
        " (`deadlock_resolution=False`: no resolution, untuned), the paper's setting. Time per"
        " step includes the deadlock logic (it runs inside `act`).",
        "* Success = no contact and every agent in its target from its t_c on (strict TRAS);"
        " collision-free = the paper's weaker rate; deadlock = collision-free but not every"
        " agent in its target at the end of the horizon.",
        f"* Wall time of the sweep: {wall_seconds / 60:.1f} min.",
        "",
        "## Compute time per step (ms, mean ± std over runs, all agents; paper Table 2 in brackets)",
        "",
    ]
    conds = [c for c in plan.conditions if c == "nominal"] or list(plan.conditions[:1])
    header = "| method | " + " | ".join(f"{d}D n={n}" for d in plan.dims for n in plan.ns) + " |"
    lines += [header, "|---|" + "---:|" * (len(plan.dims) * len(plan.ns))]
    by = {(r["method"], r["dim"], r["n"], r["condition"]): r for r in rows}
    for m in plan.methods:
        cells = []
        for d in plan.dims:
            for n in plan.ns:
                r = by.get((m, d, n, conds[0]))
                paper = PAPER_TABLE2_MS.get((policy_spec(m)[0], d), {}).get(n)
                cell = "–" if r is None else f"{r['act_ms_mean']:.3f} ± {r['act_ms_std']:.3f}"
                cells.append(cell + (f" [{paper}]" if paper is not None else ""))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    def rate_table(metric, methods):
        """One row per (method, dim, n), one column per condition; "–" where not run."""
        out = ["| method | dim | n | " + " | ".join(plan.conditions) + " |",
               "|---|---:|---:|" + "---:|" * len(plan.conditions)]
        for m in methods:
            for d in plan.dims:
                for n in plan.ns:
                    vals = [by.get((m, d, n, c)) for c in plan.conditions]
                    out.append(f"| {m} | {d} | {n} | " + " | ".join(
                        "–" if v is None or v[metric] is None else _fmt_pct(v[metric])
                        for v in vals) + " |")
        return out

    for metric, title in (("success_rate", "Strict TRAS success rate"),
                          ("collision_free_rate", "Collision-free rate (the paper's success rate)"),
                          ("deadlock_rate", "Deadlock rate")):
        lines += ["", f"## {title}", "", *rate_table(metric, plan.methods)]
    tubed = [m for m in plan.methods
             if any(r["method"] == m and r["certificate_rate"] is not None for r in rows)]
    if tubed:
        lines += ["", "## Tube certificate (share of episodes in which it held at every step)", "",
                  "Theorem 1 (i)-(iv) and Theorem 2 on the recorded tubes and bodies "
                  "(`stt_apps.evaluation.tube_certificate`): tubes in their targets from t_c on, "
                  "off obstacles, pairwise disjoint, positive radii, every whole body inside "
                  "its tube.", "", *rate_table("certificate_rate", tubed)]
    lines += ["", "## Arrival time / t_c (mean over arrived agents) and min agent clearance (m)", ""]
    lines += ["| method | dim | n | condition | arrival / t_c | min clearance |", "|---|---:|---:|---|---:|---:|"]
    for r in rows:
        arr = "–" if r["arrival_over_tc"] is None else f"{r['arrival_over_tc']:.2f}"
        lines.append(f"| {r['method']} | {r['dim']} | {r['n']} | {r['condition']} | {arr} | "
                     f"{r['min_clearance_agents']:.3f} |")
    if narrow:
        lines += ["", "## Narrow passage (paper Part 1)", "",
                  "![narrow passage](narrow_passage.png)", "",
                  "| method | success | collision-free | crossing times (s) | reach times (s) |",
                  "|---|---|---|---|---|"]
        for m, v in narrow.items():
            lines.append(f"| {m} | {v['success']} | {v['collision_free']} | {v['crossing_times']} | "
                         f"{v['reach_time']} |")
    lines += ["", "![success rates](success_rates.png)", "", "![time per step](time_per_step.png)", ""]
    path = out_dir / "comparison.md"
    path.write_text("\n".join(lines))
    return path


def _plots(rows: list[dict], plan: Plan, out_dir: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    by = {(r["method"], r["dim"], r["n"], r["condition"]): r for r in rows}
    fig = Figure(figsize=(4.0 * len(plan.dims) * len(plan.ns), 3.6), dpi=100)
    FigureCanvasAgg(fig)
    width = 0.8 / max(len(plan.methods), 1)
    panels = [(d, n) for d in plan.dims for n in plan.ns]
    for i, (d, n) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        x = np.arange(len(plan.conditions))
        for j, m in enumerate(plan.methods):
            vals = [by.get((m, d, n, c), {}).get("success_rate", np.nan) for c in plan.conditions]
            ax.bar(x + j * width, 100 * np.array(vals), width, label=m)
        ax.set_xticks(x + 0.4 - width / 2, plan.conditions, rotation=20, fontsize=7)
        ax.set_ylim(0, 105)
        ax.set_title(f"{d}D, n = {n}: strict TRAS success (%)", fontsize=9)
    fig.axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "success_rates.png")

    fig = Figure(figsize=(4.5 * len(plan.dims), 3.6), dpi=100)
    FigureCanvasAgg(fig)
    cond = plan.conditions[0]
    for i, d in enumerate(plan.dims):
        ax = fig.add_subplot(1, len(plan.dims), i + 1)
        for m in plan.methods:
            ys = [by.get((m, d, n, cond), {}).get("act_ms_mean", np.nan) for n in plan.ns]
            ax.plot(plan.ns, ys, "o-", label=m)
        ax.set_yscale("log")
        ax.set_xlabel("agents n")
        ax.set_ylabel("policy time per step (ms)")
        ax.set_title(f"{d}D, {cond}", fontsize=9)
    fig.axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "time_per_step.png")


def narrow_passage_study(out_dir: Path, methods=("sbc_literal", "sbc", "stt"), seed: int = 0) -> dict:
    """Paper Part 1: SBC (literal, and with its deadlock resolution) against
    STT through a gap that fits one robot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from policies import make_policy
    from stt_env import nav2d_v0

    from .evaluation import run_episode
    from .plotting import _draw, _limits  # noqa: PLC2701 - same package

    out, results = {}, {}
    for m in methods:
        env = nav2d_v0.parallel_env(scenario="narrow_passage", social=[0.1, 0.9])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            name, kwargs = policy_spec(m)
            res = run_episode(env, make_policy(name, env, **kwargs), seed=seed, policy_name=m)
        x = res.positions[:, :, 0]
        crossed = np.sign(x) != np.sign(x[0])
        cross = [float(res.times[np.argmax(crossed[:, k])]) if crossed[:, k].any() else None
                 for k in range(x.shape[1])]
        s = res.summary
        out[m] = {"success": s["success"], "collision_free": s["collision_free"],
                  "crossing_times": cross, "reach_time": [round(v, 2) if np.isfinite(v) else None
                                                         for v in s["reach_time"]]}
        results[m] = res
    fig = Figure(figsize=(6.0 * len(methods), 3.4), dpi=100)
    FigureCanvasAgg(fig)
    for i, m in enumerate(methods):
        ax = fig.add_subplot(1, len(methods), i + 1)
        res = results[m]
        _draw(ax, res, res.positions.shape[0] - 1, _limits(res))
        ax.set_title(f"{m}: s = 0.1 (yellow) / 0.9 (blue)", fontsize=9)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_dir / "narrow_passage.png")
    return out


def plan_from_args(args) -> Plan:
    """The plan of ``stt-env compare``: the full or ``--quick`` plan, narrowed
    by ``--methods``, ``--dims``, ``--ns``, ``--conditions`` and re-seeded by
    ``--seeds N`` / ``--seed-base S`` (seeds S … S+N−1)."""
    plan = Plan.quick() if args.quick else Plan()
    for key in ("methods", "dims", "ns", "conditions"):
        value = getattr(args, key, None)
        if value:
            plan = replace(plan, **{key: tuple(value)})
    bad = [c for c in plan.conditions if c not in CONDITIONS]
    if bad:
        raise ValueError(f"unknown condition(s) {bad}; valid: {list(CONDITIONS)}")
    for m in plan.methods:
        policy_spec(m)
    base = getattr(args, "seed_base", None)
    count = args.seeds if args.seeds is not None else (len(plan.seeds) if base is not None else None)
    if count is not None:
        start = SEED_BASE if base is None else int(base)
        plan = replace(plan, seeds=tuple(range(start, start + count)))
    return plan


def deadlock_figure(path: str | Path, seed: int = 6000, n: int = 10, dim: int = 2) -> dict:
    """Each baseline literal (top row) and with its deadlock resolution
    (bottom row) at the end of one random_swap episode (issue 18's evidence of
    where the literal methods stall). Returns each panel's strict success."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .plotting import _draw, _limits  # noqa: PLC2701 - same package

    rows = [[b + LITERAL for b in BASELINES], list(BASELINES)]
    fig = Figure(figsize=(4.0 * len(BASELINES), 8.4), dpi=100)
    FigureCanvasAgg(fig)
    out = {}
    for i, row in enumerate(rows):
        for j, m in enumerate(row):
            res = _episode(Job(m, dim, n, "nominal", seed))
            out[m] = res.summary["success"]
            ax = fig.add_subplot(len(rows), len(row), i * len(row) + j + 1,
                                 projection="3d" if dim == 3 else None)
            _draw(ax, res, res.positions.shape[0] - 1, _limits(res))
            arrived = int(np.isfinite(res.summary["reach_time"]).sum())
            ax.set_title(f"{m}: {arrived}/{n} arrived, t = {res.times[-1]:.1f} s "
                         f"(t_c = {res.summary['t_c'][0]:.1f} s)", fontsize=9)
    fig.suptitle(f"random_swap {dim}D, n = {n}, seed {seed}, nominal: literal (top) and with "
                 "deadlock resolution (bottom)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    return out


def compare_main(args) -> int:
    plan = plan_from_args(args)
    print(f"seeds: {list(plan.seeds)}")
    print(f"{len(plan.jobs())} episodes: methods {list(plan.methods)}, dims {list(plan.dims)}, "
          f"n {list(plan.ns)}, conditions {list(plan.conditions)}; executor {args.executor}")
    t0 = time.perf_counter()
    cache = Path(args.out) / "episodes.jsonl"
    records = run_plan(plan, args.executor, args.workers, args.address,
                       progress=not args.no_progress, cache=cache)
    narrow = None if args.quick or getattr(args, "no_narrow", False) else narrow_passage_study(Path(args.out))
    wall = time.perf_counter() - t0
    path = write_report(records, plan, Path(args.out), wall, narrow)
    for r in aggregate(records):
        print(f"{r['method']:>8} {r['dim']}D n={r['n']:<3} {r['condition']:<16} success "
              f"{_fmt_pct(r['success_rate']):>5}  collision-free {_fmt_pct(r['collision_free_rate']):>5}  "
              f"{r['act_ms_mean']:.3f} ms/step")
    print(f"wrote {path}")
    return 0
