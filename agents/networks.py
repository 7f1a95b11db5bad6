"""A policy shared across object slots, for MaskablePPO.

The flat state vector gives every slot its own input weights, so an MLP must learn each slot
separately and has never seen a slot that was always empty in training. Here every present
object becomes a token (its slot features, its own goal and the other goal), tokens attend to
each other (what is in the way of a push), and one shared head scores pick and push of each
token. The policy is equivariant to slot order and defined for any object count.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

GOAL_FEATURES = 6


class SlotEncoder(BaseFeaturesExtractor):
    """Tokens per slot through ``layers`` self-attention blocks; features are the tokens then
    their mean over present objects, flattened: ``(slots + 1) * embed_dim``."""

    def __init__(
        self, observation_space: gym.spaces.Box, slots: int, embed_dim: int = 64,
        heads: int = 4, layers: int = 2,
    ) -> None:  # fmt: skip
        size = int(observation_space.shape[0])
        if (size - GOAL_FEATURES) % slots:
            raise ValueError(f"observation of {size} floats does not split into {slots} slots")
        super().__init__(observation_space, (slots + 1) * embed_dim)
        self.slots, self.slot_len = slots, (size - GOAL_FEATURES) // slots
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


class SlotPolicy(MaskableActorCriticPolicy):
    """MaskablePPO's actor-critic with :class:`SlotEncoder` features, :class:`SlotHead`
    logits and :class:`ContextValue`; ``policy_kwargs``: ``slots``, ``embed_dim``, ``heads``,
    ``layers``."""

    def __init__(
        self, *args: Any, slots: int, embed_dim: int = 64, heads: int = 4, layers: int = 2,
        **kwargs: Any,
    ) -> None:  # fmt: skip
        self.slots, self.embed_dim, self.heads, self.layers = slots, embed_dim, heads, layers
        kwargs.update(
            features_extractor_class=SlotEncoder,
            features_extractor_kwargs={
                "slots": slots, "embed_dim": embed_dim, "heads": heads, "layers": layers,
            },
            net_arch={"pi": [], "vf": []},
        )  # fmt: skip
        super().__init__(*args, **kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        # What SlotPolicy.load needs: its own arguments, not the ones it derives from them.
        data = super()._get_constructor_parameters()
        for derived in ("net_arch", "features_extractor_class", "features_extractor_kwargs"):
            data.pop(derived, None)
        data.update(slots=self.slots, embed_dim=self.embed_dim, heads=self.heads,
                    layers=self.layers)  # fmt: skip
        return data

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        # The shared per-slot head and the context value replace the linear ones; the
        # optimizer is rebuilt so that it holds their parameters.
        self.action_net = SlotHead(self.slots, self.embed_dim)
        self.value_net = ContextValue(self.slots, self.embed_dim)
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )
