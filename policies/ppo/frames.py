"""Target-aligned observation frames for the learned policy.

In the world frame, "pass the gap heading -x" and "pass it heading +x" are two
different skills for one shared network; in ``narrow_passage`` the policy
learned only one of them (docs/ppo/README.md, runs 10 and 13). Expressing every
agent's observation in a frame whose first axis points from its start towards
its target makes the two one skill.

The frame is fixed per agent and episode, from the observation at reset (the
direction of ``target_offset`` then), so it does not spin when the agent
reaches or circles its target. In 3D only the yaw is aligned (rotation about
z), so "up" stays up. Rotations act on every vector of the observation: own
``pos``, ``vel``, ``target_offset`` and every token's ``rel_pos`` and
``rel_vel``; scalars (time to go, social index, radius, mask) are unchanged,
and empty token slots (zeros) stay zero. A policy's action ``a_local`` is
turned back with ``R.T``.

``R`` has the local axes as rows, so ``v_local = R @ v_world``. Rotations are
written as elementwise products and sums in a fixed order (:func:`_rotate`),
not ``einsum`` or BLAS, so they give the same bits on every machine.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

FRAMES = ("world", "target")


def check_frame(frame: str) -> str:
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    return frame


def target_rotations(layout, obs: np.ndarray) -> np.ndarray:
    """``(B, d, d)`` rotations whose first row is the horizontal direction of each
    row's ``target_offset`` (identity where the offset's horizontal part is ~0)."""
    obs = np.atleast_2d(np.asarray(obs, np.float64))
    off = layout.unpack(obs)["target_offset"][:, :2]
    norm = np.sqrt(off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1])
    ok = norm > 1e-9
    c = np.where(ok, off[:, 0] / np.where(ok, norm, 1.0), 1.0)
    s = np.where(ok, off[:, 1] / np.where(ok, norm, 1.0), 0.0)
    R = np.zeros((obs.shape[0], layout.dim, layout.dim))
    R[:, 0, 0], R[:, 0, 1] = c, s
    R[:, 1, 0], R[:, 1, 1] = -s, c
    if layout.dim == 3:
        R[:, 2, 2] = 1.0
    return R


@lru_cache(maxsize=None)
def _vector_index(layout) -> np.ndarray:
    """``(n_vectors, d)`` flat indices of every d-vector of the observation:
    own pos, vel, target_offset, then each token's rel_pos and rel_vel."""
    d = layout.dim
    starts = [0, d, 2 * d]
    for off, count in ((layout.nbr_offset, layout.n_neighbors), (layout.obs_offset, layout.n_obstacles)):
        for k in range(count):
            base = off + k * layout.token_size
            starts += [base, base + d]
    return np.array(starts)[:, None] + np.arange(d)[None, :]


def vector_starts(layout) -> np.ndarray:
    """Flat index of the first entry of every d-vector of the observation (int64)."""
    return np.ascontiguousarray(_vector_index(layout)[:, 0], np.int64)


def _rotate(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``out[b, ..., i] = sum_j M[b, i, j] v[b, ..., j]``, summed in order of ``j``."""
    lead = (slice(None),) + (None,) * (v.ndim - 2)
    out = np.empty(np.broadcast_shapes(v.shape, v.shape[:-1] + (M.shape[1],)))
    for i in range(M.shape[1]):
        acc = M[lead + (i, 0)] * v[..., 0]
        for j in range(1, M.shape[2]):
            acc = acc + M[lead + (i, j)] * v[..., j]
        out[..., i] = acc
    return out


def to_frame(layout, obs: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Observations ``(B, size)`` expressed in the frames ``R`` ``(B, d, d)`` (a new array)."""
    obs = np.asarray(obs)
    idx = _vector_index(layout)
    out = np.atleast_2d(obs).astype(np.float64, copy=True)
    out[:, idx] = _rotate(np.asarray(R, np.float64), out[:, idx])
    return out.astype(obs.dtype).reshape(obs.shape)


def action_to_world(action: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Local actions ``(B, d)`` back to the world frame: ``R.T @ a``."""
    return _rotate(np.swapaxes(np.asarray(R, np.float64), 1, 2), np.asarray(action, np.float64))
