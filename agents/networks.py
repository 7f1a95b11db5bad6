"""The slot-attention policy for MaskablePPO: ``forearm_push.networks`` (the network, which
the RLlib module shares) inside sb3-contrib's actor-critic."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

from forearm_push.networks import ContextValue, SlotAttention, SlotHead


class SlotEncoder(SlotAttention):
    """:class:`SlotAttention` as an SB3 features extractor (``features_dim`` is all SB3 reads
    of one; its parameter names are those the shipped agent was saved with)."""

    def __init__(
        self, observation_space: gym.spaces.Box, slots: int, embed_dim: int = 64,
        heads: int = 4, layers: int = 2,
    ) -> None:  # fmt: skip
        super().__init__(int(observation_space.shape[0]), slots, embed_dim, heads, layers)

    @property
    def features_dim(self) -> int:
        """The size of the features: ``(slots + 1) * embed_dim``."""
        return self.out_dim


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
