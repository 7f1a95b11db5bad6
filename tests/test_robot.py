"""The Python surface of the UR5 model: round trips, timing, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from forearm_push import UrdfError
from forearm_push.robot import UR5

URDF = Path(__file__).resolve().parents[1] / "rust" / "core" / "assets" / "ur5.urdf"


def test_fk_ik_round_trip() -> None:
    robot = UR5()
    rng = np.random.default_rng(0)
    lim = robot.joint_limits
    for _ in range(200):
        q = rng.uniform(lim[:, 0] / 2, lim[:, 1] / 2)
        T = robot.fk(q)
        assert T.shape == (4, 4) and T.dtype == np.float64
        sols = robot.ik(T)
        assert sols.ndim == 2 and sols.shape[1] == 6 and 1 <= len(sols) <= 8
        for s in sols:
            np.testing.assert_allclose(robot.fk(s), T, atol=1e-9)
        near = robot.ik_nearest(T, q)
        assert near is not None
        np.testing.assert_allclose(near, q, atol=1e-6)


def test_link_poses_end_at_tool0() -> None:
    robot = UR5()
    q = robot.home
    poses = robot.link_poses(q)
    assert "base_link" in poses and "tool0" in poses and "forearm_link" in poses
    np.testing.assert_allclose(poses["tool0"], robot.fk(q), atol=1e-12)


def test_home_is_above_the_table_pointing_down() -> None:
    robot = UR5()
    T = robot.fk(robot.home)
    np.testing.assert_allclose(T[:3, 3], [-0.40, 0.10, 0.50], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)


def test_unreachable_pose_gives_nothing() -> None:
    robot = UR5()
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.0]
    assert robot.ik(T).shape == (0, 6)
    assert robot.ik_nearest(T, np.zeros(6)) is None


def test_move_time_is_the_trapezoid() -> None:
    robot = UR5()
    q = robot.home
    q2 = q.copy()
    q2[0] += 2.0
    v, a = np.pi / 2, 2.5
    assert robot.move_time(q, q2) == pytest.approx(2.0 / v + v / a, abs=1e-12)


def test_action_durations_grow_with_distance() -> None:
    robot = UR5()
    near = robot.pick_time(np.array([-0.4, 0.05]), np.array([-0.4, 0.0]))
    far = robot.pick_time(np.array([-0.4, 0.05]), np.array([-0.4, -0.28]))
    assert near["feasible"] and far["feasible"]
    assert 2.0 < near["duration"] < far["duration"]
    assert sum(t for _, t in near["segments"]) == pytest.approx(near["duration"])
    short = robot.push_time(np.array([-0.3, 0.0]), np.array([-0.3, 0.05]))
    long = robot.push_time(np.array([-0.3, 0.0]), np.array([-0.3, 0.25]))
    assert 0 < short["duration"] < long["duration"]
    bad = robot.pick_time(np.array([-2.0, 0.0]), np.array([-0.4, 0.0]))
    assert not bad["feasible"] and "IK" in bad["reason"]


def test_bad_inputs_raise_naming_the_problem(tmp_path: Path) -> None:
    robot = UR5()
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        robot.fk(np.zeros(5))
    with pytest.raises(ValueError, match="not finite"):
        robot.fk(np.array([0, 0, np.nan, 0, 0, 0.0]))
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        robot.ik(np.eye(3))
    with pytest.raises(ValueError, match="rigid"):
        robot.ik(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        robot.pick_time(np.array([np.inf, 0.0]), np.array([-0.4, 0.0]))
    with pytest.raises(FileNotFoundError, match="nowhere.urdf"):
        UR5.from_urdf("nowhere.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='base_link'>")
    with pytest.raises(UrdfError, match="malformed"):
        UR5.from_urdf(str(bad))
    tilted = tmp_path / "tilted.urdf"
    text = URDF.read_text()
    assert text.count('<joint name="elbow_joint"') == 1
    start = text.index('<joint name="elbow_joint"')
    end = text.index("</joint>", start)
    tilted.write_text(
        text[:start] + text[start:end].replace('xyz="0 0 1"', 'xyz="1 0 0"') + text[end:]
    )
    with pytest.raises(UrdfError, match="elbow_joint"):
        UR5.from_urdf(str(tilted))
    robot.fk(np.zeros(6))


def test_version_is_the_crate_version() -> None:
    import tomllib

    import forearm_push

    cargo = tomllib.loads((URDF.parents[3] / "Cargo.toml").read_text())
    assert forearm_push.__version__ == cargo["workspace"]["package"]["version"]


def test_python_help_has_no_rust_markup() -> None:
    import inspect

    from forearm_push import _core

    docs = {}
    for name, obj in vars(_core).items():
        if inspect.isclass(obj):
            docs[name] = obj.__doc__
            for attr, member in vars(obj).items():
                if not attr.startswith("__"):
                    docs[f"{name}.{attr}"] = getattr(member, "__doc__", None)
    assert docs["UR5.push_time"] and docs["UR5"]
    for where, doc in docs.items():
        assert "`" not in (doc or "") and "[`" not in (doc or ""), f"{where}: {doc}"
