"""The results table of the PPO checkpoints on held-out seeds, with and without
orbiting obstacles, with the targets beside it.

    python -m train.ppo_results --seeds 2000-2024 --obstacles 0,4,8 --out docs/ppo/results

Runs ``make_policy("ppo", env)`` (the shipped checkpoint of each world, or
``--path-2d`` / ``--path-3d``) on ``random_swap`` with the env's default
arguments plus ``n_obstacles`` orbiting obstacles, for each world, n, obstacle
count and condition (the comparison's conditions,
:data:`stt_apps.compare.CONDITIONS`), and records each episode as ``stt-env
compare`` does (:mod:`stt_apps.metrics`); ``OUT/episodes.jsonl`` caches
finished episodes (keyed by checkpoint and by `stt_apps.compare.code_version`: records of other
code or another shipped checkpoint are dropped and run again), so an interrupted run resumes. A checkpoint that cannot see
obstacles is refused where there are some; ``--allow-unseen-obstacles`` runs
it anyway (to measure what it does there). The seeds must be held out:
training validated on 500-515 and drew its episodes from seeds 0-7's streams.
Prints a Markdown table and writes it to ``OUT/results.md``.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from train.common import _parse_seeds
from stt_apps.jsonio import dumps as strict_dumps

#: targets (strict TRAS success, collision-free), nominal dynamics, no obstacles: {(dim, n): (success, cf)}
TARGETS = {(2, 5): (0.90, 0.95), (2, 10): (0.75, 0.90), (2, 20): (0.50, 0.80), (3, 5): (0.80, None),
           (3, 10): (0.60, None)}


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def run_job(dim: int, n: int, obstacles: int, condition: str, seed: int, path: str | None,
            allow_unseen: bool) -> dict:
    """One deterministic episode: the comparison's per-episode quantities, or the
    refusal (``refused``: the error's text) of a checkpoint blind to obstacles."""
    from policies import make_policy
    from stt_apps.compare import CONDITIONS, code_version
    from stt_apps.evaluation import run_episode
    from stt_apps.metrics import episode_metrics
    from stt_env import nav2d_v0, nav3d_v0

    mod = nav2d_v0 if dim == 2 else nav3d_v0
    env = mod.parallel_env(scenario="random_swap", n_agents=n, n_obstacles=obstacles, **CONDITIONS[condition])
    job = {"dim": dim, "n": n, "obstacles": obstacles, "condition": condition, "seed": seed,
           "checkpoint": path or "shipped", "allow_unseen_obstacles": bool(allow_unseen),
           "code_version": code_version()}
    kwargs = {"path": path} if path else {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            policy = make_policy("ppo", env, allow_unseen_obstacles=allow_unseen, **kwargs)
    except ValueError as err:
        if "cannot see obstacles" not in str(err):
            raise
        return {**job, "refused": str(err)}
    res = run_episode(env, policy, seed=seed, policy_name="ppo")
    task = env.unwrapped.task
    m = episode_metrics(res, task.target, task.target_radius)
    return {**job, **{k: m[k] for k in ("success", "collision_free", "all_reached_by_tc", "arrival_over_tc",
                                        "min_clearance_agents", "min_clearance_obstacles")}}


def aggregate(records: list[dict]) -> list[dict]:
    """One row per (dim, n, obstacles, condition): rates, or ``refused``."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["dim"], r["n"], r["obstacles"], r["condition"]), []).append(r)
    rows = []
    for (dim, n, obstacles, cond), rs in groups.items():
        row = {"dim": dim, "n": n, "obstacles": obstacles, "condition": cond, "runs": len(rs)}
        if any("refused" in r for r in rs):
            row["refused"] = True
        else:
            row.update(success_rate=float(np.mean([r["success"] for r in rs])),
                       collision_free_rate=float(np.mean([r["collision_free"] for r in rs])),
                       reached_by_tc_rate=float(np.mean([r["all_reached_by_tc"] for r in rs])))
        rows.append(row)
    return rows


def table(rows: list[dict], conditions: tuple[str, ...] | None = None) -> str:
    """Markdown: one line per (world, n, obstacles), a success / collision-free cell
    per condition (in the order of ``conditions``, default: as they come)."""
    conds = list(conditions or dict.fromkeys(r["condition"] for r in rows))
    cells = {(r["dim"], r["n"], r["obstacles"], r["condition"]): r for r in rows}
    head = ["world", "n", "obstacles", "target, no obstacles (success / collision-free)"] + \
        [f"{c}: success / collision-free" for c in conds]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for dim, n, obstacles in dict.fromkeys((r["dim"], r["n"], r["obstacles"]) for r in rows):
        tgt = TARGETS.get((dim, n)) if obstacles == 0 else None
        out = [f"{dim}D", str(n), str(obstacles),
               f"≥ {_pct(tgt[0])} / {'≥ ' + _pct(tgt[1]) if tgt[1] else '–'}" if tgt else "–"]
        for c in conds:
            r = cells.get((dim, n, obstacles, c))
            out.append("" if r is None else "refused" if r.get("refused")
                       else f"{_pct(r['success_rate'])} / {_pct(r['collision_free_rate'])}")
        lines.append("| " + " | ".join(out) + " |")
    return "\n".join(lines)


def _key(rec: dict) -> tuple:
    return tuple(rec[k] for k in ("dim", "n", "obstacles", "condition", "seed", "checkpoint",
                                  "allow_unseen_obstacles"))


def load_cache(cache: Path) -> tuple[dict, int]:
    """The cached records of ``cache`` that today's code (``code_version``: the env,
    the policies and their shipped checkpoints) would repeat, by job, and how many
    others it held; the file is rewritten without those, so it never mixes versions."""
    from stt_apps.compare import code_version

    if not cache.exists():
        return {}, 0
    version = code_version()
    records = [json.loads(line) for line in cache.read_text().splitlines() if line.strip()]
    keep = [r for r in records if r.get("code_version") == version]
    if len(keep) < len(records):
        cache.write_text("".join(strict_dumps(r) + "\n" for r in keep))
    return {_key(r): r for r in keep}, len(records) - len(keep)


def main(argv: list[str] | None = None) -> list[dict]:
    from stt_apps.compare import CONDITIONS

    p = argparse.ArgumentParser(prog="ppo_results", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="2000-2024", help="held-out seeds")
    p.add_argument("--dims", default="2,3")
    p.add_argument("--ns", default="5,10,20")
    p.add_argument("--obstacles", default="0,4,8", help="orbiting obstacles (random_swap n_obstacles)")
    p.add_argument("--conditions", default="nominal,disturbance,unknown_dynamics",
                   help=f"comma list of {', '.join(CONDITIONS)}")
    p.add_argument("--path-2d", default=None, help="checkpoint for 2D (default: the shipped one)")
    p.add_argument("--path-3d", default=None, help="checkpoint for 3D (default: the shipped one)")
    p.add_argument("--allow-unseen-obstacles", action="store_true",
                   help="run checkpoints that cannot see obstacles where there are some")
    p.add_argument("--out", default="out/ppo_results")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    conds = tuple(c for c in args.conditions.split(",") if c)
    unknown = set(conds) - set(CONDITIONS)
    if unknown:
        raise ValueError(f"unknown conditions {sorted(unknown)}; valid: {', '.join(CONDITIONS)}")
    paths = {2: args.path_2d, 3: args.path_3d}
    jobs = [(d, n, m, c, s) for d in (int(x) for x in args.dims.split(","))
            for n in (int(x) for x in args.ns.split(",")) for m in (int(x) for x in args.obstacles.split(","))
            for c in conds for s in _parse_seeds(args.seeds)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "episodes.jsonl"
    done, stale = load_cache(cache)
    if stale:
        print(f"{stale} cached episodes in {cache} ran other code (or another shipped "
              "checkpoint): dropped, run again", flush=True)
    records = []
    with open(cache, "a") as sink:
        for i, job in enumerate(jobs):
            rec = done.get((*job, paths[job[0]] or "shipped", args.allow_unseen_obstacles))
            if rec is None:
                rec = run_job(*job, paths[job[0]], args.allow_unseen_obstacles)
                sink.write(strict_dumps(rec) + "\n")
                sink.flush()
            records.append(rec)
            if not args.no_progress and (i + 1) % 25 == 0:
                print(f"{i + 1}/{len(jobs)} episodes", flush=True)
    rows = aggregate(records)
    text = table(rows, conds)
    print(text)
    command = " ".join(["python -m train.ppo_results", *(argv if argv is not None else __import__("sys").argv[1:])])
    (out / "results.md").write_text(f"`{command}`\n\n{text}\n")
    return rows


if __name__ == "__main__":
    main()
