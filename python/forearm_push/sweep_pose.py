"""``forearm-push sweep-pose``: search the sweep pose that puts the most of the arm into the
objects' height band without tipping them over in 3D, and report what touches (docs/v1/).

The search itself is the core's (``UR5.sweep_search``): each candidate (tool height, roll about
the push direction, tilt below the horizontal) is scored over a grid of pushes in the
workspace. A candidate is eligible when the timing model accepts at least
``ELIGIBLE_FRACTION`` of the pushes the best-feasible candidate accepts, and when the 3D engine,
executing every valid push of ``SCREEN_SCENES`` reset scenes in that pose (``UR5.sweep_screen``),
sees at most ``FAILURE_LIMIT`` of them topple or drop an object. Among the eligible, the widest
median contact across the push wins, widths within ``WIDTH_TIE`` of the widest counting as a
tie, which the most pushes with the forearm in the band break (the paper's forearm push), then
the most feasible pushes, then the config's own pose.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from forearm_push._core import UR5
from forearm_push.config import config_dict, load_config

#: Tool heights tried (m): from just above the table to well above the paper's 0.07.
HEIGHTS = (0.03, 0.05, 0.07, 0.09, 0.11)
#: Rolls about the push direction tried (degrees).
ROLLS = (-135.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0, 180.0)
#: Tilts of the tool z below the horizontal tried (degrees).
TILTS = (-15.0, 0.0, 15.0, 30.0, 45.0, 60.0, 75.0)
#: A candidate must be feasible for this fraction of the pushes the most feasible one is.
ELIGIBLE_FRACTION = 0.9
#: Reset scenes (seeds 0, 1, ...) whose valid pushes the 3D screen executes per candidate.
SCREEN_SCENES = 10
#: Largest fraction of a candidate's 3D pushes that may topple or drop an object.
FAILURE_LIMIT = 0.02
#: Median contact widths closer than this to the widest tie (m).
WIDTH_TIE = 0.005
#: Bins of the angle between the push and the radial direction (degrees).
ANGLE_BINS = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0)


@dataclass
class Report:
    """The search's results: every candidate, the paper's pose and the chosen one."""

    band: float
    #: The objects' tipping height: their radius over the table friction (m).
    tipping_height: float
    candidates: list[dict[str, Any]]
    paper: dict[str, Any]
    chosen: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        """The report as JSON-ready data (NaN, the median of no push, as null)."""
        return _no_nan(
            {
                "band": self.band,
                "eligible_fraction": ELIGIBLE_FRACTION,
                "paper": self.paper,
                "chosen": self.chosen,
                "candidates": self.candidates,
            }
        )


def _no_nan(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_no_nan(v) for v in value]
    return value


def _grid() -> np.ndarray:
    rows = [(h, math.radians(r), math.radians(t)) for h in HEIGHTS for r in ROLLS for t in TILTS]
    return np.array(rows, dtype=np.float64)


def _angle_histogram(angles: list[float]) -> list[int]:
    counts, _ = np.histogram(np.asarray(angles, dtype=np.float64), bins=ANGLE_BINS)
    return [int(c) for c in counts]


def _summary(c: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in c.items() if k not in ("angles", "forearm_angles")}
    out["roll_deg"] = math.degrees(c["roll"])
    out["tilt_deg"] = math.degrees(c["tilt"])
    out["forearm_pushes"] = len(c["forearm_angles"])
    out["angle_bins_deg"] = list(ANGLE_BINS)
    out["pushes_per_angle_bin"] = _angle_histogram(c["angles"])
    out["forearm_pushes_per_angle_bin"] = _angle_histogram(c["forearm_angles"])
    return out


def _kept(c: dict[str, Any]) -> bool:
    """Whether a screened candidate's 3D pushes pass the screen."""
    return c.get("failure_rate") is not None and c["failure_rate"] <= FAILURE_LIMIT


def search(config: str | None = None) -> Report:
    """Runs the search with the config's robot, timing and object height, and the screen
    with its scene and physics."""
    cfg = load_config(config)
    settings = config_dict(cfg)
    band = float(settings["scene"]["object_height"])
    robot = UR5(cfg)
    results = [_summary(c) for c in robot.sweep_search(_grid(), band, cfg)]
    t = settings["timing"]
    paper = next(
        c
        for c in results
        if math.isclose(c["push_height"], t["push_height"])
        and math.isclose(c["roll"], t["sweep_roll"], abs_tol=1e-12)
        and math.isclose(c["tilt"], t["sweep_tilt"], abs_tol=1e-12)
    )
    most = max(c["feasible"] for c in results)
    feasible = [c for c in results if c["feasible"] >= ELIGIBLE_FRACTION * most]
    rows = np.array([(c["push_height"], c["roll"], c["tilt"]) for c in feasible])
    for c, screen in zip(feasible, robot.sweep_screen(rows, SCREEN_SCENES, cfg), strict=True):
        # A pose that touches nothing has no valid push to screen, and no rate (None).
        c["failure_rate"] = screen.pop("failure_rate")
        c["screen"] = screen
    eligible = [c for c in feasible if _kept(c)]
    widest = max(c["median_width"] for c in eligible)
    tied = [c for c in eligible if c["median_width"] >= widest - WIDTH_TIE]
    # Last, the config's own pose, so a tie of equal widths does not end on their rounding.
    chosen = max(tied, key=lambda c: (c["forearm_pushes"], c["feasible"], c is paper))
    tipping = settings["scene"]["object_radius"] / settings["physics"]["table_friction"]
    return Report(band=band, tipping_height=tipping, candidates=results, paper=paper, chosen=chosen)


def _row(name: str, c: dict[str, Any]) -> str:
    links = ", ".join(f"{k} {v}" for k, v in sorted(c["links"].items(), key=lambda kv: -kv[1]))
    return (
        f"| {name} | {c['push_height']:.2f} | {c['roll_deg']:.0f} | {c['tilt_deg']:.0f} | "
        f"{c['feasible']}/{c['pushes']} | {c['touching']} | {100 * c['median_width']:.1f} | "
        f"{100 * c['median_depth']:.1f} | {100 * c['forearm_clearance']:.1f} | "
        f"{c['forearm_pushes']} | {_screened(c)} | {links} |"
    )


def _screened(c: dict[str, Any]) -> str:
    screen = c.get("screen")
    if screen is None:
        return "-"
    if c["failure_rate"] is None:
        return "no valid push"
    return f"{screen['failed']}/{screen['pushes']} ({100 * c['failure_rate']:.0f} %)"


def _by_tilt(report: Report) -> list[str]:
    """Per tilt, the screened candidates' failure rates and their widest contact."""
    rows = []
    for tilt in TILTS:
        group = [
            c
            for c in report.candidates
            if "screen" in c and math.isclose(c["tilt_deg"], tilt, abs_tol=1e-9)
        ]
        rates = [100 * c["failure_rate"] for c in group if c["failure_rate"] is not None]
        if not rates:
            continue
        kept = [c for c in group if _kept(c)]
        widest = max((c["median_width"] for c in kept), default=math.nan)
        forearm = max((c["forearm_pushes"] for c in kept), default=0)
        rows.append(
            f"| {tilt:.0f} | {len(group)} | {min(rates):.0f} | {float(np.median(rates)):.0f} | "
            f"{max(rates):.0f} | {len(kept)} | {_cm(widest)} | {forearm} |"
        )
    return rows


def _cm(metres: float) -> str:
    return "-" if math.isnan(metres) else f"{100 * metres:.1f}"


def markdown(report: Report) -> str:
    """The short human-readable report."""
    p, c = report.paper, report.chosen
    feasible = [x for x in report.candidates if x["feasible"] > 0]
    top = sorted(feasible, key=lambda x: (-x["median_width"], -x["feasible"]))[:8]
    # The pose with the forearm in the band most often (the chosen one may have none).
    f = max(feasible, key=lambda x: (x["forearm_pushes"], x["median_width"]))
    lines = [
        "# The sweep pose of Sort-v1",
        "",
        "Written by `forearm-push sweep-pose`. Each candidate (tool height, roll about the push",
        "direction, tilt of the tool z below the horizontal) is timed on "
        f"{p['pushes']} pushes (a 4 x 5 grid",
        "of tool starts over the workspace, 8 directions, 0.15 m each) with the collision-checked",
        "timing model; the contact is the arm's collision geometry inside the band "
        f"[0, {report.band:.2f}] m at",
        "mid-sweep, projected onto the table. Width is across the push, depth along it, medians",
        "over the feasible pushes; forearm clearance is the median height of the lowest point",
        "of the forearm's collision cylinder. Links: in how many feasible pushes each has a",
        "slice in the band.",
        "",
        "| pose | height (m) | roll (deg) | tilt (deg) | feasible | touching | width (cm) | "
        "depth (cm) | forearm clearance (cm) | forearm touches | 3D: toppled or fallen | links |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        _row("paper (v0)", p),
        _row("chosen (v1)", c),
        *(_row(f"top {k + 1}", x) for k, x in enumerate(top)),
        "",
        f"Eligible: feasible for at least {ELIGIBLE_FRACTION:.0%} of the pushes the most "
        "feasible candidate is, and in 3D no more than "
        f"{FAILURE_LIMIT:.0%} of its pushes topple or drop an object (3D column: every valid "
        f"push of the reset scenes of seeds 0-{SCREEN_SCENES - 1}, each from its reset state, "
        "executed by the arm in the 3D engine; '-': not screened, too few feasible pushes). "
        f"Chosen: the widest median contact, widths within {100 * WIDTH_TIE:.1f} cm of it "
        "tied, ties to the most pushes with the forearm in the band, then the most feasible, "
        "then the config's own pose.",
        "",
        "## The 3D screen, by tilt",
        "",
        "Screened candidates of each tilt (every height and roll), the percentage of their 3D "
        "pushes that toppled or dropped an object, and of those kept the widest contact and "
        "the most pushes with the forearm in the band:",
        "",
        "| tilt (deg) | screened | least (%) | median (%) | most (%) | kept | widest kept (cm) "
        "| forearm touches, kept |",
        "|---|---|---|---|---|---|---|---|",
        *_by_tilt(report),
        "",
        "Why: a cylinder pushed above its tipping height, its radius over the table",
        f"friction ({report.tipping_height:.3f} m here), tips over before it slides, and the "
        "links slanted into the band meet the cylinders high on their sides.",
        "",
        "## When the forearm itself touches",
        "",
        "Feasible pushes of the pose with the forearm in the band most often "
        f"({f['push_height']:.2f} m, roll {f['roll_deg']:.0f}, tilt {f['tilt_deg']:.0f} degrees; "
        f"the chosen pose has it in {c['forearm_pushes']}), and those in which the forearm has "
        "a slice in the band, by the angle between the push direction and the radial direction "
        "from the base (0: pushing away from the base):",
        "",
        "| angle (deg) | pushes | forearm touches |",
        "|---|---|---|",
        *(
            f"| {lo:.0f}-{hi:.0f} | {n} | {m} |"
            for lo, hi, n, m in zip(
                ANGLE_BINS[:-1],
                ANGLE_BINS[1:],
                f["pushes_per_angle_bin"],
                f["forearm_pushes_per_angle_bin"],
                strict=True,
            )
        ),
        "",
        "Why: the shoulder lift, elbow and wrist 1 axes are parallel and horizontal, so the",
        "upper arm and the forearm turn in one vertical plane through the shoulder, and the",
        "forearm's projection on the table is nearly radial. With the wrist 0.25-0.55 m from",
        "the base, the triangle shoulder-elbow-wrist (0.425 m, 0.392 m) stands in that vertical",
        "plane with the elbow far above (elbow up) or below (elbow down) the line from the",
        "shoulder to the wrist, so the forearm meets the band only near the wrist, and only",
        "when the wrist cluster sits low; the elbow-down branches that would lay it flat put",
        "the elbow under the table and fail the collision check.",
        "",
        "## IK branches at the sweep starts (chosen pose)",
        "",
        "Each IK solution alone, by its index in `UR5.ik`'s order (shoulder, wrist, elbow "
        "branches): starts where it exists within the joint limits, where it also clears the "
        "table and the base by the margin, its median elbow height and median contact width.",
        "",
        "| branch | reachable | collision-free | elbow height (m) | width (cm) |",
        "|---|---|---|---|---|",
        *(
            f"| {b['branch']} | {b['reachable']} | {b['free']} | {b['elbow_height']:.3f} | "
            f"{_cm(b['median_width'])} |"
            for b in c["branches"]
        ),
        "",
    ]
    return "\n".join(lines)


def main(config: str | None, out: Path) -> Report:
    """Runs the search and writes ``sweep_pose.json`` and ``sweep_pose.md`` into ``out``."""
    report = search(config)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep_pose.json").write_text(json.dumps(report.to_json(), indent=1, allow_nan=False))
    (out / "sweep_pose.md").write_text(markdown(report))
    return report
