"""ORCA's half-plane construction stays finite, without floating-point warnings, for
every finite relative state the observations allow: overlapping, tangent, coincident
and fast pairs (the unused cone term of an overlapping pair divided by 1e-300 and
overflowed)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.baselines.orca import orca_lines, orca_planes

coord = st.floats(-1e3, 1e3, allow_nan=False)
speed = st.floats(-1e6, 1e6, allow_nan=False)      # observations are capped at 1e6 (stt_env.validation)


@pytest.mark.parametrize("build,dim", [(orca_lines, 2), (orca_planes, 3)])
@given(data=st.data())
@settings(max_examples=60, deadline=None)
def test_constraints_are_finite_without_warnings(build, dim, data):
    pos = np.array(data.draw(st.lists(coord, min_size=dim, max_size=dim)))
    vel = np.array(data.draw(st.lists(speed, min_size=dim, max_size=dim)))
    R = data.draw(st.floats(0.05, 5.0))
    scale = data.draw(st.sampled_from([1.0, 0.0, 1e-3]))      # also coincident and close pairs
    rel = pos * scale
    if data.draw(st.booleans()) and np.linalg.norm(rel) > 0:  # exactly tangent
        rel = rel / np.linalg.norm(rel) * R * (1 + 1e-15)
    with np.errstate(all="raise", under="ignore"):   # what numpy warns about by default
        point, direc = build(rel[None], vel[None], np.array([R]), np.array([2.0]), np.array([0.5]),
                             np.zeros(dim), 0.02)
    assert np.isfinite(point).all() and np.isfinite(direc).all()


def test_an_overlapping_fast_pair_uses_the_dt_cutoff_circle():
    P, V, R, dt = np.array([[0.5, 0.0, 0.0]]), np.array([[0.0, 1e5, 0.0]]), 1.0, 0.02
    with np.errstate(all="raise", under="ignore"):   # what numpy warns about by default          # before: overflow in the unused cone term
        point, normal = orca_planes(P, V, np.array([R]), np.array([2.0]), np.array([1.0]), np.zeros(3), dt)
    w = V[0] - P[0] / dt
    n = w / np.linalg.norm(w)
    np.testing.assert_allclose(normal[0], n)
    np.testing.assert_allclose(point[0], (R / dt - np.linalg.norm(w)) * n)
