"""Every number that sets how often a loop runs is bounded: out of range, it raises a
ConfigError naming the key and its range, instead of hanging with the GIL released."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import forearm_push
from forearm_push import ConfigError
from forearm_push._core import Batch, Planner

ID = forearm_push.registration.SORT_V0

LOOP_BOUNDS: list[tuple[str, Any, str]] = [
    ("push.backoff_step", 1e-9, r"in \[0.0001, 0.6\]"),
    ("push.backoff_step", 1.0, r"in \[0.0001, 0.6\]"),
    ("physics.dt", 1e-9, r"in \[0.001, 0.1\]"),
    ("physics.dt", 0.2, r"in \[0.001, 0.1\]"),
    ("physics.settle_time", 100.0, r"in \[0, 10\]"),
    ("physics.solver_iterations", 0, r"in \[1, 64\]"),
    ("physics.solver_iterations", 65, r"in \[1, 64\]"),
    ("pick.placement_attempts", 0, r"in \[1, 10000\]"),
    ("pick.placement_attempts", 20_000, r"in \[1, 10000\]"),
    ("timing.sweep_samples", 1, r"in \[2, 1000\]"),
    ("timing.sweep_samples", 5000, r"in \[2, 1000\]"),
    ("timing.approach_samples", 1, r"in \[2, 1000\]"),
    ("timing.approach_samples", 5000, r"in \[2, 1000\]"),
    ("timing.cartesian_speed", 1e-3, r">= 0.0005 m / physics.dt = 0.01 m/s"),
    ("timing.gripper_close", 1e5, r"in \[0, 60\] s"),
    ("timing.gripper_open", -1.0, r"in \[0, 60\] s"),
    ("task.max_steps", 0, r"in \[1, 1000000\]"),
    ("task.max_steps", 2_000_000, r"in \[1, 1000000\]"),
    ("render.width", 0, r"in \[1, 4096\]"),
    ("render.height", 5000, r"in \[1, 4096\]"),
    ("render.pixel_width", 5000, r"in \[1, 4096\]"),
    ("render.pixel_height", 0, r"in \[1, 4096\]"),
    ("scene.max_objects", 0, r"in \[1, 64\]"),
    ("scene.max_objects", 65, r"in \[1, 64\]"),
    ("scene.n_objects", [0, 3], r"\[min, max\] with 1 <= min <= max <= scene.max_objects = 10"),
    ("scene.n_objects", [3, 11], r"\[min, max\] with 1 <= min <= max <= scene.max_objects = 10"),
    ("scene.goal_radius", 2.0, r"in \(0, 1\]"),
    ("scene.table_x", [-100.0, 0.0], r"in \[-5, 5\]"),
    ("scene.table_y", [-0.8, 100.0], r"in \[-5, 5\]"),
    ("scene.workspace_x", [-9.0, -0.25], r"in \[-5, 5\]"),
    ("scene.workspace_y", [-0.3, 9.0], r"in \[-5, 5\]"),
]


#: The sweep pose's angles (Sort-v1's search), each bounded on both sides.
POSE_BOUNDS: list[tuple[str, Any, str]] = [
    ("timing.sweep_roll", 4.0, r"in \[-3.14159\d*, 3.14159\d*\] rad"),
    ("timing.sweep_roll", -4.0, r"in \[-3.14159\d*, 3.14159\d*\] rad"),
    ("timing.sweep_tilt", 2.0, r"in \[-1.5707\d*, 1.5707\d*\] rad"),
    ("timing.sweep_tilt", -2.0, r"in \[-1.5707\d*, 1.5707\d*\] rad"),
]


@pytest.mark.parametrize(("key", "value", "rule"), LOOP_BOUNDS + POSE_BOUNDS)
def test_loop_counts_out_of_range_raise_naming_the_key(key: str, value: Any, rule: str) -> None:
    with pytest.raises(ConfigError, match=rf"`{key}(\[\d\])?` = .*out of range: {rule}"):
        gym.make(ID, **{key: value})


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("velocity_scaling", 1e-6, r"joint 0 turns at most .* rad/s .*>= 0.05 rad/s"),
        ("max_joint_velocity", 1e-3, r"joint 0 turns at most 0.0005 rad/s .*>= 0.05 rad/s"),
        ("max_joint_acceleration", 1e-3, r"accelerate at most 0.0005 rad/s\^2 .*>= 0.05"),
    ],
)
def test_joints_too_slow_for_a_bounded_3d_step_raise(key: str, value: float, message: str) -> None:
    # At 1e-6 of the default speed, one 3D pick would step for days with the GIL released.
    with pytest.raises(ConfigError, match=message):
        gym.make(ID, execution="3d", **{key: value})


def test_the_bounds_still_run_an_episode() -> None:
    env = gym.make(ID, dt=0.001, cartesian_speed=0.5, backoff_step=1e-4, n_objects=[3, 3]).unwrapped
    env.reset(seed=0)
    push = int(np.flatnonzero(env.action_masks()[env.slots :])[0]) + env.slots
    assert env.step(push)[4]["action_valid"]


def test_planner_and_batch_sizes_are_bounded() -> None:
    config = forearm_push.Config()
    with pytest.raises(ValueError, match=r"lookahead depth = 100 is out of range: in \[1, 6\]"):
        Planner(config, "lookahead", depth=100)
    with pytest.raises(ValueError, match=r"lookahead beam = 0 is out of range: in \[1, 32\]"):
        Planner(config, "lookahead", beam=0)
    with pytest.raises(ValueError, match=r"n_envs = 0 is out of range: in \[1, 65536\]"):
        Batch(config, 0)
    with pytest.raises(ValueError, match=r"threads = 5000 is out of range: in \[0, 1024\]"):
        Batch(config, 2, threads=5000)
    env = gym.make(ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"frames = 5000 is out of range: in \[1, 1000\]"):
        env.animate(env.slots, frames=5000)
