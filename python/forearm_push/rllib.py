"""RLlib (new API stack) on the Rust batch, with action masks (needs
``pip install forearm_push[rllib]``).

    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from forearm_push.rllib import ENV, MaskedSlotAttention, rllib_env_config

    config = (
        PPOConfig()
        .environment(ENV, env_config={"env": {"n_objects": [3, 6]}})
        .env_runners(num_env_runners=2, num_envs_per_env_runner=8, **rllib_env_config())
        .rl_module(rl_module_spec=RLModuleSpec(module_class=MaskedSlotAttention))
    )

``ENV`` (registered with ``ray.tune`` on import) makes one :class:`MaskedSortVectorEnv` per
env runner: the batch itself, taken as is by RLlib's ``VECTOR_ENTRY_POINT`` mode, observing
``{"action_mask", "observations"}``. The modules add ``log(mask)`` to their logits, so a
masked action is never sampled.

Seeding: RLlib's env creator gets no worker index, but every env runner resets its env once
with ``seed + worker_index`` (``config.debugging(seed=seed)``). The env maps that seed ``s``
to the disjoint block ``s * num_envs + i`` of single-env seeds, so env i of runner w replays
the single env reset with seed ``(seed + w) * num_envs + i``: runs with the same seed repeat
their episodes, and no two runners share one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis import ValueFunctionAPI
from ray.rllib.core.rl_module.rl_module import RLModule
from ray.rllib.core.rl_module.torch import TorchRLModule
from ray.rllib.utils.torch_utils import FLOAT_MIN
from ray.tune.registry import register_env

from forearm_push.config import ConfigLike
from forearm_push.networks import ContextValue, SlotAttention, SlotHead, mlp
from forearm_push.vector import SortVectorEnv

ENV = "forearm_push/RLlibSort-v0"
ENV_CONFIG_KEYS = ("env", "threads", "reward_scale", "num_envs")
MODULE_PATH = ("learner_group", "learner", "rl_module", DEFAULT_MODULE_ID)


class MaskedSortVectorEnv(SortVectorEnv):
    """:class:`~forearm_push.vector.SortVectorEnv` observing ``{"action_mask": float32 (2 N,),
    "observations": the state}``, the form RLlib's masking modules read, its rewards times
    ``reward_scale``. The masks come from the batch, computed in parallel in Rust. Reset with
    an integer seed ``s``, env i replays the single env reset with seed ``s * num_envs + i``
    (see the module docstring)."""

    def __init__(
        self,
        num_envs: int = 1,
        config: ConfigLike = None,
        threads: int = 0,
        reward_scale: float = 1.0,
        **overrides: Any,
    ) -> None:
        super().__init__(num_envs, config, threads, **overrides)
        if self.obs_mode != "state":
            raise ValueError(f"the RLlib env needs obs_mode 'state', not {self.obs_mode!r}")
        if not np.isfinite(reward_scale) or reward_scale <= 0:
            raise ValueError(f"reward_scale must be a positive number, got {reward_scale!r}")
        self.reward_scale = float(reward_scale)
        mask = gym.spaces.Box(0.0, 1.0, (self._n_actions,), np.float32)
        self.single_observation_space = gym.spaces.Dict(
            {"action_mask": mask, "observations": self.single_observation_space}
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:  # type: ignore[override]
        if isinstance(seed, int | np.integer):
            seed = [int(seed) * self.num_envs + i for i in range(self.num_envs)]
        obs, infos = super().reset(seed=seed, options=options)
        return self._with_masks(obs), infos

    def step(self, actions: Any) -> tuple[Any, ...]:  # type: ignore[override]
        obs, rewards, terminated, truncated, infos = super().step(actions)
        return self._with_masks(obs), rewards * self.reward_scale, terminated, truncated, infos

    def _with_masks(self, obs: NDArray[np.float32]) -> dict[str, NDArray[np.float32]]:
        return {"action_mask": self.action_masks().astype(np.float32), "observations": obs}


def make_env(env_config: dict[str, Any]) -> MaskedSortVectorEnv:
    """RLlib's env creator: ``env_config`` holds ``num_envs`` (from RLlib) and optionally
    ``env`` (the keys that differ from configs/paper.toml), ``threads`` (the batch's, default
    1: an env runner has one CPU) and ``reward_scale`` (default 1)."""
    unknown = set(env_config) - set(ENV_CONFIG_KEYS)
    if unknown:
        raise ValueError(f"unknown RLlib env_config keys {sorted(unknown)}: use {ENV_CONFIG_KEYS}")
    return MaskedSortVectorEnv(
        int(env_config.get("num_envs", 1)),
        env_config.get("env"),
        threads=int(env_config.get("threads", 1)),
        reward_scale=float(env_config.get("reward_scale", 1.0)),
    )


def rllib_env_config() -> dict[str, Any]:
    """The ``env_runners`` settings that hand RLlib the batch as is."""
    return {"gym_env_vectorize_mode": gym.VectorizeMode.VECTOR_ENTRY_POINT}


def masked_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``logits`` with ``log(mask)`` added, floored at RLlib's ``FLOAT_MIN``."""
    return logits + torch.clamp(torch.log(mask), min=FLOAT_MIN)


class MaskedModule(TorchRLModule, ValueFunctionAPI):
    """An actor-critic over the Dict observation: subclasses give ``features``, ``logits``
    and ``value`` of the state; the mask is applied to the logits here."""

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """What both heads read."""
        raise NotImplementedError

    def logits(self, features: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Unmasked action logits."""
        raise NotImplementedError

    def value(self, features: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """State values, shape (batch,)."""
        raise NotImplementedError

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        obs = batch[Columns.OBS]
        features = self.features(obs["observations"])
        logits = masked_logits(self.logits(features, obs["observations"]), obs["action_mask"])
        return {Columns.ACTION_DIST_INPUTS: logits, Columns.EMBEDDINGS: features}

    def compute_values(
        self, batch: dict[str, Any], embeddings: torch.Tensor | None = None
    ) -> torch.Tensor:
        obs = batch[Columns.OBS]["observations"]
        return self.value(self.features(obs) if embeddings is None else embeddings, obs)


class MaskedMLP(MaskedModule):
    """Separate policy and value MLPs (tanh, as SB3's MlpPolicy) over the state;
    ``model_config``: ``net_arch`` (default [256, 256])."""

    def setup(self) -> None:
        size = int(self.observation_space["observations"].shape[0])
        widths = [size, *self.model_config.get("net_arch", [256, 256])]
        self.pi = mlp(widths, int(self.action_space.n), out_gain=0.01)
        self.vf = mlp(widths, 1, out_gain=1.0)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return obs

    def logits(self, features: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return self.pi(obs)

    def value(self, features: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return self.vf(obs).squeeze(-1)


class MaskedSlotAttention(MaskedModule):
    """The slot-attention actor-critic of the shipped SB3 agent (``forearm_push.networks``):
    shared encoder, per-slot head, value from the context; ``model_config``: ``embed_dim``,
    ``heads``, ``layers`` (default 64, 4, 2). Needs the goal-relative state."""

    def setup(self) -> None:
        size = int(self.observation_space["observations"].shape[0])
        slots = int(self.action_space.n) // 2
        embed_dim = int(self.model_config.get("embed_dim", 64))
        self.encoder = SlotAttention(
            size, slots, embed_dim, int(self.model_config.get("heads", 4)),
            int(self.model_config.get("layers", 2)),
        )  # fmt: skip
        self.head = SlotHead(slots, embed_dim)
        self.vf = ContextValue(slots, embed_dim)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs)

    def logits(self, features: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return self.head(features)

    def value(self, features: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        return self.vf(features).squeeze(-1)


def load_module(path: str | Path) -> RLModule:
    """The module of an ``Algorithm.save_to_path`` checkpoint, or of a module checkpoint
    directory."""
    path = Path(path)
    module_dir = path.joinpath(*MODULE_PATH)
    if not module_dir.is_dir():
        module_dir = path
    if not (module_dir / "module_state.pkl").is_file():
        raise FileNotFoundError(f"{str(path)!r} holds no RLlib module checkpoint")
    return RLModule.from_checkpoint(module_dir.resolve())


MODULES: dict[str, type[MaskedModule]] = {"mlp": MaskedMLP, "slot_attention": MaskedSlotAttention}


class ModulePolicy:
    """A trained RLlib module as a policy with SB3's ``predict`` (the argmax of its masked
    logits), for ``forearm_push.experiment`` and ``agents.evaluate``."""

    uses_masks = True

    def __init__(self, module: RLModule) -> None:
        self.module = module
        self.module.eval()

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> ModulePolicy:
        """The policy of a checkpoint (see :func:`load_module`)."""
        return cls(load_module(path))

    def predict(
        self,
        observation: NDArray[np.float32],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
        action_masks: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[np.int64], Any]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        if action_masks is None:
            raise ValueError("the RLlib policy needs action_masks")
        masks = np.asarray(action_masks, dtype=np.float32)
        batch = {
            Columns.OBS: {
                "observations": torch.as_tensor(obs.reshape(-1, obs.shape[-1])),
                "action_mask": torch.as_tensor(masks.reshape(-1, masks.shape[-1])),
            }
        }
        with torch.no_grad():
            logits = self.module.forward_inference(batch)[Columns.ACTION_DIST_INPUTS]
        if deterministic:
            actions = logits.argmax(-1)
        else:
            actions = torch.distributions.Categorical(logits=logits).sample()
        out = actions.numpy().astype(np.int64)
        return (out[0] if single else out), state


register_env(ENV, make_env)
