"""The joint trajectory binding (SortCore.trajectory) and the MuJoCo cross-check of the 3D
execution engine (forearm_push.mujoco_check)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from forearm_push import InvalidActionError, load_config
from forearm_push._core import UR5, Config, SortCore
from forearm_push.cli import main
from forearm_push.config import config_dict

mujoco = pytest.importorskip("mujoco")

from forearm_push import mujoco_check as mjc  # noqa: E402

#: The agreement bars on pushes, from the measured distribution (docs/crosscheck/summary.json,
#: README "Cross-check in MuJoCo") with margin: the pushed object's final position, median over
#: the pushes that moved it alone (measured about 1 mm) and over all pushes.
ALONE_MEDIAN_BAR = 0.003
PUSHED_MEDIAN_BAR = 0.01
IN_GOAL_BAR = 0.9


def _core(n: int = 6, seed: int = 1006, **overrides: object) -> tuple[SortCore, Config]:
    overrides = {"physics.execution": "3d", "scene.n_objects": [n, n], **overrides}
    config = load_config(None, **overrides)
    core = SortCore(config)
    core.reset(seed)
    return core, config


def _valid(core: SortCore, kind: str) -> list[int]:
    mask = core.action_masks()
    s = core.slots
    span = range(s) if kind == "pick" else range(s, 2 * s)
    return [a for a in span if mask[a]]


def _segment(traj: dict, motion: str) -> tuple[float, float]:
    seg = next(s for s in traj["segments"] if s["motion"] == motion)
    return seg["start"], seg["start"] + seg["duration"]


def test_push_trajectory_follows_the_sweep_from_home_to_home() -> None:
    core, config = _core()
    ur5 = UR5(config)
    push_height = config_dict(config)["timing"]["push_height"]
    pushes = _valid(core, "push")
    assert pushes
    for action in pushes[:3]:
        # Fine samples (0.2 mm of sweep apart), so the first and last in the sweep are at its ends.
        traj = core.trajectory(action, 0.002)
        times, q = traj["times"], traj["q"]
        assert traj["kind"] == "push" and q.shape == (len(times), 6) and q.dtype == np.float64
        assert times[0] == 0.0 and times[-1] == pytest.approx(traj["duration"])
        assert np.all(np.diff(times) > 0)
        np.testing.assert_allclose(q[0], ur5.home, atol=1e-12)
        np.testing.assert_allclose(q[-1], ur5.home, atol=1e-12)
        start, end = np.asarray(traj["sweep_start"]), np.asarray(traj["sweep_end"])
        direction = (end - start) / np.linalg.norm(end - start)
        t0, t1 = _segment(traj, "sweep")
        inside = (times >= t0) & (times <= t1)
        assert inside.sum() > 10
        tool = np.array([ur5.fk(qk)[:3, 3] for qk in q[inside]])
        # On the sweep line at the push height (joint-space interpolation between the IK
        # samples leaves the tool a fraction of a millimetre off the line).
        rel = tool[:, :2] - start
        across = rel[:, 0] * direction[1] - rel[:, 1] * direction[0]
        along = rel @ direction
        assert np.abs(across).max() < 1e-3
        assert np.abs(tool[:, 2] - push_height).max() < 1e-3
        assert along[0] == pytest.approx(0.0, abs=1e-3)
        assert along[-1] == pytest.approx(np.linalg.norm(end - start), abs=1e-3)
        assert np.all(np.diff(along) > -1e-9)
        # The whole action is approach, descent, sweep, lift and return.
        motions = [s["motion"] for s in traj["segments"]]
        assert motions == ["toapproach", "descend", "sweep", "lift", "tohome"]


def test_pick_trajectory_grasps_over_the_object_and_releases_at_the_place_point() -> None:
    core, config = _core()
    ur5 = UR5(config)
    picks = _valid(core, "pick")
    assert picks
    traj = core.trajectory(picks[0])
    assert traj["kind"] == "pick" and traj["grasp_time"] < traj["release_time"]
    times, q = traj["times"], traj["q"]
    at = lambda t: ur5.fk(q[np.searchsorted(times, t)])[:3, 3]  # noqa: E731
    grasp, release = at(traj["grasp_time"]), at(traj["release_time"])
    np.testing.assert_allclose(grasp[:2], core.positions[traj["object"]], atol=1e-6)
    np.testing.assert_allclose(release[:2], traj["place"], atol=1e-6)
    assert grasp[2] == pytest.approx(config_dict(config)["timing"]["grasp_height"], abs=1e-6)


def test_trajectory_rejects_invalid_actions_and_steps() -> None:
    core, _ = _core()
    mask = core.action_masks()
    invalid = [a for a in range(2 * core.slots) if not mask[a]]
    assert invalid
    with pytest.raises(InvalidActionError, match=f"invalid action {invalid[0]}"):
        core.trajectory(invalid[0])
    with pytest.raises(InvalidActionError, match="outside the action space"):
        core.trajectory(2 * core.slots)
    action = _valid(core, "push")[0]
    for dt in (0.0, -0.01, float("nan"), 5.0):
        with pytest.raises(ValueError, match="dt = "):
            core.trajectory(action, dt)


def test_trajectory_samples_are_the_3d_engines_steps() -> None:
    core, config = _core()
    action = _valid(core, "push")[0]
    dt = config_dict(config)["physics3d"]["time_step"]
    traj = core.trajectory(action)
    assert len(traj["times"]) == int(np.ceil(traj["duration"] / dt)) + 1
    fine = core.trajectory(action, 0.002)
    # The coarse samples lie on the fine trajectory.
    matched = 0
    for t, qk in zip(traj["times"][::7], traj["q"][::7], strict=True):
        k = min(np.searchsorted(fine["times"], t), len(fine["times"]) - 1)
        if np.isclose(fine["times"][k], t, atol=1e-12):
            matched += 1
            np.testing.assert_allclose(fine["q"][k], qk, atol=1e-9)
    assert matched >= len(traj["times"][::7]) // 2


def test_mujoco_arm_is_the_cores_arm() -> None:
    """MuJoCo's own URDF import and FK put every collision primitive where the core does."""
    core, config = _core()
    ur5 = UR5(config)
    model = mjc.build(config, core.positions)
    m = model.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for q in [ur5.home, *rng.uniform(-np.pi, np.pi, size=(5, 6))]:
        d.qpos[model.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        shapes = ur5.collision_shapes(q)
        geoms = [g for g in range(m.ngeom) if model.link_of[g] is not None]
        assert len(geoms) == len(shapes)
        for g, s in zip(geoms, shapes, strict=True):
            assert model.link_of[g] == s["link"]
            np.testing.assert_allclose(d.geom_xpos[g], s["pose"][:3, 3], atol=1e-9)
            # Cylinders run along z in both.
            np.testing.assert_allclose(
                d.geom_xmat[g].reshape(3, 3)[:, 2], s["pose"][:3, 2], atol=1e-9
            )
            assert m.geom_size[g][0] == pytest.approx(s["radius"])
            assert m.geom_size[g][1] == pytest.approx(0.5 * s["length"])


def test_objects_far_from_the_sweep_stay_put_in_mujoco() -> None:
    """Standing on the table through a whole action, a cylinder the arm never comes near
    neither creeps nor tips (MuJoCo's soft contacts could let it)."""
    core, config = _core()
    far_total = 0
    for action in _valid(core, "push")[:2]:
        traj = core.trajectory(action)
        start, end = np.asarray(traj["sweep_start"]), np.asarray(traj["sweep_end"])
        result = mjc.execute(core, action, config)
        for i, p in enumerate(core.positions):
            f = np.clip((p - start) @ (end - start) / np.sum((end - start) ** 2), 0.0, 1.0)
            if np.hypot(*(p - start - f * (end - start))) > 0.2:
                far_total += 1
                assert np.hypot(*(result.positions[i] - p)) < 5e-4
                assert all(o != i for _, o in result.contacts) and i not in result.toppled
    assert far_total > 0


#: Two to four valid pushes on each of four of the experiment's reset tables (n = 3..6).
SMALL = mjc.Sample(n_min=3, n_max=6, scenes=1, pushes=3, picks=0)


def _small(**mujoco_overrides: object) -> dict:
    sample = mjc.Sample(**{**SMALL.__dict__, "mujoco_overrides": mujoco_overrides})
    return mjc.summarize(mjc.run_pairs(sample))["push"]


def test_mujoco_and_rapier3d_agree_on_pushes() -> None:
    summary = _small()
    alone = summary["own_object_difference_moved_alone_m"]
    assert summary["actions"] >= 10 and alone["count"] >= 4
    assert alone["median"] < ALONE_MEDIAN_BAR
    assert summary["own_object_difference_m"]["median"] < PUSHED_MEDIAN_BAR
    assert summary["in_goal_agreement"] >= IN_GOAL_BAR


@pytest.mark.parametrize(
    "wrong",
    [
        # Cylinders 3 mm wider in MuJoCo: the flange meets them 3 mm earlier.
        {"scene.object_radius": 0.033},
        # A slippery MuJoCo table (0.05 for 0.4): the pushed object slides on when the arm stops.
        {"physics.table_friction": 0.05},
    ],
)
def test_the_agreement_bar_fails_with_a_wrong_model(wrong: dict) -> None:
    summary = _small(**wrong)
    assert summary["own_object_difference_moved_alone_m"]["median"] > ALONE_MEDIAN_BAR


def test_crosscheck_command_writes_its_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "crosscheck"
    args = ["crosscheck", "--n-min", "3", "--n-max", "3", "--scenes", "1", "--pushes", "1"]
    assert main([*args, "--picks", "1", "--out", str(out), "--no-progress"]) == 0
    assert "rapier3d vs MuJoCo" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["push"]["actions"] == 1 and summary["pick"]["actions"] == 1
    with open(out / "pairs.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["kind"] for r in rows] == ["push", "pick"]
    assert (out / "agreement.png").stat().st_size > 0


def test_crosscheck_command_rejects_bad_counts(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["crosscheck", "--n-min", "5", "--n-max", "3"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["forearm-push: error: --n-min 5 is above --n-max 3"]
