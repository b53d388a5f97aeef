"""Compiled (numba) kernels of the STT policy: the one fast implementation.

Everything the policy computes per env step -- the closed-form radii (eq.
rad_sol with eq. rad_agent and the shares of eq. SIF), the closed-form control
(eq. Control_ras with the safeguards of docs/decisions.md #5-#6) and the tube advance
(eq. cen_dynamic: the paper's flow, then a velocity filter that keeps tubes
disjoint and clear of obstacles, docs/decisions.md #1-#4, #14-#16) --
lives in this package, as scalar helpers in the paper's notation plus loops
over agents, obstacles and neighbour pairs, one file per concern:

* ``layout``: columns of the packed parameter and output arrays, jit options;
* ``scalar``: the paper's scalar terms and the caps;
* ``lp``: the tube velocity filter, a small linear program solved incrementally;
* ``control``: the closed-form control of one agent (eq. Control_ras);
* ``grid``: neighbour lists of the tube centres;
* ``advance``: the tube advance of all agents and the radii;
* ``step``: ``policy_step``, the policy's one call per env step, and its workspaces;
* ``arrays``: the kernels behind the public array functions of ``tubes.py`` and
  ``control.py``.

``tubes_reference.py`` and ``control_reference.py`` are the slow oracles the
tests compare against.  The files call each other's jitted functions, which
numba's cache does not track across files: ``stt_env.jitcache`` guards them as
one group (``policies/stt/__init__.py``).

Conventions
-----------
* Vectors are padded to 3 components (z = 0 in 2D); ``dim`` only selects the
  tangential rule of docs/decisions.md #4 and the coordinates the controller touches.
* Per-agent tube parameters come packed in one ``(n, NP)`` float array (see
  ``pack_tube_params``; column names ``P_*``).
* Float errors follow numpy (``error_model="numpy"``): x/0 = inf, never an
  exception.  Every kernel is ``cache=True``: compiled once per machine, then
  loaded from ``__pycache__``; nothing compiles at import time.

Neighbour search
----------------
Pair terms only involve neighbours (eq. neighborhood: ``||c_k - c_l|| <=
r_max,k + r_max,l``).  Candidates come from a Verlet list: every pair with
``||c_k - c_l|| <= r_max,k + r_max,l + skin`` at build time, each agent's list
sorted by index, rebuilt as soon as some centre has moved more than skin / 2
since the build (so no true neighbour can be missing).  The list is built by
brute force (all pairs) for small n and with a uniform grid (cell list) for large
n: cells of 2 r + skin with r the longest reach while reaches are alike, else most
tubes' reach (90th percentile); each pair is found from the tube with the longer
reach, which searches cells up to 2 r_k + skin away, so one fast order-2 tube (a
long braking reach) widens only its own search.  Both builders give
the same sorted lists, so every result is bitwise independent of which is used.
The few quantities that involve *all* pairs are kept exact:

* the displacement limiter looks at every agent whose gap could bind
  (gap < 2 |Delta_k| / theta); when that reach exceeds the list's guarantee the
  agent falls back to a scan over all agents (rare: a huge step);
* global minima of pair gaps (diagnostics) use an exact ring search on the grid.
"""
from __future__ import annotations

# one namespace for the callers (kernels.policy_step, kernels.P_TC, ...); each file
# holds one concern (docs/architecture.md)
from .layout import (  # noqa: F401
    FILTER_SWEEPS, C_BRAKE, C_FF, C_SLACK, C_K1, C_K2, C_ORDER, C_RHO, C_ULIM, C_VLIM, F_LEFT_FUNNEL,
    F_LEFT_TUBE, F_OVERSHOOT, F_SATURATED, GRID_MIN_AGENTS, INF, NAN, NC, NP,
    NS, P_ACAP, P_B, P_FLOOR, P_H1, P_H2, P_H3, P_HH2, P_HH3, P_LOGS, P_MAXSTEP, P_NU, P_RMAX,
    P_RMIN, P_S, P_TC, P_VCAP, P_VTUBE, ESCAPE_TIME, REACH_LEAD, SLIDE_TOL, STALL_TIME, TIE_SHARE, S_ACCEL_RATIO, S_ANY_CAPPED, S_ANY_LEFT,
    S_ANY_SAT, S_CAPPED_STEPS, S_LEFT_STEPS, S_MAX_RATIO, S_MIN_OBS_GAP, S_MIN_RADIUS,
    S_MIN_TUBE_GAP, S_REBUILDS, S_SAT_STEPS, S_SPEED_RATIO, S_STEPS, S_STILL_MAX, S_VIOL,
    S_VIOL_TOTAL, S_WORST_ACCEL_RATIO, S_WORST_OBS_GAP, S_WORST_RADIUS, S_WORST_RATIO,
    S_WORST_SPEED_RATIO, S_WORST_TUBE_GAP, S_FILTER_SOFT, S_FILTER_HARD, pack_tube_params, pad3, reset_episode_scalars,
    use_grid_for)
from .scalar import (  # noqa: F401
    agent_dprime, agent_gap, agent_term, goal_braking, goal_factor, goal_gain, log_decay,
    near_agent, near_obstacle, obstacle_gap, obstacle_term, pair_share, radius_from_exponents,
    sif_weight, slide_sign, speed_scale, tangential, unit_or_axis)
from .control import (  # noqa: F401
    add_feedforward, box_scale, brake_correction, control_rows, funnel, funnel_decayed, stage1,
    stage2_coord, stage2_norm_limit, transformed)
from .grid import (  # noqa: F401
    build_grid, build_neighbour_list, list_still_valid, min_pair_gap)
from .advance import (  # noqa: F401
    advance_tubes, break_deadlocks, control_kernel, list_reach, outgrew_list, pair_allowance, radii_from_list,
    radii_kernel, scratch_size, sif_weights, step_tubes_kernel, sub_step_bound, tube_reach)
from .lp import LP_FEASIBLE, LP_HARD, LP_SOFT, filter_velocity, filter_velocity_array  # noqa: F401
from .step import (  # noqa: F401
    F_BUILT, F_DELTA, F_DIM, F_DT, F_HOLD, F_LITERAL, F_SKIN, F_SUBSTEPS, F_T, F_TCTRL, F_THETA,
    F_USE_GRID, HEADER, I_COLS, I_PTR, I_ROWS, NF, NI, NO, NOS, NV, NW, OS_BODY, OS_RADII,
    OS_RATIO, O_ACTION, O_CENTRES, O_FF, O_R2, O_SCRATCH, V_HIGH, V_LOW, V_MU, V_P, V_Q,
    V_TARGET, W_C, W_CTRL, W_FPAR, W_OPOS, W_ORAD, W_OSC, W_OV, W_P, W_REF, W_SCAL, W_SCRATCH,
    W_ESCAPE, W_OVEL, W_SREF, W_STILL, W_TV, W_V, W_YIELD, W_X2, W_Y, policy_step, workspace_layout)
from .arrays import (  # noqa: F401
    box_kernel, dprime_kernel, funnel_kernel, goal_step_kernel,
    log_weights_kernel, neighbourhoods_kernel, radii_geometry_kernel,
    repulsion_geometry_kernel, safety_gaps_kernel, shares_kernel, slide_sign_kernel,
    stage1_kernel, stage2_kernel, tangential_kernel)
