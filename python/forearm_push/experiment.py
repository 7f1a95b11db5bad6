"""The paper's experiment: task completion time of each method over object counts.

Every method runs on the same scenes (scene k of count n comes from seed ``seed + 1000 n + k``),
the episodes spread over worker processes. Output: a table on the terminal, ``episodes.csv``
(one row per episode), ``results.csv``, ``results.json`` and ``completion_time.png`` (in the
style of the paper's Fig. 3).
"""

from __future__ import annotations

import csv
import json
import os
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table
from tqdm import tqdm

from forearm_push.config import ConfigLike, load_config
from forearm_push.policies import NAMES, make_policy
from forearm_push.registration import SORT_V0

BASELINE = "pick_place"
PAPER_SCALE_SCENES = 100
PAPER_SCALE_OUT = "results/paper_scale"
METHODS = ("pick_place", "pick_place_greedy", "greedy", "time_aware_greedy", "lookahead")
EXPERIMENT_KEYS = {
    "n_min", "n_max", "scenes", "seed", "methods", "lookahead_depth", "lookahead_beam",
    "workers", "out", "config",
}  # fmt: skip


class SettingsError(ValueError):
    """An experiment setting is unknown, of the wrong type or out of range (the message
    names it), or the settings file is not valid TOML."""


@dataclass
class Settings:
    """What to run; every field is a key of ``configs/experiments/*.toml``."""

    n_min: int = 3
    n_max: int = 10
    scenes: int = 30
    seed: int = 0
    methods: list[str] = field(default_factory=lambda: list(METHODS))
    lookahead_depth: int = 2
    lookahead_beam: int = 3
    workers: int = 0
    out: str = "results/experiment"
    config: ConfigLike = None

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str]) -> Settings:
        """Settings from a TOML file; unknown keys, bad values and bad TOML raise
        ``SettingsError`` (a ``ValueError``), a missing file ``FileNotFoundError``."""
        with open(path, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as e:
                raise SettingsError(f"{path}: {e}") from None
        unknown = set(data) - EXPERIMENT_KEYS
        if unknown:
            raise SettingsError(f"{path}: unknown experiment keys {sorted(unknown)}")
        settings = cls(**data)
        settings.validate()
        return settings

    def validate(self) -> None:
        """Raise ``SettingsError`` naming the first bad field."""
        for name in ("n_min", "n_max", "scenes", "seed", "lookahead_depth", "lookahead_beam",
                     "workers"):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise SettingsError(f"{name} = {value!r}: need an integer")
        if not 1 <= self.n_min <= self.n_max:
            raise SettingsError(
                f"n_min = {self.n_min}, n_max = {self.n_max}: need 1 <= n_min <= n_max"
            )
        if self.scenes < 1:
            raise SettingsError(f"scenes = {self.scenes}: need at least 1")
        if self.seed < 0 or self.workers < 0:
            raise SettingsError(f"seed = {self.seed}, workers = {self.workers}: need >= 0")
        if not isinstance(self.methods, list) or not self.methods:
            raise SettingsError(f"methods = {self.methods!r}: need a non-empty list of names")
        bad = [m for m in self.methods if m not in NAMES]
        if bad:
            raise SettingsError(f"unknown methods {bad}: choose from {list(NAMES)}")
        if self.lookahead_depth < 1 or self.lookahead_beam < 1:
            raise SettingsError("lookahead_depth and lookahead_beam must be at least 1")
        if not isinstance(self.out, str):
            raise SettingsError(f"out = {self.out!r}: need a folder path")


@dataclass
class Episode:
    """One method on one scene; ``start_heuristic`` (sum of object-to-goal distances at the
    start, m) identifies the scene."""

    method: str
    n: int
    scene: int
    start_heuristic: float
    time: float
    success: bool
    picks: int
    pushes: int
    invalid: int
    steps: int


def scene_seed(settings: Settings, n: int, k: int) -> int:
    """The seed of scene k with n objects: the same for every method."""
    return settings.seed + 1000 * n + k


class Policy(Protocol):
    """What an episode needs of a policy: SB3's ``predict``. Policies that set
    ``uses_masks`` get ``action_masks=`` on every call, as MaskablePPO wants."""

    def predict(self, observation: Any, **kwargs: Any) -> tuple[Any, Any]: ...


def run_episode(policy: Policy, method: str, n: int, k: int, settings: Settings) -> Episode:
    """Run one episode of ``policy`` on scene (n, k)."""
    env = gym.make(SORT_V0, config=settings.config, n_objects=[n, n])
    obs, info = env.reset(seed=scene_seed(settings, n, k))
    table = env.unwrapped
    h0 = table.heuristic
    masks = getattr(policy, "uses_masks", False)
    picks = pushes = invalid = steps = 0
    done = False
    while not done:
        kwargs = {"action_masks": table.action_masks()} if masks else {}
        action, _ = policy.predict(obs, **kwargs)
        obs, _, terminated, truncated, info = env.step(int(action))
        steps += 1
        if not info["action_valid"]:
            invalid += 1
        elif info["action_kind"] == "pick":
            picks += 1
        else:
            pushes += 1
        done = terminated or truncated
    env.close()
    return Episode(
        method, n, k, h0, float(info["elapsed"]), bool(info["is_success"]),
        picks, pushes, invalid, steps,
    )  # fmt: skip


def evaluate(policy: Policy, method: str, settings: Settings) -> list[Episode]:
    """``policy`` (any SB3-style ``predict``, a trained agent for one) on every scene of
    ``settings``, in this process: the scenes every other method gets."""
    counts = range(settings.n_min, settings.n_max + 1)
    return [
        run_episode(policy, method, n, k, settings) for n in counts for k in range(settings.scenes)
    ]


def describe(method: str, episodes: list[Episode]) -> str:
    """One line: the mean completion time of ``episodes``, their success rate and invalid
    actions."""
    return (
        f"{method}: {np.mean([e.time for e in episodes]):.1f} s mean completion time over "
        f"{len(episodes)} scenes, {np.mean([e.success for e in episodes]):.0%} sorted, "
        f"{sum(e.invalid for e in episodes)} invalid actions"
    )


def _run_batch(method: str, n: int, ks: list[int], settings: Settings) -> list[Episode]:
    policy = make_policy(
        method, settings.config, settings.seed, settings.lookahead_depth, settings.lookahead_beam
    )
    return [run_episode(policy, method, n, k, settings) for k in ks]


def run(settings: Settings, progress: bool = True) -> list[Episode]:
    """Every method on every scene, spread over worker processes."""
    settings.validate()
    load_config(settings.config)  # fail before starting workers
    counts = range(settings.n_min, settings.n_max + 1)
    jobs = [(m, n, [k]) for n in counts for k in range(settings.scenes) for m in settings.methods]
    workers = settings.workers or os.cpu_count() or 1
    episodes: list[Episode] = []
    bar = tqdm(total=len(jobs), desc="episodes", disable=not progress)
    if workers == 1:
        for job in jobs:
            episodes.extend(_run_batch(*job, settings))
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run_batch, *job, settings) for job in jobs]
            for future in as_completed(futures):
                episodes.extend(future.result())
                bar.update()
    bar.close()
    episodes.sort(key=lambda e: (settings.methods.index(e.method), e.n, e.scene))
    return episodes


def mean_ci(values: np.ndarray, seed: int = 0, resamples: int = 2000) -> tuple[float, float, float]:
    """Mean and a 95 % bootstrap percentile interval."""
    if len(values) == 1:
        v = float(values[0])
        return v, v, v
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(resamples, len(values)), replace=True).mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(values.mean()), float(lo), float(hi)


def summarise(episodes: list[Episode], methods: list[str]) -> list[dict[str, Any]]:
    """Per method and object count: mean time with its CI, success rate, picks, pushes, and
    the reduction against pick&place on the same scenes."""
    rows = []
    counts = sorted({e.n for e in episodes})
    base = {n: np.mean([e.time for e in episodes if e.method == BASELINE and e.n == n])
            for n in counts} if BASELINE in methods else {}  # fmt: skip
    for method in methods:
        for n in counts:
            eps = [e for e in episodes if e.method == method and e.n == n]
            times = np.array([e.time for e in eps])
            mean, lo, hi = mean_ci(times)
            rows.append({
                "method": method, "n": n, "scenes": len(eps),
                "time_mean": mean, "time_ci_low": lo, "time_ci_high": hi,
                "success_rate": float(np.mean([e.success for e in eps])),
                "picks_mean": float(np.mean([e.picks for e in eps])),
                "pushes_mean": float(np.mean([e.pushes for e in eps])),
                "invalid_mean": float(np.mean([e.invalid for e in eps])),
                "reduction_vs_pick_place": float(1 - mean / base[n]) if n in base else None,
            })  # fmt: skip
    return rows


def average_reduction(rows: list[dict[str, Any]], method: str) -> float | None:
    """The method's reduction against pick&place, averaged over object counts."""
    values = [r["reduction_vs_pick_place"] for r in rows if r["method"] == method]
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def print_table(rows: list[dict[str, Any]], methods: list[str], console: Console) -> None:
    """The results on the terminal: per object count, each method's mean completion time with
    its 95 % CI, and its reduction against pick&place on the same scenes."""
    counts = sorted({r["n"] for r in rows})
    table = Table(
        title="task completion time (s): mean ± 95% CI half-width (reduction vs pick&place)"
    )
    table.add_column("n", justify="right")
    for method in methods:
        table.add_column(method, justify="right")
    cell = {(r["method"], r["n"]): r for r in rows}
    for n in counts:
        cells = []
        for method in methods:
            r = cell[(method, n)]
            red = r["reduction_vs_pick_place"]
            red_s = "" if red is None or method == BASELINE else f" ({100 * red:+.0f}%)"
            half = (r["time_ci_high"] - r["time_ci_low"]) / 2
            cells.append(f"{r['time_mean']:.1f} ±{half:.1f}{red_s}")
        table.add_row(str(n), *cells)
    averages = [average_reduction(rows, m) for m in methods]
    table.add_row(
        "avg", *("" if a is None or m == BASELINE else f"{100 * a:+.1f}%"
                 for m, a in zip(methods, averages, strict=True)),
    )  # fmt: skip
    table.add_row(
        "success",
        *(f"{100 * np.mean([cell[(m, n)]['success_rate'] for n in counts]):.0f}%" for m in methods),
    )
    console.print(table)


MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "h", "*")
LINESTYLES = ("-", "--", ":", "-.")


def plot(rows: list[dict[str, Any]], methods: list[str], path: Path) -> None:
    """Completion time against object count, one line per method with its 95 % bootstrap
    band. Each method has its own marker and line style and is shifted a little along x, so
    methods with equal times (pick_place and pick_place_greedy) stay visible."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    shift = min(0.06, 0.4 / max(len(methods) - 1, 1))
    for i, method in enumerate(methods):
        mine = sorted((r for r in rows if r["method"] == method), key=lambda r: r["n"])
        ns = np.array([r["n"] for r in mine]) + (i - (len(methods) - 1) / 2) * shift
        (line,) = ax.plot(
            ns,
            [r["time_mean"] for r in mine],
            marker=MARKERS[i % len(MARKERS)],
            linestyle=LINESTYLES[i % len(LINESTYLES)],
            markersize=5,
            label=method,
        )
        ax.fill_between(
            ns,
            [r["time_ci_low"] for r in mine],
            [r["time_ci_high"] for r in mine],
            alpha=0.2,
            color=line.get_color(),
        )
    ax.set_xlabel("number of objects")
    ax.set_ylabel("task completion time (s)")
    ax.set_title("Sorting task: completion time vs object count")
    ax.grid(alpha=0.3)
    ax.legend(title="bands: 95 % bootstrap interval", title_fontsize="small", fontsize="small")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(
    episodes: list[Episode], rows: list[dict[str, Any]], settings: Settings
) -> dict[str, Path]:
    """Write ``episodes.csv``, ``results.csv``, ``results.json`` and the plot."""
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "episodes": out / "episodes.csv",
        "csv": out / "results.csv",
        "json": out / "results.json",
        "png": out / "completion_time.png",
    }
    with open(paths["episodes"], "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(asdict(episodes[0])))
        writer.writeheader()
        writer.writerows(asdict(e) for e in episodes)
    with open(paths["csv"], "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = {
        "settings": asdict(settings),
        "average_reduction_vs_pick_place": {
            m: average_reduction(rows, m) for m in settings.methods if m != BASELINE
        },
        "rows": rows,
    }
    paths["json"].write_text(json.dumps(summary, indent=2))
    plot(rows, settings.methods, paths["png"])
    return paths


def main(settings: Settings, progress: bool = True) -> dict[str, Path]:
    """Run, print, write."""
    console = Console()
    episodes = run(settings, progress)
    rows = summarise(episodes, settings.methods)
    print_table(rows, settings.methods, console)
    paths = write_outputs(episodes, rows, settings)
    console.print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return paths
