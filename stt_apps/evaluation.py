"""Episode runner: trajectories, policy compute time, the TRAS monitor summary and,
for policies with tubes, the tube certificate.

The certificate checks at every step the claims of Theorem 1 (theorem_tube)
(i) tube inside the target ball from t_c on, (ii) tube off every obstacle,
(iii) tubes pairwise disjoint, (iv) radius > 0, and of Theorem 2
(theorem_ras) the output inside its tube (eq. stt_con). It reads the true
obstacle states from the env: it is evaluation tooling, not part of the policy.
A policy exposes tubes as ``policy.tubes = (centres (n, d), radii (n,))``,
describing the tube at the instant of the observation it just acted on.

Positions, obstacles and targets are the env's float64 state. A policy computes
its tubes from float32 observations, so a tube that is exactly clear of what it
observed can be off the true state by the float32 rounding of the positions:
the checks that compare a tube with the true state (tube off obstacles, output
and body inside the tube) allow :func:`observation_tolerance`; tube against
tube, tube against target and the radius are exact (docs/decisions.md,
"The tube certificate's tolerance").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .jsonio import jsonable
from .metrics import act_times, fmt_length


@dataclass
class EpisodeResult:
    scenario: str
    policy: str
    seed: int | None
    dt: float
    times: np.ndarray  # (T+1,)
    positions: np.ndarray  # (T+1, n, d)
    obstacle_positions: np.ndarray  # (T+1, m, d)
    act_seconds: np.ndarray  # (T,) wall time of policy.act for all agents
    summary: dict
    snapshot0: dict  # static scene data for plotting (targets, radii, social, ...)
    tube_centres: np.ndarray | None = None  # (T, n, d) tube at the observation instant
    tube_radii: np.ndarray | None = None  # (T, n)
    certificate: dict | None = None
    policy_diagnostics: dict = field(default_factory=dict)

    def table(self) -> str:
        """A short human-readable report."""
        s = self.summary
        ms = self.steady_act_ms()
        rows = [
            ("scenario / policy", f"{self.scenario} / {self.policy} (seed {self.seed})"),
            ("steps, t_end", f"{s['steps']}, {s['t_end']:.2f} s"),
            ("success (TRAS)", str(s["success"])),
            ("collision-free", str(s["collision_free"])),
            ("all reached by t_c", str(s["all_reached_by_tc"])),
            ("min clearance agents / obstacles",
             f"{fmt_length(s['min_clearance_agents'])} / {fmt_length(s['min_clearance_obstacles'])} m"),
            ("policy time per step", f"{np.median(ms):.3f} ms median, {ms.mean():.3f} ± {ms.std():.3f} "
                                     f"ms mean (first call {1e3 * self.act_seconds[0]:.1f} ms)"
             if ms.size else "–"),
        ]
        reach = np.asarray(s["reach_time"], float)
        t_c = np.asarray(s["t_c"], float)
        if reach.size:
            arrived = np.isfinite(reach)
            rows.append(("latest reach time / its t_c",
                         f"{reach[arrived].max():.2f} s / {t_c[arrived][np.argmax(reach[arrived])]:.2f} s"
                         + ("" if arrived.all() else f" ({int((~arrived).sum())} never arrived)")
                         if arrived.any() else f"none arrived (t_c {t_c.max():.2f} s)"))
        if self.certificate is not None:
            rows += certificate_rows(self.certificate)
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)

    def steady_act_ms(self) -> np.ndarray:
        """Per-step policy time in ms without the first call (which may include
        one-time work such as loading compiled kernels)."""
        return 1e3 * (self.act_seconds[1:] if self.act_seconds.size > 1 else self.act_seconds)

    def to_json(self) -> dict:
        out = {"scenario": self.scenario, "policy": self.policy, "seed": self.seed, "dt": self.dt,
               "summary": self.summary,
               **act_times(self),
               "certificate": self.certificate, "policy_diagnostics": self.policy_diagnostics}
        return jsonable(out)


FLOAT32_EPS = float(np.finfo(np.float32).eps)


def observation_tolerance(*arrays) -> float:
    """How far a quantity computed from float32 observations can be from the env's
    float64 state: ``4 eps32 L``, with ``L`` (at least 1 m) the largest coordinate
    in ``arrays``. A policy sees its own position and its neighbours' and the
    obstacles' relative positions rounded to float32 (half an ulp each, at most
    ``eps32 L`` together) and places its tube relative to them; twice that bound."""
    scale = max([1.0] + [float(np.abs(a).max()) for a in arrays if np.size(a)])
    return 4.0 * FLOAT32_EPS * scale


def tube_certificate(times, positions, obstacle_pos, obstacle_radius, body_radius, target,
                     target_radius, t_c, centres, radii, tol: float = 1e-9,
                     obs_tol: float | None = None) -> dict:
    """Check Theorem 1 (i)-(iv) and Theorem 2 at every recorded step.

    ``tol`` is the exact checks' round-off allowance; ``obs_tol`` that of the checks
    against the true state (default :func:`observation_tolerance` of the positions,
    obstacles and tubes; 0 for exact).

    ``centres (T, n, d)`` and ``radii (T, n)`` are the tubes at ``times[:T]``
    and are compared with ``positions[:T]`` (the outputs at the same instants).
    Pairwise checks look only at pairs whose surfaces are less than one largest
    radius apart (a uniform grid, :mod:`stt_env.spatial`; farther pairs cannot
    intersect), so memory stays O(n) per step; the reported minimum gaps are
    exact when below that radius and ``inf`` otherwise.
    """
    from stt_env.spatial import pairs_within

    T, n = centres.shape[0], centres.shape[1]
    t, y = times[:T], positions[:T]
    # (i) tube inside the target ball from t_c on
    after = t[:, None] >= t_c[None, :] - 1e-9
    reach_margin = target_radius[None, :] - (np.linalg.norm(centres - target[None], axis=-1) + radii)
    reach_margin = np.where(after, reach_margin, np.inf)
    # Theorem 2: output (and whole body, docs/decisions.md #5) inside its tube
    err = np.linalg.norm(y - centres, axis=-1)
    norm_err = err / np.maximum(radii, 1e-300)
    body_margin = radii - err - body_radius[None, :]
    # (ii) tubes off obstacles and (iii) tubes pairwise disjoint, step by step
    obs_gap, tube_gap = np.inf, np.inf
    r_big = float(radii.max()) if radii.size else 0.0
    o_big = float(obstacle_radius.max()) if obstacle_radius.size else 0.0
    for k in range(T):
        c = np.ascontiguousarray(centres[k])
        if n > 1:
            rows, idx, dist = pairs_within(c, c, 3 * r_big, unique=True)
            if idx.size:
                tube_gap = min(tube_gap, float((dist - radii[k, rows] - radii[k, idx]).min()))
        if obstacle_pos.shape[1]:
            o = np.ascontiguousarray(obstacle_pos[k])
            rows, idx, dist = pairs_within(c, o, 2 * r_big + o_big)
            if idx.size:
                obs_gap = min(obs_gap, float((dist - obstacle_radius[idx] - radii[k, rows]).min()))
    if obs_tol is None:
        obs_tol = observation_tolerance(positions, obstacle_pos, centres)
    loose = tol + obs_tol
    checks = {
        "reach_stay": bool(reach_margin.min() >= -tol),
        "avoid_obstacles": bool(obs_gap > -loose),
        "tubes_disjoint": bool(tube_gap > -tol),
        "radius_positive": bool(radii.min() > 0),
        "output_in_tube": bool((err - radii).max() <= loose),
        "body_in_tube": bool(body_margin.min() >= -loose),
    }
    return {
        "holds": all(checks.values()),
        "failed": [k for k, ok in checks.items() if not ok],
        **checks,
        "min_reach_margin": float(reach_margin.min()),
        "min_tube_obstacle_gap": float(obs_gap),
        "min_tube_gap": float(tube_gap),
        "min_radius": float(radii.min()),
        "max_normalised_error": float(norm_err.max()),
        "min_body_margin": float(body_margin.min()),
        "steps_output_outside": int((err - radii > loose).any(axis=1).sum()),
        "observation_tolerance": float(obs_tol),
    }


CERTIFICATE_MARGINS = {  # check: (margin key, what it measures, exact or against the true state)
    "reach_stay": ("min_reach_margin", "tube inside its target from t_c on", False),
    "avoid_obstacles": ("min_tube_obstacle_gap", "tube-obstacle gap", True),
    "tubes_disjoint": ("min_tube_gap", "tube-tube gap", False),
    "radius_positive": ("min_radius", "smallest radius", False),
    "output_in_tube": ("max_normalised_error", "largest |y - c| / r", True),
    "body_in_tube": ("min_body_margin", "body inside its tube, margin", True),
}


def certificate_rows(c: dict) -> list[tuple[str, str]]:
    """Table rows of a certificate: whether it holds and, for a failed check, its
    margin against the tolerance it was held to."""
    tol = c.get("observation_tolerance", 0.0)
    if c["holds"]:
        verdict = f"holds (checks against the true state to {tol:.1g} m, the float32 observations)"
    else:
        parts = []
        for name in c["failed"]:
            key, what, loose = CERTIFICATE_MARGINS[name]
            allowed = f" (allowed {tol:.1g} m for float32 observations)" if loose else ""
            parts.append(f"{name}: {what} {c[key]:.3g}{allowed}")
        verdict = "FAILS: " + "; ".join(parts)
    return [("tube certificate", verdict),
            ("max |y-c|/r, min tube gap",
             f"{c['max_normalised_error']:.3f}, {fmt_length(c['min_tube_gap'])} m")]


def run_episode(env, policy, seed: int | None = 0, max_steps: int | None = None,
                policy_name: str | None = None) -> EpisodeResult:
    """Run one episode of ``policy`` in ``env`` (a ParallelEnv) and record it.

    ``max_steps`` caps the episode (defaults to the env's ``max_cycles``)."""
    base = env.unwrapped
    obs, infos = env.reset(seed=seed)
    policy.reset(obs, infos)
    cap = base.max_cycles if max_steps is None else int(max_steps)
    times, pos, opos, act_s = [base.t], [base.pos.copy()], [base.obstacle_pos.copy()], []
    has_tubes = hasattr(policy, "tubes")
    cents, rads = [], []
    snapshot0 = base.snapshot()
    for _ in range(cap):
        if not env.agents:
            break
        if len(obs) != len(env.agents):  # agents that just ended keep a final observation
            obs = {a: obs[a] for a in env.agents}
        t0 = time.perf_counter()
        actions = policy.act(obs)
        act_s.append(time.perf_counter() - t0)
        if has_tubes and policy.tubes is not None:
            c, r = policy.tubes
            cents.append(np.array(c, float))
            rads.append(np.array(r, float))
            base.set_overlay(c, r)
        obs, _, _, _, infos = env.step(actions)
        times.append(base.t)
        pos.append(base.pos.copy())
        opos.append(base.obstacle_pos.copy())
    result = EpisodeResult(
        scenario=base.scenario_name, policy=policy_name or type(policy).__name__, seed=seed,
        dt=base.dt, times=np.array(times), positions=np.array(pos), obstacle_positions=np.array(opos),
        act_seconds=np.array(act_s), summary=base.monitor.summary(), snapshot0=snapshot0,
    )
    diag = getattr(policy, "diagnostics", None)
    if callable(diag):
        diag = diag()
    if isinstance(diag, dict):
        result.policy_diagnostics = diag
    if cents:
        task = base.task
        result.tube_centres, result.tube_radii = np.array(cents), np.array(rads)
        result.certificate = tube_certificate(
            result.times, result.positions, result.obstacle_positions, task.obstacles.radius,
            task.body_radius, task.target, task.target_radius, task.t_c,
            result.tube_centres, result.tube_radii)
    return result
