"""forearm_push: a UR5 sorting cylinders with pick&place and forearm pushes, as a Gymnasium
environment with a Rust core. ``import forearm_push`` registers ``forearm_push/Sort-v0``."""

from forearm_push._core import (
    Config,
    ConfigError,
    InvalidActionError,
    SceneError,
    UrdfError,
    __version__,
)
from forearm_push.config import UnexpectedKeywordError, load_config
from forearm_push.envs.sort import ForearmPushSortEnv
from forearm_push.registration import register_envs

__all__ = [
    "Config",
    "ConfigError",
    "ForearmPushSortEnv",
    "InvalidActionError",
    "SceneError",
    "UnexpectedKeywordError",
    "UrdfError",
    "__version__",
    "load_config",
    "register_envs",
]

register_envs()
