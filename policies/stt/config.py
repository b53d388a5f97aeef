"""Parameters of the STT policy: ``STTConfig``, the paper's presets, an auto rule.

Every per-agent field accepts a scalar or an (n,) sequence; ``resolve(tasks)``
returns a copy with every field broadcast to float arrays of shape (n,) (p, q,
mu may also be (n, d): one funnel per coordinate, Stage z of eq. Control_ras).

Paper values are used where the paper gives them (section "Case Studies");
values the paper leaves open are marked "silent" and were chosen by us so
that the closed loop works at the env step dt = 0.02 s.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from stt_env.timing import authority

from .budget import tube_limits, tube_share

__all__ = ["STTConfig", "PRESETS"]

_PER_AGENT = ("h1", "h2", "h3", "hhat2", "hhat3", "r_min", "r_max", "nu", "b",
              "kappa1", "kappa2", "p", "q", "mu")


@dataclasses.dataclass
class STTConfig:
    """STT parameters (scalars or per-agent arrays).

    h1            goal gain, must exceed 1/t_c (eq. goal); None -> 1.5/t_c
    h2, h3        obstacle normal / tangential gains (eq. cen_dynamic)
    hhat2, hhat3  agent normal / tangential gains (eq. cen_dynamic)
    r_min, r_max  tube radius bounds (Assumption 3, eq. m_obs, eq. rad_sol)
    nu            smooth-min sharpness (eq. rad_sol); None -> 50 / r_max
                  (docs/decisions.md #7: a new neighbour lowers r by <= ln 2/nu = 1.4 % r_max)
    b             SIF decay after t_c (eq. SIF), b in [0, 1]
    kappa1        stage-1 gain (eq. Control_ras); None -> from the actuator bounds
    kappa2        stage-2 gain, order-2 agents (eq. Control_ras); None -> from the bounds
    p, q, mu      stage-2 funnel gamma = (p - q) e^{-mu t} + q, p > q > 0; None -> from
                  the bounds (``gains``: the outer loop slower than the inner one)
    substeps      tube sub-steps per env step (docs/decisions.md #3)
    literal_sif   True: the paper's eq. SIF verbatim (shares need not sum to 1)
    hold_after_arrival  arrived tubes stop avoiding agents (see TubeParams)
    gap_fraction  max fraction of a safety gap closed per sub-step (docs/decisions.md #3)
    error_clip    delta: normalised errors clipped to 1 - delta (docs/decisions.md #6)
    tube_speed    cap on the tube centre's speed |dc/dt| (m/s; TubeParams.max_speed, also
                  the cap on the avoidance terms). The paper assumes unbounded inputs;
                  with an action box a tube faster than its robot cannot be tracked.
                  None -> policies.stt.budget.tube_limits from the task's known bounds
                  (docs/decisions.md #9); inf disables it (paper-literal eq. cen_dynamic).
    tube_accel    cap on |d^2c/dt^2| (m/s^2; TubeParams.max_accel), None -> tube_limits
                  (order 2: a share of the guaranteed acceleration; order 1: inf).
    velocity_cap  order 2: norm cap on the stage-1 reference r2 (m/s) fed to the
                  velocity funnel. None -> tube speed cap + sqrt(authority (r_min - rho))
                  + w_max (the correction's disturbance slack, docs/decisions.md #12).
    feedforward   stage 1 adds the tube velocity to its reference (docs/decisions.md #12);
                  False: the paper's r2 = -kappa1 eps (y - c).
    landing_reserve  the tubes land on their targets at (1 - landing_reserve) t_c
                  (eq. goal with that prescribed time), so a tube held back by
                  avoidance on the way still is inside its target at t_c (Theorem 1
                  (i)); 0: at t_c, as the paper (the presets). The auto rule: 0.15.
    """

    h1: Any = None
    h2: Any = 1.0
    h3: Any = 1.0
    hhat2: Any = 0.04
    hhat3: Any = 0.04
    r_min: Any = 0.6
    r_max: Any = 0.9
    nu: Any = None
    b: Any = 0.5
    kappa1: Any = None
    kappa2: Any = None
    p: Any = None
    q: Any = None
    mu: Any = None
    substeps: int = 4
    literal_sif: bool = False
    hold_after_arrival: bool = True
    gap_fraction: float = 0.5
    error_clip: float = 1e-3
    tube_speed: Any = None
    tube_accel: Any = None
    velocity_cap: Any = None
    feedforward: bool = True
    landing_reserve: float = 0.0

    # ------------------------------------------------------------------
    def resolve(self, tasks: Sequence[Mapping[str, Any]]) -> "STTConfig":
        """Copy with every per-agent field as a float array (n,) (or (n, d))."""
        n = len(tasks)
        t_c = self.landing_times(tasks)
        order = np.array([int(task.get("order", 1)) for task in tasks])
        values = {}
        rule = None
        for name in _PER_AGENT:
            value = getattr(self, name)
            if name == "h1" and value is None:
                # auto rule (eq. goal, h1 > 1/t_c): order 1 h1 t_c = 1.1, a nearly
                # uniform speed 1.1 L/t_c; order 2 h1 t_c = 3, c - eta ~ (t_c - t)^3:
                # speed and deceleration both fall to 0 at t_c, a landing a bounded
                # acceleration can follow (peak deceleration 6 L / t_c^2)
                value = np.where(order == 2, 3.0, 1.1) / t_c
            if name in ("kappa1", "kappa2", "p", "q", "mu") and value is None:
                rule = rule or gains(tasks)
                value = rule[name]
            arr = np.asarray(value, dtype=float)
            if arr.ndim == 1 and arr.shape[0] != n and arr.shape[0] > 1:
                # a preset written for the paper's 8 agents: repeat the last value
                arr = np.concatenate([arr, np.full(max(n - arr.shape[0], 0), arr[-1])])[:n]
            if name in ("p", "q", "mu") and arr.ndim == 2:
                values[name] = np.array(arr, dtype=float)
                continue
            values[name] = np.broadcast_to(arr, (n,)).astype(float).copy()
        if self.nu is None:
            values["nu"] = 50.0 / values["r_max"]          # docs/decisions.md #7
        return dataclasses.replace(self, **values)

    def landing_times(self, tasks: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """When the tubes land on their targets: (1 - landing_reserve) t_c (eq. goal)."""
        if not 0.0 <= self.landing_reserve < 1.0:
            raise ValueError(f"landing_reserve must lie in [0, 1), got {self.landing_reserve!r}")
        return (1.0 - self.landing_reserve) * np.array([float(tk["t_c"]) for tk in tasks])

    def tube_params(self, tasks: Sequence[Mapping[str, Any]]):
        """``TubeParams`` for these tasks (targets eta, t_c, s from the tasks)."""
        from .tubes import TubeParams

        cfg = self.resolve(tasks)
        speed, accel = self.tube_limits(tasks)
        return TubeParams(
            target=np.array([np.asarray(tk["target"], float) for tk in tasks]),
            t_c=self.landing_times(tasks),
            social=[float(tk["social"]) for tk in tasks],
            h1=cfg.h1, h2=cfg.h2, h3=cfg.h3, hhat2=cfg.hhat2, hhat3=cfg.hhat3,
            r_min=cfg.r_min, r_max=cfg.r_max, nu=cfg.nu, b=cfg.b,
            literal_sif=cfg.literal_sif, hold_after_arrival=cfg.hold_after_arrival,
            gap_fraction=cfg.gap_fraction,
            max_avoid_speed=speed, max_speed=speed, max_accel=accel,
        )

    def tube_limits(self, tasks: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
        """Per-agent (speed cap, acceleration cap) of the tube centres: ``tube_speed`` /
        ``tube_accel`` when given, else what the agent can follow with its known
        bounds (policies.stt.budget.tube_limits; docs/decisions.md #9)."""
        n = len(tasks)
        b = known_bounds(tasks)
        # order 2's speed cap scales with the longest travel of the team: a tube with a
        # short travel pushed around the crowd needs the others' speed to make up time
        span = np.full(n, b["distance"].max())
        speed, accel = tube_limits(b["order"], span, self.landing_times(tasks), b["u_max"],
                                   b["g_min"], b["f_max"], b["w_max"])
        if self.tube_speed is not None:
            speed = np.broadcast_to(np.asarray(self.tube_speed, float), (n,)).copy()
        if self.tube_accel is not None:
            accel = np.broadcast_to(np.asarray(self.tube_accel, float), (n,)).copy()
        return np.asarray(speed, float), np.asarray(accel, float)

    def correction_brake(self, tasks: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """Per-agent deceleration the order-2 stage-1 correction may count on: the half
        of the authority the tube leaves (1 - tube_share); inf for order 1."""
        b = known_bounds(tasks)
        return np.where(b["order"] == 2, (1.0 - tube_share(b["order"])) * guaranteed(b), np.inf)

    def correction_slack(self, tasks: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """Per-agent speed the order-2 stage-1 correction gets on top of its braking
        cap: w_max, the bound of the disturbance on the position layer (eq.
        sysdyn_ind), which no acceleration brakes and the correction must be able
        to cancel at the tube's edge; 0 for order 1 (docs/decisions.md #12)."""
        b = known_bounds(tasks)
        return np.where(b["order"] == 2, b["w_max"], 0.0)

    def velocity_caps(self, tasks: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """Per-agent norm cap on the order-2 velocity reference (see ``velocity_cap``):
        the tube's speed cap plus the correction sqrt(a (r_min - rho)) from which
        the guaranteed acceleration a still brakes within the tube's room, plus
        the correction's slack (``correction_slack``)."""
        n = len(tasks)
        if self.velocity_cap is not None:
            return np.broadcast_to(np.asarray(self.velocity_cap, float), (n,)).copy()
        b = known_bounds(tasks)
        speed, _ = self.tube_limits(tasks)
        r_min = np.broadcast_to(np.asarray(self.resolve(tasks).r_min, float), (n,))
        room = np.maximum(r_min - b["rho"], 0.0)
        return speed + np.sqrt(guaranteed(b) * room) + self.correction_slack(tasks)

    # ------------------------------------------------------------------
    # presets (paper section "Case Studies")
    @classmethod
    def swap_circle(cls) -> "STTConfig":
        """8 robots on a circle swap to antipodes (paper 2D simulation).

        Paper: r in [0.6, 0.9], h1 = .22 .15 .13 .13 .12 .12 .12 .12,
        hhat2 = hhat3 = 0.04 (t_c,k = 5 + (k-1) s and s = 0.1 for agents 1, 5,
        else 0.99 come with the task).  Silent: h2 = h3 (no obstacles in the
        scenario; 1.0 as in the hardware study), b, substeps; the gains come
        from the actuator bounds (``gains``).
        """
        return cls(h1=[0.22, 0.15, 0.13, 0.13, 0.12, 0.12, 0.12, 0.12],
                   h2=1.0, h3=1.0, hhat2=0.04, hhat3=0.04, r_min=0.6, r_max=0.9,
                   b=0.5)

    @classmethod
    def swap_cube(cls) -> "STTConfig":
        """8 UAVs on the corners of an 8 m cube swap diagonally (paper 3D study).

        Paper: r in [0.6, 0.9], h1 = 0.07 (agent 1), 0.06 (others),
        hhat2 = hhat3 = 0.002, second-order dynamics.  Silent: h2 = h3,
        b; kappa1, kappa2 and the velocity funnel p, q, mu come from ``gains``.
        """
        return cls(h1=[0.07] + [0.06] * 7, h2=1.0, h3=1.0, hhat2=0.002, hhat3=0.002,
                   r_min=0.6, r_max=0.9, b=0.5)

    @classmethod
    def arena(cls) -> "STTConfig":
        """Hardware replica: 2 robots, 4 moving obstacles, t_c = 120 s.

        Paper: r in [0.21, 0.27], h1 = 0.05, hhat2 = hhat3 = 8, h2 = h3 = 1.
        Silent: b; the gains come from ``gains``.
        """
        return cls(h1=0.05, h2=1.0, h3=1.0, hhat2=8.0, hhat3=8.0, r_min=0.21, r_max=0.27,
                   b=0.5)

    @classmethod
    def for_tasks(cls, tasks: Sequence[Mapping[str, Any]]) -> "STTConfig":
        """The paper preset named by the tasks' "scenario", else ``auto``."""
        scenario = str(tasks[0].get("scenario", "")) if tasks else ""
        preset = PRESETS.get(scenario)
        return preset() if preset is not None else cls.auto(tasks)

    @classmethod
    def auto(cls, tasks: Sequence[Mapping[str, Any]]) -> "STTConfig":
        """A documented rule that yields admissible parameters for any task.

        * r_max,k = min(d_S,k, d_T,k, half the smallest start separation of k,
          half the smallest target separation of k)  -> Assumption 3 holds.
        * r_min at most PASSAGE_FILL x half the task's narrowest static gap
          (``static_gap``), so the tube fits through it.
        * nu = 50 / r_max (docs/decisions.md #7).
        * margin_k = ln(1 + N)/nu_k with N = plausible simultaneous neighbours
          (6 agents in 2D, 12 in 3D, + 2 obstacles): eq. rad_sol can sit that
          far below r_min (proof of Theorem part (iv)).
          r_min = rho + margin + c (r_max - rho - margin), c = 1/4 for order 1
          and 1/2 for order 2 (docs/decisions.md #19).
        * h1: None, i.e. the order rule of ``resolve`` (h1 t_c = 1.1 for order 1,
          3 for order 2);
          v_goal = 1.5 ||s - eta|| / t_c scales the barrier gains below.
        * h2 = h3: the obstacle term alone moves the centre at 2 v_goal when
          its margin is g* = (r_max - r_min)/4; hhat2 = hhat3 likewise for a
          pair at margin 2 g* with phi = 1/2.  (Gains scale with the task:
          speeds with ||s - eta||/t_c, lengths with r_max.)
        * kappa1, kappa2, p, q, mu: None, i.e. ``gains`` (from the actuator
          bounds and dt).
        """
        starts = np.array([np.asarray(tk["start"], float) for tk in tasks])
        targets = np.array([np.asarray(tk["target"], float) for tk in tasks])
        rho = np.array([float(tk.get("body_radius", 0.0)) for tk in tasks])
        t_c = np.array([float(tk["t_c"]) for tk in tasks])
        r_max, margin = auto_r_max_and_margin(tasks)
        nu = 50.0 / r_max
        room = r_max - rho - margin
        if np.any(room <= 0.0):
            raise ValueError("auto rule: r_max must exceed body radius + ln(1+N)/nu "
                             "(Assumption 3 with r_min > body radius)")
        # order 1 tracks its tube's centre to a few mm (feed-forward, docs/decisions.md
        # #12): a quarter of the room is enough; order 2 lags by a few cm: half
        order = np.array([int(tk.get("order", 1)) for tk in tasks])
        r_min = rho + margin + np.where(order == 2, 0.5, 0.25) * room
        # a tube must fit the narrowest passage between static obstacles (eq. m_obs:
        # its centre keeps r_min from every surface): at most PASSAGE_FILL of it,
        # never below the body and the smooth-min margin (feasibility refuses that)
        gap = np.array([float(tk.get("static_gap", np.inf)) for tk in tasks])
        r_min = np.maximum(np.minimum(r_min, 0.5 * PASSAGE_FILL * gap), rho + FLOOR_MARGIN * margin)
        v_goal = np.maximum(1.5 / t_c * np.linalg.norm(starts - targets, axis=1), 1e-3 * r_max)
        g = 0.25 * (r_max - r_min)
        alpha = 1.0 / (r_min + g) - 1.0 / r_max
        h2 = 2.0 * v_goal * g**3 / (alpha * (r_min + g))
        pair_distance = 2.0 * r_min + 2.0 * g
        beta = 1.0 / pair_distance - 1.0 / (2.0 * r_max)
        hhat2 = 2.0 * v_goal * (2.0 * g) ** 3 / (0.5 * beta * pair_distance)
        return cls(h1=None, h2=h2, h3=h2, hhat2=hhat2, hhat3=hhat2, r_min=r_min, r_max=r_max,
                   nu=nu, b=0.5, landing_reserve=AUTO_LANDING_RESERVE)


def known_bounds(tasks: Sequence[Mapping[str, Any]]) -> dict:
    """Per-agent arrays of what the tasks publish about the actuators, the unknown
    dynamics and the obstacles: order, u_max (the smallest action bound: ||u|| <= u_max
    fits the box), g_min, f_max, w_max, w_rate_max (Assumption 2 and the disturbance
    bounds; nominal when absent), body radius rho, travel distance ||eta - s||, t_c,
    dt, sensing range, the obstacles' speed bound, largest radius, narrowest static
    gap and coverage (stt_env.task.Task.obstacle_facts)."""
    def col(key, default):
        return np.array([float(tk.get(key, default)) for tk in tasks])

    u_max = np.array([float(np.min(np.abs(np.concatenate([
        np.asarray(tk.get("action_low", [np.inf]), float).reshape(-1),
        np.asarray(tk.get("action_high", [np.inf]), float).reshape(-1)])))) for tk in tasks])
    distance = np.array([float(np.linalg.norm(np.asarray(tk["target"], float)
                                              - np.asarray(tk["start"], float))) for tk in tasks])
    return {"order": np.array([int(tk.get("order", 1)) for tk in tasks]), "u_max": u_max,
            "g_min": col("g_min", 1.0), "f_max": col("f_max", 0.0), "w_max": col("w_max", 0.0),
            "w_rate_max": col("w_rate_max", 0.0),
            "rho": col("body_radius", 0.0), "distance": distance, "t_c": col("t_c", np.inf),
            "obstacle_speed": col("obstacle_speed", 0.0), "dt": col("dt", 0.02),
            "obstacle_radius": col("obstacle_radius", 0.0), "static_gap": col("static_gap", np.inf),
            "obstacle_coverage": col("obstacle_coverage", 0.0),
            "sensing_range": col("sensing_range", np.inf)}


def guaranteed(bounds: dict) -> np.ndarray:
    """The authority g_min u_max - f_max - w_max of ``known_bounds`` output, floored
    at 0 (stt_env.timing.authority: an infeasible task has none)."""
    return np.maximum(authority(bounds["u_max"], bounds["g_min"], bounds["f_max"],
                                bounds["w_max"]), 0.0)


def auto_r_max_and_margin(tasks: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """The auto rule's r_max (Assumption 3: min of d_S, d_T and half the smallest
    start and target separations) and funnel margin ln(1 + N)/nu, nu = 50 / r_max,
    N = plausible simultaneous neighbours (6 agents in 2D, 12 in 3D, + 2 obstacles)."""
    n = len(tasks)
    starts = np.array([np.asarray(tk["start"], float) for tk in tasks])
    targets = np.array([np.asarray(tk["target"], float) for tk in tasks])
    dim = starts.shape[1]
    d_s = np.array([float(tk.get("start_radius", np.inf)) for tk in tasks])
    d_t = np.array([float(tk.get("target_radius", np.inf)) for tk in tasks])
    half_sep = np.full(n, np.inf)
    if n > 1:
        for points in (starts, targets):
            dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
            np.fill_diagonal(dist, np.inf)
            half_sep = np.minimum(half_sep, 0.5 * dist.min(axis=1))
    r_max = np.minimum.reduce([d_s, d_t, half_sep])
    if not np.all(np.isfinite(r_max)):
        raise ValueError("auto rule needs start_radius/target_radius for a single agent")
    neighbours = min(n - 1, 6 if dim == 2 else 12) + 2
    return r_max, math.log(1 + neighbours) * r_max / 50.0


def smallest_r_min(tasks: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """The smallest r_min the auto rule builds: the body and the funnel margin
    (below it eq. rad_sol cannot hold the body; feasibility rule 4)."""
    rho = np.array([float(tk.get("body_radius", 0.0)) for tk in tasks])
    return rho + FLOOR_MARGIN * auto_r_max_and_margin(tasks)[1]


FLOOR_MARGIN = 1.01          # the smallest r_min keeps this multiple of the funnel margin beside the body
PASSAGE_FILL = 0.9            # the auto rule's smallest tube fills at most this of the narrowest gap
AUTO_LANDING_RESERVE = 0.15   # the auto rule's tubes land at 0.85 t_c (STTConfig.landing_reserve)

# discrete-time loop gains per step: G dt at the normalised error 1/2
INNER_GAIN_DT = 0.2      # order-2 velocity loop (nominal g = I)
OUTER_GAIN_DT = 0.25     # order-1 position loop
INNER_OVER_OUTER = 5.0   # order 2: the position loop this much slower than g_min x the velocity loop
FUNNEL_START = 1.2       # order 2: gamma(0) = p = FUNNEL_START q (robots start at rest on their tubes)


def gains(tasks: Sequence[Mapping[str, Any]]) -> dict:
    """Controller gains from the actuator bounds and dt (docs/decisions.md #10).

    Near the normalised error e = 1/2 the stage-1 law r2 = -kappa1 eps (y - c) is a
    proportional loop of gain G1 = kappa1 ln 3 (1/s), the stage-2 law one of gain
    G2 = 11.7 kappa2 / q^2 on x2 - r2 (eq. Control_ras, g = I).
    * order 1: G1 dt = OUTER_GAIN_DT (a stable discrete loop for any input gain of
      norm up to a few; the barrier raises the gain towards the tube's edge);
    * order 2: G2 dt = INNER_GAIN_DT; q = 2 A / G2 with A = g_min u_max - f_max -
      w_max the guaranteed acceleration (feasibility.authority; = u_max nominally,
      where the action saturates at e2 = 1/2): the velocity band q/2 is what A
      removes in one loop time 1/G2, so drift and disturbance cannot hold a
      velocity error the position funnel has no room for; p = FUNNEL_START q
      (the error starts at 0: robots start at rest on tubes at rest, and a wide
      initial funnel only softened the loop while the tube accelerated away);
      mu = 0.5 / s; the outer loop G1 = g_min G2 / INNER_OVER_OUTER, slower than
      the slowest inner loop Assumption 2 allows."""
    b = known_bounds(tasks)
    dt, u_max = b["dt"], np.where(np.isfinite(b["u_max"]), b["u_max"], 10.0)
    ln3 = math.log(3.0)
    g2 = INNER_GAIN_DT / dt
    # an infeasible task (A <= 0, reported by the feasibility check) keeps a finite band
    accel = np.maximum(authority(u_max, b["g_min"], b["f_max"], b["w_max"]), 0.1 * b["g_min"] * u_max)
    q = 2.0 * accel / g2
    kappa2 = g2 * q ** 2 / (4.0 * ln3 / 0.375)
    kappa1 = np.where(b["order"] == 2, b["g_min"] * g2 / INNER_OVER_OUTER, OUTER_GAIN_DT / dt) / ln3
    return {"kappa1": kappa1, "kappa2": kappa2, "p": FUNNEL_START * q, "q": q,
            "mu": np.full(len(tasks), 0.5)}


PRESETS = {
    "swap_circle": STTConfig.swap_circle,
    "swap_cube": STTConfig.swap_cube,
    "arena": STTConfig.arena,
}
