"""Rendering: frames show each object and goal where it is; every obs and render mode passes
check_env."""

from __future__ import annotations

import itertools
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
from forearm_push.config import config_dict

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


def signed_distance(hull: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points ``p`` (k, 2) to the convex counter-clockwise
    ``hull``: negative inside."""
    a, b = hull, np.roll(hull, -1, axis=0)
    e, w = b - a, p[:, None, :] - a[None, :, :]
    t = np.clip((w * e).sum(-1) / (e * e).sum(-1), 0.0, 1.0)
    nearest = np.linalg.norm(w - e * t[..., None], axis=-1).min(axis=1)
    side = (w[..., 0] * e[:, 1] - w[..., 1] * e[:, 0]) / np.linalg.norm(e, axis=1)
    inside = (side <= 0.0).all(axis=1)
    return np.where(inside, side.max(axis=1), nearest)


def test_a_v1_sweep_is_drawn_as_the_arms_footprint() -> None:
    """The final frame of a v1 sweep fills the footprint of the arm at the sweep's end
    (from ``UR5.push_time`` and ``UR5.footprint``), not v0's block."""
    env = gym.make(forearm_push.registration.SORT_V1, render_mode="rgb_array", n_objects=[4, 4])
    env.reset(seed=4)
    u = env.unwrapped
    push = u.slots + int(np.flatnonzero(u.action_masks()[u.slots :])[0])
    frame = u.animate(push, frames=1)[0]
    _, _, _, _, info = env.step(push)
    start, end = np.asarray(info["sweep_start"]), np.asarray(info["sweep_end"])
    cfg = config_dict(u.config)
    ur5 = forearm_push._core.UR5(u.config)
    timing = ur5.push_time(start, end)
    sweep = [name for name, _ in timing["segments"]].index("sweep")
    band = cfg["scene"]["object_height"]
    path = timing["path"][sweep]
    hulls = [[np.asarray(s["hull"]) for s in ur5.footprint(q, band)] for q in (path[0], path[-1])]
    # Pixel centres in world coordinates, from the view's affine map.
    o, ex, ey = (np.asarray(u._core.to_pixel(x, y, False)) for x, y in ((0, 0), (1, 0), (0, 1)))
    rows, cols = np.mgrid[0 : frame.shape[0], 0 : frame.shape[1]]
    pix = np.stack([cols.ravel() + 0.5, rows.ravel() + 0.5], axis=1) - o
    world = pix @ np.linalg.inv(np.stack([ex - o, ey - o]))
    rgb = frame.reshape(-1, 3).astype(int)
    orange = (rgb[:, 0] > rgb[:, 2] + 40) & (rgb[:, 1] > rgb[:, 2])
    clear = 3.0 / np.linalg.norm(ex - o)  # three pixels (m)
    d_end = np.stack([signed_distance(h, world) for h in hulls[1]])
    d_start = np.stack([signed_distance(h, world) for h in hulls[0]])
    off_lines = (np.abs(d_end) > clear).all(0) & (np.abs(d_start) > clear).all(0)
    d = (end - start) / np.linalg.norm(end - start)
    off_lines &= np.abs((world - start) @ np.array([-d[1], d[0]])) > clear
    scene = cfg["scene"]

    def off(centres: np.ndarray, radius: float) -> np.ndarray:
        gap = np.linalg.norm(world[:, None] - centres[None], axis=-1)
        return (gap > radius + clear).all(1)

    off_lines &= off(u.positions, scene["object_radius"])
    # The same table with the sweep outlined and no pusher: the fill is the difference.
    after = env.render().reshape(-1, 3).astype(int)
    inside = off_lines & (d_end.min(0) < 0.0)
    changed = (rgb != after).any(1)
    assert inside.sum() > 20 and (orange & changed)[inside].all(), "the footprint is filled"
    # Off the arm's chain, drawn at the sweep's end in the animation and at home after it.
    chain = np.array([T[:2, 3] for T in ur5.link_poses(path[-1]).values()])
    for a, b in itertools.pairwise(chain):
        e = b - a
        t = np.clip((world - a) @ e / max(e @ e, 1e-12), 0.0, 1.0)
        off_lines &= np.linalg.norm(world - a - t[:, None] * e, axis=1) > 0.02 + clear
    rel = world - end
    push_cfg = cfg["push"]
    in_block = (np.abs(rel @ d) < push_cfg["pusher_width"] / 2) & (
        np.abs(rel @ np.array([-d[1], d[0]])) < push_cfg["pusher_length"] / 2
    )
    block_only = off_lines & in_block & (d_end.min(0) > 0.0)
    assert block_only.sum() > 20 and not changed[block_only].any(), "the block is not drawn"
