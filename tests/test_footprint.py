"""The v1 pusher: the arm's footprint (``UR5.footprint``) at sampled sweep states equals the
band-clipped projection of its collision shapes, computed here independently from
``UR5.collision_shapes``: dense points of each shape's surface inside the band, projected,
and their convex hull."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from forearm_push import load_config
from forearm_push._core import UR5

BAND = 0.10
#: The core inscribes a 24-gon in each cylinder's section: at most r (1 - cos(pi / 24)),
#: 0.3 mm for the largest shape that reaches the band; the dense sampling here errs by less.
TOLERANCE = 1.5e-3
#: The links that stay at the mount (moved by the shoulder joints only), which the footprint
#: leaves out (forearm_push_core::footprint::PUSHING_FROM_JOINT).
MOUNT_LINKS = {"base_link_inertia", "shoulder_link", "upper_arm_link"}


def hull(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convex hull, counter-clockwise (gift wrapping by smallest left turn: a different
    method from the core's monotone chain)."""
    # Only points extreme in some direction can be corners: keep those (1 degree apart).
    dirs = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
    keep = set()
    for chunk in np.array_split(dirs, 10):
        proj = points @ np.stack([np.cos(chunk), np.sin(chunk)])
        keep.update(np.argmax(proj, axis=0).tolist())
    pts = np.unique(points[sorted(keep)].round(12), axis=0)
    start = int(np.lexsort((pts[:, 1], pts[:, 0]))[0])
    out = [start]
    heading = 1.5 * np.pi  # arriving at the leftmost point going down: the hull turns left
    while len(out) <= len(pts):
        v = pts - pts[out[-1]]
        length = np.hypot(v[:, 0], v[:, 1])
        turn = np.mod(np.arctan2(v[:, 1], v[:, 0]) - heading, 2 * np.pi)
        turn[length == 0] = np.inf
        best = np.flatnonzero(turn <= turn.min() + 1e-12)
        nxt = int(best[np.argmax(length[best])])
        if nxt == start:
            break
        heading = float(np.arctan2(v[nxt, 1], v[nxt, 0]))
        out.append(nxt)
    return pts[out]


def area(poly: NDArray[np.float64]) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def outside(poly: NDArray[np.float64], p: NDArray[np.float64]) -> float:
    """How far `p` lies outside the convex counter-clockwise `poly` (<= 0 inside)."""
    e = np.roll(poly, -1, axis=0) - poly
    w = p - poly
    side = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / np.linalg.norm(e, axis=1)
    return float(side.max())


def band_points(shape: dict, band: float) -> NDArray[np.float64]:
    """Dense surface points of a cylinder inside 0 <= z <= band, projected (xy)."""
    assert shape["kind"] == "cylinder", shape["kind"]
    r, length, pose = shape["radius"], shape["length"], shape["pose"]
    theta = np.linspace(0.0, 2 * np.pi, 181)
    z = np.linspace(-length / 2, length / 2, 401)
    # (1 mm and 2 degrees apart: the sagitta of 2 degrees on the 4.5 cm wrist is 7 micrometres.)
    side = np.stack(
        np.broadcast_arrays(r * np.cos(theta)[:, None], r * np.sin(theta)[:, None], z[None, :]),
        axis=-1,
    ).reshape(-1, 3)
    rho = np.linspace(0.0, r, 41)
    caps = [
        np.stack(
            np.broadcast_arrays(
                rho[:, None] * np.cos(theta), rho[:, None] * np.sin(theta), np.full(1, zc)
            ),
            axis=-1,
        ).reshape(-1, 3)
        for zc in (-length / 2, length / 2)
    ]
    local = np.concatenate([side, *caps])
    world = local @ pose[:3, :3].T + pose[:3, 3]
    keep = (world[:, 2] >= 0.0) & (world[:, 2] <= band)
    return world[keep, :2]


def sweep_states(ur5: UR5) -> list[NDArray[np.float64]]:
    """IK samples of the sweeps of a few pushes across the workspace."""
    states = []
    for s, e in [
        ((-0.50, -0.20), (-0.35, 0.05)),
        ((-0.30, 0.25), (-0.45, 0.00)),
        ((-0.40, 0.00), (-0.40, 0.25)),
        ((-0.55, 0.10), (-0.30, 0.10)),
    ]:
        t = ur5.push_time(np.array(s), np.array(e))
        assert t["feasible"], t
        sweep = t["path"][[name for name, _ in t["segments"]].index("sweep")]
        states.extend(sweep[:: len(sweep) // 3])
    return states


#: A pose that slants the forearm into the band (tool 0.03 m up, rolled -135 and tilted 60
#: degrees): Sort-v1's first pose, which the 3D screen dropped, and still a config.
SLANTED = {"push_height": 0.03, "sweep_roll": -2.356194490192345, "sweep_tilt": 1.0471975511965976}


@pytest.mark.parametrize("overrides", [{}, SLANTED], ids=["paper_pose", "slanted_pose"])
def test_the_footprint_is_the_band_clipped_projection_of_the_shapes(overrides: dict) -> None:
    ur5 = UR5(load_config(**overrides))
    checked = 0
    links = set()
    for q in sweep_states(ur5):
        slices = {s["shape"]: s for s in ur5.footprint(q, BAND)}
        for k, shape in enumerate(ur5.collision_shapes(q)):
            if shape["link"] in MOUNT_LINKS:
                # Not the pusher: the 2D world's base obstacle stands for them.
                assert k not in slices
                continue
            pts = band_points(shape, BAND)
            if len(pts) < 3 or area(hull(pts)) < 1e-6:
                # Nothing, or a sliver, in the band: the core has no slice or a sliver.
                assert k not in slices or area(slices[k]["hull"]) < 1e-4, shape["link"]
                continue
            assert k in slices, f"{shape['link']} reaches the band but has no slice"
            core = slices[k]["hull"]
            assert slices[k]["link"] == shape["link"]
            assert area(core) > 0, "counter-clockwise"
            ours = hull(pts)
            # Every point of the shape in the band is inside the core's polygon, and every
            # corner of the core's polygon is on the shape's band part.
            assert max(outside(core, p) for p in ours) < TOLERANCE
            assert max(outside(ours, p) for p in core) < TOLERANCE
            checked += 1
            links.add(shape["link"])
    assert checked >= 8, checked
    assert ("forearm_link" in links) == bool(overrides), links


def test_bad_band_raises() -> None:
    ur5 = UR5()
    with pytest.raises(ValueError, match="band = -1"):
        ur5.footprint(ur5.home, -1.0)
