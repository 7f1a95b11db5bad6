"""Gymnasium wrappers for libraries that read the action mask from the observation."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray


class ActionMaskObservation(
    gym.Wrapper[dict[str, Any], Any, Any, Any], gym.utils.RecordConstructorArgs
):
    """The observation as ``{"observation": obs, "action_mask": mask}`` (a dict observation,
    ``obs_mode="state+pixels"``, gets the ``"action_mask"`` entry beside its own).

    ``mask`` is ``env.unwrapped.action_masks()``, a bool array over the ``2 N`` actions (True =
    valid), under the ``Box(0, 1, (2 N,), bool)`` space: the key where TorchRL's
    ``ActionMask`` transform and its ``MaskedCategorical`` find it once the env is wrapped in
    ``torchrl.envs.GymWrapper``. When no action is valid the episode is over, and the mask is
    all True (as in the batch env's autoreset step), so that samplers over the last
    observation stay defined; nothing acts on it.
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        n = int(env.action_space.n)  # type: ignore[attr-defined]
        inner = env.observation_space
        self._is_dict = isinstance(inner, spaces.Dict)
        entries = dict(inner.spaces) if isinstance(inner, spaces.Dict) else {"observation": inner}
        self.observation_space = spaces.Dict(
            {**entries, "action_mask": spaces.Box(0, 1, (n,), np.bool_)}
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        return self._with_mask(obs), info

    def step(self, action: Any) -> tuple[dict[str, Any], SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._with_mask(obs), reward, terminated, truncated, info

    def _with_mask(self, obs: Any) -> dict[str, Any]:
        mask: NDArray[np.bool_] = self.env.unwrapped.action_masks()  # type: ignore[attr-defined]
        if not mask.any():
            mask = np.ones_like(mask)
        return {**(obs if self._is_dict else {"observation": obs}), "action_mask": mask}
