"""The 3D execution (physics.execution = "3d"): config, info, check_env, determinism, and the
same rollouts through the single env, the Gymnasium vector env and the SB3 VecEnv."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import forearm_push
from forearm_push.sb3 import SortVecEnv

ID = "forearm_push/Sort-v0"


def test_the_key_is_validated_by_name() -> None:
    with pytest.raises(forearm_push.ConfigError, match=r"physics\.execution"):
        gym.make(ID, execution="4d")
    with pytest.raises(forearm_push.ConfigError, match=r"physics3d\.topple_angle"):
        gym.make(ID, execution="3d", topple_angle=120.0)
    with pytest.raises(forearm_push.ConfigError, match=r"scene\.object_height"):
        gym.make(ID, object_height=-0.1)
    with pytest.raises(forearm_push.ConfigError, match=r"physics3d\.edge_rounding.*>= 0"):
        gym.make(ID, execution="3d", edge_rounding=-0.001)
    # A quarter of the 3 cm radius.
    with pytest.raises(forearm_push.ConfigError, match=r"physics3d\.edge_rounding.*0\.0075"):
        gym.make(ID, execution="3d", edge_rounding=0.01)


def test_check_env_is_clean_in_3d() -> None:
    # Made outside: gym.make calls Sort-v0 "out of date" beside Sort-v1 (registration.py).
    env = gym.make(ID, execution="3d", n_objects=[3, 4]).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def valid_actions(env: gym.Env[Any, Any], rng: np.random.Generator, steps: int) -> list[int]:
    """A run of random valid actions from reset(seed=0)."""
    env.reset(seed=0)
    out: list[int] = []
    for _ in range(steps):
        masks = env.unwrapped.action_masks()  # type: ignore[attr-defined]
        a = int(rng.choice(np.flatnonzero(masks)))
        out.append(a)
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            break
    return out


def rollout(actions: list[int], **kw: Any) -> list[tuple[Any, ...]]:
    env = gym.make(ID, execution="3d", **kw)
    obs, _ = env.reset(seed=0)
    out = [(obs.tobytes(),)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append(
            (
                obs.tobytes(),
                reward,
                terminated,
                truncated,
                info["termination"],
                repr(info.get("contacts")),
            )
        )
    return out


def test_a_3d_step_reports_its_contacts_and_predict_stays_2d() -> None:
    env = gym.make(ID, execution="3d", n_objects=[6, 6])
    env.reset(seed=1)
    core = env.unwrapped
    n = core.action_masks().size // 2  # type: ignore[attr-defined]
    push = next(n + i for i in range(6) if core.action_masks()[n + i])  # type: ignore[attr-defined]
    predicted = core.predict(push)  # type: ignore[attr-defined]
    assert "contacts" not in predicted
    _, _, _, _, info = env.step(push)
    assert info["action_kind"] == "push"
    contacts = info["contacts"]
    assert contacts, "a push touches its object"
    assert all(set(c) == {"link", "object", "motion", "segment", "time"} for c in contacts)
    assert any(c["motion"] == "sweep" and c["object"] == push - n for c in contacts)
    assert info["contacts_outside_sweep"] == [c for c in contacts if c["motion"] != "sweep"]
    assert isinstance(info["toppled"], list) and isinstance(info["missed_grasp"], bool)
    # The 2D prediction and the 3D execution differ: the block is wider than the wrist.
    assert not np.allclose(predicted["positions"], core.positions)  # type: ignore[attr-defined]


def test_3d_runs_are_deterministic() -> None:
    actions = valid_actions(gym.make(ID, execution="3d"), np.random.default_rng(3), 6)
    assert rollout(actions) == rollout(actions)


def test_sharp_edges_are_plain_cylinders_and_change_the_outcome() -> None:
    actions = valid_actions(gym.make(ID, execution="3d"), np.random.default_rng(3), 6)
    sharp = rollout(actions, edge_rounding=0.0)
    assert sharp == rollout(actions, edge_rounding=0.0)
    # The reset state is the scene's either way; the contacts of the steps differ.
    assert sharp[0] == rollout(actions)[0]
    assert sharp != rollout(actions)


def test_vector_and_sb3_envs_match_single_envs_in_3d() -> None:
    n_envs, steps = 3, 4
    rng = np.random.default_rng(5)
    singles = [gym.make(ID, execution="3d") for _ in range(n_envs)]
    for i, e in enumerate(singles):
        e.reset(seed=10 + i)
    vec = gym.make_vec(ID, num_envs=n_envs, vectorization_mode="vector_entry_point", execution="3d")
    vobs, _ = vec.reset(seed=10)
    sb3 = SortVecEnv(n_envs, execution="3d")
    sb3.seed(10)
    sobs = sb3.reset()
    for _ in range(steps):
        actions = np.array(
            [int(rng.choice(np.flatnonzero(e.unwrapped.action_masks()))) for e in singles]  # type: ignore[attr-defined]
        )
        results = [e.step(int(a)) for e, a in zip(singles, actions, strict=True)]
        vobs, vrew, vterm, _, vinfo = vec.step(actions)
        assert [bool(t) for t in vterm] == [r[2] for r in results]
        sobs, srew, sdones, sinfos = sb3.step(actions)
        for i, (obs, reward, terminated, _, info) in enumerate(results):
            # SB3 resets a finished env in the same step: its last observation is in info.
            last = sinfos[i]["terminal_observation"] if sdones[i] else sobs[i]
            assert np.array_equal(vobs[i], obs) and np.array_equal(last, obs)
            assert vrew[i] == reward and np.float32(srew[i]) == np.float32(reward)
            assert vinfo["termination"][i] == info["termination"]
            assert vinfo["n_contacts"][i] == len(info["contacts"])
            assert vinfo["n_contacts_outside_sweep"][i] == len(info["contacts_outside_sweep"])
            assert sinfos[i]["termination"] == info["termination"]
            if terminated:
                return
