"""Registration of the environment ids with Gymnasium."""

from __future__ import annotations

import tomllib

import gymnasium as gym

from forearm_push._core import Config

SORT_V0 = "forearm_push/Sort-v0"


def register_envs() -> None:
    """Register ``forearm_push/Sort-v0`` (idempotent)."""
    if SORT_V0 in gym.registry:
        return
    max_steps = tomllib.loads(Config.paper_toml())["task"]["max_steps"]
    gym.register(
        id=SORT_V0,
        entry_point="forearm_push.envs.sort:ForearmPushSortEnv",
        vector_entry_point="forearm_push.vector:SortVectorEnv",
        max_episode_steps=max_steps,
    )
