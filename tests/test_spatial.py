"""Grid neighbour search and the compiled observation builder against brute force."""

import numpy as np
import pytest
from hypothesis import given  # examples and deadline: the profile in tests/conftest.py
from hypothesis import strategies as st

from stt_env.sensing import ObsLayout, sense
from stt_env.spatial import neighbours_within


def _brute(queries, points, radius):
    d = np.linalg.norm(queries[:, None] - points[None], axis=-1)
    rows = []
    for i in range(len(queries)):
        js = np.nonzero(d[i] <= radius)[0]
        order = np.lexsort((js, d[i, js]))
        rows.append((js[order], d[i, js[order]]))
    return rows


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    """Load or compile the grid kernels before any example runs under hypothesis'
    deadline (a cold numba cache compiles them in tens of seconds)."""
    for dim in (2, 3):
        neighbours_within(np.zeros((2, dim)), np.ones((3, dim)), 1.0, 1.0)
    sense(ObsLayout(2, 1, 1), 0.0, np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2)), np.ones(2),
          np.full(2, 0.5), np.full(2, 0.1), np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1), 1.0)


@given(st.integers(0, 60), st.integers(0, 60), st.sampled_from([2, 3]), st.floats(0.1, 5.0),
       st.floats(1.0, 500.0), st.integers(0, 2**31 - 1))
def test_grid_matches_brute_force(nq, np_, dim, radius, spread, seed):
    rng = np.random.default_rng(seed)
    queries = rng.uniform(-spread, spread, (nq, dim))
    points = rng.uniform(-spread, spread, (np_, dim))
    offsets, index, dist = neighbours_within(queries, points, radius, radius)
    for i, (js, ds) in enumerate(_brute(queries, points, radius)):
        row = slice(offsets[i], offsets[i + 1])
        assert index[row].tolist() == js.tolist()
        assert np.allclose(dist[row], ds)


def _reference_obs(layout, pos, vel, target, ttg, social, rho, opos, ovel, orad, rng_, comfort=0.8):
    """Straightforward numpy version of the observation and clearances: clearance
    and discomfort count every pair that can touch or be uncomfortable (within
    max(range, 2 max rho + comfort)), tokens only those within the range."""
    n, d = pos.shape
    out = np.zeros((n, layout.size))
    out[:, :d], out[:, d:2 * d], out[:, 2 * d:3 * d] = pos, vel, target - pos
    out[:, 3 * d], out[:, 3 * d + 1] = ttg, social
    D = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    reach = max(rng_, 2 * rho.max() + comfort)
    gap = np.where(D <= reach, D - rho[:, None] - rho[None], np.inf)
    clear_aa = gap.min(axis=1)
    surf = np.linalg.norm(pos[:, None] - opos[None], axis=-1) - orad[None] if len(orad) else np.zeros((n, 0))
    clear_ao = np.where(surf <= rng_, surf - rho[:, None], np.inf).min(axis=1, initial=np.inf)
    share = social[:, None] / (social[:, None] + social[None])
    discomfort = np.where(D <= reach, share * np.maximum(0, comfort - gap), 0).sum(axis=1)
    obstacle_discomfort = np.where(surf <= rng_, np.maximum(0, comfort - (surf - rho[:, None])), 0).sum(axis=1)
    T = layout.token_size
    for i in range(n):
        js = [j for j in np.lexsort((np.arange(n), D[i])) if D[i, j] <= rng_][: layout.n_neighbors]
        for s, j in enumerate(js):
            b = layout.nbr_offset + s * T
            out[i, b:b + d], out[i, b + d:b + 2 * d] = pos[j] - pos[i], vel[j] - vel[i]
            out[i, b + 2 * d], out[i, b + 2 * d + 1] = social[j], 1
        if len(orad):
            js = [j for j in np.lexsort((np.arange(len(orad)), surf[i])) if surf[i, j] <= rng_]
            for s, j in enumerate(js[: layout.n_obstacles]):
                b = layout.obs_offset + s * T
                out[i, b:b + d], out[i, b + d:b + 2 * d] = opos[j] - pos[i], ovel[j] - vel[i]
                out[i, b + 2 * d], out[i, b + 2 * d + 1] = orad[j], 1
    return out.astype(np.float32), clear_aa, clear_ao, discomfort, obstacle_discomfort


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(5))
def test_sense_matches_reference(dim, seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(1, 40), rng.integers(0, 12)
    layout = ObsLayout(dim, int(rng.integers(0, 6)), int(rng.integers(0, 5)))
    pos, vel, target = (rng.uniform(-6, 6, (n, dim)) for _ in range(3))
    social, rho = rng.uniform(0.1, 0.9, n), rng.uniform(0.1, 0.4, n)
    t_c = rng.uniform(1, 10, n)
    opos, ovel, orad = rng.uniform(-6, 6, (m, dim)), rng.uniform(-1, 1, (m, dim)), rng.uniform(0.2, 1.0, m)
    geom = sense(layout, 0.5, pos, vel, target, t_c, social, rho, opos, ovel, orad, 2.5, comfort=0.8)
    ref, caa, cao, disc, obs_disc = _reference_obs(layout, pos, vel, target, t_c - 0.5, social, rho, opos, ovel, orad, 2.5)
    assert np.allclose(geom.obs, ref, atol=1e-6)
    assert np.allclose(geom.clearance_aa, caa) and np.allclose(geom.clearance_ao, cao)
    assert np.allclose(geom.discomfort, disc) and np.allclose(geom.obstacle_discomfort, obs_disc)


@pytest.mark.parametrize("dim", [2, 3])
def test_sense_counts_discomfort_beyond_the_range_but_observes_only_within_it(dim):
    """Comfort wider than the sensing range: a neighbour between the range and
    2 rho + comfort is uncomfortable and sets the clearance, yet is not a token."""
    rng = np.random.default_rng(dim)
    n, m = 30, 6
    layout = ObsLayout(dim, 4, 3)
    pos, vel, target = (rng.uniform(-4, 4, (n, dim)) for _ in range(3))
    social, rho = rng.uniform(0.1, 0.9, n), rng.uniform(0.1, 0.4, n)
    t_c = rng.uniform(1, 10, n)
    opos, ovel, orad = rng.uniform(-4, 4, (m, dim)), rng.uniform(-1, 1, (m, dim)), rng.uniform(0.2, 1.0, m)
    sensing, comfort = 1.0, 2.5
    geom = sense(layout, 0.5, pos, vel, target, t_c, social, rho, opos, ovel, orad, sensing, comfort=comfort)
    ref, caa, cao, disc, obs_disc = _reference_obs(layout, pos, vel, target, t_c - 0.5, social, rho, opos,
                                                   ovel, orad, sensing, comfort)
    D = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    between = (D > sensing) & (D - rho[:, None] - rho[None] < comfort)
    assert between.any(axis=1).sum() > n // 2  # the case the test is about is common here
    assert np.allclose(geom.obs, ref, atol=1e-6)
    assert np.allclose(geom.clearance_aa, caa) and np.allclose(geom.discomfort, disc)
    assert np.allclose(geom.clearance_ao, cao) and np.allclose(geom.obstacle_discomfort, obs_disc)


def test_grid_includes_pairs_exactly_at_the_radius():
    """``<= radius``, as documented: integer coordinates put points exactly on the
    radius (3-4-5 triangles), and exactly one grid cell apart."""
    queries = np.array([[0.0, 0.0], [10.0, 10.0]])
    points = np.array([[3.0, 4.0], [-5.0, 0.0], [0.0, 5.000001], [13.0, 14.0], [10.0, 5.0]])
    offsets, index, dist = neighbours_within(queries, points, 5.0, 5.0)
    assert index[offsets[0]:offsets[1]].tolist() == [0, 1]  # ties by index; 5.000001 is out
    assert index[offsets[1]:offsets[2]].tolist() == [3, 4]
    assert dist.tolist() == [5.0] * 4


def test_sense_defaults_to_no_comfort_and_handles_no_agents():
    layout = ObsLayout(2, 2, 1)
    pos = np.array([[0.0, 0.0], [0.5, 0.0]])
    args = (pos, np.zeros((2, 2)), np.ones((2, 2)), np.ones(2), np.full(2, 0.5), np.full(2, 0.1),
            np.array([[0.0, 0.6]]), np.zeros((1, 2)), np.array([0.2]), 3.0)
    geom = sense(layout, 0.0, *args)
    assert geom.discomfort.tolist() == [0.0, 0.0] and geom.obstacle_discomfort.tolist() == [0.0, 0.0]
    assert geom.clearance_aa == pytest.approx([0.3, 0.3]) and geom.obs.dtype == np.float32
    assert sense(layout, 0.0, *args, comfort=0.5).discomfort == pytest.approx([0.1, 0.1])
    empty = sense(layout, 0.0, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                  np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), 3.0)
    assert empty.obs.shape == (0, layout.size) and empty.clearance_aa.shape == (0,)


@given(st.integers(0, 50), st.integers(0, 30), st.sampled_from([2, 3]), st.booleans(), st.integers(0, 2**31 - 1))
def test_ball_overlaps_match_the_dense_check(n, m, dim, on_grid, seed):
    """The grid's ball-overlap pairs are the dense (n, n) and (n, m) checks' pairs,
    in the same (lexicographic) order, ties on the contact distance included
    (integer centres and radii 0.5 put many pairs exactly at it)."""
    from stt_env.spatial import ball_overlaps

    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-4, 4, (n, dim)), rng.uniform(-4, 4, (m, dim))
    ra, rb = rng.uniform(0.05, 0.9, n), rng.uniform(0.05, 0.9, m)
    if on_grid:
        a, b, ra, rb = np.round(a), np.round(b), np.full(n, 0.5), np.full(m, 0.5)
    D = np.linalg.norm(a[:, None] - a[None], axis=-1)
    k, l = np.nonzero(np.triu(D <= ra[:, None] + ra[None], 1))
    got = ball_overlaps(a, ra)
    assert got[0].tolist() == k.tolist() and got[1].tolist() == l.tolist()
    k, j = np.nonzero(np.linalg.norm(a[:, None] - b[None], axis=-1) <= ra[:, None] + rb[None])
    got = ball_overlaps(a, ra, b, rb)
    assert got[0].tolist() == k.tolist() and got[1].tolist() == j.tolist()


@given(st.integers(0, 60), st.sampled_from([2, 3]), st.floats(0.01, 1e4), st.booleans(), st.integers(0, 2**31 - 1))
def test_nearest_distances_match_the_dense_ones(n, dim, spread, clustered, seed):
    """Bitwise the second entry of each sorted dense distance row (the nearest
    other point), for spread and for clustered clouds with a far outlier."""
    from stt_env.spatial import nearest_distances

    rng = np.random.default_rng(seed)
    pts = rng.uniform(-spread, spread, (n, dim))
    if clustered and n > 2:
        pts[1:] *= 1e-3
        pts[n // 2] = pts[0]   # a duplicate: distance 0
    got = nearest_distances(pts)
    if n < 2:
        assert np.all(np.isinf(got))
        return
    expected = np.sort(np.linalg.norm(pts[:, None] - pts[None], axis=-1), axis=1)[:, 1]
    assert got.tolist() == expected.tolist()


@given(st.integers(1, 80), st.sampled_from([2, 3]), st.floats(0.05, 2.0), st.floats(1.0, 30.0),
       st.integers(0, 2**31 - 1))
def test_dart_board_keeps_what_one_query_per_dart_keeps(want, dim, min_sep, extent, seed):
    """The compiled dart board keeps exactly the darts that querying the kept
    points one dart at a time (neighbours_within) keeps, in batches, also when the
    board must coarsen its cells (a wide box, few points)."""
    from stt_env.spatial import DartBoard

    rng = np.random.default_rng(seed)
    board = DartBoard(want, dim, -extent / 2, extent / 2, min_sep)
    kept = np.empty((0, dim))
    for _ in range(3):
        darts = rng.uniform(-extent / 2, extent / 2, (64, dim))
        board.throw(darts)
        for p in darts:
            if kept.shape[0] == want:
                break
            if not kept.shape[0] or neighbours_within(p[None], kept, min_sep, min_sep)[0][1] == 0:
                kept = np.vstack([kept, p])
    assert board.count == kept.shape[0]
    assert board.pts[: board.count].tolist() == kept.tolist()
