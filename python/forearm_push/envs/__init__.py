"""Gymnasium environments."""

from forearm_push.envs.sort import ForearmPushSortEnv

__all__ = ["ForearmPushSortEnv"]
