"""Panics never cross the boundary as pyo3's PanicException (a BaseException): they raise a
RuntimeError naming them, and the env or batch that panicked mid-step refuses every call
until a reset, after which it replays exactly. A failed autoreset leaves the batch as it was."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import forearm_push
from forearm_push.vector import SortVectorEnv

ID = forearm_push.registration.SORT_V0
PANIC = r"internal error \(a bug, please report it\): test panic: Task::panic_next_step"


def test_a_panic_in_a_step_is_a_runtime_error_and_poisons_until_reset() -> None:
    env = gym.make(ID).unwrapped
    env.reset(seed=0)
    env._core._panic_next_step()
    try:
        env.step(0)
    except Exception as e:  # a PanicException would fly past this
        assert isinstance(e, RuntimeError)
        assert "unusable until reset()" in str(e)
        assert "test panic" in str(e)
    else:
        raise AssertionError("the step did not panic")
    for call in (lambda: env.step(0), env.action_masks, env.get_state, lambda: env.positions):
        with pytest.raises(
            RuntimeError, match=r"unusable after an internal error .*call reset\(\)"
        ):
            call()
    obs, _ = env.reset(seed=3)
    fresh = gym.make(ID).unwrapped
    np.testing.assert_array_equal(obs, fresh.reset(seed=3)[0])
    for a in np.flatnonzero(fresh.action_masks())[:3]:
        np.testing.assert_array_equal(env.step(int(a))[0], fresh.step(int(a))[0])


def test_a_panic_in_a_pool_worker_is_a_runtime_error_and_poisons_until_reset() -> None:
    vec = SortVectorEnv(4, threads=2)
    vec.reset(seed=0)
    vec._batch._panic_next_step(2)
    with pytest.raises(RuntimeError, match=PANIC):
        vec.step(np.zeros(4, dtype=np.int64))
    with pytest.raises(RuntimeError, match="call reset"):
        vec.step(np.zeros(4, dtype=np.int64))
    with pytest.raises(RuntimeError, match="call reset"):
        vec.action_masks()
    obs, _ = vec.reset(seed=5)
    fresh = SortVectorEnv(4, threads=1)
    np.testing.assert_array_equal(obs, fresh.reset(seed=5)[0])
    actions = np.zeros(4, dtype=np.int64)
    np.testing.assert_array_equal(vec.step(actions)[1], fresh.step(actions)[1])


def reset_from(vec: SortVectorEnv, seed: int) -> int:
    """Resets from ``seed`` on until every env finds a table; the seed that did."""
    while True:
        try:
            vec.reset(seed=seed)
            return seed
        except forearm_push.SceneError:
            seed += vec.num_envs


def test_a_failed_autoreset_leaves_the_vector_env_as_it_was() -> None:
    # A quarter of the tables cannot hold their objects, and every step ends its episode.
    vec = SortVectorEnv(
        3, threads=2, max_objects=12, n_objects=[3, 10], object_radius=0.09, max_steps=1
    )
    seed = reset_from(vec, 0)
    failures = 0
    for _ in range(12):
        obs_before = vec._batch.obs()
        results_before = vec._batch.results()
        positions_before = [vec.positions(i) for i in range(3)]
        try:
            vec.step(np.zeros(3, dtype=np.int64))
        except forearm_push.SceneError as e:
            failures += 1
            assert "could not sample a valid scene" in str(e)
            np.testing.assert_array_equal(vec._batch.obs(), obs_before)
            for now, before in zip(vec._batch.results(), results_before, strict=True):
                np.testing.assert_array_equal(now, before)
            for i in range(3):
                np.testing.assert_array_equal(vec.positions(i), positions_before[i])
            seed = reset_from(vec, seed + 100)
    assert failures >= 1
