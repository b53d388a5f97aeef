"""Compare policies on the same seeds with the TRAS monitor (side by side).

    python -m train.eval_ppo --policies nominal,stt,ppo --seeds 1000-1019 --out docs/ppo

Prints a markdown table (success rate, collision-free rate, mean arrival time
vs t_c, agents reached by t_c, policy time per step) and writes
``eval_<scenario>.json``, ``eval_<scenario>.png`` (per-seed outcomes) and a
snapshot figure of one seed per policy. ``--policy-kw ppo:path=...`` passes
keywords to a policy's constructor; ``--policies ppo,new=ppo --policy-kw new:path=...``
compares two checkpoints under their own labels.

The give-way columns correlate each agent's social index with its path excess
(path length until arrival / straight start-target distance - 1) over all
agents of all seeds (:func:`path_excess`) and with its arrival time, and count
how often the more egoistic agent of a pair arrives first, with a sign test
(:func:`arrival_order`; in a two-robot bottleneck: who went through first; a
second column counts an agent that never arrived as arriving last; a third
orders the agents by when they got past halfway, :func:`halfway_times`, so a
robot that yields a channel and later stops short of its target still counts).
``--scenario narrow_passage`` (a fixed pair) takes no ``--n-agents``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from train.common import _kv, _parse_seeds, giveway_stats, path_excess, scenario_kwargs, task_label  # noqa: F401
from stt_apps.jsonio import dumps as strict_dumps


def halfway_times(times: np.ndarray, positions: np.ndarray, start: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per agent: the first time it is nearer its target than its start (it has
    crossed the plane halfway between them), ``inf`` if never. In a two-robot
    channel this is who went through first, whether or not the robot then
    enters its target ball: the order of passage, not of arrival."""
    past = (np.linalg.norm(positions - target[None], axis=-1)
            < np.linalg.norm(positions - start[None], axis=-1))  # (T+1, n)
    first = np.argmax(past, axis=0)
    return np.where(past.any(axis=0), np.asarray(times, float)[first], np.inf)


def _split_label(entry: str) -> tuple[str, str]:
    """``"label=policy"`` or ``"policy"`` -> (label, registered policy name)."""
    label, _, name = entry.partition("=")
    return (label, name) if name else (label, label)


def evaluate_policy(name: str, env_fn, seeds: list[int], label: str | None = None, **policy_kw) -> dict:
    from policies import make_policy
    from stt_apps.evaluation import run_episode
    from stt_apps.metrics import episode_metrics

    env = env_fn()
    pol = make_policy(name, env, **policy_kw)
    label = label or name
    per_seed, act_ms, first_ms, soc_all, exc_all = [], [], [], [], []
    for s in seeds:
        res = run_episode(env, pol, seed=int(s), policy_name=label)
        task = env.unwrapped.task                     # drawn at this episode's reset
        m = episode_metrics(res, task.target, task.target_radius)
        summ = res.summary
        reach = np.asarray(summ["reach_time"], float)
        t_c = np.asarray(summ["t_c"], float)
        soc, exc = path_excess(res)
        snap = res.snapshot0
        halfway = halfway_times(res.times, res.positions, np.asarray(snap["start"], float),
                                np.asarray(snap["target"], float))
        soc_all.append(soc)
        exc_all.append(exc)
        per_seed.append({
            "seed": int(s), "success": m["success"], "collision_free": m["collision_free"],
            "reached_by_tc": m["reached_by_tc"], "arrived": m["arrived"],
            "reach_time_mean": m["reach_time_mean"],
            "t_c_mean": float(t_c.mean()),
            "min_clearance_agents": m["min_clearance_agents"],
            "n_contact_pairs": int(summ["n_contact_pairs"]),
            "social": soc.tolist(), "path_excess": exc.tolist(), "reach_time": reach.tolist(),
            "halfway_time": halfway.tolist(),
        })
        act_ms.append(m["act_ms_mean"])
        first_ms.append(m["first_act_ms"])
    arr = [r for r in per_seed if r["reach_time_mean"] is not None]
    return {
        "policy": label, "policy_name": name, "policy_kw": {k: str(v) for k, v in policy_kw.items()},
        "n": len(seeds), "seeds": [int(s) for s in seeds],
        "success_rate": float(np.mean([r["success"] for r in per_seed])),
        "collision_free_rate": float(np.mean([r["collision_free"] for r in per_seed])),
        "agents_reached_by_tc": float(np.mean([r["reached_by_tc"] for r in per_seed])),
        "agents_arrived": float(np.mean([r["arrived"] for r in per_seed])),
        "reach_time_mean": float(np.mean([r["reach_time_mean"] for r in arr])) if arr else None,
        "t_c_mean": float(np.mean([r["t_c_mean"] for r in per_seed])),
        "min_clearance_agents_median": float(np.median([r["min_clearance_agents"] for r in per_seed])),
        "act_ms_mean": float(np.mean(act_ms)),           # first call of each episode excluded
        "first_act_ms_mean": float(np.mean(first_ms)),   # ... and reported apart
        **giveway_stats(np.concatenate(soc_all), np.concatenate(exc_all)),
        "giveway_time_corr": _time_corr(per_seed),
        **_order_stats(per_seed),
        "per_seed": per_seed,
    }


def arrival_order(social: np.ndarray, reach: np.ndarray, unarrived_last: bool = False) -> tuple[float, int]:
    """Give-way in order, for one episode: over the pairs of agents that both
    arrived and have different social indices, how many arrived egoist first
    (the lower s strictly earlier; a tie in time counts one half). Returns
    (concordant count, number of pairs). In a two-robot bottleneck this is
    "the more egoistic robot went through first". With ``unarrived_last``
    an agent that never arrived counts as arriving after every agent that did,
    so a pair in which only one got through counts too (in a channel the one
    that yields may not make it before the horizon); pairs where neither
    arrived still do not."""
    social, reach = np.asarray(social, float), np.asarray(reach, float)
    arrived = np.isfinite(reach)
    keep = np.ones_like(arrived) if unarrived_last else arrived
    s, t, ok = social[keep], np.where(arrived, reach, np.inf)[keep], arrived[keep]
    ds = s[:, None] - s[None, :]
    with np.errstate(invalid="ignore"):
        dt = t[:, None] - t[None, :]  # inf - inf: neither arrived, not a pair
    upper = np.triu(np.ones_like(ds, dtype=bool), 1) & (ds != 0) & (ok[:, None] | ok[None, :])
    score = np.where(np.sign(ds) == np.sign(dt), 1.0, np.where(dt == 0, 0.5, 0.0))
    return float(score[upper].sum()), int(upper.sum())


def sign_test_p(k: float, n: int) -> float:
    """Two-sided exact binomial p-value of k successes in n fair trials (k
    rounded down; ties in arrival order make k a half-integer)."""
    from math import comb

    if n == 0:
        return float("nan")
    k = int(np.floor(k))
    tail = sum(comb(n, i) for i in range(max(k, n - k), n + 1)) / 2 ** n
    return float(min(1.0, 2 * tail))


# order columns: (result key, per-seed times it orders by, unarrived agents count last)
ORDER_COLUMNS = (("egoist_first", "reach_time", False),
                 ("egoist_first_any", "reach_time", True),
                 ("egoist_first_halfway", "halfway_time", True))


def _order_cell(r: dict, key: str) -> str:
    return f"{r[key]:.2f} ({r[f'{key}_pairs']}, p = {r[f'{key}_p']:.2g})"


def _order_stats(per_seed: list[dict]) -> dict:
    out = {}
    for key, times, unarrived_last in ORDER_COLUMNS:
        k = n = 0
        for p in per_seed:
            dk, dn = arrival_order(p["social"], p[times], unarrived_last)
            k, n = k + dk, n + dn
        out.update({key: k / n if n else float("nan"), f"{key}_pairs": n, f"{key}_p": sign_test_p(k, n)})
    return out


def _time_corr(per_seed: list[dict]) -> float:
    """Give-way in time: Pearson r of s against the arrival time (monitor's
    reach_time) over the agents that arrived -- positive when altruists yield by
    waiting rather than by a detour."""
    soc = np.concatenate([p["social"] for p in per_seed])
    reach = np.concatenate([p["reach_time"] for p in per_seed])
    ok = np.isfinite(reach)
    return float(np.corrcoef(soc[ok], reach[ok])[0, 1]) if ok.sum() > 2 else float("nan")


def table(rows: list[dict]) -> str:
    head = ("| policy | success | collision-free | agents reached by t_c | mean arrival time (arrived agents) "
            "| mean t_c | median min agent clearance | give-way corr(s, path excess) | path excess s<0.5 / s≥0.5 "
            "| corr(s, arrival time) | egoist arrives first (pairs, p) "
            "| egoist first, unarrived last (pairs, p) | egoist past halfway first (pairs, p) | act ms/step "
            "(first call) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        rt = f"{r['reach_time_mean']:.2f} s" if r["reach_time_mean"] is not None else "–"
        lines.append(f"| {r['policy']} | {r['success_rate']:.2f} | {r['collision_free_rate']:.2f} | "
                     f"{r['agents_reached_by_tc']:.2f} | {rt} ({r['agents_arrived']:.0%} arrived) | "
                     f"{r['t_c_mean']:.2f} s | {r['min_clearance_agents_median']:.3f} m | "
                     f"{r['giveway_corr']:+.2f} | {r['path_excess_s_lt_0.5']:.3f} / {r['path_excess_s_ge_0.5']:.3f} | "
                     f"{r['giveway_time_corr']:+.2f} | "
                     + " | ".join(_order_cell(r, key) for key, _, _ in ORDER_COLUMNS)
                     + f" | {r['act_ms_mean']:.2f} ({r['first_act_ms_mean']:.1f}) |")
    return "\n".join(lines)


def _figure(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    names = [r["policy"] for r in rows]
    x = np.arange(len(rows))
    w = 0.27
    for i, (key, lab) in enumerate((("success_rate", "success"), ("collision_free_rate", "collision-free"),
                                    ("agents_reached_by_tc", "agents reached by t_c"))):
        axes[0].bar(x + (i - 1) * w, [r[key] for r in rows], w, label=lab)
    axes[0].set(xticks=x, xticklabels=names, ylim=(0, 1.05), ylabel="rate", title="rates over seeds")
    axes[0].legend(fontsize=8)
    for r in rows:
        diff = [p["reach_time_mean"] - p["t_c_mean"] for p in r["per_seed"] if p["reach_time_mean"] is not None]
        clear = [p["min_clearance_agents"] for p in r["per_seed"]]
        axes[1].scatter(diff if len(diff) == len(clear) else [np.nan] * len(clear), clear, s=14, label=r["policy"])
    axes[1].axhline(0, color="k", lw=0.8)
    axes[1].axvline(0, color="k", lw=0.8, ls=":")
    axes[1].set(xlabel="mean arrival time − t_c per seed [s]", ylabel="min agent clearance [m]",
                title="per seed")
    axes[1].legend(fontsize=8)
    for r in rows:
        soc = np.concatenate([p["social"] for p in r["per_seed"]])
        exc = np.concatenate([p["path_excess"] for p in r["per_seed"]])
        axes[2].scatter(soc, exc, s=10, alpha=0.7, label=f"{r['policy']} (r = {r['giveway_corr']:+.2f})")
    axes[2].set(xlabel="social index s (1 = altruistic)", ylabel="path excess (path / straight − 1)",
                title="give-way: detour against social index")
    axes[2].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(prog="eval_ppo", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="random_swap")
    p.add_argument("--n-agents", type=int, default=None,
                   help="agents, for scenarios that take n_agents (default 5)")
    p.add_argument("--dim", type=int, default=2, choices=(2, 3))
    p.add_argument("--policies", default="nominal,stt,ppo",
                   help="comma list of policy names or LABEL=NAME (e.g. ppo_new=ppo with --policy-kw ppo_new:path=...)")
    p.add_argument("--seeds", default="1000-1019")
    p.add_argument("--policy-kw", action="append", default=[], metavar="LABEL:KEY=VALUE")
    p.add_argument("--env-kw", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="directory for the JSON and figures")
    p.add_argument("--snapshot-seed", type=int, default=None, help="seed of the snapshot figures (default first)")
    args = p.parse_args(argv)
    from stt_env import nav2d_v0, nav3d_v0

    module = nav2d_v0 if args.dim == 2 else nav3d_v0
    env_kw = {**scenario_kwargs(args.scenario, args.n_agents), **_kv(args.env_kw)}
    n_agents = env_kw.get("n_agents")
    seeds = _parse_seeds(args.seeds)
    pkw: dict[str, dict] = {}
    for item in args.policy_kw:
        pol, _, kv = item.partition(":")
        pkw.setdefault(pol, {}).update(_kv([kv]))
    entries = [_split_label(e) for e in args.policies.split(",") if e]
    rows = [evaluate_policy(name, lambda: module.parallel_env(**env_kw), seeds, label=label, **pkw.get(label, {}))
            for label, name in entries]
    title = f"{args.scenario} {args.dim}D" + (f" n={n_agents}" if n_agents is not None else "") + \
        f", seeds {args.seeds}"
    print(title)
    print(table(rows))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        stem = "eval_" + task_label(args.scenario, args.dim, n_agents)
        (out / f"{stem}.json").write_text(strict_dumps({"env_kwargs": env_kw, "results": rows}, indent=2))
        _figure(rows, out / f"{stem}.png", title)
        from policies import make_policy
        from stt_apps.evaluation import run_episode
        from stt_apps.plotting import snapshot_figure

        seed = seeds[0] if args.snapshot_seed is None else args.snapshot_seed
        for label, name in entries:
            env = module.parallel_env(**env_kw)
            res = run_episode(env, make_policy(name, env, **pkw.get(label, {})), seed=seed, policy_name=label)
            snapshot_figure(res, out / f"snapshot_{label}_seed{seed}.png")
    return rows


if __name__ == "__main__":
    main()
