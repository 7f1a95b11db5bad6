"""Rendering: frames show each object and goal where it is; every obs and render mode passes
check_env."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from PIL import Image

import forearm_push
import forearm_push.policies
import forearm_push.video
from forearm_push.cli import main

ID = forearm_push.registration.SORT_V0
RED, BLUE = 0, 1


def pixel(env: gym.Env, x: float, y: float, pixels: bool = False) -> tuple[int, int]:
    col, row = env.unwrapped._core.to_pixel(x, y, pixels)
    return int(np.floor(row)), int(np.floor(col))


def is_colour(rgb: np.ndarray, colour: int) -> bool:
    r, _, b = (int(v) for v in rgb)
    return r > 150 and b < 110 if colour == RED else b > 150 and r < 110


def test_frames_show_objects_and_goals_where_they_are() -> None:
    env = gym.make(ID, render_mode="rgb_array")
    for seed in range(5):
        env.reset(seed=seed)
        u = env.unwrapped
        frame = env.render()
        assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
        for p, c in zip(u.positions, u.colors, strict=True):
            assert is_colour(frame[pixel(env, *p)], c), f"object at {p} should be colour {c}"
        for g, goal in enumerate(u.goals):
            if np.min(np.linalg.norm(u.positions - goal, axis=1)) < 0.04:
                continue  # an object covers the goal centre
            r, _, b = (int(v) for v in frame[pixel(env, *goal)])
            assert (r > b + 30) if g == RED else (b > r + 30), f"goal {g} tint"


def test_pixel_observations_show_the_table() -> None:
    env = gym.make(ID, obs_mode="pixels")
    obs, _ = env.reset(seed=2)
    assert obs.shape == (84, 84, 3) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    u = env.unwrapped
    for p, c in zip(u.positions, u.colors, strict=True):
        assert is_colour(obs[pixel(env, *p, pixels=True)], c)
    obs2, *_ = env.step(0)
    assert not np.array_equal(obs, obs2), "the pick changed the image"


def test_last_action_is_drawn() -> None:
    env = gym.make(ID, render_mode="rgb_array", n_objects=[3, 3])
    env.reset(seed=4)
    before = env.render()
    slots = env.unwrapped.slots
    push = slots + int(np.flatnonzero(env.unwrapped.action_masks()[slots:])[0])
    _, _, _, _, info = env.step(push)
    assert info["action_kind"] == "push"
    after = env.render()
    mid = (np.asarray(info["sweep_start"]) + np.asarray(info["sweep_end"])) / 2
    assert not np.array_equal(before[pixel(env, *mid)], after[pixel(env, *mid)])


@pytest.mark.parametrize("obs_mode", ["state", "pixels", "state+pixels"])
@pytest.mark.parametrize("render_mode", [None, "rgb_array", "human"])
def test_check_env_passes_for_every_mode(obs_mode: str, render_mode: str | None) -> None:
    env = gym.make(ID, obs_mode=obs_mode, render_mode=render_mode).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=render_mode is None)


def test_bad_render_settings_raise() -> None:
    with pytest.raises(ValueError, match="render_mode"):
        forearm_push.ForearmPushSortEnv(render_mode="ascii")
    with pytest.raises(forearm_push.ConfigError, match="obs_mode"):
        gym.make(ID, obs_mode="voxels")
    with pytest.raises(forearm_push.ConfigError, match=r"render\.pixel_width"):
        gym.make(ID, pixel_width=0)


def test_sweeps_are_animated(env: gym.Env) -> None:
    env.reset(seed=4)
    u = env.unwrapped
    slots = u.slots
    push = slots + int(np.flatnonzero(u.action_masks()[slots:])[0])
    before = u.positions.copy()
    frames = u.animate(push, frames=6)
    assert len(frames) == 6 and all(f.shape == (256, 256, 3) for f in frames)
    assert len({f.tobytes() for f in frames}) == 6, "the pusher moves from frame to frame"
    np.testing.assert_array_equal(u.positions, before)
    final = u.predict(push)["positions"]
    u.step(push)
    np.testing.assert_array_equal(u.positions, final)
    assert len(u.animate(0)) == 1, "a pick is one frame"


def test_render_command_writes_an_animation(tmp_path: Path) -> None:
    out = tmp_path / "episode.gif"
    assert main(["render", "--policy", "greedy", "--seed", "1", "--n-objects", "3",
                 "--out", str(out)]) == 0  # fmt: skip
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.n_frames > 3
        assert gif.size == (256, 256)
    with pytest.raises(ValueError, match="gif"):
        forearm_push.video.main("greedy", 0, str(tmp_path / "episode.avi"), None, 12.0, None)
    with pytest.raises(SystemExit) as exit_:
        main(["render", "--out", str(tmp_path / "episode.avi")])
    assert exit_.value.code == 2


def test_record_video_works_on_the_env(tmp_path: Path) -> None:
    env = gym.wrappers.RecordVideo(
        gym.make(ID, render_mode="rgb_array", n_objects=[3, 3]),
        str(tmp_path / "videos"),
        episode_trigger=lambda _: True,
        disable_logger=True,
    )
    obs, _ = env.reset(seed=0)
    policy = forearm_push.policies.GreedyPolicy()
    done = False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
