"""Any layout, one checkpoint: an env's observation re-packed into the layout a
network was trained on.

An env's flat observation (:class:`stt_env.sensing.ObsLayout`) has ``K_env``
neighbour and ``M_env`` obstacle token slots, nearest first; a checkpoint was
trained with ``K_train`` and ``M_train``. :func:`repack` copies the own block,
the ``min(K_env, K_train)`` nearest neighbour tokens and the
``min(M_env, M_train)`` nearest obstacle tokens into the training layout and
leaves the other slots zero, i.e. mask 0: the attention of
:class:`~policies.ppo.extractor.SocialAttentionExtractor` ignores them. So a
checkpoint trained with K = 6 runs at any ``n_agents`` (an env with fewer
neighbour slots fills fewer) and on any ``obs_neighbors`` / ``obs_obstacles``,
seeing at most the K_train nearest neighbours and M_train nearest obstacles it
was trained on. Only the world (``dim``) must match.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=None)
def _index(src, dst) -> tuple[np.ndarray, np.ndarray]:
    """Flat ``(src_index, dst_index)`` pairs that carry ``src``'s entries into ``dst``."""
    if src.dim != dst.dim:
        raise ValueError(f"layouts of different worlds: {src.dim}D observation, {dst.dim}D network")
    tok = src.token_size
    pairs = [np.arange(src.own_size)] * 2
    pieces_src, pieces_dst = [pairs[0]], [pairs[1]]
    for s_off, d_off, count in ((src.nbr_offset, dst.nbr_offset, min(src.n_neighbors, dst.n_neighbors)),
                                (src.obs_offset, dst.obs_offset, min(src.n_obstacles, dst.n_obstacles))):
        pieces_src.append(s_off + np.arange(count * tok))
        pieces_dst.append(d_off + np.arange(count * tok))
    return np.concatenate(pieces_src), np.concatenate(pieces_dst)


def repack_index(src, dst) -> tuple[np.ndarray, np.ndarray]:
    """Flat ``(src_index, dst_index)`` int64 arrays: entry ``src_index[i]`` of a row in
    layout ``src`` goes to ``dst_index[i]`` of a zero row in layout ``dst``."""
    if src == dst:
        idx = np.arange(src.size, dtype=np.int64)
        return idx, idx
    s, d = _index(src, dst)
    return s.astype(np.int64), d.astype(np.int64)


def repack(obs: np.ndarray, src, dst) -> np.ndarray:
    """Observations ``(B, src.size)`` in layout ``src`` as ``(B, dst.size)`` in layout
    ``dst`` (a new array; the same array when the layouts are equal)."""
    obs = np.asarray(obs)
    if src == dst:
        return obs
    if obs.shape[-1] != src.size:
        raise ValueError(f"observation has {obs.shape[-1]} entries, layout {src} expects {src.size}")
    s, d = _index(src, dst)
    out = np.zeros(obs.shape[:-1] + (dst.size,), obs.dtype)
    out[..., d] = obs[..., s]
    return out
