"""Sensing: pairwise geometry once per step, and the flat observation vectors.

Each agent observes, in one float32 vector of fixed size (identical for every
agent, so one network can be shared across agents):

  own block:  pos (d), vel (d), target_offset = target - pos (d),
              time_to_go = t_c - t (1), social (1)
  K neighbour tokens, nearest first:  rel_pos (d), rel_vel (d), social (1), mask (1)
  M obstacle tokens, nearest first:   rel_pos (d), rel_vel (d), radius (1), mask (1)

``rel`` is other minus self. A neighbour is sensed when its centre is within
``sensing_range`` of the agent's centre; an obstacle when its surface is
(``||p - o|| - r_o <= sensing_range``). Empty slots are zero with mask 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObsLayout:
    """Where each named field lives in the flat observation vector."""

    dim: int
    n_neighbors: int
    n_obstacles: int

    @property
    def token_size(self) -> int:
        return 2 * self.dim + 2

    @property
    def own_size(self) -> int:
        return 3 * self.dim + 2

    @property
    def nbr_offset(self) -> int:
        return self.own_size

    @property
    def obs_offset(self) -> int:
        return self.own_size + self.n_neighbors * self.token_size

    @property
    def size(self) -> int:
        return self.obs_offset + self.n_obstacles * self.token_size

    def unpack(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Named views (no copies) of one observation ``(size,)`` or a batch ``(B, size)``."""
        obs = np.asarray(obs)
        if obs.shape[-1] != self.size:
            raise ValueError(f"observation has {obs.shape[-1]} entries, layout expects {self.size}")
        d, lead = self.dim, obs.shape[:-1]
        out = {
            "pos": obs[..., 0:d],
            "vel": obs[..., d : 2 * d],
            "target_offset": obs[..., 2 * d : 3 * d],
            "time_to_go": obs[..., 3 * d : 3 * d + 1],
            "social": obs[..., 3 * d + 1 : 3 * d + 2],
        }
        for prefix, off, count, scalar in (
            ("nbr", self.nbr_offset, self.n_neighbors, "social"),
            ("obs", self.obs_offset, self.n_obstacles, "radius"),
        ):
            tok = obs[..., off : off + count * self.token_size].reshape(lead + (count, self.token_size))
            out[f"{prefix}_tokens"] = tok
            out[f"{prefix}_rel_pos"] = tok[..., 0:d]
            out[f"{prefix}_rel_vel"] = tok[..., d : 2 * d]
            out[f"{prefix}_{scalar}"] = tok[..., 2 * d]
            out[f"{prefix}_mask"] = tok[..., 2 * d + 1]
        return out


@dataclass
class Geometry:
    """Pairwise quantities of one instant, computed once and shared by sensing,
    monitoring and rewards."""

    dist_aa: np.ndarray  # (n, n) centre distances, +inf on the diagonal
    surf_ao: np.ndarray  # (n, m) ||p - o|| - r_o
    clearance_aa: np.ndarray  # (n,) min_l ||p_k - p_l|| - rho_k - rho_l (+inf if alone)
    clearance_ao: np.ndarray  # (n,) min_j ||p_k - o_j|| - r_o,j - rho_k (+inf if none)


def pairwise_geometry(pos, body_radius, obs_pos, obs_radius) -> Geometry:
    n = pos.shape[0]
    diff = pos[None, :, :] - pos[:, None, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    dist[np.diag_indices(n)] = np.inf
    gap = dist - body_radius[:, None] - body_radius[None, :]
    clear_aa = gap.min(axis=1) if n > 1 else np.full(n, np.inf)
    if obs_pos.shape[0]:
        od = obs_pos[None, :, :] - pos[:, None, :]
        surf = np.sqrt(np.einsum("ijk,ijk->ij", od, od)) - obs_radius[None, :]
        clear_ao = surf.min(axis=1) - body_radius
    else:
        surf = np.zeros((n, 0))
        clear_ao = np.full(n, np.inf)
    return Geometry(dist, surf, clear_aa, clear_ao)


def _nearest(dist: np.ndarray, count: int, sensing_range: float):
    """Indices ``(n, count)`` of the ``count`` smallest entries per row, sorted
    (ties by index), and the mask of those within range; slots beyond the row
    length are masked."""
    n, cols = dist.shape
    take = min(count, cols)
    if take == 0:
        return np.zeros((n, count), dtype=np.int64), np.zeros((n, count), dtype=bool)
    rows = np.arange(n)[:, None]
    if take < cols and cols > 64:  # partial selection pays off only for long rows
        part = np.argpartition(dist, take - 1, axis=1)[:, :take]
        idx = part[rows, np.argsort(dist[rows, part], axis=1, kind="stable")]
    else:
        idx = np.argsort(dist, axis=1, kind="stable")[:, :take]
    mask = dist[rows, idx] <= sensing_range
    if take < count:
        pad = count - take
        idx = np.concatenate([idx, np.zeros((n, pad), dtype=idx.dtype)], axis=1)
        mask = np.concatenate([mask, np.zeros((n, pad), dtype=bool)], axis=1)
    return idx, mask


def build_observations(layout: ObsLayout, geom: Geometry, t: float, pos, vel, target, t_c,
                       social, obs_pos, obs_vel, obs_radius, sensing_range: float,
                       out: np.ndarray | None = None) -> np.ndarray:
    """All agents' observation vectors, ``(n, layout.size)`` float32."""
    n, d = pos.shape
    if out is None:
        out = np.empty((n, layout.size), dtype=np.float32)
    out[:, 0:d] = pos
    out[:, d : 2 * d] = vel
    out[:, 2 * d : 3 * d] = target - pos
    out[:, 3 * d] = t_c - t
    out[:, 3 * d + 1] = social
    blocks = (
        (layout.nbr_offset, layout.n_neighbors, geom.dist_aa, pos, vel, social),
        (layout.obs_offset, layout.n_obstacles, geom.surf_ao, obs_pos, obs_vel, obs_radius),
    )
    for off, count, dist, other_pos, other_vel, scalar in blocks:
        if count == 0:
            continue
        tok = out[:, off : off + count * layout.token_size].reshape(n, count, layout.token_size)
        idx, mask = _nearest(dist, count, sensing_range)
        if other_pos.shape[0] == 0:
            tok[:] = 0.0
            continue
        m = mask[..., None]
        tok[..., 0:d] = (other_pos[idx] - pos[:, None, :]) * m
        tok[..., d : 2 * d] = (other_vel[idx] - vel[:, None, :]) * m
        tok[..., 2 * d] = scalar[idx] * mask
        tok[..., 2 * d + 1] = mask
    return out
