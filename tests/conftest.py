"""Shared fixtures."""

from __future__ import annotations

import os

# render_mode="human" opens its window on SDL's dummy driver: CI has no display.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import pytest

import forearm_push
from forearm_push.envs.sort import ForearmPushSortEnv


@pytest.fixture
def env() -> ForearmPushSortEnv:
    e = gym.make(forearm_push.registration.SORT_V0).unwrapped
    assert isinstance(e, ForearmPushSortEnv)
    return e
