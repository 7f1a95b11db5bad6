"""The stable-baselines3 VecEnv: SB3's conventions, MaskablePPO on it unchanged."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="install forearm_push[sb3]")

from sb3_contrib import MaskablePPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import VecMonitor

from forearm_push.envs.sort import ForearmPushSortEnv
from forearm_push.registration import V1_OVERRIDES
from forearm_push.sb3 import SortVecEnv


@pytest.mark.parametrize("overrides", [{}, V1_OVERRIDES], ids=["v0", "v1"])
def test_single_env_passes_sb3_check_env(overrides: dict) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(ForearmPushSortEnv(**overrides), warn=True)


def test_vec_env_follows_sb3_conventions() -> None:
    env = SortVecEnv(4, n_objects=[3, 3])
    env.seed(7)
    obs = env.reset()
    assert obs.shape == (4, 46) and obs.dtype == np.float32
    assert all(env.observation_space.contains(o) for o in obs)
    masks = np.stack(env.env_method("action_masks"))
    assert masks.shape == (4, 20) and masks.dtype == bool
    assert env.env_method("action_masks", indices=[1])[0].tolist() == masks[1].tolist()
    assert env.env_is_wrapped(object) == [False] * 4  # type: ignore[arg-type]
    assert env.get_attr("render_mode") == [None] * 4
    env.set_attr("tag", "x", indices=[2])
    assert env.get_attr("tag", indices=[2]) == ["x"]
    # Pick all three objects: the third step ends every episode, reset in the same step.
    for step in range(3):
        obs, rewards, dones, infos = env.step(np.array([step] * 4))
    assert dones.all() and rewards.dtype == np.float32 and (rewards < 0).all()
    for o, info in zip(obs, infos, strict=True):
        assert info["is_success"] and not info["TimeLimit.truncated"]
        assert info["termination"] == "success"
        terminal = info["terminal_observation"]
        assert terminal.shape == (46,) and not np.array_equal(terminal, o)
    # After the autoreset the masks describe the new episode: nothing is sorted.
    masks = np.stack(env.env_method("action_masks"))
    assert masks[:, :3].all() and not masks[:, 3:10].any()


@pytest.mark.parametrize("overrides", [{}, V1_OVERRIDES], ids=["v0", "v1"])
def test_same_seed_same_rollout(overrides: dict) -> None:
    def rollout() -> bytes:
        env = SortVecEnv(3, **overrides)
        env.seed(5)
        chunks = [env.reset().tobytes()]
        rng = np.random.default_rng(0)
        for _ in range(60):
            m = env.action_masks()
            a = np.array([rng.choice(np.flatnonzero(r)) for r in m])
            obs, rew, done, _ = env.step(a)
            chunks += [obs.tobytes(), rew.tobytes(), done.tobytes()]
        return b"".join(chunks)

    assert rollout() == rollout()


def test_time_limit_truncation_is_flagged() -> None:
    env = SortVecEnv(2, n_objects=[3, 3], max_steps=2)
    env.seed(0)
    env.reset()
    env.step(np.array([19, 19]))  # empty slots: penalised, nothing changes
    _, _, dones, infos = env.step(np.array([19, 19]))
    assert dones.all()
    assert all(i["TimeLimit.truncated"] for i in infos)


def test_bad_input_raises() -> None:
    env = SortVecEnv(2)
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="outside"):
        env.step(np.array([0, 99]))
    with pytest.raises(ValueError, match="num_envs"):
        SortVecEnv(0)
    env.step(np.array([0, 0]))
    # Reset options are refused, not dropped: the batch draws its own tables.
    env.set_options({"scene": {"positions": [[-0.4, 0.0]], "colors": [0]}})
    with pytest.raises(ValueError, match="unknown reset option 'scene'"):
        env.reset()
    env.set_options(None)
    env.reset()


def test_maskable_ppo_trains_under_vec_monitor(tmp_path: object) -> None:
    env = VecMonitor(SortVecEnv(4, n_objects=[3, 5]))
    model = MaskablePPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0)
    model.learn(total_timesteps=1_000)
    obs = env.reset()
    masks = np.stack(env.env_method("action_masks"))
    actions, _ = model.predict(obs, action_masks=masks, deterministic=True)
    assert actions.shape == (4,)
    assert masks[np.arange(4), actions].all(), "a masked policy only takes valid actions"


def test_pixel_terminal_observations() -> None:
    env = SortVecEnv(2, n_objects=[3, 3], obs_mode="state+pixels")
    env.seed(1)
    obs = env.reset()
    assert obs["pixels"].shape == (2, 84, 84, 3)
    for step in range(3):
        obs, _, dones, infos = env.step(np.array([step, step]))
    assert dones.all()
    terminal = infos[0]["terminal_observation"]
    assert terminal["pixels"].shape == (84, 84, 3) and terminal["state"].shape == (46,)
    assert not np.array_equal(terminal["pixels"], obs["pixels"][0])


def test_missing_sb3_gives_the_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib
    import sys

    monkeypatch.delitem(sys.modules, "forearm_push.sb3")
    # None in sys.modules makes the import fail as if the package were not installed.
    monkeypatch.setitem(sys.modules, "stable_baselines3.common.vec_env.base_vec_env", None)
    with pytest.raises(ModuleNotFoundError, match=r'pip install "forearm_push\[sb3\]"'):
        importlib.import_module("forearm_push.sb3")
    monkeypatch.undo()
    assert importlib.import_module("forearm_push.sb3").SortVecEnv is SortVecEnv


def test_dummy_vec_env_flags_the_configured_step_limit() -> None:
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from forearm_push.registration import SORT_V0

    env = DummyVecEnv([lambda: gym.make(SORT_V0, max_steps=5, n_objects=[3, 3])])
    env.seed(0)
    env.reset()
    for step in range(1, 6):
        _, _, dones, infos = env.step(np.array([9]))  # masked: only the limit ends it
        assert dones[0] == (step == 5)
    assert infos[0]["TimeLimit.truncated"]


def test_vec_env_refuses_pickling_saying_why() -> None:
    import pickle

    with pytest.raises(TypeError, match="SortVecEnv does not pickle"):
        pickle.dumps(SortVecEnv(2))
