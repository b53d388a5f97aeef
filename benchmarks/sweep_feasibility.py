"""Which episodes of a comparison sweep did `policies.stt.feasibility` accept, and did
STT hold on them?

    python benchmarks/sweep_feasibility.py DIR/episodes.jsonl [--out DIR]

Rebuilds the task of every STT record of an `stt-env compare` run (same scenario,
cell, condition and seed), asks the feasibility check, and prints per cell: episodes,
accepted, accepted and held (strict success with the tube certificate), refused and
refused but held, and writes sweep_feasibility.md into --out (default out/benchmarks).
"""
from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies.stt import feasibility  # noqa: E402
from stt_apps.compare import Job, _make_env  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("episodes", help="episodes.jsonl of an stt-env compare run")
    p.add_argument("--out", default="out/benchmarks", help="directory for sweep_feasibility.md (default out/benchmarks; --out docs/benchmarks rewrites the shipped table)")
    args = p.parse_args(argv)
    cells = collections.defaultdict(lambda: [0, 0, 0, 0, 0])
    for line in Path(args.episodes).read_text().splitlines():
        rec = json.loads(line)
        if rec["method"] != "stt":
            continue
        job = Job("stt", rec["dim"], rec["n"], rec["condition"], rec["seed"],
                  scenario=rec["scenario"], obstacles=rec["obstacles"], settings=rec["settings"])
        env = _make_env(job)
        env.reset(seed=rec["seed"])
        accepted = feasibility([env.unwrapped.task_spec(a) for a in env.possible_agents]).feasible
        held = bool(rec["success"]) and bool(rec["certificate"])
        row = cells[(rec["dim"], rec["n"], rec["obstacles"], rec["condition"])]
        row[0] += 1
        row[1] += accepted
        row[2] += accepted and held
        row[3] += not accepted
        row[4] += (not accepted) and held
    header = ("| dim | n | obstacles | condition | episodes | accepted | accepted, held | "
              "refused | refused, held |\n|---:|---:|---:|---|---:|---:|---:|---:|---:|\n")
    lines = [f"| {d} | {n} | {o} | {c} | " + " | ".join(str(v) for v in row) + " |"
             for (d, n, o, c), row in sorted(cells.items())]
    table = header + "\n".join(lines) + "\n"
    accepted = sum(r[1] for r in cells.values())
    failed = sum(r[1] - r[2] for r in cells.values())
    summary = (f"Accepted {accepted} of {sum(r[0] for r in cells.values())} episodes; "
               f"{failed} accepted ones failed (strict success or the tube certificate).")
    print(table + "\n" + summary)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "sweep_feasibility.md").write_text(
            "# What the STT feasibility check accepted in this sweep\n\n"
            f"`python benchmarks/sweep_feasibility.py {args.episodes} --out {args.out}`: every STT "
            "episode's task rebuilt and checked; *held* = strict TRAS success with the tube "
            "certificate.\n\n" + table + "\n" + summary + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
