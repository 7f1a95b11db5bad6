"""Failing never pays: the step that ends an episode "fallen" or "stuck" is charged an upper
bound on a pick&place per object unsorted before or after it, so the failed episode returns
less than finishing its table by pick&place would; the batches report the same rewards."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import forearm_push
from forearm_push.envs.sort import ForearmPushSortEnv
from forearm_push.robot import UR5
from forearm_push.vector import SortVectorEnv

ID = forearm_push.registration.SORT_V0

# Pushes carry objects off a table this small; picks find no free place point this padded.
FALLS = {"table_x": [-0.6, -0.2], "table_y": [-0.35, 0.35]}
STICKS = {"padding": 0.25}


def unsorted(env: ForearmPushSortEnv) -> int:
    return len(env.positions) - env._core.sorted


def finish_by_pick_and_place(state: Any) -> float | None:
    """The return of picking every unsorted object of ``state`` in turn (under the default
    config, whose picks place freely), or None if some object cannot be picked."""
    env = gym.make(ID, max_steps=10**6).unwrapped
    env.reset(seed=0)
    env.set_state(state)
    total = 0.0
    while env._core.termination is None:
        picks = np.flatnonzero(env.action_masks()[: env.slots])
        if picks.size == 0:
            return None
        _, reward, *_ = env.step(int(picks[0]))
        total += float(reward)
    return total if env._core.termination == "success" else None


def failing_episodes(overrides: dict[str, Any], kind: str, want: int) -> list[dict[str, Any]]:
    """Random valid episodes until ``want`` of them end ``kind``: each failing step's state
    before it, the return so far, the step's reward and duration, and the unsorted counts."""
    env = gym.make(ID, **overrides).unwrapped
    found: list[dict[str, Any]] = []
    for seed in range(200):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        ret = 0.0
        while len(found) < want:
            before, unsorted_before = env.get_state(), unsorted(env)
            action = int(rng.choice(np.flatnonzero(env.action_masks())))
            _, reward, terminated, truncated, info = env.step(action)
            if info["termination"] == kind:
                found.append({
                    "state": before, "return_before": ret, "reward": float(reward),
                    "duration": info["duration"], "unsorted": max(unsorted_before, unsorted(env)),
                })  # fmt: skip
            ret += float(reward)
            if terminated or truncated:
                break
        if len(found) == want:
            return found
    raise AssertionError(f"only {len(found)} episodes ended {kind}")


@pytest.mark.parametrize(("overrides", "kind"), [(FALLS, "fallen"), (STICKS, "stuck")])
def test_a_failure_returns_less_than_finishing_by_pick_and_place(
    overrides: dict[str, Any], kind: str
) -> None:
    bound = UR5().pick_time_bound()
    compared = 0
    for ep in failing_episodes(overrides, kind, 8):
        assert ep["reward"] == pytest.approx(-ep["duration"] - ep["unsorted"] * bound, rel=1e-12)
        finish = finish_by_pick_and_place(ep["state"])
        if finish is None:
            continue
        compared += 1
        assert ep["return_before"] + ep["reward"] < ep["return_before"] + finish
    assert compared >= 4, f"only {compared} of the failing states could be finished"


def test_the_penalty_is_configurable() -> None:
    env = gym.make(ID, failure_penalty=0, **FALLS).unwrapped
    rewards = []
    for seed in range(40):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        while True:
            _, reward, terminated, truncated, info = env.step(
                int(rng.choice(np.flatnonzero(env.action_masks())))
            )
            if info["termination"] == "fallen":
                rewards.append((reward, info["duration"]))
            if terminated or truncated:
                break
    assert rewards, "some episode fell"
    assert all(r == -d for r, d in rewards), "failure_penalty = 0 turns it off"
    with pytest.raises(forearm_push.ConfigError, match="task.failure_penalty"):
        gym.make(ID, failure_penalty=-1.0)
    with pytest.raises(forearm_push.ConfigError, match='"auto" or a number of seconds'):
        gym.make(ID, failure_penalty="always")


def single_rewards(seed: int, actions: list[np.ndarray], same_step: bool) -> np.ndarray:
    """The rewards single envs give for the batch's actions, autoreset as the batch does."""
    envs = [gym.make(ID, **FALLS).unwrapped for _ in actions[0]]
    for i, e in enumerate(envs):
        e.reset(seed=seed + i)
    done = [False] * len(envs)
    out = []
    for step in actions:
        row = []
        for i, (e, a) in enumerate(zip(envs, step, strict=True)):
            if done[i] and not same_step:
                e.reset()
                done[i] = False
                row.append(0.0)
                continue
            _, reward, terminated, truncated, _ = e.step(int(a))
            row.append(float(reward))
            done[i] = terminated or truncated
            if done[i] and same_step:
                e.reset()
        out.append(row)
    return np.array(out)


def batch_rollout(env: Any, rng: np.random.Generator) -> tuple[list[np.ndarray], np.ndarray]:
    """60 steps of random valid actions on a batch: the actions and the rewards."""
    actions, rewards = [], []
    for _ in range(60):
        a = np.array([rng.choice(np.flatnonzero(m)) for m in env.action_masks()])
        actions.append(a)
        rewards.append(env.step(a)[1])
    return actions, np.array(rewards)


def test_the_batches_report_the_same_failure_rewards() -> None:
    from forearm_push.sb3 import SortVecEnv

    rng = np.random.default_rng(0)
    vec = SortVectorEnv(4, threads=2, **FALLS)
    vec.reset(seed=10)
    actions, rewards = batch_rollout(vec, rng)
    expected = single_rewards(10, actions, same_step=False)
    np.testing.assert_array_equal(rewards, expected)
    assert (expected < -UR5().pick_time_bound()).any(), "some env failed and paid"

    sb3 = SortVecEnv(4, threads=2, **FALLS)
    sb3.seed(20)
    sb3.reset()
    actions, rewards = batch_rollout(sb3, rng)
    expected = single_rewards(20, actions, same_step=True)
    np.testing.assert_array_equal(rewards, expected.astype(np.float32))
    assert (expected < -UR5().pick_time_bound()).any()
