"""STT on comparison cells, one line per episode with its diagnostics.

    python benchmarks/stt_cells.py DIM N CONDITION [SEED ...]     (default seeds 1000-1004)

Prints strict TRAS success, collision-free, late agents, steps a body left its
tube, the tube's worst speed / acceleration against its caps (vr, ar), the
longest time a tube stood still short of its target, and the worst lateness.
The experiment behind the margins of docs/feasibility.md."""
import sys, time, warnings, json
import numpy as np
sys.path.insert(0, ".")
from stt_apps.compare import Job, run_job, _make_env
from stt_apps.evaluation import run_episode
from policies import make_policy

def run(dim, n, cond, seed, verbose=False, **cfg):
    job = Job("stt", dim, n, cond, seed)
    env = _make_env(job)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pol = make_policy("stt", env, **cfg)
        res = run_episode(env, pol, seed=seed, policy_name="stt")
    s = res.summary
    d = pol.diagnostics.summary()
    reach = np.array(s["reach_time"], float); tc = np.array(s["t_c"], float)
    return dict(success=s["success"], cf=s["collision_free"], late=int(np.sum(~(reach <= tc + 1e-9))),
                left=d["left_tube_steps"], worst_ratio=round(d["worst_error_ratio"], 3),
                tube_gap=round(d["worst_tube_gap"], 4), sat=d["saturated_steps"], steps=s["steps"], still=round(d["longest_still"],2),
                vr=round(d["worst_tube_speed_ratio"],2), ar=round(d["worst_tube_accel_ratio"],2),
                maxlate=round(float(np.nanmax(np.where(np.isfinite(reach), reach, np.inf) - tc)),2),
                tc=float(tc.max()))

if __name__ == "__main__":
    dim, n, cond = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    seeds = [int(x) for x in sys.argv[4:]] or list(range(1000, 1005))
    ok = 0
    for seed in seeds:
        t = time.time()
        r = run(dim, n, cond, seed)
        ok += r["success"]
        print(seed, r, f"{time.time()-t:.1f}s", flush=True)
    print(f"dim={dim} n={n} {cond}: {ok}/{len(seeds)}")
