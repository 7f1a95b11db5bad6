"""Shared fixtures."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable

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


def forked_exit_code(target: Callable[[], None]) -> int | None:
    """Runs ``target`` in a child forked from this process (multiprocessing's default on
    Linux): its exit code, ``None`` (the child killed) if it has not ended within 120 s."""
    child = multiprocessing.get_context("fork").Process(target=target)
    child.start()
    child.join(120)
    if child.exitcode is None:
        child.kill()
        return None
    return child.exitcode
