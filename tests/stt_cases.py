"""Random tube-synthesis cases shared by the vectorised and kernel tests."""

import numpy as np

from policies.stt import tubes as T


def random_case(rng, n, dim, slots, literal=False, hold=True, crowd=1.5):
    centres = rng.uniform(-crowd, crowd, (n, dim))
    positions = rng.uniform(-2.5, 2.5, (n, slots, dim))
    radii = rng.uniform(0.05, 0.4, (n, slots))
    mask = rng.random((n, slots)) < 0.7
    r_min = rng.uniform(0.2, 0.4, n)
    r_max = r_min + rng.uniform(0.1, 0.4, n)
    params = T.TubeParams(target=rng.uniform(-3, 3, (n, dim)), t_c=rng.uniform(1, 10, n),
                          social=rng.uniform(0.05, 0.95, n), h1=rng.uniform(0.2, 2.0, n),
                          h2=rng.uniform(0.1, 1, n), h3=rng.uniform(0.1, 1, n),
                          hhat2=rng.uniform(0.01, 1, n), hhat3=rng.uniform(0.01, 1, n),
                          r_min=r_min, r_max=r_max, nu=50 / r_max,
                          b=rng.choice([0.0, 0.3, 1.0], n), literal_sif=literal,
                          hold_after_arrival=hold,
                          **{"max_avoid_speed": rng.choice([np.inf, 2.0], n),
                             **documented_caps(rng, n)})
    return centres, T.Obstacles(positions, radii, mask), params


def documented_caps(rng, n):
    """Tube speed / acceleration caps of docs/decisions.md #9 for random known bounds,
    derived here from the rule (not from the policy's config): A = g_min u_max - f_max
    - w_max; order 1: speed A/2; order 2: acceleration A/2 and speed 4 L / t_c (here
    L / t_c drawn directly).  Half the cases have no caps (the paper's tubes)."""
    if rng.random() < 0.5:
        return {}
    u_max, g_min = rng.uniform(1.0, 6.0, n), rng.uniform(0.5, 1.0, n)
    f_max, w_max = rng.uniform(0.0, 0.2, n) * u_max, rng.uniform(0.0, 0.1, n) * u_max
    A = g_min * u_max - f_max - w_max
    if rng.random() < 0.5:                                  # order 1
        return {"max_speed": 0.5 * A, "max_avoid_speed": 0.5 * A}
    speed = 4.0 * rng.uniform(0.3, 1.5, n)                  # 4 L / t_c
    return {"max_speed": speed, "max_avoid_speed": speed, "max_accel": 0.5 * A}
