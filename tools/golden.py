"""Golden runs: what a refactor must leave bit-identical.

For a fixed list of (scenario, world, policy, seed, env keywords), the first
``STEPS`` env steps are recorded: every position, action and reward, and the
monitor's summary.  tests/test_golden.py compares the current code with the
record in tests/data/golden.json, hash for hash.

    python tools/golden.py            # compare; exit 1 and name the runs that differ
    python tools/golden.py --update   # rewrite the record

Rewrite the record only for an intended change of behaviour, and say so in the
commit: a refactor (docs/architecture.md) must pass against the old record.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "tests" / "data" / "golden.json"
STEPS = 120

_UNKNOWN = {"dynamics": "randomized", "disturbance": 0.3}
_BASELINES = ("nominal", "sbc", "ra_cbf", "wbvc", "orca", "ppo")
# (scenario, dim, policy, seed, env keywords)
RUNS = [
    *[("random_swap", dim, "stt", seed, {"n_agents": 5, **kw})
      for dim in (2, 3) for seed in (11, 12) for kw in ({}, _UNKNOWN)],
    *[("random_swap", dim, policy, 11, {"n_agents": 5})
      for dim in (2, 3) for policy in _BASELINES],
    ("swap_circle", 2, "stt", 0, {}),
    ("swap_cube", 3, "stt", 0, {}),
    ("arena", 2, "stt", 3, {}),
    ("narrow_passage", 2, "stt", 0, {}),
    ("crowd", 2, "stt", 5, {}),
]


def _sha(arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def record(scenario: str, dim: int, policy: str, seed: int, env_kw: dict) -> dict:
    """The first STEPS steps of one run, as hashes (and per-step sums to locate a change)."""
    from policies import make_policy
    from stt_env import nav2d_v0, nav3d_v0
    from stt_apps.jsonio import jsonable

    make = nav2d_v0 if dim == 2 else nav3d_v0
    env = make.parallel_env(scenario=scenario, **env_kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obs, infos = env.reset(seed=seed)
        pol = make_policy(policy, env)
        pol.reset(obs, infos)
        agents = list(env.possible_agents)
        positions, actions, rewards = [], [], []
        for _ in range(STEPS):
            if not env.agents:
                break
            act = pol.act(obs)
            actions.append(np.array([act.get(a, np.full(dim, np.nan)) for a in agents]))
            obs, rew, _, _, infos = env.step(act)
            positions.append(env.unwrapped.pos.copy())
            rewards.append(np.array([rew.get(a, np.nan) for a in agents]))
    summary = jsonable(env.unwrapped.monitor.summary())   # json floats are exact (repr)
    return {
        "steps": len(positions),
        "positions": _sha(positions),
        "actions": _sha(actions),
        "rewards": _sha(rewards),
        "summary": hashlib.sha256(json.dumps(summary, sort_keys=True).encode()).hexdigest(),
        "position_sums": [repr(float(p.sum())) for p in positions],
    }


def key(run) -> str:
    scenario, dim, policy, seed, env_kw = run
    extra = ",".join(f"{k}={v}" for k, v in sorted(env_kw.items()))
    return f"{scenario}/{dim}d/{policy}/seed{seed}" + (f"/{extra}" if extra else "")


def record_all() -> dict:
    return {key(run): record(*run) for run in RUNS}


def differences(expected: dict, actual: dict) -> list[str]:
    """One line per run that differs: which records, and the first step whose positions differ."""
    out = []
    for name in sorted(set(expected) | set(actual)):
        e, a = expected.get(name), actual.get(name)
        if e is None or a is None:
            out.append(f"{name}: {'new' if e is None else 'missing'} run")
            continue
        fields = [f for f in ("steps", "positions", "actions", "rewards", "summary") if e[f] != a[f]]
        if fields:
            first = next((i for i, (x, y) in enumerate(zip(e["position_sums"], a["position_sums"]))
                          if x != y), None)
            out.append(f"{name}: {', '.join(fields)} differ" +
                       (f" (positions from step {first})" if first is not None else ""))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--update", action="store_true", help="rewrite tests/data/golden.json")
    args = parser.parse_args(argv)
    actual = record_all()
    if args.update:
        RECORD.write_text(json.dumps(actual, indent=1, sort_keys=True) + "\n")
        print(f"wrote {RECORD.relative_to(ROOT)}: {len(actual)} runs")
        return 0
    diff = differences(json.loads(RECORD.read_text()), actual)
    print("\n".join(diff) if diff else f"all {len(actual)} runs bit-identical")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
