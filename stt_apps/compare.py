"""Comparison harness: the paper's Part 2 protocol (Table 2 and the success-rate
figure) and more, run in our envs, plus the Part 1 narrow passage.

    stt-env compare [--quick] [--scenario NAME] [--executor serial|process|ray]
                    [--methods M ...] [--dims D ...] [--ns N ...] [--obstacles K ...]
                    [--conditions C ...] [--seeds N] [--seed-base S] [--set KEY=VALUE ...]

Methods run in the same env with the same sensing, dynamics and disturbance;
each baseline runs as its authors run it (``sbc``, ...) and as the literal
method (``sbc_literal``, ...; :func:`policy_spec`). The default task is
``random_swap`` in 2D and 3D for n in {5, 10, 20} with 0, 4 and 8 orbiting
obstacles (its ``n_obstacles``) and fixed seeds; ``--scenario NAME`` runs any
scenario in the dims it exists in (n and the obstacle count are axes where the
scenario takes ``n_agents`` / ``n_obstacles``, else its own). Conditions are
nominal, bounded disturbance (one bound for every method, independent of dt),
unknown dynamics (``dynamics="randomized"``) and both.
Per episode we record the policy's compute time per step, strict TRAS success,
the paper's weaker collision-free flag, arrival time relative to t_c, minimum
clearances and deadlocks (collision-free but not all in their targets at the
end of the horizon). Results go to strict JSON (plots can be redrawn without
rerunning: ``stt-env compare --replot OUT/comparison.json``), a Markdown report
and PNG plots.

Finished episodes are appended to ``OUT/episodes.jsonl`` as they complete
(one JSON line each, flushed and fsynced); rerunning the same command resumes
an interrupted sweep. Each record carries the :func:`code_version` that ran it.
On resume (:func:`read_cache`) nothing is deleted: a record from other code, or
one that is not a valid record (a missing or wrong-typed metric), is named and
moved aside with the file (``episodes.jsonl.aside-K``), and its episode runs
again; a last line half-written at a kill goes to ``episodes.jsonl.partial``;
a line that is not an episode record at all (not JSON, no job keys) stops the
sweep with a ``ValueError`` naming the file and line.

This module sits above both ``stt_env`` and ``policies`` (like the CLI); the
env itself never imports policies.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import time
import warnings
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from .firstrun import compile_notice
from .jsonio import dumps, restore_floats

DISTURBANCE = 0.3  # w_max used in the disturbed conditions, for every method
CONDITIONS = {
    "nominal": {},
    "disturbance": {"disturbance": DISTURBANCE},
    "unknown_dynamics": {"dynamics": "randomized"},
    "both": {"dynamics": "randomized", "disturbance": DISTURBANCE},
}
BASELINES = ("sbc", "ra_cbf", "wbvc", "orca")
# Each baseline twice: as its authors run it (deadlock resolution and the task-rule
# tuning, the policy's defaults) and "<name>_literal", the literal method
# (deadlock_resolution=False: no resolution, untuned).
LITERAL = "_literal"
METHODS = ("stt", *BASELINES, *(b + LITERAL for b in BASELINES), "nominal", "ppo")
DEFAULT_SCENARIO = "random_swap"
DEFAULT_OUT = Path("out") / "compare"


def policy_spec(method: str) -> tuple[str, dict]:
    """``(policy name, keywords)`` of a comparison method: ``"sbc_literal"``
    is ``("sbc", {"deadlock_resolution": False})``; any other name is itself."""
    base = method[: -len(LITERAL)] if method.endswith(LITERAL) else None
    if base is not None:
        if base not in BASELINES:
            raise ValueError(f"{method!r}: only the baselines {list(BASELINES)} have a literal variant")
        return base, {"deadlock_resolution": False}
    return method, {}


def method_names() -> list[str]:
    """Every method name the comparison (and ``stt-env run --policy``) accepts."""
    from policies import names

    return sorted({*names(), *METHODS})


def supports(method: str, dim: int) -> bool:
    """Whether ``method`` runs in ``dim`` (PPO: needs its inference dependencies and
    a shipped checkpoint of that world; it runs at every n with the env's default
    layout)."""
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
TIGHTNESS = (1.25, 1.5, 2.0, 3.0, 4.0, 6.0, 10.0)   # k of the tightness study, t_c = k t_opt(A)
TIGHTNESS_METHODS = ("stt", *BASELINES, "nominal", "ppo")


@dataclass(frozen=True)
class Job:
    """One seeded episode. ``settings`` is the canonical JSON of extra env/scenario
    keywords (``--set``), ``"{}"`` when none."""

    method: str
    dim: int
    n: int
    condition: str
    seed: int
    scenario: str = DEFAULT_SCENARIO
    obstacles: int = 0
    settings: str = "{}"
    tightness: float | None = None   # t_c = k t_opt(A); None: the env's default rule


JOB_KEYS = tuple(f.name for f in fields(Job))
CORE_KEYS = JOB_KEYS[:5]  # what makes a line an episode record at all


@dataclass(frozen=True)
class Plan:
    methods: tuple[str, ...] = METHODS
    dims: tuple[int, ...] = (2, 3)
    ns: tuple[int, ...] = (5, 10, 20)
    conditions: tuple[str, ...] = tuple(CONDITIONS)
    seeds: tuple[int, ...] = tuple(range(SEED_BASE, SEED_BASE + 25))
    scenario: str = DEFAULT_SCENARIO
    obstacles: tuple[int, ...] = (0,)
    settings: str = "{}"
    tightness: tuple[float, ...] = ()   # empty: the env's default t_c; else one cell per k

    @classmethod
    def full(cls) -> "Plan":
        """The study of ``stt-env compare``: every method, 2D and 3D, n = 5, 10, 20,
        0, 4 and 8 orbiting obstacles, four conditions, 25 seeds."""
        return cls(obstacles=(0, 4, 8))

    @classmethod
    def quick(cls) -> "Plan":
        """A CI-sized sweep: 2D, n = 5, no obstacles, two seeds, nominal and disturbed."""
        return cls(dims=(2,), ns=(5,), conditions=("nominal", "disturbance"),
                   seeds=(SEED_BASE, SEED_BASE + 1))

    @classmethod
    def tightness_study(cls, quick: bool = False) -> "Plan":
        """The success-vs-tightness study of ``stt-env compare --tightness``: the main
        methods, 2D and 3D, n = 10, nominal and unknown dynamics + disturbance, 25
        seeds, t_c = k t_opt(A) for each k of ``TIGHTNESS``; ``quick``: 2D, n = 5,
        two seeds, k = 1.5 and 4."""
        if quick:
            return cls(methods=TIGHTNESS_METHODS, dims=(2,), ns=(5,), conditions=("nominal",),
                       seeds=(SEED_BASE, SEED_BASE + 1), tightness=(1.5, 4.0))
        return cls(methods=TIGHTNESS_METHODS, ns=(10,), conditions=("nominal", "both"),
                   tightness=TIGHTNESS)

    def jobs(self) -> list[Job]:
        return [Job(m, d, n, c, s, self.scenario, k, self.settings, t)
                for t in (self.tightness or (None,))
                for d in self.dims for n in self.ns for k in self.obstacles for c in self.conditions
                for m in self.methods if supports(m, d) for s in self.seeds]

    def skipped(self) -> list[tuple[str, int]]:
        """``(method, dim)`` pairs of the plan that cannot run here (see :func:`supports`)."""
        return [(m, d) for m in self.methods for d in self.dims if not supports(m, d)]


def scenario_axes(name: str, dim: int) -> dict:
    """What ``stt-env compare --scenario name`` can vary in ``dim``: ``n`` and
    ``obstacles`` are ``None`` where the scenario takes ``n_agents`` /
    ``n_obstacles`` (any count), else the scenario's own fixed count;
    ``default_n`` / ``default_obstacles`` are the scenario's defaults."""
    from stt_env import scenarios

    task = scenarios.make(name, dim=dim, rng=0)
    kws = scenarios.valid_kwargs(name)
    n0, k0 = int(task.n_agents), int(len(task.obstacles.radius))
    return {"n": None if "n_agents" in kws else n0, "obstacles": None if "n_obstacles" in kws else k0,
            "default_n": n0, "default_obstacles": k0}


def env_kwargs(job: Job) -> dict:
    """The env keywords of a job: scenario, condition, ``--set`` settings, and the
    counts where the scenario takes them."""
    from stt_env import scenarios

    kws = scenarios.valid_kwargs(job.scenario)
    kw = {"scenario": job.scenario, **CONDITIONS[job.condition], **json.loads(job.settings)}
    if "n_agents" in kws:
        kw["n_agents"] = job.n
    if "n_obstacles" in kws:
        kw["n_obstacles"] = job.obstacles
    if job.tightness is not None:
        kw["tightness"] = job.tightness
    return kw


def _make_env(job: Job):
    from stt_env import nav2d_v0, nav3d_v0

    mod = nav3d_v0 if job.dim == 3 else nav2d_v0
    return mod.parallel_env(**env_kwargs(job))


def _episode(job: Job, env=None):
    """The recorded episode (:class:`~stt_apps.evaluation.EpisodeResult`) of one job."""
    from policies import make_policy

    from .evaluation import run_episode

    env = _make_env(job) if env is None else env
    name, kwargs = policy_spec(job.method)
    if name == "ppo":  # measured where a checkpoint blind to obstacles is refused by default
        kwargs = {**kwargs, "allow_unseen_obstacles": True}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        policy = make_policy(name, env, **kwargs)
        return run_episode(env, policy, seed=job.seed, policy_name=job.method)


# --- the episode record ------------------------------------------------------
# Bump RECORD_FORMAT when run_job's record changes; code_version() hashes it with
# the sources that decide an episode's numbers, so a cache from other code is never
# taken for this code's results.
RECORD_FORMAT = 3
VERSIONED_SOURCES = ("stt_env", "policies", "stt_apps/evaluation.py", "stt_apps/metrics.py")
FLOAT = (int, float)
# every metric of a record and the types it may hold (None: not defined for the episode)
METRIC_TYPES = {
    "success": (bool,), "collision_free": (bool,), "all_reached_by_tc": (bool,), "deadlock": (bool,),
    "arrival_over_tc": (*FLOAT, type(None)), "fraction_arrived": FLOAT,
    "min_clearance_agents": FLOAT, "min_clearance_obstacles": FLOAT,
    "act_ms_mean": (*FLOAT, type(None)), "act_ms_std": (*FLOAT, type(None)), "steps": (int,),
    "certificate": (bool, type(None)), "certificate_failed": (list, type(None)),
    "t_c_rule": (str,), "tightness_posed": FLOAT, "stt_tightness_min": FLOAT,
    "encounters": (list,),
    "code_version": (str,),
}
JOB_TYPES = {"method": (str,), "dim": (int,), "n": (int,), "condition": (str,), "seed": (int,),
             "scenario": (str,), "obstacles": (int,), "settings": (str,),
             "tightness": (*FLOAT, type(None))}
FLOAT_KEYS = tuple(k for k, types in METRIC_TYPES.items() if float in types)


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """A short hash of the code that decides an episode's numbers (the env, the
    policies and their shipped checkpoints, the episode runner and metrics) and of
    the record format."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256(f"record format {RECORD_FORMAT}".encode())
    for part in VERSIONED_SOURCES:
        path = root / part
        for f in sorted(path.rglob("*")) if path.is_dir() else [path]:
            if f.is_file() and f.suffix in (".py", ".zip", ".npz", ".json") and "__pycache__" not in f.parts:
                digest.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:12]


def t_c_rule(job: Job) -> str:
    """Which rule set the job's prescribed times: ``"given"`` (``--set t_c``),
    ``"tightness"`` (t_c = k t_opt(A)) or ``"default"`` (the env's policy-neutral
    default: the scenario's own t_c, raised to ``DEFAULT_TIGHTNESS`` t_opt(A)
    where shorter; stt_env.timing)."""
    if "t_c" in json.loads(job.settings):
        return "given"
    return "default" if job.tightness is None else "tightness"


def posed_tightness(env) -> tuple[float, float]:
    """(t_c / t_opt(A), STT's smallest feasible t_c / t_opt(A)) of the env's task,
    the largest over its agents: how tight the task is, and where STT's
    feasibility boundary lies (policies.stt.feasibility, rule 2) on that scale."""
    from policies.stt.feasibility import feasibility
    from stt_env.timing import lone_time_optimal

    task = env.unwrapped.task
    specs = [env.unwrapped.task_spec(a) for a in env.possible_agents]
    t_c = np.asarray(task.t_c, float)
    t_opt = lone_time_optimal(task.order, task.start, task.target, task.action_bound,
                              *(np.array([s[key] for s in specs]) for key in ("g_min", "f_max", "w_max")))
    with np.errstate(divide="ignore", invalid="ignore"):
        posed = np.where(t_opt > 0, t_c / t_opt, np.inf)
        stt = np.where(t_opt > 0, np.asarray(feasibility(specs).t_c_min, float) / t_opt, np.inf)
    return float(np.min(posed)), float(np.max(stt))


def stated_rule(method: str):
    """The method's own stated yield rule (``yield_share_rule`` of its policy class;
    None when it is not socially aware or not available here)."""
    from policies import policy_class

    try:
        return getattr(policy_class(policy_spec(method)[0]), "yield_share_rule", None)
    except ValueError:
        return None


def social_record(res, task, method: str) -> list:
    """The encounters of an episode (:func:`stt_apps.metrics.encounters`) as rows
    ``[s_k, s_l, lateral share, delay share, stated share]`` (None where undefined
    or the method states no rule), four decimals."""
    from .metrics import encounters

    e = encounters(res.times, res.positions, task.start, task.target, task.body_radius, task.social,
                   reach_time=res.summary["reach_time"], t_c=task.t_c)
    s_k, s_l = task.social[e["pairs"][:, 0]], task.social[e["pairs"][:, 1]]
    rule = stated_rule(method)
    expected = rule(s_k, s_l) if rule is not None else np.full(len(s_k), np.nan)

    def cell(x):
        return None if not np.isfinite(x) else round(float(x), 4)

    return [[cell(a), cell(b), cell(c), cell(d), cell(r)]
            for a, b, c, d, r in zip(s_k, s_l, e["lateral"], e["delay"], expected)]


def run_job(job: Job) -> dict:
    """One seeded episode of one method; a plain dict (JSON-ready): the quantities
    of :mod:`stt_apps.metrics`, for policies with tubes the certificate, and which
    rule set t_c (``t_c_rule``, ``tightness_posed`` = min over agents of t_c /
    t_opt(A), ``stt_tightness_min`` = the k from which STT's feasibility check
    accepts the task)."""
    from .metrics import episode_metrics

    env = _make_env(job)
    res = _episode(job, env)
    task = env.unwrapped.task
    posed, stt_min = posed_tightness(env)
    social = social_record(res, task, job.method)
    m = episode_metrics(res, task.target, task.target_radius)
    cert = res.certificate       # policies with tubes: Theorems 1-2 checked at every step
    return {
        **asdict(job),
        **{key: m[key] for key in ("success", "collision_free", "all_reached_by_tc", "deadlock",
                                   "arrival_over_tc")},
        "fraction_arrived": m["arrived"],
        **{key: m[key] for key in ("min_clearance_agents", "min_clearance_obstacles",
                                   "act_ms_mean", "act_ms_std")},
        "steps": int(res.summary["steps"]),
        "certificate": None if cert is None else bool(cert["holds"]),
        "certificate_failed": None if cert is None else list(cert["failed"]),
        "t_c_rule": t_c_rule(job), "tightness_posed": posed, "stt_tightness_min": stt_min,
        "encounters": social,
        "code_version": code_version(),
    }


def record_problem(rec: dict) -> str | None:
    """Why ``rec`` is not a valid episode record of this code (``None`` if it is).
    Non-finite floats arrive as the strings of :mod:`stt_apps.jsonio`."""
    for key, types in {**JOB_TYPES, **METRIC_TYPES}.items():
        if key not in rec:
            return f"no {key!r}"
        value = restore_floats(rec[key]) if key in FLOAT_KEYS else rec[key]
        if not isinstance(value, types) or (bool not in types and isinstance(value, bool)):
            return f"{key!r} is {value!r}, not {' or '.join(t.__name__ for t in types)}"
    if rec["certificate_failed"] is not None and not all(isinstance(x, str) for x in rec["certificate_failed"]):
        return f"'certificate_failed' is {rec['certificate_failed']!r}, not a list of names"
    return None


def from_json_record(rec: dict) -> dict:
    """A record as read from JSON: non-finite floats restored, and the job keys a
    record of an older format lacks filled with their defaults."""
    out = {**{f.name: f.default for f in fields(Job)[len(CORE_KEYS):]}, **rec}
    return {k: restore_floats(v) if k in FLOAT_KEYS else v for k, v in out.items()}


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
    return tuple(get(k) for k in JOB_KEYS)


def _aside_path(path: Path) -> Path:
    k = 1
    while path.with_name(f"{path.name}.aside-{k}").exists():
        k += 1
    return path.with_name(f"{path.name}.aside-{k}")


def read_cache(path: str | Path) -> dict[tuple, dict]:
    """The finished episodes of a sweep's JSON-lines cache that this code can reuse,
    by job key; nothing in the file is ever deleted.

    * A line that is not JSON, or not a JSON object with the job keys (a JSON
      array, say), raises ``ValueError`` naming the file and the line; the file
      is left as it is.
    * A record from other code (its ``code_version`` differs or is missing) or
      one that fails :func:`record_problem` is named in a warning; the whole file
      is moved aside to ``<file>.aside-K`` and the reusable records are written
      back, so those episodes run again.
    * A last line without its newline that does not parse is the record a sweep
      was killed while writing: it is moved to ``<file>.partial`` (with a warning)
      and its episode runs again; a complete one only gets its newline."""
    path = Path(path)
    if not path.exists():
        return {}
    data = path.read_bytes()
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    partial = False
    if tail.strip():
        try:
            json.loads(tail)
        except (json.JSONDecodeError, UnicodeDecodeError):
            partial = True
        else:
            lines.append(tail)
    done: dict[tuple, dict] = {}
    kept: list[bytes] = []
    stale, invalid = [], []
    version = code_version()
    for number, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}, line {number}: corrupt record ({err}); remove or repair "
                             f"that line to resume") from None
        if not isinstance(rec, dict) or any(k not in rec for k in CORE_KEYS):
            raise ValueError(f"{path}, line {number}: not an episode record (a JSON object with "
                             f"the keys {list(CORE_KEYS)}, one per line)")
        problem = record_problem(rec)
        if problem is None and rec["code_version"] != version:
            stale.append(f"line {number} ({rec['code_version']})")
        elif problem is not None and "code_version" not in rec:
            stale.append(f"line {number} (no code version)")
        elif problem is not None:
            invalid.append(f"line {number}: {problem}")
        else:
            done[_job_key(rec)] = from_json_record(rec)
            kept.append(raw)
    if partial:
        with open(path.with_name(path.name + ".partial"), "ab") as f:
            f.write(tail + b"\n")
        warnings.warn(f"{path}, line {len(lines) + 1}: a half-written last record (the sweep was "
                      f"killed while writing it) moved to {path.name}.partial; its episode runs again",
                      RuntimeWarning, stacklevel=2)
    if stale or invalid:
        aside = _aside_path(path)
        what = []
        if stale:
            what.append(f"{len(stale)} record(s) from other code than this ({version}): "
                        + ", ".join(stale[:5]) + (" ..." if len(stale) > 5 else ""))
        if invalid:
            what.append(f"{len(invalid)} invalid record(s): " + "; ".join(invalid[:5])
                        + (" ..." if len(invalid) > 5 else ""))
        os.replace(path, aside)
        path.write_bytes(b"".join(raw + b"\n" for raw in kept))
        warnings.warn(f"{path}: " + "; ".join(what) + f". The file was moved to {aside.name} and "
                      f"the {len(kept)} reusable record(s) written back; those episodes run again",
                      RuntimeWarning, stacklevel=2)
    elif partial:
        with open(path, "r+b") as f:
            f.truncate(len(data) - len(tail))
    elif tail.strip():  # complete but for its newline
        with open(path, "ab") as f:
            f.write(b"\n")
    return done


def _append(sink, rec: dict) -> None:
    """One record, one line, on disk before the next episode starts."""
    sink.write(dumps(rec) + "\n")
    sink.flush()
    os.fsync(sink.fileno())


def run_plan(plan: Plan, executor: str = "serial", workers: int = 2, address: str | None = None,
             progress: bool = True, cache: str | Path | None = None) -> list[dict]:
    """Run every job of ``plan``; records come back in job order for every executor.

    ``cache``: a JSON-lines file; each finished episode is appended as it
    completes, and jobs already in it are not run again, so an interrupted
    sweep resumes where it stopped (:func:`read_cache`). ``progress``: a tqdm
    bar over the episodes still to run."""
    from tqdm import tqdm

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
        with tqdm(total=len(todo), desc="episodes", unit="ep", smoothing=0.05,
                  disable=not progress or not todo) as bar:
            for pos, rec in EXECUTORS[executor]([jobs[i] for i in todo], workers, address):
                if sink is not None:
                    _append(sink, rec)
                out[todo[pos]] = from_json_record(json.loads(dumps(rec)))
                bar.update(1)
    finally:
        if sink is not None:
            sink.close()
    return out


# --- aggregation and report -------------------------------------------------
CELL = ("method", "dim", "n", "obstacles", "condition", "tightness")


def _encounter_columns(records: list[dict]) -> dict:
    """The encounter rows of ``records`` as float arrays (nan where undefined)."""
    rows = [e for r in records for e in r.get("encounters", [])]
    a = np.array([[np.nan if v is None else v for v in e] for e in rows], float).reshape(-1, 5)
    return {"s_k": a[:, 0], "s_l": a[:, 1], "lateral": a[:, 2], "delay": a[:, 3], "rule": a[:, 4]}


def social_summary(records: list[dict]) -> dict:
    """Who gave way in a cell, over all its encounters (stt_apps.metrics.split_errors):
    ``yield_count`` encounters with a measurable lateral share, its mean distance
    from phi and from the method's stated rule, the inverted fraction, and the
    delay share's distance from phi."""
    from .metrics import split_errors

    c = _encounter_columns(records)
    phi = c["s_k"] / (c["s_k"] + c["s_l"])
    has_rule = bool(np.isfinite(c["rule"]).any())
    lat = split_errors(phi, c["lateral"], c["rule"] if has_rule else None)
    delay = split_errors(phi, c["delay"])
    return {"yield_count": lat["count"], "yield_from_phi": lat["from_phi"],
            "yield_from_rule": lat["from_rule"], "yield_inverted": lat["inverted"],
            "delay_from_phi": delay["from_phi"]}


def aggregate(records: list[dict]) -> list[dict]:
    """One row per (method, dim, n, obstacles, condition)."""
    groups: dict[tuple, list[dict]] = {}
    for r in map(from_json_record, records):
        groups.setdefault(tuple(r[k] for k in CELL), []).append(r)
    rows = []
    for key, rs in sorted(groups.items(), key=lambda kv: tuple(-1.0 if v is None else v for v in kv[0])):
        arrival = [r["arrival_over_tc"] for r in rs if r["arrival_over_tc"] is not None]
        certs = [r["certificate"] for r in rs if r.get("certificate") is not None]
        act = [r["act_ms_mean"] for r in rs if r["act_ms_mean"] is not None]
        rows.append({
            **dict(zip(CELL, key)), "scenario": rs[0]["scenario"], "runs": len(rs),
            "success_rate": float(np.mean([r["success"] for r in rs])),
            "collision_free_rate": float(np.mean([r["collision_free"] for r in rs])),
            "deadlock_rate": float(np.mean([r["deadlock"] for r in rs])),
            "arrival_over_tc": float(np.mean(arrival)) if arrival else None,
            "min_clearance_agents": float(np.min([r["min_clearance_agents"] for r in rs])),
            "min_clearance_obstacles": float(np.min([r["min_clearance_obstacles"] for r in rs])),
            "act_ms_mean": float(np.mean(act)) if act else None,
            "act_ms_std": float(np.std(act)) if act else None,
            "certificate_rate": float(np.mean(certs)) if certs else None,
            "late_rate": float(np.mean([not r["all_reached_by_tc"] for r in rs])),
            **social_summary(rs),
            "t_c_rules": sorted({r.get("t_c_rule", "default") for r in rs}),
            "tightness_posed": float(np.median([r.get("tightness_posed", np.nan) for r in rs])),
            "stt_tightness_min": float(np.median([r.get("stt_tightness_min", np.nan) for r in rs])),
        })
    return rows


def _fmt_pct(x):
    return f"{100 * x:.0f} %"


def plan_from_json(data: dict) -> Plan:
    """The :class:`Plan` of a ``comparison.json`` (an older file lacks the later axes)."""
    known = {f.name for f in fields(Plan)}
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in known}
    return Plan(**kw)


def write_report(records: list[dict], plan: Plan, out_dir: Path, wall_seconds: float,
                 narrow: dict | None = None) -> Path:
    """``comparison.md``, ``comparison.json`` (strict JSON) and the PNG plots in ``out_dir``."""
    from .metrics import fmt_length

    rows = aggregate(records)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "comparison.json").write_text(dumps(
        {"plan": asdict(plan), "records": records, "rows": rows, "narrow_passage": narrow,
         "wall_seconds": wall_seconds, "code_version": code_version()}, indent=1))
    plots(records, plan, out_dir)
    settings = json.loads(plan.settings)
    lines = [
        "# Comparison: STT against the baselines in the same env",
        "",
        "Regenerate with `stt-env compare --out DIR` (this file, `comparison.json` and the PNGs);",
        "`stt-env compare --quick` is the CI-sized version; `stt-env compare --replot "
        "DIR/comparison.json` redraws them from the JSON.",
        "",
        f"* Task: `{plan.scenario}`" + (f" with {', '.join(f'{k}={v}' for k, v in settings.items())}"
                                         if settings else "")
        + f", {len(plan.seeds)} seeded runs per cell, seeds "
        f"{plan.seeds[0]}–{plan.seeds[-1]}; dims {list(plan.dims)}; n in {list(plan.ns)}; "
        f"obstacles in {list(plan.obstacles)}"
        + (" (random_swap: balls orbiting the centre, `n_obstacles`)." if plan.scenario == "random_swap"
           else "."),
        f"* Conditions: {', '.join(plan.conditions)} (disturbance bound w_max = {DISTURBANCE}, "
        "the same for every method, independent of dt).",
        "* Prescribed times: "
        + ("given by `--set t_c`" if "t_c" in settings else
           "the env's policy-neutral default, the same for every method: the scenario's own t_c, "
           "raised to k t_opt(A) where shorter (k = 4 for order 1, 4.5 for order 2; t_opt(A) the lone "
           "agent's time-optimal manoeuvre at the guaranteed authority A; `stt_env.timing`). "
           "`stt-env compare --tightness` measures every method along k.")
        + " Each record keeps its rule (`t_c_rule`) and its k (`tightness_posed`).",
        "* PPO: the shipped checkpoint of each world (docs/ppo/README.md), in "
        f"{', '.join(f'{d}D' for d in plan.dims if supports('ppo', d)) or 'no world'} here, at every n with"
        " the env's default observation layout (re-packed into its training layout).",
        "* Baselines run twice: `<name>` as their authors run them (deadlock resolution and the"
        " task-rule tuning of each card) and `<name>_literal`, the literal method"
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
    k0 = plan.obstacles[0]
    lines += [f"Condition {conds[0]}, {k0} obstacles.", ""]
    header = "| method | " + " | ".join(f"{d}D n={n}" for d in plan.dims for n in plan.ns) + " |"
    lines += [header, "|---|" + "---:|" * (len(plan.dims) * len(plan.ns))]
    by = {tuple(r[k] for k in CELL[:-1]): r for r in rows if r["tightness"] is None}
    for m in plan.methods:
        cells = []
        for d in plan.dims:
            for n in plan.ns:
                r = by.get((m, d, n, k0, conds[0]))
                paper = PAPER_TABLE2_MS.get((policy_spec(m)[0], d), {}).get(n)
                cell = ("–" if r is None or r["act_ms_mean"] is None
                        else f"{r['act_ms_mean']:.3f} ± {r['act_ms_std']:.3f}")
                cells.append(cell + (f" [{paper}]" if paper is not None and k0 == 0 else ""))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")

    def rate_table(metric, methods):
        """One row per (method, dim, n, obstacles), one column per condition; "–" where not run."""
        out = ["| method | dim | n | obstacles | " + " | ".join(plan.conditions) + " |",
               "|---|---:|---:|---:|" + "---:|" * len(plan.conditions)]
        for m in methods:
            for d in plan.dims:
                for n in plan.ns:
                    for k in plan.obstacles:
                        vals = [by.get((m, d, n, k, c)) for c in plan.conditions]
                        if all(v is None for v in vals):
                            continue
                        out.append(f"| {m} | {d} | {n} | {k} | " + " | ".join(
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
    lines += ["", "## Who gives way: the social metric", "",
              "Per encounter (two bodies within 4 body-radius sums of each other; "
              "`stt_apps.metrics.encounters`, the same for every method), at the closest approach: "
              "agent k's share of the two bodies' offsets from their straight paths (lateral) and of "
              "their lags behind a steady pace (delay), against the paper's phi_kl = s_k/(s_k+s_l) and "
              "against the method's own stated rule (`yield_share_rule` of its policy: STT and ORCA "
              "phi; RA-CBF sin²(π/2 phi); WBVC 1/2 + (s_k − s_l)/4; SBC 1/2; nominal and PPO state "
              "none). Mean absolute distances over the cell's encounters; *inverted*: unequal-index "
              "encounters where the more altruistic agent gave way less (beyond 0.02). In a crowded "
              "swap several neighbours act at once, so a share is a noisy reading of one pair; the "
              "head-on two-agent measurement is docs/benchmarks/social_split.md.", "",
              "![who gives way](social_share.png)", "",
              "| method | dim | n | obstacles | condition | encounters | lateral − phi | lateral − own rule "
              "| inverted | delay − phi |", "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|"]

    def _num(x, pct=False):
        return "–" if x is None else (_fmt_pct(x) if pct else f"{x:.2f}")

    for r in rows:
        if r["tightness"] is not None or r["method"] not in plan.methods:
            continue
        lines.append(f"| {r['method']} | {r['dim']} | {r['n']} | {r['obstacles']} | {r['condition']} | "
                     f"{r['yield_count']} | {_num(r['yield_from_phi'])} | {_num(r['yield_from_rule'])} | "
                     f"{_num(r['yield_inverted'], True)} | {_num(r['delay_from_phi'])} |")
    lines += ["", "## Arrival time / t_c (mean over arrived agents) and min clearances (m)", ""]
    lines += ["| method | dim | n | obstacles | condition | arrival / t_c | min clearance agents "
              "| min clearance obstacles |", "|---|---:|---:|---:|---|---:|---:|---:|"]
    for r in rows:
        arr = "–" if r["arrival_over_tc"] is None else f"{r['arrival_over_tc']:.2f}"
        lines.append(f"| {r['method']} | {r['dim']} | {r['n']} | {r['obstacles']} | {r['condition']} | "
                     f"{arr} | {fmt_length(r['min_clearance_agents'])} | "
                     f"{fmt_length(r['min_clearance_obstacles'])} |")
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


def write_tightness_report(records: list[dict], plan: Plan, out_dir: Path, wall_seconds: float) -> Path:
    """``tightness.md``, ``tightness.json`` and ``tightness.png`` of a tightness study."""
    from .plotting import TIGHTNESS_METRICS, tightness_figure

    rows = [r for r in aggregate(records) if r["tightness"] is not None]
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "tightness.json").write_text(dumps(
        {"plan": asdict(plan), "records": records, "rows": rows, "wall_seconds": wall_seconds,
         "code_version": code_version()}, indent=1))
    tightness_figure(rows, plan, out_dir / "tightness.png")
    ks = sorted({r["tightness"] for r in rows})
    lines = [
        "# Success against the tightness of the prescribed time",
        "",
        "Regenerate with `stt-env compare --tightness --out DIR` (this file, `tightness.json` and "
        "`tightness.png`; resumable like the comparison).",
        "",
        f"* Task: `{plan.scenario}`, n in {list(plan.ns)}, obstacles {list(plan.obstacles)}, "
        f"{len(plan.seeds)} seeded runs per point, seeds {plan.seeds[0]}–{plan.seeds[-1]}; "
        f"conditions {', '.join(plan.conditions)}.",
        "* Each point poses t_c = k t_opt(A) (env keyword `tightness`): t_opt(A) is the lone agent's "
        "time-optimal manoeuvre with the guaranteed authority A = g_min u_max − f_max − w_max "
        "(L/A for order 1, 2 sqrt(L/A) for order 2; `stt_env.timing`), the same for every method. "
        "The env's default is k = 4 (2D, order 1) and 4.5 (3D, order 2).",
        "* STT's feasibility boundary: the median over the runs of the smallest k "
        "`policies.stt.feasibility` accepts (its rule 2); below it STT makes no promise.",
        "* Late = some agent not in its target at its t_c; success = strict TRAS (no contact, "
        "every agent in its target from its t_c on).",
        f"* Wall time of the sweep: {wall_seconds / 60:.1f} min.",
        "",
        "![tightness](tightness.png)",
    ]
    by = {(r["method"], r["dim"], r["condition"], r["tightness"]): r for r in rows}
    for d in plan.dims:
        for c in plan.conditions:
            bound = [r["stt_tightness_min"] for r in rows if r["dim"] == d and r["condition"] == c]
            stt = f"{np.median(bound):.2f}" if bound else "–"
            lines += ["", f"## {d}D, {c} (STT feasible from k = {stt})", ""]
            lines += ["| method | metric | " + " | ".join(f"k={k:g}" for k in ks) + " |",
                      "|---|---|" + "---:|" * len(ks)]
            for m in plan.methods:
                if not any((m, d, c, k) in by for k in ks):
                    continue
                for metric, label in TIGHTNESS_METRICS:
                    lines.append(f"| {m} | {label} | " + " | ".join(
                        "–" if (m, d, c, k) not in by else _fmt_pct(by[(m, d, c, k)][metric])
                        for k in ks) + " |")
    path = out_dir / "tightness.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def replot(json_path: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Redraw the PNG plots of a ``comparison.json`` without running anything
    (into its own directory unless ``out_dir`` is given); returns the files."""
    json_path = Path(json_path)
    data = json.loads(json_path.read_text())
    out = json_path.parent if out_dir is None else Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan = plan_from_json(data["plan"])
    if plan.tightness:
        from .plotting import tightness_figure

        path = out / "tightness.png"
        tightness_figure([r for r in aggregate(data["records"]) if r["tightness"] is not None], plan, path)
        return [path]
    return plots([from_json_record(r) for r in data["records"]], plan, out)


def plots(records: list[dict], plan: Plan, out_dir: Path) -> list[Path]:
    """``success_rates.png`` and ``time_per_step.png`` of the aggregated records, and
    ``social_share.png``: each method's measured lateral share against phi over all
    its encounters, with its stated rule."""
    from .plotting import social_share_figure, success_rate_figure, time_per_step_figure

    out_dir = Path(out_dir)
    rows = aggregate(records)
    paths = [out_dir / "success_rates.png", out_dir / "time_per_step.png", out_dir / "social_share.png"]
    success_rate_figure(rows, plan, paths[0])
    time_per_step_figure(rows, plan, paths[1])
    columns = {m: _encounter_columns([r for r in records if r["method"] == m]) for m in plan.methods}
    social_share_figure({m: c for m, c in columns.items() if len(c["s_k"])}, plan, paths[2])
    return paths


def narrow_passage_study(out_dir: Path, methods=("sbc_literal", "sbc", "stt"), seed: int = 0) -> dict:
    """Paper Part 1: SBC (literal, and with its deadlock resolution) against
    STT through a gap that fits one robot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from policies import make_policy
    from stt_env import nav2d_v0

    from .evaluation import run_episode
    from .plotting import _draw, _legend_outside, _limits, scene_legend_handles  # noqa: PLC2701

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
    fig = Figure(figsize=(5.2 * len(methods), 3.3), dpi=100)
    FigureCanvasAgg(fig)
    limits = np.stack([_limits(r) for r in results.values()])   # one frame for every panel
    limits = np.stack([limits[:, 0].min(axis=0), limits[:, 1].max(axis=0)])
    for i, m in enumerate(methods):
        ax = fig.add_subplot(1, len(methods), i + 1)
        res = results[m]
        _draw(ax, res, res.positions.shape[0] - 1, limits)
        first = [c for c in out[m]["crossing_times"] if c is not None]
        order = ("nobody passes" if not first else
                 "s = 0.1 passes first" if out[m]["crossing_times"][0] is not None
                 and (out[m]["crossing_times"][1] is None
                      or out[m]["crossing_times"][0] <= out[m]["crossing_times"][1])
                 else "s = 0.9 passes first")
        ax.set_title(f"{m}: {order}; {'success' if out[m]['success'] else 'no success'}", fontsize=9)
    fig.suptitle("narrow passage, social indices 0.1 / 0.9: paths to the end of the episode", fontsize=10)
    fig.tight_layout()
    _legend_outside(fig, scene_legend_handles(results[methods[-1]]))
    out_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_dir / "narrow_passage.png", bbox_inches="tight")
    return out


AXIS_KEYWORDS = ("scenario", "n_agents", "n_obstacles", "dynamics", "disturbance")


def plan_from_args(args) -> Plan:
    """The plan of ``stt-env compare``, every argument checked before any episode
    runs (``ValueError`` naming the argument and what it accepts): the full or
    ``--quick`` plan of ``--scenario`` (default random_swap), narrowed by
    ``--methods``, ``--dims``, ``--ns``, ``--obstacles``, ``--conditions``,
    re-seeded by ``--seeds N`` / ``--seed-base S`` (seeds S … S+N−1), with
    ``--set`` keywords for every env."""
    from stt_env import scenarios

    scenario = scenarios.check_name(getattr(args, "scenario", None) or DEFAULT_SCENARIO)
    tightness = getattr(args, "tightness", None)
    if tightness is not None:
        plan = Plan.tightness_study(args.quick)
        if tightness:
            bad = [k for k in tightness if not (np.isfinite(k) and k > 0)]
            if bad:
                raise ValueError(f"--tightness {bad}: every k must be a finite number > 0")
            plan = replace(plan, tightness=tuple(sorted(set(float(k) for k in tightness))))
    else:
        plan = Plan.quick() if args.quick else Plan.full()
    valid_dims = scenarios.dims(scenario)
    if scenario != DEFAULT_SCENARIO:
        axes = scenario_axes(scenario, valid_dims[0])
        plan = replace(plan, scenario=scenario, ns=(axes["default_n"],),
                       obstacles=(axes["default_obstacles"],),
                       dims=valid_dims[:1] if args.quick else valid_dims)
    for key in ("methods", "dims", "ns", "obstacles", "conditions"):
        value = getattr(args, key, None)
        if value:
            plan = replace(plan, **{key: tuple(value)})
    bad = [d for d in plan.dims if d not in valid_dims]
    if bad:
        raise ValueError(f"--dims {bad}: scenario {scenario!r} exists in {list(valid_dims)} only")
    for d in plan.dims:
        axes = scenario_axes(scenario, d)
        for key, flag, word in (("n", "--ns", "agents"), ("obstacles", "--obstacles", "obstacles")):
            fixed, chosen = axes[key], getattr(plan, "ns" if key == "n" else key)
            if fixed is not None and set(chosen) != {fixed}:
                raise ValueError(f"{flag} {list(chosen)}: scenario {scenario!r} has a fixed number of "
                                 f"{word} ({fixed}) in {d}D")
    bad = [c for c in plan.conditions if c not in CONDITIONS]
    if bad:
        raise ValueError(f"--conditions: unknown condition(s) {bad}; valid: {list(CONDITIONS)}")
    valid = method_names()
    bad = [m for m in plan.methods if m not in valid]
    if bad:
        raise ValueError(f"--methods: unknown method(s) {bad}; valid: {valid}")
    for m in plan.methods:
        policy_spec(m)
    for name, values, low in (("--ns", plan.ns, 1), ("--obstacles", plan.obstacles, 0)):
        if any(v < low for v in values):
            raise ValueError(f"{name} {list(values)}: every value must be an integer >= {low}")
    base = getattr(args, "seed_base", None)
    count = args.seeds if args.seeds is not None else (len(plan.seeds) if base is not None else None)
    if count is not None:
        if count < 1 or (base is not None and base < 0):
            raise ValueError(f"--seeds {count} / --seed-base {base}: need at least 1 seed and a base >= 0")
        start = SEED_BASE if base is None else int(base)
        plan = replace(plan, seeds=tuple(range(start, start + count)))
    settings = dict(getattr(args, "settings", None) or {})
    axis = sorted(set(settings) & set(AXIS_KEYWORDS))
    if axis:
        raise ValueError(f"--set {axis}: these are axes of the comparison; use --scenario, --ns, "
                         f"--obstacles or --conditions")
    if plan.tightness and ("t_c" in settings or "tightness" in settings):
        raise ValueError("--tightness sets t_c = k t_opt(A) for every cell; drop --set t_c / tightness")
    plan = replace(plan, settings=json.dumps(settings, sort_keys=True))
    for d in plan.dims:  # every env keyword checked now, not when its first job starts
        _make_env(Job(plan.methods[0], d, plan.ns[0], plan.conditions[0], plan.seeds[0],
                      plan.scenario, plan.obstacles[0], plan.settings))
    return plan


def deadlock_figure(path: str | Path, seed: int = 6000, n: int = 10, dim: int = 2) -> dict:
    """Each baseline literal (top row) and with its deadlock resolution
    (bottom row) at the end of one random_swap episode (where the literal
    methods stall). Returns each panel's strict success."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .plotting import _draw, _legend_outside, _limits, scene_legend_handles  # noqa: PLC2701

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
    _legend_outside(fig, scene_legend_handles(res))
    fig.savefig(path, bbox_inches="tight")
    return out


def compare_main(args, plan: Plan | None = None) -> int:
    """``stt-env compare``: run the plan (``plan`` or :func:`plan_from_args`; resuming
    ``OUT/episodes.jsonl``) and write the report, or with ``--replot FILE`` only
    redraw the plots of a JSON."""
    if getattr(args, "replot", None):
        for path in replot(args.replot, args.out):
            print(f"wrote {path}")
        return 0
    plan = plan_from_args(args) if plan is None else plan
    out = Path(args.out or DEFAULT_OUT)
    jobs = plan.jobs()
    print(f"{len(jobs)} episodes: {plan.scenario}, methods {list(plan.methods)}, dims {list(plan.dims)}, "
          f"n {list(plan.ns)}, obstacles {list(plan.obstacles)}, conditions {list(plan.conditions)}, "
          + (f"tightness {list(plan.tightness)}, " if plan.tightness else "") +
          f"seeds {plan.seeds[0]}-{plan.seeds[-1]}; executor {args.executor}; code {code_version()}")
    skipped = plan.skipped()
    if skipped:
        print("not run here: " + ", ".join(f"{m} in {d}D" for m, d in skipped)
              + " (ppo needs its inference dependencies and a shipped checkpoint of the world)")
    notice = compile_notice(tuple(policy_spec(m)[0] for m in plan.methods))
    if notice:
        print(f"stt-env: {notice}", flush=True)
    t0 = time.perf_counter()
    records = run_plan(plan, args.executor, args.workers, args.address,
                       progress=not args.no_progress, cache=out / "episodes.jsonl")
    narrow = None
    if plan.tightness:
        path = write_tightness_report(records, plan, out, time.perf_counter() - t0)
        print(f"wrote {path}")
        return 0
    if not args.quick and not getattr(args, "no_narrow", False) and plan.scenario == DEFAULT_SCENARIO:
        narrow = narrow_passage_study(out)
    wall = time.perf_counter() - t0
    path = write_report(records, plan, out, wall, narrow)
    for r in aggregate(records):
        ms = "–" if r["act_ms_mean"] is None else f"{r['act_ms_mean']:.3f}"
        print(f"{r['method']:>14} {r['dim']}D n={r['n']:<3} obstacles={r['obstacles']:<3} "
              f"{r['condition']:<16} success {_fmt_pct(r['success_rate']):>5}  "
              f"collision-free {_fmt_pct(r['collision_free_rate']):>5}  {ms} ms/step")
    print(f"wrote {path}")
    return 0
