"""SAMARL-style features extractor: own token as query, masked attention over
neighbour tokens (which carry their social index) and obstacle tokens.

Input: the flat observation of :mod:`stt_env.sensing` (``ObsLayout``)::

    own (3d+2): pos, vel, target_offset, time_to_go, social
    K neighbour tokens (2d+2): rel_pos, rel_vel, social, mask
    M obstacle tokens  (2d+2): rel_pos, rel_vel, radius, mask

Network::

    q   = MLP_own(own / scales)                                   (E)
    k_j = MLP_nbr([rel_pos/ps, rel_vel/vs, social, |rel_pos|/ps])  (E) per neighbour
    k_j = MLP_obs([rel_pos/ps, rel_vel/vs, radius/ps, surface gap/ps]) per obstacle
    a   = MultiHeadAttention(query=q, keys=[null, k_1..], key_padding_mask=~mask)
    features = concat(q, a)                                        (2E)

The learned ``null`` key is always present, so a step where nothing is sensed
(all slots masked) attends to it instead of producing NaN.
The layout sizes come in through ``features_extractor_kwargs`` (``dim``,
``n_neighbors``, ``n_obstacles``) and are checked against the observation space.
"""

from __future__ import annotations

import gymnasium
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn


def _mlp(inp: int, width: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inp, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())


class SocialAttentionExtractor(BaseFeaturesExtractor):
    def __init__(self, observation_space: gymnasium.spaces.Box, dim: int, n_neighbors: int,
                 n_obstacles: int, embed_dim: int = 64, n_heads: int = 4, pos_scale: float = 5.0,
                 vel_scale: float = 3.0, time_scale: float = 10.0):
        d, K, M = int(dim), int(n_neighbors), int(n_obstacles)
        own, tok = 3 * d + 2, 2 * d + 2
        expected = own + (K + M) * tok
        if observation_space.shape != (expected,):
            raise ValueError(f"observation space {observation_space.shape} does not match the layout "
                             f"dim={d}, n_neighbors={K}, n_obstacles={M} (size {expected})")
        if embed_dim % n_heads:
            raise ValueError("embed_dim must be a multiple of n_heads")
        super().__init__(observation_space, features_dim=2 * int(embed_dim))
        self.dim, self.n_neighbors, self.n_obstacles = d, K, M
        self.own_size, self.token_size = own, tok
        self.pos_scale, self.vel_scale = float(pos_scale), float(vel_scale)
        E = int(embed_dim)
        own_scale = [1 / pos_scale] * d + [1 / vel_scale] * d + [1 / pos_scale] * d + [1 / time_scale, 1.0]
        self.register_buffer("own_scale", th.tensor(own_scale, dtype=th.float32))
        self.own_net = _mlp(own, E)
        self.nbr_net = _mlp(2 * d + 2, E) if K else None
        self.obs_net = _mlp(2 * d + 2, E) if M else None
        self.null_key = nn.Parameter(th.zeros(1, 1, E))
        self.attn = nn.MultiheadAttention(E, int(n_heads), batch_first=True)

    def _tokens(self, obs: th.Tensor, offset: int, count: int, obstacle: bool):
        d, B = self.dim, obs.shape[0]
        tok = obs[:, offset: offset + count * self.token_size].reshape(B, count, self.token_size)
        rel_pos = tok[..., :d] / self.pos_scale
        rel_vel = tok[..., d: 2 * d] / self.vel_scale
        scalar = tok[..., 2 * d: 2 * d + 1]
        mask = tok[..., 2 * d + 1] > 0.5
        dist = th.linalg.vector_norm(rel_pos, dim=-1, keepdim=True)
        if obstacle:  # radius in length units; distance to the surface
            scalar = scalar / self.pos_scale
            dist = dist - scalar
        feat = th.cat([rel_pos, rel_vel, scalar, dist], dim=-1)
        return feat, mask

    def forward(self, observations: th.Tensor) -> th.Tensor:
        obs = observations.float()
        B = obs.shape[0]
        q = self.own_net(obs[:, : self.own_size] * self.own_scale)
        keys = [self.null_key.expand(B, 1, -1)]
        pads = [th.zeros(B, 1, dtype=th.bool, device=obs.device)]
        if self.nbr_net is not None:
            feat, mask = self._tokens(obs, self.own_size, self.n_neighbors, obstacle=False)
            keys.append(self.nbr_net(feat))
            pads.append(~mask)
        if self.obs_net is not None:
            off = self.own_size + self.n_neighbors * self.token_size
            feat, mask = self._tokens(obs, off, self.n_obstacles, obstacle=True)
            keys.append(self.obs_net(feat))
            pads.append(~mask)
        kv = th.cat(keys, dim=1)
        pad = th.cat(pads, dim=1)
        att, _ = self.attn(q.unsqueeze(1), kv, kv, key_padding_mask=pad, need_weights=False)
        return th.cat([q, att.squeeze(1)], dim=-1)


def extractor_kwargs(layout, **overrides) -> dict:
    """``features_extractor_kwargs`` for an env's ``obs_layout``."""
    return {"dim": layout.dim, "n_neighbors": layout.n_neighbors,
            "n_obstacles": layout.n_obstacles, **overrides}
