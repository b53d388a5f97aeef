"""Mutation testing of stt-env, on demand (not in CI); see docs/testing.md.

    python tools/mutation.py                # --planted --kernels: the curated lists
    python tools/mutation.py --planted      # the planted bugs (issues 19, 29), one at a time
    python tools/mutation.py --kernels      # curated mutants of the numba kernels
    python tools/mutation.py --mutmut       # mutmut 3 on the pure-Python core
    python tools/mutation.py --only NAME    # one curated mutant (repeatable)

Curated mutants are text patches (an exact ``old`` snippet, found exactly once,
replaced by ``new``). Each one is applied to a fresh copy of the package in a
temporary directory (file times kept, so numba's on-disk cache stays valid for the
files that are not mutated), and the mutant's fast tests run there; the mutant is
*killed* when pytest reports failing tests (exit code 1), *survived* when they pass.
Any other exit code (a collection or import error) is reported as an error, not as
a kill: a curated mutant must be caught by a test, not by a crash. The working tree
is never modified.

``--mutmut`` runs ``mutmut run --max-children 1`` with the ``[tool.mutmut]``
configuration of pyproject.toml (the modules and tests it uses are listed there),
then prints mutmut's counts and surviving mutants (``mutmut results``). Install it
with ``pip install -e .[mutation]``. A full run of the four modules took 11 minutes
on the loaded 2-core machine (docs/testing.md); adding scenarios, task and obstacles
more than doubles it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COPY = ("stt_env", "policies", "stt_apps", "train", "tools", "tests", "pyproject.toml")
FAST = ("-m", "not slow", "-x", "-q", "-p", "no:cacheprovider")

# the targeted tests first: with -x the run stops at the first failure
ENV_TESTS = ("tests/test_monitor.py", "tests/test_rewards.py", "tests/test_dynamics.py",
             "tests/test_env.py")
SENSING_TESTS = ("tests/test_spatial.py", "tests/test_rewards.py", "tests/test_env.py")
SPATIAL_TESTS = ("tests/test_spatial.py", "tests/test_env.py")


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    what: str


# The first round: seven realistic slips the fast suite once missed (the tube's
# step cap belongs to the STT controller's tests and is not in this list).
PLANTED = [
    Mutant("monitor-late-by-one-step", "stt_env/monitor.py",
           "(t >= self.t_c - 1e-9)", "(t >= self.t_c + self.dt - 1e-9)", ENV_TESTS,
           'checks "in target from t_c on" one step late'),
    Mutant("monitor-never-records-outside", "stt_env/monitor.py",
           "self.ever_outside_after_tc |= (~inside) & (t >= self.t_c - 1e-9)", "pass", ENV_TESTS,
           "never records an agent outside its target after t_c"),
    Mutant("order2-disturbance-without-h", "stt_env/env.py",
           "self.x2 += h * w[:, 1]", "self.x2 += w[:, 1]", ENV_TESTS,
           "order-2 disturbance added to the velocity without the step size"),
    Mutant("dynamics-same-seed-every-episode", "stt_env/env.py",
           "self.dynamics = Dynamics(n, d, order, self.dynamics_kind, rng=rng,",
           "self.dynamics = Dynamics(n, d, order, self.dynamics_kind,"
           " rng=np.random.default_rng(self._np_random_seed),", ENV_TESTS,
           "randomized dynamics drawn from the same seed in every episode"),
    Mutant("reach-paid-every-step", "stt_env/rewards.py",
           '"reach": weights["reach"] * first_entry', '"reach": weights["reach"] * inside', ENV_TESTS,
           "reach reward paid on every step inside the target"),
    Mutant("late-from-2-t_c", "stt_env/rewards.py",
           "late = (~inside) & (t >= t_c)", "late = (~inside) & (t >= 2 * t_c)",
           ENV_TESTS, "late penalty starting at 2 t_c instead of t_c"),
]

POLICY_LIFECYCLE_TESTS = ("tests/test_policy_lifecycle.py", "tests/test_rules.py")
ENV_LIFECYCLE_TESTS = ("tests/test_env_lifecycle.py", "tests/test_dynamics.py")
RULE_TESTS = ("tests/test_rules.py", "tests/test_policy_lifecycle.py")
RESUME_TESTS = ("tests/test_compare.py",)

# A second round: slips in a policy's lifecycle (reset in mid-episode,
# reuse over episodes), in the env's reset and action checks, in documented rules,
# in the certificate's report and in a sweep's resume. Each is caught by the fast
# suite (docs/testing.md lists the first failing test).
PLANTED_LIFECYCLE = [
    Mutant("stt-clock-from-zero-after-reset", "policies/stt/policy.py",
           "t0 = round(t0 / self.dt) * self.dt", "t0 = 0.0", POLICY_LIFECYCLE_TESTS,
           "an STT policy reset in mid-episode starts its clock at 0, not at the env's time"),
    Mutant("baseline-cache-outlives-episode", "policies/baselines/_common.py",
           "key = (self.episode, tuple(agents))", "key = tuple(agents)", POLICY_LIFECYCLE_TESTS,
           "the baselines' per-agent arrays (t_c, bounds) kept from the previous episode"),
    Mutant("baseline-rng-kept-across-episodes", "policies/baselines/_common.py",
           "self.rng = task_rng(self.tasks, salt=zlib.crc32(self.name.encode()))",
           "self.rng = getattr(self, 'rng', None) or task_rng(self.tasks, salt=zlib.crc32(self.name.encode()))",
           POLICY_LIFECYCLE_TESTS, "the deadlock perturbations continue the previous episode's stream"),
    Mutant("random-seeded-once", "policies/basic.py",
           "self.rng = (task_rng(self.tasks, salt=self.seed) if self.seed is not None",
           "self.rng = getattr(self, 'rng', None) or (task_rng(self.tasks, salt=self.seed) if self.seed is not None",
           POLICY_LIFECYCLE_TESTS, "the random policy's stream is seeded at the first episode only"),
    Mutant("baseline-dict-order-kept", "policies/baselines/_common.py",
           "if agents != self.agents:\n            rows", "if False:\n            rows", POLICY_LIFECYCLE_TESTS,
           "the baselines take the agents in the dict's order (perturbations by position)"),
    Mutant("baseline-nudge-by-position", "policies/baselines/_common.py",
           "[arrays[\"rows\"]]", "[:len(arrays[\"rows\"])]", POLICY_LIFECYCLE_TESTS,
           "a perturbation row goes to the agent's position in the batch, not to its name"),
    Mutant("policy-other-env-targets-unchecked", "policies/base.py",
           "off = np.abs(seen - target) > tol", "off = np.zeros(seen.shape, dtype=bool)",
           POLICY_LIFECYCLE_TESTS, "a policy reset with another env's observations does not compare the targets"),
    Mutant("env-state-before-reset", "stt_env/env.py",
           "        if not hasattr(self, \"pos\"):\n            raise RuntimeError(\"call reset() before state()\")\n",
           "", ENV_LIFECYCLE_TESTS, "env.state() before reset fails with an AttributeError"),
    Mutant("env-float-seed-truncated", "stt_env/env.py",
           "seed = check.integer(\"seed\", seed, 0)", "seed = int(seed)", ENV_LIFECYCLE_TESTS,
           "reset(seed=2.5) silently runs seed 2"),
    Mutant("env-string-action-parsed", "stt_env/env.py",
           "live = np.asarray([actions[a] for a in self.agents])",
           "live = np.asarray([actions[a] for a in self.agents], dtype=np.float64)", ENV_LIFECYCLE_TESTS,
           "an action \"0.5\" (a string) is parsed as the number 0.5"),
    Mutant("env-reset-options-ignored", "stt_env/env.py",
           "            if options:\n                warnings.warn(", "            if False:\n                warnings.warn(",
           ENV_LIFECYCLE_TESTS, "reset(options=...) ignores unknown keys silently"),
    Mutant("dynamics-scale-first-axis", "stt_env/env.py",
           "axis=0).max()) or 1.0", "axis=0)[0]) or 1.0", RULE_TESTS,
           "the randomized dynamics scale with the layout's x extent only"),
    Mutant("stt-list-valid-for-a-whole-skin", "policies/stt/kernels/grid.py",
           "half2 = (0.5 * skin) ** 2", "half2 = (2.0 * skin) ** 2", RULE_TESTS,
           "the STT neighbour list is kept until a centre moved 2 skins (misses neighbours)"),
    Mutant("orca-reciprocity-half", "policies/baselines/orca.py",
           "alpha_n = s_i / np.maximum(s_i + s_j, 1e-12)", "alpha_n = 0.5 + 0.0 * s_j",
           RULE_TESTS, "ORCA takes half of the avoidance whatever the social indices"),
    Mutant("wbvc-gamma-is-s", "policies/baselines/wbvc.py",
           "gam = 1.0 - views[\"social\"][:, 0]", "gam = views[\"social\"][:, 0]", RULE_TESTS,
           "WBVC's own egoism is s instead of 1 - s"),
    Mutant("certificate-body-margin-without-body", "stt_apps/evaluation.py",
           "body_margin = radii - err - body_radius[None, :]", "body_margin = radii - err",
           RULE_TESTS, "the certificate's body margin forgets the body radius"),
    Mutant("certificate-obstacle-gap-without-radius", "stt_apps/evaluation.py",
           "(dist - obstacle_radius[idx] - radii[k, rows])", "(dist - radii[k, rows])",
           RULE_TESTS, "the certificate's tube-obstacle gap forgets the obstacle's radius"),
    Mutant("resume-keeps-half-record", "stt_apps/compare.py",
           "f.truncate(len(data) - len(tail))", "f.truncate(len(data))", RESUME_TESTS,
           "a resumed sweep leaves the half-written last record in its cache"),
    Mutant("resume-without-newline", "stt_apps/compare.py",
           "        with open(path, \"ab\") as f:\n            f.write(b\"\\n\")\n", "",
           RESUME_TESTS, "a resumed sweep appends after a last record that has no newline"),
]

STT_TESTS = ("tests/test_stt_kernels.py", "tests/test_stt_tubes.py", "tests/test_stt_control.py",
             "tests/test_stt_feasibility.py", "tests/test_stt_policy.py")

# Mutants of the compiled kernels (mutmut does not mutate decorated functions, so
# nothing of them is in its score): stt_env's sensing and grid, and the STT
# controller's kernels (policies/stt/kernels/), plausible slips in each concern.
KERNELS = [
    Mutant("stt-own-share-ignores-social-index", "policies/stt/kernels/advance.py",
           "    allow = (1.0 - phi) * theta * gap\n", "    allow = theta * gap\n", STT_TESTS,
           "a tube takes the whole theta part of a pair's allowance, whatever its share"),
    Mutant("stt-obstacle-row-ignores-motion", "policies/stt/kernels/advance.py",
           "        b = h * (ux * vx + uy * vy + uz * vz) - pair_allowance(gap, theta, h, a_k)",
           "        b = -pair_allowance(gap, theta, h, a_k)", STT_TESTS,
           "the obstacle rows treat moving obstacles as standing still"),
    Mutant("stt-ball-grows-beyond-authority", "policies/stt/kernels/advance.py",
           "            radius *= 2.0\n", "            radius *= 3.0\n", STT_TESTS,
           "an obstacle row grows the filter's ball beyond the robot's whole authority"),
    Mutant("stt-braking-allowance-without-fraction", "policies/stt/kernels/advance.py",
           "reach = h * math.sqrt(2.0 * theta * brake * gap)",
           "reach = h * math.sqrt(2.0 * brake * gap)", STT_TESTS,
           "the braking-aware allowance uses the whole gap instead of its fraction"),
    Mutant("stt-goal-braking-off", "policies/stt/kernels/scalar.py",
           "    if along <= allow:\n        return dx, dy, dz, False",
           "    if True:\n        return dx, dy, dz, False", STT_TESTS,
           "no goal braking: a held-back tube overshoots its target"),
    Mutant("stt-feedforward-dropped", "policies/stt/kernels/control.py",
           "        r2[k, i] += lam * ff[k, i]", "        r2[k, i] += 0.0 * ff[k, i]", STT_TESTS,
           "stage 1 without the tube-velocity feed-forward"),
    Mutant("stt-brake-correction-unbounded", "policies/stt/kernels/control.py",
           "math.sqrt(2.0 * brake * distance) + slack, row_sq", "1e9, row_sq", STT_TESTS,
           "the order-2 correction is not capped to what the robot can brake"),
    Mutant("stt-correction-slack-dropped", "policies/stt/kernels/control.py",
           "math.sqrt(2.0 * brake * distance) + slack, row_sq", "math.sqrt(2.0 * brake * distance), row_sq",
           STT_TESTS, "the order-2 correction cannot cancel the position-layer disturbance"),
    Mutant("stt-stage1-error-sign", "policies/stt/kernels/control.py",
           "r2[k, i] = -gain * (y[k, i] - c[k, i])", "r2[k, i] = gain * (y[k, i] - c[k, i])", STT_TESTS,
           "stage 1 pushes away from the tube centre"),
    Mutant("stt-shares-sum-to-half", "policies/stt/kernels/scalar.py",
           "        return w_k / total\n", "        return w_k / total * 0.5\n", STT_TESTS,
           "the SIF pair shares sum to one half"),
    Mutant("sense-social-share-swapped", "stt_env/sensing.py",
           "discomfort[i] += social[i] / (social[i] + social[j])",
           "discomfort[i] += social[j] / (social[i] + social[j])", SENSING_TESTS,
           "the agent bears the neighbour's share of the discomfort (eq. SIF split reversed)"),
    Mutant("sense-clearance-never-updated", "stt_env/sensing.py",
           "if gap < clear_aa[i]:", "if gap > clear_aa[i]:", SENSING_TESTS,
           "agent-agent clearance stays +inf"),
    Mutant("sense-rel-pos-sign", "stt_env/sensing.py",
           "out[i, base + a] = p_other[a] - p[a]", "out[i, base + a] = p[a] - p_other[a]",
           SENSING_TESTS, "token rel_pos is self minus other"),
    Mutant("sense-rel-vel-dropped", "stt_env/sensing.py",
           "out[i, base + d + a] = v_other[a] - v[a]", "out[i, base + d + a] = v_other[a]",
           SENSING_TESTS, "token rel_vel is the other's absolute velocity"),
    Mutant("sense-target-offset-sign", "stt_env/sensing.py",
           "out[i, 2 * d + a] = target[i, a] - pos[i, a]",
           "out[i, 2 * d + a] = pos[i, a] - target[i, a]", SENSING_TESTS,
           "own target_offset is pos - target"),
    Mutant("sense-neighbour-beyond-range", "stt_env/sensing.py",
           "if slot < K and dist[s] <= sensing_range:", "if slot < K:", SENSING_TESTS,
           "neighbours found for contact/comfort beyond the sensing range are observed"),
    Mutant("sense-obstacle-centre-distance", "stt_env/sensing.py",
           "if surf[s] > sensing_range:", "if dist[s] > sensing_range:", SENSING_TESTS,
           "obstacles sensed by centre distance, not surface distance"),
    Mutant("sense-obstacle-gap-without-body", "stt_env/sensing.py",
           "obstacle_discomfort[i] += comfort - (surf[s] - rho[i])",
           "obstacle_discomfort[i] += comfort - surf[s]", SENSING_TESTS,
           "obstacle discomfort forgets the robot's body radius"),
    Mutant("sense-obstacles-unsorted", "stt_env/sensing.py",
           "sort_row(surf, index, lo, hi)  # by surface", "pass  # by surface", SENSING_TESTS,
           "obstacle tokens ordered by centre distance, not surface distance"),
    Mutant("grid-skips-upper-cell", "stt_env/spatial.py",
           "for a in range(max(c0 - 1, 0), min(c0 + 1, s0 - 1) + 1):",
           "for a in range(max(c0 - 1, 0), min(c0, s0 - 1) + 1):", SPATIAL_TESTS,
           "the grid search skips the next cell along axis 0"),
    Mutant("grid-radius-strict", "stt_env/spatial.py",
           "if acc <= r2:", "if acc < r2:", SPATIAL_TESTS,
           "pairs exactly at the radius are dropped"),
    Mutant("sort-ties-reversed", "stt_env/spatial.py",
           "(key[w] == kv and index[w] > iv)", "(key[w] == kv and index[w] < iv)", SPATIAL_TESTS,
           "equal distances ordered by decreasing index"),
    Mutant("sort-skips-first", "stt_env/spatial.py",
           "while w >= lo and", "while w > lo and", SPATIAL_TESTS,
           "the insertion sort never moves an entry before the row's first"),
]

# Curated mutants that no test can kill, with the reason (docs/testing.md lists them).
# (Mutants that make a kernel write out of bounds or allocate without bound are
# not listed: numba does not check bounds, so they corrupt memory or exhaust it
# instead of failing a test.)
EQUIVALENT: dict[str, str] = {}


def _copy_tree(dest: Path) -> None:
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns(".hypothesis", "mutants"))
        else:
            shutil.copy2(src, dest / name)


def run_mutant(m: Mutant) -> dict:
    """Apply ``m`` to a temporary copy, run its tests there, classify the outcome."""
    with tempfile.TemporaryDirectory(prefix=f"mutant-{m.name}-") as tmp:
        tmp = Path(tmp)
        _copy_tree(tmp)
        target = tmp / m.path
        text = target.read_text()
        count = text.count(m.old)
        if count != 1:
            return {"name": m.name, "status": "stale", "detail": f"patch matches {count} times"}
        target.write_text(text.replace(m.old, m.new))
        tests = [t for t in m.tests if (tmp / t).exists()]
        env = {**os.environ, "PYTHONPATH": str(tmp), "PYTHONDONTWRITEBYTECODE": "1"}
        start = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "pytest", *FAST, *tests], cwd=tmp, env=env,
                              capture_output=True, text=True)
        seconds = time.monotonic() - start
    lines = proc.stdout.strip().splitlines()
    failed = [ln.split(" ")[1] for ln in lines if ln.startswith("FAILED ")]
    status = {0: "survived", 1: "killed"}.get(proc.returncode, "error")
    if status == "survived" and m.name in EQUIVALENT:
        status = "equivalent"
    tally = next((ln for ln in reversed(lines) if " passed" in ln or " error" in ln), None)
    return {"name": m.name, "status": status, "seconds": round(seconds, 1),
            "detail": failed[0] if failed else (tally or proc.stderr[-300:])}


def run_curated(mutants: list[Mutant]) -> list[dict]:
    results = []
    for m in mutants:
        res = run_mutant(m)
        results.append(res)
        print(f"{res['status']:>10}  {m.name:<36} {res.get('seconds', '')!s:>6}s  {res['detail']}",
              flush=True)
    counts = {s: sum(r["status"] == s for r in results)
              for s in ("killed", "survived", "equivalent", "error", "stale")}
    scored = counts["killed"] + counts["survived"]
    score = 100.0 * counts["killed"] / scored if scored else 0.0
    print(f"score {counts['killed']}/{scored} = {score:.0f} % killed; {counts}")
    return results


def run_mutmut() -> int:
    if shutil.which("mutmut") is None:
        sys.exit("mutmut is not installed: pip install -e .[mutation]")
    rc = subprocess.call(["mutmut", "run", "--max-children", "1"], cwd=ROOT)
    subprocess.call(["mutmut", "export-cicd-stats"], cwd=ROOT)
    stats = ROOT / "mutants" / "mutmut-cicd-stats.json"
    if stats.exists():
        print(json.dumps(json.loads(stats.read_text()), indent=1))
    subprocess.call(["mutmut", "results"], cwd=ROOT)
    return rc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planted", action="store_true", help="the planted bugs (issues 19 and 29)")
    ap.add_argument("--kernels", action="store_true", help="curated mutants of the numba kernels")
    ap.add_argument("--mutmut", action="store_true", help="mutmut on the pure-Python core")
    ap.add_argument("--only", action="append", default=[], metavar="NAME",
                    help="run only this curated mutant (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the curated mutants and exit")
    args = ap.parse_args(argv)
    curated = PLANTED + PLANTED_LIFECYCLE + KERNELS
    if args.list:
        for m in curated:
            print(f"{m.name:<36} {m.path:<20} {m.what}")
        return 0
    if args.only:
        unknown = set(args.only) - {m.name for m in curated}
        if unknown:
            ap.error(f"unknown mutants {sorted(unknown)}; see --list")
        chosen = [m for m in curated if m.name in args.only]
    else:
        if not (args.planted or args.kernels or args.mutmut):
            args.planted = args.kernels = True
        chosen = ((PLANTED + PLANTED_LIFECYCLE) if args.planted else []) + (KERNELS if args.kernels else [])
    rc = 0
    if chosen:
        results = run_curated(chosen)
        rc |= any(r["status"] in ("survived", "error", "stale") for r in results)
    if args.mutmut:
        rc |= run_mutmut() != 0
    return int(rc)


if __name__ == "__main__":
    sys.exit(main())
