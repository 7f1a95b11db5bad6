"""Collision-checked feasibility: every configuration of an action keeps every link's URDF
collision shape above the table and off the base, by ``timing.collision_margin``.

The link heights are recomputed here independently of the core's collision module: from the
URDF's ``<collision>`` elements (read with ElementTree) posed by ``UR5.link_poses``."""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET
from functools import cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from numpy.typing import NDArray

import forearm_push
from forearm_push import ConfigError, UrdfError
from forearm_push._core import Config
from forearm_push.config import load_config
from forearm_push.robot import UR5

ID = forearm_push.registration.SORT_V0
URDF = Path(__file__).resolve().parents[1] / "rust" / "core" / "assets" / "ur5.urdf"
MARGIN = 0.005  # configs/paper.toml
STEP = 0.05
# Links whose height the mount fixes: the check leaves them out.
MOUNTED = {"base_link_inertia", "shoulder_link"}


def rpy_matrix(r: float, p: float, y: float) -> NDArray[np.float64]:
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


@cache
def urdf_cylinders() -> dict[str, list[tuple[NDArray[np.float64], float, float]]]:
    """link -> [(origin 4x4, radius, half length)] of its collision cylinders."""
    out: dict[str, list[tuple[NDArray[np.float64], float, float]]] = {}
    for link in ET.parse(URDF).getroot().iter("link"):
        for col in link.iter("collision"):
            origin = col.find("origin")
            assert origin is not None
            xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
            m = np.eye(4)
            m[:3, :3] = rpy_matrix(*rpy)
            m[:3, 3] = xyz
            cyl = col.find("geometry/cylinder")
            assert cyl is not None, "the embedded URDF has cylinders only"
            out.setdefault(link.get("name", ""), []).append(
                (m, float(cyl.get("radius", "")), 0.5 * float(cyl.get("length", "")))
            )
    return out


def table_heights(robot: UR5, q: NDArray[np.float64]) -> dict[str, float]:
    """Lowest point of each checked link's collision shape above z = 0, from link_poses."""
    poses = robot.link_poses(q)
    out: dict[str, float] = {}
    for link, shapes in urdf_cylinders().items():
        if link in MOUNTED:
            continue
        for origin, r, h in shapes:
            m = poses[link] @ origin
            az = m[2, 2]  # world z of the cylinder's axis
            low = m[2, 3] - h * abs(az) - r * math.sqrt(max(0.0, 1.0 - az * az))
            out[link] = min(out.get(link, math.inf), low)
    return out


# The base cluster: vertical cylinders on the base axis, (radius, z low, z high).
BASE = [(0.075, 0.0, 0.09), (0.06, 0.089159 - 0.075, 0.089159 + 0.075)]


@cache
def surface_points() -> dict[str, list[tuple[NDArray[np.float64], NDArray[np.float64]]]]:
    """link -> [(origin, 3 x k points on its cylinder: rims, a lateral grid, cap disks)], for
    the links checked against the base, about 5 mm apart."""
    out: dict[str, list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = {}
    phi = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
    for link, shapes in urdf_cylinders().items():
        if link in MOUNTED or link == "upper_arm_link":
            continue
        for origin, r, h in shapes:
            z = np.linspace(-h, h, max(2, math.ceil(2 * h / 0.005) + 1))
            lateral = [(r * np.cos(p), r * np.sin(p), zz) for p in phi for zz in z]
            caps = [
                (rr * np.cos(p), rr * np.sin(p), zz)
                for p in phi
                for rr in np.linspace(0.0, r, 6)
                for zz in (-h, h)
            ]
            out.setdefault(link, []).append((origin, np.array(lateral + caps).T))
    return out


def base_gap(robot: UR5, q: NDArray[np.float64]) -> float:
    """Distance from the elbow-and-later links to the base cluster, from points on their
    cylinders: an overestimate, by about 3 mm at most."""
    poses = robot.link_poses(q)
    best = math.inf
    for link, shapes in surface_points().items():
        for origin, local in shapes:
            m = poses[link] @ origin
            pts = m[:3, :3] @ local + m[:3, 3:4]
            rho = np.hypot(pts[0], pts[1])
            for radius, lo, hi in BASE:
                dr = np.maximum(rho - radius, 0.0)
                dz = np.maximum(np.maximum(lo - pts[2], pts[2] - hi), 0.0)
                best = min(best, float(np.min(np.hypot(dr, dz))))
    return best


def sampled(path: list[NDArray[np.float64]], step: float = STEP) -> list[tuple[int, NDArray]]:
    """(segment, configuration) along each segment's joint path, at most `step` apart."""
    out: list[tuple[int, NDArray]] = []
    for k, vertices in enumerate(path):
        out.append((k, vertices[0]))
        for a, b in itertools.pairwise(vertices):
            n = max(1, math.ceil(float(np.max(np.abs(b - a))) / step))
            out.extend((k, a + (b - a) * i / n) for i in range(1, n + 1))
    return out


def lowest_along(robot: UR5, path: list[NDArray[np.float64]]) -> tuple[float, str, int]:
    """The lowest link point over the whole path: (height, link, segment) of the first
    configuration, in path order, where any link is under the margin, else the minimum."""
    best = (math.inf, "", -1)
    for k, q in sampled(path):
        heights = table_heights(robot, q)
        link = min(heights, key=heights.__getitem__)
        if heights[link] < MARGIN:
            first_low = next(n for n, z in heights.items() if z < MARGIN)  # chain order
            return heights[first_low], first_low, k
        if heights[link] < best[0]:
            best = (heights[link], link, k)
    return best


def min_height(robot: UR5, path: list[NDArray[np.float64]]) -> tuple[float, str]:
    """The lowest point of any checked link over the whole path, and its link."""
    lows = [min((z, n) for n, z in table_heights(robot, q).items()) for _, q in sampled(path)]
    return min(lows)


def unchecked() -> Config:
    return load_config(check_collisions=False)


def test_the_embedded_collision_shapes_are_the_urdf_cylinders() -> None:
    robot = UR5()
    q = robot.home
    shapes = robot.collision_shapes(q)
    poses = robot.link_poses(q)
    assert [s["link"] for s in shapes] == list(urdf_cylinders())
    for s in shapes:
        ((origin, r, h),) = urdf_cylinders()[s["link"]]
        assert s["kind"] == "cylinder" and s["radius"] == r and s["length"] == pytest.approx(2 * h)
        np.testing.assert_allclose(s["pose"], poses[s["link"]] @ origin, atol=1e-12)


def test_clearances_are_the_link_heights_from_link_poses() -> None:
    robot = UR5()
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 6)
        ours = table_heights(robot, q)
        core = robot.clearances(q)
        for link, c in core.items():
            if link in MOUNTED:
                assert c == {"table": None, "base": None}
                continue
            assert c["table"] == pytest.approx(ours[link], abs=1e-12), link
            if link == "upper_arm_link":
                assert c["base"] is None
            else:
                assert c["base"] is not None and c["base"] >= 0.0


def test_seed0_action11_put_the_elbow_under_the_table_and_is_now_checked() -> None:
    """Seed 0, action 11 (push of object 1): the kinematic model alone reached it with the
    elbow 0.2 m under the table. With the check, it is either invalid, naming the link and
    the segment, or planned on another IK branch that keeps every link above the table."""
    off = gym.make(ID, check_collisions=False).unwrapped
    off.reset(seed=0)
    before = off.predict(11)
    assert before["action_valid"]
    robot_off = UR5(unchecked())
    timing = robot_off.push_time(before["sweep_start"], before["sweep_end"])
    low, link = min_height(robot_off, timing["path"])
    assert low < -0.1, (low, link)
    elbow = min(robot_off.link_poses(q)["forearm_link"][2, 3] for _, q in sampled(timing["path"]))
    assert elbow < -0.15

    on = gym.make(ID).unwrapped
    on.reset(seed=0)
    after = on.predict(11)
    checked = UR5().push_time(before["sweep_start"], before["sweep_end"])
    if after["action_valid"]:
        assert checked["feasible"] and checked["duration"] != timing["duration"]
        assert min_height(UR5(), checked["path"])[0] >= MARGIN
    else:
        reason = after["invalid_reason"]
        assert "the table" in reason and "segment" in reason and "link `" in reason, reason
        assert not on.action_masks()[11]


def reset_actions(seeds: range) -> list[dict[str, Any]]:
    """Every action valid under the kinematic model alone in the reset states of `seeds`."""
    off = gym.make(ID, check_collisions=False).unwrapped
    out = []
    for seed in seeds:
        off.reset(seed=seed)
        n = len(off.positions)
        for a in range(2 * off.slots):
            kind_index = a if a < off.slots else a - off.slots
            if kind_index >= n:
                continue
            pred = off.predict(a)
            if pred["action_valid"]:
                p = off.positions[kind_index]
                out.append({"seed": seed, "action": a, "pred": pred, "p": p})
    return out


def test_link_heights_of_reset_actions_agree_with_link_poses() -> None:
    """Over 1,000+ actions of reset states: where the independent heights say every link
    clears the margin, the core keeps the action as it was (same duration, the same path);
    where they say a link dips under it, the core rejects it naming that link and segment,
    or re-plans it on a branch that the heights say is clear."""
    robot_off, robot_on = UR5(unchecked()), UR5()
    actions = reset_actions(range(90))
    assert len(actions) >= 1000, len(actions)
    on = gym.make(ID).unwrapped
    kept = rejected = replanned = base = 0
    current_seed = -1
    for act in actions:
        pred = act["pred"]
        if "sweep_start" in pred:
            args = (pred["sweep_start"], pred["sweep_end"])
            t_off, t_on = robot_off.push_time(*args), robot_on.push_time(*args)
        else:
            args = (act["p"], pred["place"])
            t_off, t_on = robot_off.pick_time(*args), robot_on.pick_time(*args)
        assert t_off["feasible"] and t_off["duration"] == pred["duration"]
        low, link, segment = lowest_along(robot_off, t_off["path"])
        if low >= MARGIN:
            if t_on["feasible"] and t_on["duration"] == t_off["duration"]:
                kept += 1
            else:
                near_base = min(base_gap(robot_off, q) for _, q in sampled(t_off["path"]))
                # Clear of the table: only the base can have stopped or re-planned it.
                if not t_on["feasible"]:
                    assert "the base" in t_on["reason"], t_on["reason"]
                # The sampled gap overestimates the distance by millimetres.
                assert near_base < MARGIN + 0.01, near_base
                base += 1
        elif t_on["feasible"]:
            assert t_on["duration"] != t_off["duration"]
            assert min_height(robot_on, t_on["path"])[0] >= MARGIN
            replanned += 1
        else:
            reason = t_on["reason"]
            if "the table" in reason:
                # The first branch's first offending link and segment are the ones named.
                assert f"link `{link}`" in reason and f"segment {segment} " in reason, (
                    reason,
                    link,
                    segment,
                )
            rejected += 1
        # The env agrees with the timing model for pushes (the sweep is pure geometry).
        if "sweep_start" in pred:
            if act["seed"] != current_seed:
                on.reset(seed=act["seed"])
                current_seed = act["seed"]
            assert on.predict(act["action"])["action_valid"] == t_on["feasible"]
    assert kept > 800 and rejected + replanned > 0, (kept, rejected, replanned, base)


def test_the_margin_key_moves_the_line() -> None:
    """A push whose lowest link point sits at height m: feasible (unchanged) with a margin
    just below m, not on its first branch just above it."""
    off = gym.make(ID, check_collisions=False).unwrapped
    off.reset(seed=3)
    pred = next(p for a in range(off.slots, 2 * off.slots) if (p := off.predict(a))["action_valid"])
    args = (pred["sweep_start"], pred["sweep_end"])
    path = UR5(unchecked()).push_time(*args)["path"]
    low = min_height(UR5(), path)[0]
    assert 0.0 < low < 0.05
    below = UR5(load_config(collision_margin=low - 1e-3)).push_time(*args)
    assert below["feasible"] and below["duration"] == pred["duration"]
    above = UR5(load_config(collision_margin=low + 1e-3)).push_time(*args)
    assert not above["feasible"] or above["duration"] != pred["duration"]
    if not above["feasible"]:
        assert "the table" in above["reason"] and f"margin {low + 1e-3}" in above["reason"]


def test_a_larger_margin_masks_a_superset() -> None:
    envs = [gym.make(ID, collision_margin=m).unwrapped for m in (0.0, 0.01, 0.04)]
    counts = [0, 0, 0]
    for seed in range(15):
        masks = []
        for k, env in enumerate(envs):
            env.reset(seed=seed)
            masks.append(env.action_masks())
            counts[k] += int(masks[-1].sum())
        # Not a strict subset in general (another branch may be taken), but here and
        # overall, a larger margin never makes more actions valid.
        assert masks[1].sum() <= masks[0].sum() and masks[2].sum() <= masks[1].sum()
    assert counts[2] < counts[0], counts


@pytest.mark.parametrize(
    ("key", "value", "rule"),
    [
        ("timing.collision_margin", -0.01, r"in \[0, 0.05\] m"),
        ("timing.collision_margin", 0.2, r"in \[0, 0.05\] m"),
        ("timing.collision_step", 0.0, r"in \[0.001, 0.5\] rad"),
        ("timing.collision_step", 1.0, r"in \[0.001, 0.5\] rad"),
        ("robot.gripper", [-0.1, 0.05, 0.1], r"in \[0, 0.5\] m"),
        ("robot.gripper", [0.1, 0.0, 0.1], r"three positive sizes"),
    ],
)
def test_bad_collision_keys_raise_naming_the_key(key: str, value: Any, rule: str) -> None:
    with pytest.raises(ConfigError, match=rf"`{key}(\[\d\])?` = .*out of range: {rule}"):
        gym.make(ID, **{key: value})


def test_non_numbers_raise_naming_the_key() -> None:
    with pytest.raises(ConfigError, match="timing.collision_margin"):
        gym.make(ID, collision_margin=float("nan"))
    with pytest.raises(ConfigError, match="timing.check_collisions"):
        gym.make(ID, check_collisions="yes")


def test_a_mesh_collision_is_a_urdf_error_naming_the_link(tmp_path: Path) -> None:
    text = URDF.read_text().replace(
        '<cylinder radius="0.045" length="0.12"/>\n      </geometry>\n    </collision>',
        '<mesh filename="wrist.stl"/>\n      </geometry>\n    </collision>',
        1,
    )
    bad = tmp_path / "mesh.urdf"
    bad.write_text(text)
    with pytest.raises(UrdfError, match=r"link `wrist_1_link`.*wrist\.stl"):
        UR5.from_urdf(str(bad))


def test_a_gripper_box_is_checked_like_a_link() -> None:
    """A 0.10 m gripper below tool0, which the paper's model puts at the 0.05 m grasp
    height, goes through the table in every pick; pushes hold the tool sideways."""
    robot = UR5(load_config(gripper=[0.08, 0.06, 0.10]))
    shapes = robot.collision_shapes(robot.home)
    gripper = shapes[-1]
    assert gripper["link"] == "gripper" and gripper["kind"] == "box"
    np.testing.assert_allclose(gripper["size"], [0.08, 0.06, 0.10])
    tool = robot.fk(robot.home)
    np.testing.assert_allclose(gripper["pose"][:3, 3], tool[:3, 3] + 0.05 * tool[:3, 2])
    pick = robot.pick_time(np.array([-0.4, 0.1]), np.array([-0.4, -0.1]))
    assert not pick["feasible"] and "link `gripper`" in pick["reason"], pick
    assert "the table" in pick["reason"]
    push = robot.push_time(np.array([-0.45, 0.0]), np.array([-0.35, 0.0]))
    assert push["feasible"], push
    assert UR5().pick_time(np.array([-0.4, 0.1]), np.array([-0.4, -0.1]))["feasible"]


def test_check_collisions_off_is_the_kinematic_model_alone() -> None:
    """Switched off, no action is rejected for a collision, and every action valid with the
    check is valid without it, at the same duration or (re-planned) another."""
    off, on = (gym.make(ID, check_collisions=c).unwrapped for c in (False, True))
    for seed in range(5):
        off.reset(seed=seed)
        on.reset(seed=seed)
        m_off, m_on = off.action_masks(), on.action_masks()
        assert not np.any(m_on & ~m_off)
        for a in np.flatnonzero(~m_off):
            reason = off.predict(int(a)).get("invalid_reason", "")
            assert "comes within" not in reason
