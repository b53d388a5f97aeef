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
                          max_avoid_speed=rng.choice([np.inf, 2.0], n))
    return centres, T.Obstacles(positions, radii, mask), params
