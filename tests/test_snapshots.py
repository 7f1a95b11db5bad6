"""Snapshots and configs as bytes and text: pickling round trips, exactly."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import forearm_push
from forearm_push import Config
from forearm_push._core import TaskState
from forearm_push.envs.sort import ForearmPushSortEnv

ID = forearm_push.registration.SORT_V0


def test_config_pickles_equal_and_hashes_alike() -> None:
    config = forearm_push.load_config(n_objects=[3, 6], velocity_scaling=0.3, obs_mode="pixels")
    for clone in (pickle.loads(pickle.dumps(config)), copy.deepcopy(config)):
        assert clone == config
        assert hash(clone) == hash(config)
        assert clone.to_toml() == config.to_toml()
    assert config != Config()
    assert config != "not a config"
    assert len({Config(), Config(), config}) == 2


def test_config_repr_names_the_changed_keys_and_evaluates_back() -> None:
    assert repr(Config()) == "Config()"
    config = forearm_push.load_config(n_objects=[3, 6], obs_mode="pixels")
    text = repr(config)
    assert "scene.n_objects" in text and "task.obs_mode" in text, text
    assert "velocity_scaling" not in text, "unchanged keys stay out"
    assert eval(text, {"Config": Config}) == config


def test_config_from_toml_validates() -> None:
    assert Config.from_toml("[task]\nmax_steps = 60\n") == forearm_push.load_config(max_steps=60)
    with pytest.raises(forearm_push.ConfigError, match="physics.dt"):
        Config.from_toml("[physics]\ndt = -1.0\n")


def test_a_pickled_snapshot_has_the_same_future() -> None:
    env = gym.make(ID).unwrapped
    env.reset(seed=7)
    rng = np.random.default_rng(0)
    env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
    env.step(19)  # an invalid one: the step counters differ from the valid ones
    state = env.get_state()
    copied = pickle.loads(pickle.dumps(state))
    assert isinstance(copied, TaskState)
    assert copied.to_bytes() == state.to_bytes()
    actions = [int(a) for a in rng.integers(0, 20, size=30)]

    def future(env: ForearmPushSortEnv) -> list[bytes]:
        out = []
        for a in actions:
            obs, reward, terminated, truncated, _ = env.step(a)
            out.append(obs.tobytes() + np.float64(reward).tobytes())
            if terminated or truncated:
                env.reset()
        # An unseeded reset goes on with the snapshot's generator.
        out.append(env.reset()[0].tobytes())
        return out

    expected = future(env)
    other = gym.make(ID).unwrapped
    other.reset(seed=99)
    other.set_state(copied)
    assert future(other) == expected
    # A new env, never reset, is started by the snapshot.
    fresh = gym.make(ID).unwrapped
    fresh.set_state(copied)
    assert future(fresh) == expected


def test_bad_snapshot_bytes_raise_value_error() -> None:
    env = gym.make(ID).unwrapped
    env.reset(seed=1)
    data = env.get_state().to_bytes()
    with pytest.raises(ValueError, match="not a forearm_push task snapshot"):
        TaskState.from_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt"):
        TaskState.from_bytes(data[:-5])
    with pytest.raises(ValueError, match="format 7 is not supported"):
        TaskState.from_bytes(data[:4] + bytes([7, 0, 0, 0]) + data[8:])
    small = gym.make(ID, max_objects=12).unwrapped
    with pytest.raises(ValueError, match="slots"):
        small.set_state(TaskState.from_bytes(data))
