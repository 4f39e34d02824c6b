"""Permutation-invariant encoders over every observed pedestrian (``dqn.encoder``).

An MLP over the flat observation sees the K nearest pedestrians in slots whose order is
distance; a set encoder embeds each present pedestrian with the same weights and pools
them, so the order does not matter, absent slots count for nothing, and K can grow
(``observation.pedestrians``) without a wider first layer.

``deep-sets``      phi(pedestrian) for each present slot, summed and maxed (Zaheer et al. 2017).
``ego-attention``  the ego's embedding queries the embeddings of the ego and the present
                   pedestrians (multi-head attention), as in rl-agents' EgoAttentionNetwork
                   (Leurent and Mercat 2019); the ego is always there, so the set is never empty.

Both read hcdqn's observation layout (``hcdqn.interface``: the ego fields, then one slot per
pedestrian, ``present`` first); inputs an agent appends after the observation (dqn-svo's angle)
join the ego's features. The Q head over the pooled features is an MLP or dueling head.
"""

from __future__ import annotations

import torch
from torch import nn

from hcdqn.errors import ConfigError
from hcdqn.interface import LAYOUTS, PEDESTRIAN_FIELDS, layout_of_size

ENCODERS = ("mlp", "deep-sets", "ego-attention")
SLOT = len(PEDESTRIAN_FIELDS)
PRESENT = PEDESTRIAN_FIELDS.index("present")


def pedestrian_slots(obs_dim: int, encoder: str) -> tuple[int, int]:
    """(ego fields, K) of an observation of `obs_dim` entries, or a one-line error if it is not hcdqn's layout."""
    layout = layout_of_size(obs_dim)
    if layout is None:
        egos = " or ".join(str(len(fields)) for fields in LAYOUTS.values())
        raise ConfigError(
            f"dqn.encoder = {encoder!r} is invalid for observations of size {obs_dim}; allowed: 'mlp' (a set encoder "
            f"reads hcdqn's layout: {egos} ego fields, then {SLOT} per pedestrian)"
        )
    version, k = layout
    return len(LAYOUTS[version]), k


class PedestrianSetEncoder(nn.Module):
    """Observation (plus appended inputs) -> a fixed-width feature vector, invariant to the
    order of the pedestrian slots."""

    def __init__(self, obs_dim: int, input_dim: int, kind: str, width: int = 64, heads: int = 2) -> None:
        super().__init__()
        self.kind = kind
        self.ego_dim, self.k = pedestrian_slots(obs_dim, kind)
        self.obs_dim, self.extra = obs_dim, input_dim - obs_dim
        ego_in = self.ego_dim + self.extra
        self.ego = nn.Sequential(nn.Linear(ego_in, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())
        self.pedestrian = nn.Sequential(nn.Linear(SLOT, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())
        if kind == "ego-attention":
            if width % heads:
                raise ConfigError(f"dqn.attention_heads = {heads} is invalid; allowed: a divisor of dqn.encoder_width ({width})")
            self.attention = nn.MultiheadAttention(width, heads, batch_first=True)
            self.width = 2 * width  # the ego's own embedding and what it attends to
        else:
            self.width = 3 * width  # the ego's embedding, the sum and the max over pedestrians

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        ego_in = torch.cat((x[:, : self.ego_dim], x[:, self.obs_dim :]), dim=1)
        slots = x[:, self.ego_dim : self.obs_dim].reshape(-1, self.k, SLOT)  # -1: a traced network takes any batch
        present = slots[:, :, PRESENT] > 0.5  # (batch, K)
        ego = self.ego(ego_in)
        peds = self.pedestrian(slots)
        if self.kind == "ego-attention":
            entities = torch.cat((ego.unsqueeze(1), peds), dim=1)
            ignore = torch.cat((torch.zeros_like(present[:, :1]), ~present), dim=1)
            attended, _ = self.attention(ego.unsqueeze(1), entities, entities, key_padding_mask=ignore, need_weights=False)
            return torch.cat((ego, attended.squeeze(1)), dim=1)
        mask = present.unsqueeze(2).to(peds.dtype)
        pooled_sum = (peds * mask).sum(dim=1)
        pooled_max = (peds * mask).amax(dim=1)  # embeddings are >= 0 (ReLU), so absent slots (0) never win
        return torch.cat((ego, pooled_sum, pooled_max), dim=1)


class SetQNetwork(nn.Module):
    """A set encoder, then a Q head (``head``: an MLP or dueling network over its features)."""

    def __init__(self, encoder: PedestrianSetEncoder, head: nn.Module) -> None:
        super().__init__()
        self.encoder, self.head = encoder, head

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(x))
