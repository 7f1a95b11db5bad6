"""Registration of the environment ids with Gymnasium."""

from __future__ import annotations

import gymnasium as gym

SORT_V0 = "forearm_push/Sort-v0"


def register_envs() -> None:
    """Register ``forearm_push/Sort-v0`` (idempotent)."""
    if SORT_V0 in gym.registry:
        return
    # No max_episode_steps: the env truncates at its own task.max_steps, so a config or an
    # override that changes it is obeyed (a registered TimeLimit would cut episodes at its
    # fixed limit); the env's spec reports the limit.
    gym.register(
        id=SORT_V0,
        entry_point="forearm_push.envs.sort:ForearmPushSortEnv",
        vector_entry_point="forearm_push.vector:SortVectorEnv",
    )
