"""Observing an env never changes its future: action_masks, predict and get_state called at
random between steps leave a rollout of valid and invalid actions bit-identical, single and
batched."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import forearm_push
from forearm_push.envs.sort import ForearmPushSortEnv
from forearm_push.vector import SortVectorEnv

ID = forearm_push.registration.SORT_V0
V1 = forearm_push.registration.V1_OVERRIDES


def observe(env: ForearmPushSortEnv, rng: np.random.Generator) -> None:
    for _ in range(rng.integers(0, 4)):
        match rng.integers(0, 4):
            case 0:
                env.action_masks()
            case 1:
                env.predict(int(rng.integers(0, env.action_space.n)))
            case 2:
                env.set_state(env.get_state())
            case _:
                env.get_state()


def rollout(seed: int, steps: int, observer: int | None, env_id: str = ID) -> list[bytes]:
    """Uniformly random actions over the whole space (most are invalid: empty slots, sorted
    objects), resetting finished episodes; observed at random when ``observer`` is given."""
    env = gym.make(env_id, max_steps=10**6).unwrapped
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(seed)
    watcher = None if observer is None else np.random.default_rng(observer)
    out = [obs.tobytes()]
    for _ in range(steps):
        if watcher is not None:
            observe(env, watcher)
        obs, reward, terminated, truncated, info = env.step(
            int(actions.integers(0, env.action_space.n))
        )
        out += [obs.tobytes(), np.float64(reward).tobytes(), repr(sorted(info.items())).encode()]
        if terminated or truncated:
            obs, _ = env.reset()
            out.append(obs.tobytes())
    return out


def test_the_issue_case_masks_before_an_invalid_step() -> None:
    places = []
    for masks in (True, False):
        env = gym.make(ID).unwrapped
        env.reset(seed=0)
        if masks:
            env.action_masks()
        assert not env.step(9)[4]["action_valid"]
        assert env.step(1)[4]["action_valid"]
        places.append(env.positions[1].copy())
    np.testing.assert_array_equal(places[0], places[1])


@pytest.mark.parametrize("env_id", [ID, forearm_push.registration.SORT_V1])
def test_observers_never_change_a_single_env_rollout(env_id: str) -> None:
    for seed in (0, 1):
        plain = rollout(seed, 120, None, env_id)
        for observer in (10, 11):
            assert rollout(seed, 120, observer, env_id) == plain, (seed, observer)


def batch_rollout(threads: int, observer: int | None, overrides: dict | None = None) -> list[bytes]:
    env = SortVectorEnv(4, threads=threads, **(overrides or {}))
    obs, _ = env.reset(seed=3)
    actions = np.random.default_rng(0)
    watcher = None if observer is None else np.random.default_rng(observer)
    out = [obs.tobytes()]
    for _ in range(80):
        if watcher is not None and watcher.random() < 0.5:
            env.action_masks()
        obs, rewards, terminated, truncated, _ = env.step(actions.integers(0, 20, size=4))
        out += [obs.tobytes(), rewards.tobytes(), terminated.tobytes(), truncated.tobytes()]
    return out


@pytest.mark.parametrize("overrides", [{}, V1], ids=["v0", "v1"])
def test_observers_never_change_a_batched_rollout(overrides: dict) -> None:
    plain = batch_rollout(1, None, overrides)
    assert batch_rollout(2, 5, overrides) == plain
    assert batch_rollout(1, 6, overrides) == plain
