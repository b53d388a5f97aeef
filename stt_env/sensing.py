"""Sensing: pairwise geometry once per step, and the flat observation vectors.

Each agent observes, in one float32 vector of fixed size (identical for every
agent, so one network can be shared across agents):

  own block:  pos (d), vel (d), target_offset = target - pos (d),
              time_to_go = t_c - t (1), social (1)
  K neighbour tokens, nearest first:  rel_pos (d), rel_vel (d), social (1), mask (1)
  M obstacle tokens, nearest first:   rel_pos (d), rel_vel (d), radius (1), mask (1)

``rel`` is other minus self. A neighbour is sensed when its centre is within
``sensing_range`` of the agent's centre; an obstacle when its surface is
(``||p - o|| - r_o <= sensing_range``). Ties are broken by index. Empty slots
are zero with mask 0. The observation builder is one numba kernel over a
uniform-grid neighbour search (compiled on first use, cached on disk).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .spatial import neighbours_within, sort_row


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
    """Per-agent quantities of one instant, computed once and shared by sensing,
    monitoring and rewards.

    Clearances (distance minus radii) are taken over the pairs within
    ``max(sensing_range, 2 max rho + comfort)`` for agents and
    ``sensing_range`` of the surface for obstacles; ``+inf`` when there is none
    (no neighbour that close). Pairs are found with a uniform grid
    (:mod:`stt_env.spatial`), so a step costs O(n x neighbours).
    """

    clearance_aa: np.ndarray  # (n,) min_l ||p_k - p_l|| - rho_k - rho_l
    clearance_ao: np.ndarray  # (n,) min_j ||p_k - o_j|| - r_o,j - rho_k
    obs: np.ndarray  # (n, layout.size) float32 observation vectors
    # (n,) sum_l s_k/(s_k + s_l) max(0, comfort - gap_kl): the agent's share of the
    # closeness of its neighbours, split as the paper's SIF splits avoidance effort
    # (eq. SIF)
    discomfort: np.ndarray
    # (n,) sum_j max(0, comfort - gap_kj) over obstacles: all the agent's to avoid.
    # Kept apart from the social term so that a reward can weigh them differently
    # (a narrow channel's walls are close to everyone who uses it)
    obstacle_discomfort: np.ndarray


@njit(cache=True, inline="always")  # once per token: a call would cost more than the copy
def _token(out, i, base, p, v, p_other, v_other, scalar):
    """One token of row i: relative position and velocity, social index or radius, mask."""
    d = p.shape[0]
    for a in range(d):
        out[i, base + a] = p_other[a] - p[a]
        out[i, base + d + a] = v_other[a] - v[a]
    out[i, base + 2 * d] = scalar
    out[i, base + 2 * d + 1] = 1.0


@njit(cache=True)
def _sense(pos, vel, target, time_to_go, social, rho, obs_pos, obs_vel, obs_radius,
           sensing_range, contact_range, comfort, K, M, token, out, clear_aa, clear_ao, discomfort,
           obstacle_discomfort):
    n, d = pos.shape
    m = obs_pos.shape[0]
    for i in range(n):
        for a in range(d):
            out[i, a] = pos[i, a]
            out[i, d + a] = vel[i, a]
            out[i, 2 * d + a] = target[i, a] - pos[i, a]
        out[i, 3 * d] = time_to_go[i]
        out[i, 3 * d + 1] = social[i]
    own = 3 * d + 2
    out[:, own:] = 0.0
    # agents: CSR rows sorted by (distance, index); the row contains i itself
    offsets, index, dist = neighbours_within(pos, pos, max(sensing_range, contact_range),
                                             max(sensing_range, contact_range))
    for i in range(n):
        clear_aa[i] = np.inf
        discomfort[i] = 0.0
        slot = 0
        for s in range(offsets[i], offsets[i + 1]):
            j = index[s]
            if j == i:
                continue
            gap = dist[s] - rho[i] - rho[j]
            if gap < clear_aa[i]:
                clear_aa[i] = gap
            if gap < comfort:
                discomfort[i] += social[i] / (social[i] + social[j]) * (comfort - gap)
            if slot < K and dist[s] <= sensing_range:
                _token(out, i, own + slot * token, pos[i], vel[i], pos[j], vel[j], social[j])
                slot += 1
    # obstacles: sensed by surface distance ||p - o|| - r_o <= sensing_range
    for i in range(n):
        clear_ao[i] = np.inf
        obstacle_discomfort[i] = 0.0
    if m == 0:
        return
    r_max = obs_radius.max()
    offsets, index, dist = neighbours_within(pos, obs_pos, sensing_range + r_max,
                                             sensing_range + r_max)
    surf = np.empty(offsets[n] - offsets[0])
    for i in range(n):
        lo, hi = offsets[i], offsets[i + 1]
        for s in range(lo, hi):
            surf[s] = dist[s] - obs_radius[index[s]]
        sort_row(surf, index, lo, hi)  # by surface distance, not centre distance
        slot = 0
        for s in range(lo, hi):
            if surf[s] > sensing_range:
                break
            j = index[s]
            if surf[s] - rho[i] < clear_ao[i]:
                clear_ao[i] = surf[s] - rho[i]
            if surf[s] - rho[i] < comfort:
                obstacle_discomfort[i] += comfort - (surf[s] - rho[i])
            if slot < M:
                _token(out, i, own + (K + slot) * token, pos[i], vel[i], obs_pos[j], obs_vel[j],
                       obs_radius[j])
                slot += 1


def sense(layout: ObsLayout, t: float, pos, vel, target, t_c, social, body_radius,
          obs_pos, obs_vel, obs_radius, sensing_range: float, comfort: float = 0.0) -> Geometry:
    """Observations of all agents, their clearances and social discomfort within
    ``comfort`` (see :class:`Geometry`), one compiled pass."""
    n = pos.shape[0]
    out = np.empty((n, layout.size), dtype=np.float32)
    clear_aa, clear_ao, discomfort, obstacle_discomfort = (np.empty(n) for _ in range(4))
    # pairs that can touch or be uncomfortable must be found even beyond the sensing range
    contact_range = 2.0 * float(body_radius.max()) + float(comfort) if n else 0.0
    _sense(np.ascontiguousarray(pos, dtype=np.float64), np.ascontiguousarray(vel, dtype=np.float64),
           target, np.asarray(t_c - t, dtype=np.float64), social, body_radius,
           np.ascontiguousarray(obs_pos, dtype=np.float64),
           np.ascontiguousarray(obs_vel, dtype=np.float64), obs_radius, float(sensing_range),
           contact_range, float(comfort), layout.n_neighbors, layout.n_obstacles, layout.token_size,
           out, clear_aa, clear_ao, discomfort, obstacle_discomfort)
    return Geometry(clear_aa, clear_ao, out, discomfort, obstacle_discomfort)
