"""The results table of the shipped PPO checkpoints on held-out seeds, with the
issue-14 targets beside it.

    python -m train.ppo_results --seeds 2000-2024 --out docs/ppo/results

Runs ``make_policy("ppo", env)`` (the shipped checkpoint of each world) on
``random_swap`` with the env's default arguments, for each world, n and
condition, through the comparison harness (:func:`stt_apps.compare.run_plan`:
the same episode record as ``stt-env compare``; ``OUT/episodes.jsonl`` caches
finished episodes, so an interrupted run resumes). The seeds must be held out:
training validated on 500-509 and drew its episodes from seeds 0-7's streams.
Prints a Markdown table and writes it to ``OUT/results.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from train.common import _parse_seeds

#: issue 14's targets (strict TRAS success, collision-free), nominal dynamics: {(dim, n): (success, cf)}
TARGETS = {(2, 5): (0.90, 0.95), (2, 10): (0.75, 0.90), (2, 20): (0.50, 0.80), (3, 5): (0.80, None),
           (3, 10): (0.60, None)}


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.0f} %"


def table(rows: list[dict], conditions: tuple[str, ...] | None = None) -> str:
    """Markdown: one line per (world, n), a success / collision-free cell per condition
    (in the order of ``conditions``, default: as they come)."""
    conds = list(conditions or dict.fromkeys(r["condition"] for r in rows))
    cells = {(r["dim"], r["n"], r["condition"]): r for r in rows}
    head = ["world", "n", "target (success / collision-free)"] + [f"{c}: success / collision-free" for c in conds]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for dim, n in dict.fromkeys((r["dim"], r["n"]) for r in rows):
        tgt = TARGETS.get((dim, n))
        out = [f"{dim}D", str(n), f"≥ {_pct(tgt[0])} / {'≥ ' + _pct(tgt[1]) if tgt[1] else '–'}" if tgt else "–"]
        for c in conds:
            r = cells.get((dim, n, c))
            out.append(f"{_pct(r['success_rate'])} / {_pct(r['collision_free_rate'])}" if r else "")
        lines.append("| " + " | ".join(out) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    from stt_apps.compare import CONDITIONS, Plan, aggregate, run_plan

    p = argparse.ArgumentParser(prog="ppo_results", description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", default="2000-2024", help="held-out seeds")
    p.add_argument("--dims", default="2,3")
    p.add_argument("--ns", default="5,10,20")
    p.add_argument("--conditions", default="nominal,disturbance,unknown_dynamics",
                   help=f"comma list of {', '.join(CONDITIONS)}")
    p.add_argument("--out", default="out/ppo_results")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    conds = tuple(c for c in args.conditions.split(",") if c)
    unknown = set(conds) - set(CONDITIONS)
    if unknown:
        raise ValueError(f"unknown conditions {sorted(unknown)}; valid: {', '.join(CONDITIONS)}")
    plan = Plan(methods=("ppo",), dims=tuple(int(d) for d in args.dims.split(",")),
                ns=tuple(int(n) for n in args.ns.split(",")), conditions=conds,
                seeds=tuple(_parse_seeds(args.seeds)))
    out = Path(args.out)
    records = run_plan(plan, progress=not args.no_progress, cache=out / "episodes.jsonl")
    rows = aggregate(records)
    text = table(rows, conds)
    print(text)
    (out / "results.md").write_text(f"`python -m train.ppo_results --seeds {args.seeds} --dims {args.dims} "
                                    f"--ns {args.ns} --conditions {args.conditions}`\n\n{text}\n")
    return rows


if __name__ == "__main__":
    main()
