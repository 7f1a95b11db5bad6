"""An independent check of the 3D execution engine (rapier3d, ``physics.execution = "3d"``) in
MuJoCo (``pip install mujoco``, part of the ``test`` extra).

The MuJoCo model is built from the same URDF by MuJoCo's own importer (its FK, its collision
primitives), plus what the core puts around it: a table box with its top at z = 0 and the
scene's extent, upright free cylinders (``scene.object_radius``, ``object_height``,
``object_mass``) and the ``robot.gripper`` box if one is configured. The arm is kinematic: every
step its joints are written to the action's joint trajectory (``SortCore.trajectory``, the same
samples the rapier3d engine poses its links at) and their velocities to the trajectory's finite
difference, and a large joint armature keeps contacts from deflecting it within a step, so it
behaves as rapier's kinematic bodies do. Gravity acts on the objects.

Friction: rapier combines the objects' and links' ``physics.friction`` by average (equal values:
that value) and the table's ``physics.table_friction`` with them by minimum (the table
collider's rule). MuJoCo takes the larger of two geoms' frictions, unless one geom has a higher
``priority``, whose friction is then used: the table here has priority 1 and friction
min(table_friction, friction), so the three coefficients are rapier's. Sliding friction only
(condim 3) in an elliptic (isotropic) cone, as rapier's Coulomb contacts: with MuJoCo's default
pyramidal cone a cylinder pushed head-on slides centimetres off the flange, sideways, where
rapier's (and the symmetric physical) push keeps it on the sweep line. Neither bounces
(``physics.restitution`` is 0 in the paper's config; MuJoCo's contacts are soft).

A pick attaches its object to ``tool0`` when the gripper closes, as the rapier3d engine does
(if its axis is within the object radius of the tool's, at the grasp height): it then follows
the tool, written as the arm is, and is released at rest when the gripper opens. It never
collides with the arm, but does with the other objects. It keeps its own mass where rapier's
carried object is kinematic. That is not what separates the engines' picks: with a
thousandfold mass, MuJoCo's picks that rapier's topple neighbours still do not (4 checked).

:func:`execute` runs one action of a ``SortCore``'s current table; :func:`crosscheck` runs a
sample of actions of the experiment's reset states in both engines and writes the comparison
(``forearm-push crosscheck``).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forearm_push._core import UR5, UR5_URDF, Config, SortCore
from forearm_push.config import ConfigLike, config_dict, load_config
from forearm_push.experiment import Settings, scene_seed

#: MuJoCo's step (s): the step REFERENCE.md measured (12k steps/s with 8 cylinders).
TIME_STEP = 0.002
#: Joint armature (kg m^2): orders of magnitude above the arm's own inertia, so a contact
#: cannot deflect the driven arm within a step (rapier's links are kinematic).
ARMATURE = 1.0e4
#: A link touches an object at this distance or closer (m), as in the rapier3d engine.
TOUCH = 1e-3
#: Depth under the table top past which an object has fallen (m), as in the rapier3d engine.
FALL_DEPTH = 0.05
#: An object moved if its centre ended farther than this from where it stood (m).
MOVED = 1e-3
#: The name of the carried object in contacts, as in the rapier3d engine.
PICKED_LINK = "picked_object"

# Collision bits: the table collides with objects, objects with everything, the arm with
# objects only (and the carried object not with the arm).
_TABLE, _OBJECT, _ARM = 1, 2, 4

_COMPILER = (
    '<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="true" '
    'strippath="true"/></mujoco>'
)


def urdf_text(config: Config) -> str:
    """The URDF of ``config``'s arm: ``robot.urdf``'s file, or the embedded UR5."""
    path = config_dict(config)["robot"]["urdf"]
    return Path(path).read_text() if path else UR5_URDF


def _with_compiler(urdf: str) -> str:
    """The URDF with MuJoCo's compiler element inside ``<robot>`` (REFERENCE.md)."""
    start = urdf.index("<robot")
    end = urdf.index(">", start) + 1
    return urdf[:end] + _COMPILER + urdf[end:]


@dataclass
class Result:
    """What one MuJoCo execution did."""

    #: Object centres afterwards, projected onto the table, (n, 2).
    positions: NDArray[np.float64]
    #: Objects whose axis ended tilted past ``physics3d.topple_angle``.
    toppled: list[int]
    #: Objects that fell off the table.
    fallen: list[int]
    #: Every (link, object) that touched (``picked_object`` for the carried one).
    contacts: set[tuple[str, int]]
    #: Whether the pick's gripper closed on nothing.
    missed_grasp: bool
    #: MuJoCo steps simulated.
    steps: int


@dataclass
class Model:
    """A compiled MuJoCo model of one table, with the indices :func:`execute` needs."""

    model: Any
    arm_qpos: NDArray[np.intp]
    arm_dof: NDArray[np.intp]
    tool: int
    #: Per geom: the arm link's name, or None.
    link_of: list[str | None]
    #: Per geom: whether it is the arm's.
    is_arm: NDArray[np.bool_]
    #: Per geom: the object's index, or -1.
    object_of: NDArray[np.intp]
    #: Per object: its body, free joint's qpos address and dof address.
    bodies: list[int]
    qpos: list[int]
    dof: list[int]


def build(config: Config, positions: NDArray[np.float64], picked: int | None = None) -> Model:
    """The MuJoCo model of ``config``'s arm and table with cylinders standing at
    ``positions`` (n, 2); ``picked`` (a pick's object) does not collide with the arm."""
    import mujoco

    values = config_dict(config)
    scene, physics, robot = values["scene"], values["physics"], values["robot"]
    spec = mujoco.MjSpec.from_string(_with_compiler(urdf_text(config)))
    spec.option.timestep = TIME_STEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -physics["gravity"]]
    # Isotropic Coulomb friction, as rapier's: the default pyramidal cone's edges favour
    # directions of the contact frame and slide a head-on pushed cylinder off the flange.
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    friction = physics["friction"]
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = _ARM, 0
        geom.friction = [friction, 0.0, 0.0]
    for joint in spec.joints:
        joint.armature = ARMATURE
    gripper = robot["gripper"]
    if any(g > 0 for g in gripper):
        # The core's gripper box, at its pose in tool0's frame (from the core's own shapes).
        ur5 = UR5(config)
        home = ur5.home
        shape = next(s for s in ur5.collision_shapes(home) if s["link"] == "gripper")
        local = np.linalg.inv(ur5.fk(home)) @ shape["pose"]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, local[:3, :3].flatten())
        spec.body("tool0").add_geom(
            name="gripper",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=0.5 * np.asarray(shape["size"]),
            pos=local[:3, 3],
            quat=quat,
            contype=_ARM,
            conaffinity=0,
            friction=[friction, 0.0, 0.0],
            mass=1e-3,
        )
    (x0, x1), (y0, y1) = scene["table_x"], scene["table_y"]
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5],
        pos=[0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.5],
        friction=[min(physics["table_friction"], friction), 0.0, 0.0],
        priority=1,
        contype=_TABLE,
        conaffinity=0,
    )
    radius, half = scene["object_radius"], 0.5 * scene["object_height"]
    for i, (x, y) in enumerate(np.asarray(positions, dtype=np.float64)):
        body = spec.worldbody.add_body(name=f"object{i}", pos=[x, y, half])
        body.add_freejoint()
        affinity = _TABLE | _OBJECT | (0 if picked == i else _ARM)
        body.add_geom(
            name=f"object{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[radius, half, 0.0],
            mass=scene["object_mass"],
            friction=[friction, 0.0, 0.0],
            contype=_OBJECT,
            conaffinity=affinity,
        )
    model = spec.compile()
    # The URDF's joints, in chain order (the objects' are free joints).
    arm = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    link_of: list[str | None] = [None] * model.ngeom
    object_of = np.full(model.ngeom, -1, dtype=np.intp)
    n = len(positions)
    for g in range(model.ngeom):
        name = model.body(model.geom_bodyid[g]).name
        if name.startswith("object"):
            object_of[g] = int(name.removeprefix("object"))
        elif model.geom(g).name != "table":
            link_of[g] = "gripper" if model.geom(g).name == "gripper" else name
    bodies = [model.body(f"object{i}").id for i in range(n)]
    return Model(
        model=model,
        arm_qpos=np.array([model.jnt_qposadr[j] for j in arm], dtype=np.intp),
        arm_dof=np.array([model.jnt_dofadr[j] for j in arm], dtype=np.intp),
        tool=model.body("tool0").id,
        link_of=link_of,
        is_arm=np.array([link is not None for link in link_of]),
        object_of=object_of,
        bodies=bodies,
        qpos=[int(model.jnt_qposadr[model.body_jntadr[b]]) for b in bodies],
        dof=[int(model.jnt_dofadr[model.body_jntadr[b]]) for b in bodies],
    )


def _tool_poses(m: Model, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """tool0's position (T, 3) and quaternion (T, 4) at each configuration, by MuJoCo's FK."""
    import mujoco

    d = mujoco.MjData(m.model)
    pos = np.empty((len(q), 3))
    quat = np.empty((len(q), 4))
    for k, qk in enumerate(q):
        d.qpos[m.arm_qpos] = qk
        mujoco.mj_kinematics(m.model, d)
        pos[k] = d.xpos[m.tool]
        quat[k] = d.xquat[m.tool]
    return pos, quat


def _compose(p1: Any, q1: Any, p2: Any, q2: Any) -> tuple[NDArray[np.float64], ...]:
    """The pose (p1, q1) * (p2, q2)."""
    import mujoco

    p, q = np.empty(3), np.empty(4)
    mujoco.mju_mulPose(p, q, np.asarray(p1), np.asarray(q1), np.asarray(p2), np.asarray(q2))
    return p, q


def execute(core: SortCore, action: int, config: Config) -> Result:
    """Executes ``action`` of ``core``'s current table in MuJoCo (``core`` is not changed);
    an invalid action raises ``InvalidActionError``."""
    import mujoco

    values = config_dict(config)
    scene, physics = values["scene"], values["physics"]
    traj = core.trajectory(action, TIME_STEP)
    positions = core.positions
    pick = traj["kind"] == "pick"
    picked = int(traj["object"]) if pick else None
    m = build(config, positions, picked)
    model, d = m.model, mujoco.MjData(m.model)
    times, q = traj["times"], traj["q"]
    # The trajectory's joint velocity over each step (the last step repeats).
    dq = np.diff(q, axis=0, append=q[-1:]) / TIME_STEP
    tool_pos, tool_quat = _tool_poses(m, q)
    radius, half = scene["object_radius"], 0.5 * scene["object_height"]
    grasp_height = values["timing"]["grasp_height"]
    d.qpos[m.arm_qpos] = q[0]
    mujoco.mj_forward(model, d)
    contacts: set[tuple[str, int]] = set()
    carried: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    grasped = released = missed = False
    fallen: list[int] = []
    settle_steps = math.ceil(physics["settle_time"] / TIME_STEP)
    steps = 0
    next_qpos = np.empty(model.nq)
    qvel = np.empty(model.nv)
    for k in range(len(times) - 1 + settle_steps):
        moving = k < len(times) - 1
        kk = min(k, len(times) - 1)
        if pick and not grasped and times[kk] >= traj["grasp_time"]:
            grasped = True
            carried = _grasp(m, d, picked, tool_pos[kk], tool_quat[kk], radius, half, grasp_height)
            missed = carried is None
        if carried is not None and not released and times[kk] >= traj["release_time"]:
            released = True
            carried = None
            d.qvel[m.dof[picked] : m.dof[picked] + 6] = 0.0
        if not moving and _max_speed(m, d, radius) < physics["settle_speed"]:
            break
        d.qpos[m.arm_qpos] = q[kk]
        d.qvel[m.arm_dof] = dq[kk] if moving else 0.0
        if carried is not None:
            a = m.qpos[picked]
            kn = min(kk + 1, len(times) - 1)
            p, r = _compose(tool_pos[kk], tool_quat[kk], *carried)
            d.qpos[a : a + 3], d.qpos[a + 3 : a + 7] = p, r
            next_qpos[:] = d.qpos
            p, r = _compose(tool_pos[kn], tool_quat[kn], *carried)
            next_qpos[a : a + 3], next_qpos[a + 3 : a + 7] = p, r
            mujoco.mj_differentiatePos(model, qvel, TIME_STEP, d.qpos, next_qpos)
            d.qvel[m.dof[picked] : m.dof[picked] + 6] = qvel[m.dof[picked] : m.dof[picked] + 6]
        mujoco.mj_step(model, d)
        steps += 1
        _record(m, d, picked, contacts)
        for i, b in enumerate(m.bodies):
            if i not in fallen and d.xpos[b][2] < -FALL_DEPTH:
                fallen.append(i)
    cos_topple = math.cos(math.radians(values["physics3d"]["topple_angle"]))
    toppled = [
        i
        for i, b in enumerate(m.bodies)
        if i not in fallen and d.xmat[b].reshape(3, 3)[2, 2] < cos_topple
    ]
    return Result(
        positions=np.array([d.xpos[b][:2] for b in m.bodies]),
        toppled=toppled,
        fallen=fallen,
        contacts=contacts,
        missed_grasp=missed,
        steps=steps,
    )


def _grasp(
    m: Model,
    d: Any,
    i: int | None,
    tool_pos: NDArray[np.float64],
    tool_quat: NDArray[np.float64],
    radius: float,
    half: float,
    grasp_height: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The carried object's pose in tool0's frame, or None when the gripper closes beside it
    (the rapier3d engine's grasp test)."""
    import mujoco

    assert i is not None
    c = d.xpos[m.bodies[i]]
    if math.hypot(c[0] - tool_pos[0], c[1] - tool_pos[1]) > radius or (
        abs(c[2] - grasp_height) > half
    ):
        return None
    inv_p, inv_q = np.empty(3), np.empty(4)
    mujoco.mju_negPose(inv_p, inv_q, tool_pos, tool_quat)
    return _compose(inv_p, inv_q, c.copy(), d.xquat[m.bodies[i]].copy())


def _record(m: Model, d: Any, picked: int | None, contacts: set[tuple[str, int]]) -> None:
    """Adds each touching (link, object) of the step to ``contacts``."""
    if d.ncon == 0:
        return
    g = d.contact.geom[: d.ncon]
    o1, o2 = m.object_of[g[:, 0]], m.object_of[g[:, 1]]
    arm1, arm2 = m.is_arm[g[:, 0]], m.is_arm[g[:, 1]]
    keep = (arm1 & (o2 >= 0)) | (arm2 & (o1 >= 0))
    if picked is not None:
        keep |= (o1 >= 0) & (o2 >= 0) & ((o1 == picked) | (o2 == picked))
    keep &= d.contact.dist[: d.ncon] <= TOUCH
    for k in np.flatnonzero(keep):
        a, b = int(o1[k]), int(o2[k])
        if a >= 0 and b >= 0:
            contacts.add((PICKED_LINK, b if a == picked else a))
        else:
            link = m.link_of[g[k, 0]] or m.link_of[g[k, 1]]
            assert link is not None
            contacts.add((link, max(a, b)))


def _max_speed(m: Model, d: Any, radius: float) -> float:
    """The fastest object's speed (m/s; spin as rim speed), as the rapier3d engine's."""
    speed = 0.0
    for a in m.dof:
        v = d.qvel[a : a + 6]
        speed = max(speed, float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:])) * radius)
    return speed


# The comparison.


@dataclass
class Sample:
    """Which actions :func:`crosscheck` runs: the valid pushes (at most ``pushes`` per table,
    in action order) and ``picks`` valid picks of the reset state of each experiment scene
    (scene k of count n from seed ``seed + 1000 n + k``, k < ``scenes``, n in
    [``n_min``, ``n_max``])."""

    n_min: int = 3
    n_max: int = 10
    scenes: int = 3
    seed: int = 0
    pushes: int = 10
    picks: int = 1
    config: ConfigLike = None
    out: str = "docs/crosscheck"
    #: Config overrides for MuJoCo's model alone (a deliberately wrong model, to show that
    #: the agreement measured can fail).
    mujoco_overrides: dict[str, Any] = field(default_factory=dict)


def _in_goal(p: NDArray[np.float64], goal: NDArray[np.float64], radius: float) -> bool:
    return bool(np.hypot(*(p - goal)) <= radius)


def compare(core: SortCore, action: int, config: Config, seed: int) -> dict[str, Any]:
    """One action executed in both engines from ``core``'s current table (restored after),
    MuJoCo's model from ``config`` (normally ``core``'s): a row of ``pairs.csv`` and the
    per-object differences."""
    state = core.get_state()
    before = core.positions
    colors, goals = core.colors, core.goals
    goal_radius = config_dict(config)["scene"]["goal_radius"]
    t0 = time.perf_counter()
    _, _, _, info = core.step(action)
    t1 = time.perf_counter()
    core.set_state(state)
    mj = execute(core, action, config)
    t2 = time.perf_counter()
    rapier = np.asarray(info["positions"])
    diff = np.hypot(*(rapier - mj.positions).T)
    moved = (np.hypot(*(rapier - before).T) > MOVED) | (
        np.hypot(*(mj.positions - before).T) > MOVED
    )
    obj = int(info["action_object"])
    in_goal = [
        (
            _in_goal(rapier[i], goals[colors[i]], goal_radius),
            _in_goal(mj.positions[i], goals[colors[i]], goal_radius),
        )
        for i in range(len(before))
    ]
    r_contacts = {(c["link"], int(c["object"])) for c in info["contacts"]}
    return {
        "seed": seed,
        "n": len(before),
        "action": action,
        "kind": info["action_kind"],
        "object": obj,
        "diff": diff,
        "moved": moved,
        "rapier_move": float(np.hypot(*(rapier[obj] - before[obj]))),
        "mujoco_move": float(np.hypot(*(mj.positions[obj] - before[obj]))),
        "in_goal": in_goal,
        "rapier_contacts": r_contacts,
        "mujoco_contacts": mj.contacts,
        "rapier_toppled": sorted(info["toppled"]),
        "mujoco_toppled": mj.toppled,
        "rapier_fallen": sorted(info["fallen"]),
        "mujoco_fallen": mj.fallen,
        "rapier_s": t1 - t0,
        "mujoco_s": t2 - t1,
    }


def actions_of(core: SortCore, pushes: int, picks: int) -> list[int]:
    """The first ``pushes`` valid pushes and ``picks`` valid picks of ``core``'s table."""
    mask = core.action_masks()
    slots = core.slots
    valid_picks = [a for a in range(slots) if mask[a]]
    valid_pushes = [a for a in range(slots, 2 * slots) if mask[a]]
    return valid_pushes[:pushes] + valid_picks[:picks]


def run_pairs(sample: Sample, progress: bool = False) -> list[dict[str, Any]]:
    """Every sampled action compared (:func:`compare`), in scene order."""
    from tqdm import tqdm

    scenes = Settings(seed=sample.seed)
    jobs: list[tuple[int, int]] = [
        (n, scene_seed(scenes, n, k))
        for n in range(sample.n_min, sample.n_max + 1)
        for k in range(sample.scenes)
    ]
    rows: list[dict[str, Any]] = []
    for n, seed in tqdm(jobs, disable=not progress, desc="crosscheck"):
        config = load_config(
            sample.config, **{"physics.execution": "3d", "scene.n_objects": [n, n]}
        )
        mj_config = load_config(config, **sample.mujoco_overrides)
        core = SortCore(config)
        core.reset(seed)
        for action in actions_of(core, sample.pushes, sample.picks):
            rows.append(compare(core, action, mj_config, seed))
    return rows


def _stats(x: Iterable[float]) -> dict[str, float | int]:
    a = np.asarray(list(x), dtype=np.float64)
    if a.size == 0:
        return {"count": 0}
    return {
        "count": int(a.size),
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "max": float(a.max()),
    }


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Agreement of the two engines over ``rows`` (from :func:`run_pairs`), per kind."""
    out: dict[str, Any] = {}
    for kind in ("push", "pick"):
        rs = [r for r in rows if r["kind"] == kind]
        if not rs:
            continue
        own = [float(r["diff"][r["object"]]) for r in rs]
        # Actions that moved their object alone, in both engines: no object-object contacts,
        # whose order is chaotic.
        alone = [float(r["diff"][r["object"]]) for r in rs if r["moved"].sum() == 1]
        others = [
            float(r["diff"][j])
            for r in rs
            for j in range(r["n"])
            if j != r["object"] and r["moved"][j]
        ]
        goals = [g for r in rs for g in r["in_goal"]]
        goals_moved = [g for r in rs for g, m in zip(r["in_goal"], r["moved"], strict=True) if m]
        pairs_r = [(r["action"], c) for r in rs for c in r["rapier_contacts"]]
        pairs_m = [(r["action"], c) for r in rs for c in r["mujoco_contacts"]]
        both = sum(len(r["rapier_contacts"] & r["mujoco_contacts"]) for r in rs)
        out[kind] = {
            "actions": len(rs),
            "own_object_difference_m": _stats(own),
            "own_object_difference_moved_alone_m": _stats(alone),
            "other_moved_objects_difference_m": _stats(others),
            "in_goal_agreement": float(np.mean([a == b for a, b in goals])),
            "in_goal_agreement_moved": float(np.mean([a == b for a, b in goals_moved])),
            # MuJoCo's travel of the action's object less rapier3d's (m).
            "own_travel_difference_m": {
                k: float(f(np.array([r["mujoco_move"] - r["rapier_move"] for r in rs])))
                for k, f in (("median", np.median), ("mean", np.mean))
            },
            "contact_sets_equal": float(
                np.mean([r["rapier_contacts"] == r["mujoco_contacts"] for r in rs])
            ),
            "contacts_rapier": len(pairs_r),
            "contacts_mujoco": len(pairs_m),
            "contacts_in_both": both,
            "toppled_rapier": sum(len(r["rapier_toppled"]) for r in rs),
            "toppled_mujoco": sum(len(r["mujoco_toppled"]) for r in rs),
            "toppled_agreement": float(
                np.mean([r["rapier_toppled"] == r["mujoco_toppled"] for r in rs])
            ),
            "fallen_agreement": float(
                np.mean([r["rapier_fallen"] == r["mujoco_fallen"] for r in rs])
            ),
            "rapier_ms_median": 1e3 * float(np.median([r["rapier_s"] for r in rs])),
            "mujoco_ms_median": 1e3 * float(np.median([r["mujoco_s"] for r in rs])),
        }
    return out


def _links(contacts: set[tuple[str, int]]) -> str:
    return " ".join(f"{link}:{o}" for link, o in sorted(contacts))


def write(rows: list[dict[str, Any]], summary: dict[str, Any], sample: Sample) -> Path:
    """``summary.json``, ``pairs.csv`` and ``agreement.png`` into ``sample.out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(sample.out)
    out.mkdir(parents=True, exist_ok=True)
    keys = ("n_min", "n_max", "scenes", "seed", "pushes", "picks")
    settings: dict[str, Any] = {k: getattr(sample, k) for k in keys}
    settings["mujoco_time_step"] = TIME_STEP
    with open(out / "summary.json", "w") as f:
        json.dump({"settings": settings, **summary}, f, indent=2)
        f.write("\n")
    with open(out / "pairs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([
            "seed", "n", "action", "kind", "object", "own_difference_m", "rapier_own_move_m",
            "mujoco_own_move_m", "other_moved", "other_max_difference_m", "in_goal_disagree",
            "rapier_contacts", "mujoco_contacts", "rapier_toppled", "mujoco_toppled",
        ])  # fmt: skip
        for r in rows:
            others = [r["diff"][j] for j in range(r["n"]) if j != r["object"] and r["moved"][j]]
            w.writerow([
                r["seed"], r["n"], r["action"], r["kind"], r["object"],
                f"{r['diff'][r['object']]:.5f}", f"{r['rapier_move']:.5f}",
                f"{r['mujoco_move']:.5f}", len(others),
                f"{max(others, default=0.0):.5f}", sum(a != b for a, b in r["in_goal"]),
                _links(r["rapier_contacts"]), _links(r["mujoco_contacts"]),
                " ".join(map(str, r["rapier_toppled"])), " ".join(map(str, r["mujoco_toppled"])),
            ])  # fmt: skip
    pushes = [r for r in rows if r["kind"] == "push"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    own = np.array([r["diff"][r["object"]] for r in pushes])
    others = np.array([
        r["diff"][j] for r in pushes for j in range(r["n"]) if j != r["object"] and r["moved"][j]
    ])  # fmt: skip
    bins = np.logspace(-5, 0, 41)
    ax1.hist([np.maximum(own, 1e-5), np.maximum(others, 1e-5)], bins=bins,
             label=["pushed object", "other moved objects"])  # fmt: skip
    ax1.set_xscale("log")
    ax1.set_xlabel("final position, rapier3d vs MuJoCo (m)")
    ax1.set_ylabel("objects")
    ax1.set_title(f"{len(pushes)} pushes")
    ax1.legend()
    ax2.scatter([r["rapier_move"] for r in pushes], [r["mujoco_move"] for r in pushes], s=8)
    top = max([r["rapier_move"] for r in pushes] + [r["mujoco_move"] for r in pushes] + [0.01])
    ax2.plot([0, top], [0, top], "k--", lw=0.8)
    ax2.set_xlabel("pushed object's travel in rapier3d (m)")
    ax2.set_ylabel("in MuJoCo (m)")
    ax2.set_title("pushed object's travel")
    fig.tight_layout()
    fig.savefig(out / "agreement.png", dpi=120)
    plt.close(fig)
    return out


def crosscheck(sample: Sample, progress: bool = True) -> dict[str, Any]:
    """Runs :func:`run_pairs`, writes the files (:func:`write`) and returns the summary."""
    start = time.perf_counter()
    rows = run_pairs(sample, progress)
    summary = summarize(rows)
    summary["wall_s"] = time.perf_counter() - start
    write(rows, summary, sample)
    return summary


__all__ = [
    "Model",
    "Result",
    "Sample",
    "build",
    "compare",
    "crosscheck",
    "execute",
    "run_pairs",
    "summarize",
    "urdf_text",
    "write",
]
