"""How real is the push: the planners' 2D prediction against the 3D execution.

Every method of the experiment runs on the experiment's scenes twice: with
``physics.execution = "2d"`` and with ``"3d"`` (rapier3d, the arm's URDF collision shapes
along its joint trajectory). The planners predict with the 2D model either way. Before each
executed action ``predict(action)`` gives the 2D outcome from the current state; after the
step the env's positions are the executed outcome. Output, in ``out``:

- ``pushes.csv.gz`` (gzipped CSV: ``pandas.read_csv`` reads it as it is): one row per
  object per valid action of the 3D runs (pushes and picks, column ``kind``): the
  object's start, predicted and executed final centre (m), the error between the last
  two, whether it moved (by more than :data:`MOVED` in the prediction,
  in the execution), whether its centre is in its goal region in each, and the contacts
  the execution reported with it, ``link:motion`` space-separated in order of first contact
  (``wrist_3_link:sweep``; a pick's carried object touching another is the link
  ``picked_object``; a motion other than ``sweep`` is a contact outside the sweep).
  Objects that moved in neither are rows too: every object of every action is there.
- ``episodes.csv``: one row per method, scene and execution, with the termination.
- ``summary.json``: per method and over all of them, the error statistics, in-goal
  agreement, contact link counts, and completion time and success under 3D execution next
  to 2D execution of the same scenes; the settings.
- ``error_distribution.png``: the distributions (CDFs) of the errors.

In the 2D runs prediction and execution are the same computation, so their largest error
is in the summary as a check (``check_2d_max_error_mm``, 0).
"""

from __future__ import annotations

import csv
import gzip
import io
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rich.console import Console
from rich.table import Table

from forearm_push import experiment as exp
from forearm_push.config import ConfigLike, config_dict, load_config

#: An object counts as moved by an action when its centre moved more than this (m), in the
#: prediction or in the execution: well above the 3D engine's settling jitter, well below
#: any push's displacement.
MOVED = 1e-3
EXECUTIONS = ("2d", "3d")
DEFAULT_OUT = "docs/validate"


@dataclass
class Record:
    """One object in one executed valid action (a row of ``pushes.csv.gz``); coordinates in m.
    ``role`` is ``"pushed"`` or ``"picked"`` for the object acted on, ``"other"`` otherwise."""

    method: str
    n: int
    scene: int
    step: int
    action: int
    kind: str
    object: int
    role: str
    color: int
    start_x: float
    start_y: float
    pred_x: float
    pred_y: float
    exec_x: float
    exec_y: float
    error: float
    pred_moved: bool
    exec_moved: bool
    pred_in_goal: bool
    exec_in_goal: bool
    contacts: str


@dataclass
class Run:
    """One episode under one execution, with its records, its termination (``"success"``,
    ``"toppled"``, ``"fallen"``, ``"stuck"``, or ``"truncated"``) and the kind of its last
    action (``"pick"`` or ``"push"``: the one that failed, if it failed)."""

    execution: str
    episode: exp.Episode
    termination: str
    last_action: str
    records: list[Record] = field(default_factory=list)


def in_goal(
    positions: NDArray[np.float64],
    colors: NDArray[np.int64],
    goals: NDArray[np.float64],
    radius: float,
) -> NDArray[np.bool_]:
    """Per object, whether its centre is within ``radius`` of its own goal centre (the
    core's sorted test)."""
    offset = positions - goals[colors]
    return np.hypot(offset[:, 0], offset[:, 1]) <= radius


def _contacts(contacts: list[dict[str, Any]], obj: int) -> str:
    """The ``link:motion`` of each of ``contacts`` with ``obj``, in order of first contact."""
    return " ".join(
        dict.fromkeys(f"{c['link']}:{c['motion']}" for c in contacts if c["object"] == obj)
    )


class Recorder:
    """A :class:`forearm_push.experiment.StepObserver` that records every object of every
    valid action: the 2D prediction just before the step and the execution just after."""

    def __init__(self, method: str, n: int, scene: int) -> None:
        self.method, self.n, self.scene = method, n, scene
        self.records: list[Record] = []
        self.termination = "truncated"
        self.last_action = ""
        self._step = 0

    def before(self, table: Any, action: int) -> None:
        self._action = action
        self._start = table.positions.copy()
        self._predicted = table.predict(action)

    def after(self, table: Any, info: dict[str, Any]) -> None:
        self._step += 1
        self.termination = info["termination"] or "truncated"
        self.last_action = str(info["action_kind"])
        if not info["action_valid"]:
            return
        start, pred, done = self._start, self._predicted["positions"], table.positions
        colors, goals, radius = table.colors, table.goals, table.goal_radius
        pred_in, exec_in = (in_goal(p, colors, goals, radius) for p in (pred, done))
        contacts = info.get("contacts", [])
        acted, kind = int(info["action_object"]), str(info["action_kind"])
        error = np.hypot(*(done - pred).T)
        pred_moved = np.hypot(*(pred - start).T) > MOVED
        exec_moved = np.hypot(*(done - start).T) > MOVED
        role = "pushed" if kind == "push" else "picked"
        for i in range(len(start)):
            record = Record(
                self.method, self.n, self.scene, self._step, self._action, kind, i,
                role if i == acted else "other", int(colors[i]),
                float(start[i, 0]), float(start[i, 1]), float(pred[i, 0]), float(pred[i, 1]),
                float(done[i, 0]), float(done[i, 1]), float(error[i]),
                bool(pred_moved[i]), bool(exec_moved[i]), bool(pred_in[i]), bool(exec_in[i]),
                _contacts(contacts, i),
            )  # fmt: skip
            self.records.append(record)


def execution_of(settings: exp.Settings) -> str:
    """The ``physics.execution`` of the settings' config."""
    return str(config_dict(load_config(settings.config))["physics"]["execution"])


def _run_batch(method: str, n: int, ks: list[int], settings: exp.Settings) -> list[Run]:
    """The episodes of ``method`` on scenes ``ks`` of count ``n``, recorded (a module-level
    function, for worker processes)."""
    execution = execution_of(settings)
    policy = exp.policy_for(method, settings)
    runs = []
    for k in ks:
        recorder = Recorder(method, n, k)
        episode = exp.run_episode(policy, method, n, k, settings, recorder)
        runs.append(
            Run(execution, episode, recorder.termination, recorder.last_action, recorder.records)
        )
    return runs


def run(settings: exp.Settings, progress: bool = True) -> list[Run]:
    """Every method on every scene of ``settings``, executed in 2D and in 3D (whatever the
    config's ``physics.execution``), in the order execution, method, n, scene."""
    settings.validate()
    per_execution = {
        e: replace(settings, config=load_config(settings.config, **{"physics.execution": e}))
        for e in EXECUTIONS
    }
    counts = range(settings.n_min, settings.n_max + 1)
    jobs = [
        (m, n, [k], per_execution[e]) for e in EXECUTIONS for m in settings.methods
        for n in counts for k in range(settings.scenes)
    ]  # fmt: skip
    return [
        r for batch in exp.run_jobs(jobs, settings.workers, progress, _run_batch) for r in batch
    ]


def stats_mm(errors: list[float]) -> dict[str, float | int | None]:
    """Count, median, 90th percentile, max and mean of ``errors`` (m), in mm."""
    if not errors:
        return {"count": 0, "median": None, "p90": None, "max": None, "mean": None}
    a = 1000 * np.asarray(errors)
    return {
        "count": len(errors),
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


def agreement(records: list[Record]) -> dict[str, float | int | None]:
    """In-goal agreement of ``records``: the share (%) whose predicted and executed in-goal
    flags are equal, and the counts of each disagreement."""
    same = [r.pred_in_goal == r.exec_in_goal for r in records]
    return {
        "count": len(records),
        "percent": 100 * float(np.mean(same)) if same else None,
        "predicted_in_executed_out": sum(r.pred_in_goal and not r.exec_in_goal for r in records),
        "predicted_out_executed_in": sum(r.exec_in_goal and not r.pred_in_goal for r in records),
    }


def _count(
    actions: dict[tuple[Any, ...], list[Record]], key: Callable[[str, str], str | None]
) -> dict[str, int]:
    """Per ``key(link, motion)`` of a contact (None: not counted), the number of ``actions``
    with such a contact, most first."""
    counts: dict[str, int] = {}
    for rows in actions.values():
        keys = {k for r in rows for c in r.contacts.split() if (k := key(*c.split(":")))}
        for k in keys:
            counts[k] = counts.get(k, 0) + 1
    return dict(sorted(counts.items(), key=lambda item: (-item[1], item[0])))


def _link(link: str, motion: str) -> str:
    return link


def _outside_sweep(link: str, motion: str) -> str | None:
    return None if motion == "sweep" else link


def _motion(link: str, motion: str) -> str:
    return motion


def _moved_others(records: list[Record]) -> list[Record]:
    return [r for r in records if r.role == "other" and (r.pred_moved or r.exec_moved)]


def action_summary(records: list[Record]) -> dict[str, Any]:
    """What the 3D execution did against the 2D prediction, over ``records``: pushes and
    picks apart."""
    out: dict[str, Any] = {}
    for kind, role in (("push", "pushed"), ("pick", "picked")):
        mine = [r for r in records if r.kind == kind]
        actions: dict[tuple[Any, ...], list[Record]] = {}
        for r in mine:
            actions.setdefault((r.method, r.n, r.scene, r.step), []).append(r)
        acted = [r for r in mine if r.role == role]
        others = _moved_others(mine)
        block: dict[str, Any] = {
            "count": len(actions),
            f"{role}_error_mm": stats_mm([r.error for r in acted]),
            "others_moved": {
                "in_prediction": sum(r.pred_moved for r in others),
                "in_execution": sum(r.exec_moved for r in others),
                "in_both": sum(r.pred_moved and r.exec_moved for r in others),
                "error_mm": stats_mm([r.error for r in others]),
            },
            "in_goal_agreement": {
                role: agreement(acted),
                "others_moved": agreement(others),
                "all_objects": agreement(mine),
            },
            "contact_links": _count(actions, _link),
            f"links_touching_{role}": _count(
                {key: [r for r in rows if r.role == role] for key, rows in actions.items()}, _link
            ),
            "contact_motions": _count(actions, _motion),
            "contact_links_outside_sweep": _count(actions, _outside_sweep),
            "with_contact_outside_sweep": sum(
                any(c.split(":")[1] != "sweep" for r in rows for c in r.contacts.split())
                for rows in actions.values()
            ),
        }
        if kind == "push":
            short, side = _along_push(acted)
            block["pushed_shortfall_mm"] = stats_mm(short)
            block["pushed_lateral_mm"] = stats_mm(side)
        out[f"{kind}es" if kind == "push" else f"{kind}s"] = block
    return out


def _along_push(records: list[Record]) -> tuple[list[float], list[float]]:
    """Of each pushed object's error: how far the execution ends short of the prediction
    along the predicted displacement (m, negative: beyond it), and how far it ends to the
    side of it (m, unsigned). Objects the prediction did not move are left out."""
    short, side = [], []
    for r in records:
        d = np.array([r.pred_x - r.start_x, r.pred_y - r.start_y])
        if not np.hypot(*d) > MOVED:
            continue
        u = d / np.hypot(*d)
        e = np.array([r.pred_x - r.exec_x, r.pred_y - r.exec_y])
        short.append(float(e @ u))
        side.append(float(abs(u[0] * e[1] - u[1] * e[0])))
    return short, side


def episode_summary(runs: list[Run]) -> dict[str, Any]:
    """Completion time and outcomes of ``runs`` (one execution)."""
    terminations: dict[str, int] = {}
    failed_by: dict[str, int] = {}
    for r in runs:
        terminations[r.termination] = terminations.get(r.termination, 0) + 1
        if not r.episode.success:
            key = f"{r.termination} by {r.last_action}"
            failed_by[key] = failed_by.get(key, 0) + 1
    sorted_times = [r.episode.time for r in runs if r.episode.success]
    return {
        "episodes": len(runs),
        "time_mean": float(np.mean([r.episode.time for r in runs])),
        "time_mean_sorted": float(np.mean(sorted_times)) if sorted_times else None,
        "success_rate": float(np.mean([r.episode.success for r in runs])),
        "terminations": dict(sorted(terminations.items())),
        "failures_by_last_action": dict(sorted(failed_by.items())),
        "picks_mean": float(np.mean([r.episode.picks for r in runs])),
        "pushes_mean": float(np.mean([r.episode.pushes for r in runs])),
    }


def summarise(runs: list[Run], settings: exp.Settings) -> dict[str, Any]:
    """The summary: per method and over all methods, :func:`action_summary` of the 3D runs,
    and :func:`episode_summary` of each execution with the mean time on the scenes both
    executions sorted (a paired comparison); and per method and execution the reduction of
    mean completion time against pick&place on the scenes both sorted (a failed episode
    stops early, so unpaired means would reward failing)."""
    by_method: dict[str, Any] = {}
    groups = [(m, [m]) for m in settings.methods] + [("all", list(settings.methods))]
    for name, methods in groups:
        mine = [r for r in runs if r.episode.method in methods]
        block = action_summary([rec for r in mine if r.execution == "3d" for rec in r.records])
        per = {e: [r for r in mine if r.execution == e] for e in EXECUTIONS}
        block["episodes"] = {e: episode_summary(per[e]) for e in EXECUTIONS}
        both = [
            (a.episode.time, b.episode.time)
            for a, b in zip(per["2d"], per["3d"], strict=True)
            if a.episode.success and b.episode.success
        ]
        block["episodes"]["both_sorted"] = {
            "episodes": len(both),
            "time_mean_2d": float(np.mean([a for a, _ in both])) if both else None,
            "time_mean_3d": float(np.mean([b for _, b in both])) if both else None,
        }
        by_method[name] = block
    if exp.BASELINE in settings.methods:
        for e in EXECUTIONS:
            base = {
                (r.episode.n, r.episode.scene): r.episode
                for r in runs
                if r.execution == e and r.episode.method == exp.BASELINE
            }
            for name in settings.methods:
                mine = [r.episode for r in runs if r.execution == e and r.episode.method == name]
                paired = [(x, base[(x.n, x.scene)]) for x in mine]
                paired = [(x, b) for x, b in paired if x.success and b.success]
                ep = by_method[name]["episodes"][e]
                ep["reduction_vs_pick_place"] = {
                    "episodes": len(paired),
                    "reduction": 1
                    - np.mean([x.time for x, _ in paired]) / np.mean([b.time for _, b in paired])
                    if paired
                    else None,
                }
    check = max((rec.error for r in runs if r.execution == "2d" for rec in r.records), default=0)
    return {
        "settings": {
            **{
                k: v
                for k, v in asdict(replace(settings, config=None)).items()
                if k not in ("out", "workers")
            },
            "config": None if settings.config is None else str(settings.config),
            "moved_threshold_m": MOVED,
        },
        "check_2d_max_error_mm": 1000 * check,
        "methods": by_method,
    }


def plot(records: list[Record], path: Path) -> None:
    """CDFs of the 3D execution's error against the 2D prediction, log x: the pushed object,
    the other objects a push moved, the picked object's place and the objects a pick moved."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # Errors below 0.01 mm are drawn at 0.01 mm, the left edge of the log axis.
    floor = 1e-2
    curves = [
        ("push: pushed object", [r for r in records if r.role == "pushed"]),
        ("push: other moved objects", _moved_others([r for r in records if r.kind == "push"])),
        ("pick: picked object", [r for r in records if r.role == "picked"]),
        ("pick: other moved objects", _moved_others([r for r in records if r.kind == "pick"])),
    ]
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    for (label, rows), style in zip(curves, exp.LINESTYLES, strict=True):
        if not rows:
            continue
        errors = np.sort(np.maximum(1000 * np.array([r.error for r in rows]), floor))
        share = np.arange(1, len(errors) + 1) / len(errors)
        ax.step(errors, share, where="post", linestyle=style, label=f"{label} ({len(rows)})")
    ax.set_xscale("log")
    ax.set_xlim(left=floor)
    ax.set_xlabel("|executed (3D) - predicted (2D)| final centre (mm, log scale)")
    ax.set_ylabel("fraction of objects")
    ax.set_title("How real is the push: 2D prediction vs 3D execution")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(runs: list[Run], summary: dict[str, Any], out: Path) -> dict[str, Path]:
    """Write ``pushes.csv.gz``, ``episodes.csv``, ``summary.json`` and the plot into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "pushes": out / "pushes.csv.gz",
        "episodes": out / "episodes.csv",
        "summary": out / "summary.json",
        "png": out / "error_distribution.png",
    }
    records = [rec for r in runs if r.execution == "3d" for rec in r.records]
    # gzip without a time stamp or name in its header, so the same run writes the same bytes.
    with (
        open(paths["pushes"], "wb") as raw,
        gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) as packed,
        io.TextIOWrapper(packed, encoding="utf-8", newline="") as f,
    ):
        writer = csv.DictWriter(f, fieldnames=[x.name for x in fields(Record)])
        writer.writeheader()
        writer.writerows(asdict(r) for r in records)
    with open(paths["episodes"], "w", newline="") as f:
        names = ["execution", *(x.name for x in fields(exp.Episode)), "termination"]
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        for r in runs:
            row = {"execution": r.execution, **asdict(r.episode), "termination": r.termination}
            writer.writerow(row)
    paths["summary"].write_text(json.dumps(summary, indent=2) + "\n")
    plot(records, paths["png"])
    return paths


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def print_table(summary: dict[str, Any], console: Console) -> None:
    """Per method: the pushed object's and the other moved objects' error, the in-goal
    agreement of the objects of pushes, and completion time and success in 2D and 3D."""
    table = Table(title="2D prediction vs 3D execution (push errors in mm: median / p90)")
    for column in ("method", "pushes", "pushed", "others", "in goal", "time 2D/3D", "sorted"):
        table.add_column(column, justify="right")
    for name, block in summary["methods"].items():
        push, ep = block["pushes"], block["episodes"]
        pushed, others = push["pushed_error_mm"], push["others_moved"]["error_mm"]
        agree = push["in_goal_agreement"]["all_objects"]["percent"]
        table.add_row(
            name, str(push["count"]),
            f"{_mm(pushed['median'])}/{_mm(pushed['p90'])}",
            f"{_mm(others['median'])}/{_mm(others['p90'])}",
            "-" if agree is None else f"{agree:.0f}%",
            f"{ep['2d']['time_mean']:.1f}/{ep['3d']['time_mean']:.1f}",
            f"{100 * ep['2d']['success_rate']:.0f}/{100 * ep['3d']['success_rate']:.0f}%",
        )  # fmt: skip
    console.print(table)


def main(settings: exp.Settings, out: Path, progress: bool = True) -> dict[str, Path]:
    """Run, summarise, print, write."""
    console = Console()
    runs = run(settings, progress)
    summary = summarise(runs, settings)
    print_table(summary, console)
    paths = write_outputs(runs, summary, out)
    console.print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return paths


def default_out(config: ConfigLike) -> Path:
    """``docs/validate/<name>``: the config file's stem, or ``v0`` for the default config."""
    if config is None:
        return Path(DEFAULT_OUT) / "v0"
    return Path(DEFAULT_OUT) / Path(str(config)).stem
