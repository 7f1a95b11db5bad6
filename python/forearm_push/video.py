"""``forearm-push render``: an animation of a whole episode under a policy, sweeps animated."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from PIL import Image

from forearm_push.config import ConfigLike
from forearm_push.policies import PlannerPolicy, make_policy
from forearm_push.registration import SORT_V0


def episode_frames(
    policy: PlannerPolicy,
    seed: int,
    config: ConfigLike = None,
    frames_per_push: int = 12,
    n_objects: int | None = None,
) -> list[NDArray[np.uint8]]:
    """Every frame of one episode: the start, each sweep animated, each action's outcome."""
    overrides = {} if n_objects is None else {"n_objects": [n_objects, n_objects]}
    env = gym.make(SORT_V0, config=config, render_mode="rgb_array", **overrides)
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    done = False
    while not done:
        action, _ = policy.predict(obs)
        frames.extend(env.unwrapped.animate(int(action), frames_per_push))
        obs, _, terminated, truncated, _ = env.step(int(action))
        done = terminated or truncated
    env.close()
    return frames


MP4_NEEDS = '.mp4 needs imageio with ffmpeg: pip install "imageio[ffmpeg]"'


def check_path(path: Path) -> None:
    """A ``ValueError`` unless ``path`` ends in .gif or .mp4, and a ``DependencyNotInstalled``
    for an .mp4 without imageio, before any frame is rendered."""
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{str(path)!r}: write a .gif or an .mp4")
    if suffix == ".mp4" and importlib.util.find_spec("imageio") is None:
        raise gym.error.DependencyNotInstalled(MP4_NEEDS)


def write(frames: list[NDArray[np.uint8]], path: Path, fps: float) -> None:
    """GIF (Pillow) or MP4 (imageio with ffmpeg, ``pip install imageio[ffmpeg]``)."""
    check_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        images = [Image.fromarray(f) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
        )
    else:
        import imageio.v3 as iio

        iio.imwrite(path, np.stack(frames), fps=fps)


def main(
    policy: str, seed: int, out: str, config: str | None, fps: float, n_objects: int | None
) -> Path:
    """Render one episode of ``policy`` on scene ``seed`` to ``out``."""
    path = Path(out)
    check_path(path)
    frames = episode_frames(make_policy(policy, config, seed), seed, config, n_objects=n_objects)
    write(frames, path, fps)
    return path
