"""Torch networks over the goal-relative state (needs torch), shared by the agents' SB3
policy (``agents/networks.py``) and the RLlib modules (``forearm_push.rllib``).

The flat state vector gives every slot its own input weights, so an MLP must learn each slot
separately and has never seen a slot that was always empty in training. Here every present
object becomes a token (its slot features, its own goal and the other goal), tokens attend to
each other (what is in the way of a push), and one shared head scores pick and push of each
token. The network is equivariant to slot order and defined for any object count.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn

GOAL_FEATURES = 6


class SlotAttention(nn.Module):
    """Tokens per slot through ``layers`` self-attention blocks; the output is the tokens
    then their mean over present objects, flattened: ``(slots + 1) * embed_dim``."""

    def __init__(
        self, obs_size: int, slots: int, embed_dim: int = 64, heads: int = 4, layers: int = 2
    ) -> None:
        if (obs_size - GOAL_FEATURES) % slots:
            raise ValueError(f"observation of {obs_size} floats does not split into {slots} slots")
        super().__init__()
        self.slots, self.slot_len = slots, (obs_size - GOAL_FEATURES) // slots
        self.out_dim = (slots + 1) * embed_dim
        self.embed = nn.Sequential(
            nn.Linear(self.slot_len + 4, embed_dim), nn.ReLU(), nn.Linear(embed_dim, embed_dim)
        )
        block = nn.TransformerEncoderLayer(
            embed_dim, heads, dim_feedforward=2 * embed_dim, dropout=0.0, batch_first=True
        )
        self.attend = nn.TransformerEncoder(block, layers, enable_nested_tensor=False)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        b = observations.shape[0]
        objects = observations[:, : self.slots * self.slot_len].reshape(b, self.slots, -1)
        goals = observations[:, self.slots * self.slot_len :].reshape(b, 1, 2, 3)[..., :2]
        red, blue = objects[..., 2:3], objects[..., 3:4]
        own = red * goals[:, :, 0] + blue * goals[:, :, 1]
        other = red * goals[:, :, 1] + blue * goals[:, :, 0]
        present = (red + blue).squeeze(-1) > 0.5
        # A row with no object (never observed in the task) would make attention undefined.
        present[:, 0] |= ~present.any(dim=1)
        tokens = self.embed(torch.cat([objects, own, other], dim=-1))
        tokens = self.attend(tokens, src_key_padding_mask=~present)
        weight = present.unsqueeze(-1).to(tokens.dtype)
        context = (tokens * weight).sum(1) / weight.sum(1)
        return torch.cat([tokens.flatten(1), context], dim=1)


class SlotHead(nn.Module):
    """Pick and push logits of every slot from its token and the context, ordered as the
    action space: all picks, then all pushes."""

    def __init__(self, slots: int, embed_dim: int) -> None:
        super().__init__()
        self.slots, self.embed_dim = slots, embed_dim
        self.score = nn.Sequential(
            nn.Linear(2 * embed_dim, embed_dim), nn.ReLU(), nn.Linear(embed_dim, 2)
        )
        nn.init.orthogonal_(self.score[-1].weight, gain=0.01)
        nn.init.zeros_(self.score[-1].bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        tokens = features[:, : self.slots * self.embed_dim].reshape(-1, self.slots, self.embed_dim)
        context = features[:, self.slots * self.embed_dim :].unsqueeze(1)
        pair = torch.cat([tokens, context.expand(-1, self.slots, -1)], dim=-1)
        return self.score(pair).transpose(1, 2).flatten(1)


class ContextValue(nn.Module):
    """The state value from the context alone."""

    def __init__(self, slots: int, embed_dim: int) -> None:
        super().__init__()
        self.start = slots * embed_dim
        self.value = nn.Sequential(
            nn.Linear(embed_dim, embed_dim), nn.ReLU(), nn.Linear(embed_dim, 1)
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.value(features[:, self.start :])


def mlp(sizes: list[int], out: int, out_gain: float) -> nn.Sequential:
    """Linear layers of widths ``sizes`` with tanh between them (SB3's MlpPolicy), then a
    linear output of ``out``; orthogonal init, the output layer's with ``out_gain``."""
    layers: list[nn.Module] = []
    for width_in, width_out in itertools.pairwise(sizes):
        layers += [nn.Linear(width_in, width_out), nn.Tanh()]
    layers.append(nn.Linear(sizes[-1], out))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            last = layer is layers[-1]
            nn.init.orthogonal_(layer.weight, gain=out_gain if last else 2**0.5)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)
