"""Registration of the environment ids with Gymnasium."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym

SORT_V0 = "forearm_push/Sort-v0"
SORT_V1 = "forearm_push/Sort-v1"

#: What Sort-v1 changes from the paper's config (configs/v1.toml holds the same keys): the
#: arm's own footprint as the pusher. The sweep pose `forearm-push sweep-pose` chose is the
#: paper's (docs/v1/sweep_pose.md), so no timing key changes. They are the id's
#: ``defaults``: a config or an override that sets one of these keys wins.
V1_OVERRIDES: dict[str, Any] = {
    "push.model": "arm",
}


def register_envs() -> None:
    """Register ``forearm_push/Sort-v0`` and ``forearm_push/Sort-v1`` (idempotent)."""
    # Gymnasium calls an id "out of date" once a higher version is registered. Both are
    # current here: v0 is the paper's model, v1 the arm's, and neither replaces the other.
    warnings.filterwarnings(
        "ignore", message=r".*The environment forearm_push/Sort-v0 is out of date"
    )
    # No max_episode_steps: the env truncates at its own task.max_steps, so a config or an
    # override that changes it is obeyed (a registered TimeLimit would cut episodes at its
    # fixed limit); the env's spec reports the limit.
    for env_id, kwargs in ((SORT_V0, {}), (SORT_V1, {"defaults": V1_OVERRIDES})):
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="forearm_push.envs.sort:ForearmPushSortEnv",
            vector_entry_point="forearm_push.vector:SortVectorEnv",
            kwargs=dict(kwargs),
        )
