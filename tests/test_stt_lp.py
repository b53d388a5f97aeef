"""The tube filter's small problem (policies/stt/kernels/lp.py) against an exact
brute force: the point of a ball nearest a desired velocity that meets a list of
half-spaces, and, when no point meets the soft rows, the one with the least
largest violation."""
from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings, strategies as st

from policies.stt.kernels.lp import LP_FEASIBLE, LP_HARD, LP_SOFT, filter_velocity_array


def _candidates(rows, centre, radius, desired, dim):
    """Every KKT candidate of min |v - d| s.t. rows, |v - o| <= R: the projection of d
    onto the affine set of up to dim active rows, then (when outside) onto that set's
    circle of the ball."""
    n, b = rows[:, :dim], rows[:, 3]
    out = []
    for size in range(dim + 1):
        for active in itertools.combinations(range(len(rows)), size):
            A = n[list(active)]
            if size:
                if np.linalg.matrix_rank(A) < size:
                    continue
                # least-norm correction onto {A v = b}
                v = desired + A.T @ np.linalg.solve(A @ A.T, b[list(active)] - A @ desired)
                # the point of the affine set nearest the ball's centre, for the sphere part
                base = centre + A.T @ np.linalg.solve(A @ A.T, b[list(active)] - A @ centre)
                basis = np.eye(dim) - A.T @ np.linalg.solve(A @ A.T, A)
            else:
                v, base, basis = desired.copy(), centre.copy(), np.eye(dim)
            out.append(v)
            # on the sphere: base + s (projection of d - base onto the set's directions)
            along = basis @ (desired - base)
            rest = radius ** 2 - np.sum((base - centre) ** 2)
            if rest >= 0.0 and np.linalg.norm(along) > 1e-12:
                out.append(base + np.sqrt(rest) * along / np.linalg.norm(along))
    return out


def _brute(rows, centre, radius, desired, dim):
    best, best_d = None, np.inf
    for v in _candidates(rows, centre, radius, desired, dim):
        if np.linalg.norm(v - centre) <= radius * (1 + 1e-9) + 1e-12 and \
                np.all(rows[:, :dim] @ v >= rows[:, 3] - 1e-9):
            d = np.linalg.norm(v - desired)
            if d < best_d:
                best, best_d = v, d
    return best


@st.composite
def problems(draw):
    dim = draw(st.sampled_from([2, 3]))
    seed = draw(st.integers(0, 2 ** 31 - 1))
    rng = np.random.default_rng(seed)
    m = int(rng.integers(0, 7))
    normals = rng.normal(size=(m, 3))
    if dim == 2:
        normals[:, 2] = 0.0
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    b = rng.normal(scale=0.7, size=m)
    centre, desired = np.zeros(3), np.zeros(3)
    centre[:dim] = rng.normal(scale=0.4, size=dim)
    desired[:dim] = rng.normal(scale=1.5, size=dim)
    radius = float(rng.uniform(0.3, 1.5))
    hard = int(rng.integers(0, m + 1))
    return dim, np.c_[normals, b], hard, centre, radius, desired


@settings(max_examples=300)
@given(problems())
def test_feasible_problems_are_solved_exactly(problem):
    dim, rows, hard, centre, radius, desired = problem
    status, v = filter_velocity_array(rows, hard, centre[:dim], radius, desired[:dim], dim)
    ref = _brute(rows, centre[:dim], radius, desired[:dim], dim)
    if ref is None:
        assert status != LP_FEASIBLE
        return
    assert status == LP_FEASIBLE
    np.testing.assert_allclose(v[:dim], ref, atol=1e-7)
    if dim == 2:
        assert v[2] == 0.0


@settings(max_examples=300)
@given(problems())
def test_infeasible_problems_keep_the_ball_and_the_hard_rows_and_minimise_the_worst_violation(problem):
    dim, rows, hard, centre, radius, desired = problem
    status, v = filter_velocity_array(rows, hard, centre[:dim], radius, desired[:dim], dim)
    v = v[:dim]
    assert np.linalg.norm(v - centre[:dim]) <= radius * (1 + 1e-9) + 1e-12
    if status == LP_FEASIBLE:
        return
    hard_rows = rows[:hard]
    if status == LP_SOFT:
        assert np.all(hard_rows[:, :dim] @ v >= hard_rows[:, 3] - 1e-9)
        # no point of the ball that meets the hard rows breaks the soft rows less
        worst = np.max(rows[hard:, 3] - rows[hard:, :dim] @ v)
        rng = np.random.default_rng(0)
        pts = rng.normal(size=(4000, dim))
        pts = centre[:dim] + radius * pts / np.linalg.norm(pts, axis=1, keepdims=True) \
            * rng.uniform(0, 1, size=(4000, 1)) ** (1 / dim)
        ok = np.all(pts @ hard_rows[:, :dim].T >= hard_rows[:, 3] - 1e-12, axis=1) \
            if hard else np.ones(len(pts), dtype=bool)
        if ok.any():
            sample_worst = np.max(rows[hard:, 3][None] - pts[ok] @ rows[hard:, :dim].T, axis=1)
            assert worst <= sample_worst.min() + 1e-6
    else:
        assert status == LP_HARD
        assert _brute(hard_rows, centre[:dim], radius, desired[:dim], dim) is None


def test_a_row_that_always_holds_changes_nothing():
    """The speed-cut slot of the tube filter is a row n . v >= -inf (kernels.advance)."""
    rows = np.array([[0.0, 1.0, 0.0, 0.3], [1.0, 0.0, 0.0, -np.inf]])
    status, v = filter_velocity_array(rows, 2, [0.0, 0.0], 1.0, [0.5, -0.5], 2)
    assert status == LP_FEASIBLE
    np.testing.assert_allclose(v[:2], [0.5, 0.3], atol=1e-12)
