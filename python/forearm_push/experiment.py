"""The paper's experiment: task completion time of each method over object counts.

Every method runs on the same scenes (scene k of count n comes from seed ``seed + 1000 n + k``),
the episodes spread over worker processes. Output: a table on the terminal, ``episodes.csv``
(one row per episode), ``results.csv``, ``results.json`` and ``completion_time.png`` (in the
style of the paper's Fig. 3). With ``budgets`` set, MCTS also runs at each budget on the
first ``budget_scenes`` scenes of every count, for its time/quality curve:
``budget_curve.csv`` and ``budget_curve.png``. With ``optimum_nodes`` set, every scene's best
plan over sequences of valid actions is searched for exhaustively (``forearm_push._core.optimum``)
and joins the table as the method ``optimum``, with ``optimum.csv`` (one row per scene: the
plan, whether the search closed, its lower bound, nodes and CPU time).
"""

from __future__ import annotations

import csv
import json
import os
import time
import tomllib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol, TypeVar

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table
from tqdm import tqdm

from forearm_push._core import MAX_OPTIMUM_NODES, optimum
from forearm_push.config import ConfigLike, load_config
from forearm_push.policies import MAX_SIMULATIONS, NAMES, PlannerPolicy, make_policy
from forearm_push.registration import SORT_V0

BASELINE = "pick_place"
#: The method name of the exhaustive search's best plans (``optimum_nodes``).
OPTIMUM = "optimum"
PAPER_SCALE_SCENES = 100
PAPER_SCALE_OUT = "results/paper_scale"
METHODS = ("pick_place", "pick_place_greedy", "greedy", "time_aware_greedy", "lookahead")
EXPERIMENT_KEYS = {
    "n_min", "n_max", "scenes", "seed", "methods", "lookahead_depth", "lookahead_beam",
    "mcts_simulations", "budgets", "budget_scenes", "optimum_nodes", "workers", "out", "config",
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
    mcts_simulations: int = 100
    #: MCTS simulation budgets of the time/quality curve (empty: no curve).
    budgets: list[int] = field(default_factory=list)
    #: Scenes per object count of the curve (the first of the experiment's).
    budget_scenes: int = 20
    #: Node budget of each scene's exhaustive search for its best plan (0: no search).
    optimum_nodes: int = 0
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
                     "mcts_simulations", "budget_scenes", "optimum_nodes", "workers"):  # fmt: skip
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
        budgets = self.budgets if isinstance(self.budgets, list) else [self.budgets]
        for name, value in [("mcts_simulations", self.mcts_simulations)] + [
            ("budgets", b) for b in budgets
        ]:
            ok = isinstance(value, int) and not isinstance(value, bool)
            if not (ok and 1 <= value <= MAX_SIMULATIONS):
                raise SettingsError(
                    f"{name}: {value!r} is not a simulation budget in [1, {MAX_SIMULATIONS}]"
                )
        if not isinstance(self.budgets, list):
            raise SettingsError(f"budgets = {self.budgets!r}: need a list of budgets")
        if self.budget_scenes < 1:
            raise SettingsError(f"budget_scenes = {self.budget_scenes}: need at least 1")
        if not 0 <= self.optimum_nodes <= MAX_OPTIMUM_NODES:
            raise SettingsError(
                f"optimum_nodes = {self.optimum_nodes}: need 0 (no search) to {MAX_OPTIMUM_NODES}"
            )
        if self.optimum_nodes and BASELINE not in self.methods:
            raise SettingsError(
                f"optimum_nodes = {self.optimum_nodes} needs {BASELINE!r} in methods, its baseline"
            )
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
    #: CPU seconds the policy spent deciding (this process's thread): not compared, since
    #: it varies from run to run.
    decide_seconds: float = field(default=0.0, compare=False)


def scene_seed(settings: Settings, n: int, k: int) -> int:
    """The seed of scene k with n objects: the same for every method."""
    return settings.seed + 1000 * n + k


class Policy(Protocol):
    """What an episode needs of a policy: SB3's ``predict``. Policies that set
    ``uses_masks`` get ``action_masks=`` on every call, as MaskablePPO wants."""

    def predict(self, observation: Any, **kwargs: Any) -> tuple[Any, Any]: ...


class StepObserver(Protocol):
    """What watches an episode's steps: ``before`` gets the unwrapped env and the chosen
    action just before the step, ``after`` the env and the step's info just after it."""

    def before(self, table: Any, action: int) -> None: ...

    def after(self, table: Any, info: dict[str, Any]) -> None: ...


def run_episode(
    policy: Policy,
    method: str,
    n: int,
    k: int,
    settings: Settings,
    observer: StepObserver | None = None,
) -> Episode:
    """Run one episode of ``policy`` on scene (n, k), each step shown to ``observer``."""
    env = gym.make(SORT_V0, config=settings.config, n_objects=[n, n])
    obs, info = env.reset(seed=scene_seed(settings, n, k))
    table = env.unwrapped
    h0 = table.heuristic
    masks = getattr(policy, "uses_masks", False)
    picks = pushes = invalid = steps = 0
    done = False
    decide = 0.0
    while not done:
        kwargs = {"action_masks": table.action_masks()} if masks else {}
        start = time.thread_time()
        action, _ = policy.predict(obs, **kwargs)
        decide += time.thread_time() - start
        if observer is not None:
            observer.before(table, int(action))
        obs, _, terminated, truncated, info = env.step(int(action))
        if observer is not None:
            observer.after(table, info)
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
        picks, pushes, invalid, steps, decide,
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


def policy_for(method: str, settings: Settings) -> PlannerPolicy:
    """The shipped policy ``method`` with the planner settings of ``settings``."""
    return make_policy(
        method, settings.config, settings.seed, settings.lookahead_depth,
        settings.lookahead_beam, settings.mcts_simulations,
    )  # fmt: skip


def _run_batch(method: str, n: int, ks: list[int], settings: Settings) -> list[Episode]:
    policy = policy_for(method, settings)
    return [run_episode(policy, method, n, k, settings) for k in ks]


Job = tuple[str, int, list[int], Settings]
T = TypeVar("T")


def run_jobs(
    jobs: list[Job],
    workers: int,
    progress: bool,
    batch: Callable[[str, int, list[int], Settings], list[T]],
) -> list[list[T]]:
    """Each job's results, ``batch(*job)``, in job order, over
    ``workers`` processes (0: one per core); ``batch`` must be a module-level function."""
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=len(jobs), desc="episodes", disable=not progress)
    if workers == 1:
        results = []
        for job in jobs:
            results.append(batch(*job))
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(batch, *job) for job in jobs]
            for _ in as_completed(futures):
                bar.update()
            results = [f.result() for f in futures]
    bar.close()
    return results


def run(settings: Settings, progress: bool = True) -> list[Episode]:
    """Every method on every scene, spread over worker processes."""
    settings.validate()
    load_config(settings.config)  # fail before starting workers
    counts = range(settings.n_min, settings.n_max + 1)
    jobs = [
        (m, n, [k], settings) for n in counts for k in range(settings.scenes)
        for m in settings.methods
    ]  # fmt: skip
    episodes = [e for r in run_jobs(jobs, settings.workers, progress, _run_batch) for e in r]
    episodes.sort(key=lambda e: (settings.methods.index(e.method), e.n, e.scene))
    return episodes


def run_budgets(settings: Settings, progress: bool = True) -> dict[int, list[Episode]]:
    """MCTS at each of ``settings.budgets`` on the first ``budget_scenes`` scenes of every
    count (the experiment's scenes), and pick&place on them as the baseline (key 0)."""
    settings.validate()
    load_config(settings.config)
    counts = range(settings.n_min, settings.n_max + 1)
    scenes = range(min(settings.budget_scenes, settings.scenes))
    runs = [(0, BASELINE, settings)] + [
        (b, "mcts", replace(settings, mcts_simulations=b)) for b in settings.budgets
    ]
    jobs = [(m, n, [k], s) for _, m, s in runs for n in counts for k in scenes]
    results = iter(run_jobs(jobs, settings.workers, progress, _run_batch))
    per_run = len(counts) * len(scenes)
    return {b: [e for _ in range(per_run) for e in next(results)] for b, _, _ in runs}


@dataclass
class Searched:
    """The exhaustive search on one scene: the best plan's cost (s; time plus any failure
    penalty), how it ends, a lower bound on every plan's cost (s; the cost itself when the
    search closed), the nodes expanded, the CPU seconds spent, and the plan as action indices
    (pick i is i, push i is slots + i)."""

    n: int
    scene: int
    start_heuristic: float
    cost: float
    termination: str | None
    lower_bound: float
    closed: bool
    nodes: int
    cpu_seconds: float = field(compare=False)
    plan: str


def search_scene(n: int, k: int, settings: Settings) -> tuple[Episode, Searched]:
    """The exhaustive search for the best plan of scene (n, k) from its start, within
    ``settings.optimum_nodes`` nodes: as an episode of method ``optimum`` and in full."""
    env = gym.make(SORT_V0, config=settings.config, n_objects=[n, n])
    env.reset(seed=scene_seed(settings, n, k))
    table = env.unwrapped
    start = time.thread_time()
    found = optimum(table.config, table.get_state(), settings.optimum_nodes)
    cpu = time.thread_time() - start
    plan = [int(a) for a in found["plan"]]
    pushes = sum(a >= table.slots for a in plan)
    env.close()
    episode = Episode(
        OPTIMUM, n, k, table.heuristic, float(found["cost"]),
        found["termination"] == "success", len(plan) - pushes, pushes, 0, len(plan), cpu,
    )  # fmt: skip
    searched = Searched(
        n, k, table.heuristic, float(found["cost"]), found["termination"],
        float(found["lower_bound"]), bool(found["closed"]), int(found["nodes"]), cpu,
        " ".join(map(str, plan)),
    )  # fmt: skip
    return episode, searched


def _search_batch(
    _: str, n: int, ks: list[int], settings: Settings
) -> list[tuple[Episode, Searched]]:
    return [search_scene(n, k, settings) for k in ks]


def run_optimum(settings: Settings, progress: bool = True) -> list[tuple[Episode, Searched]]:
    """The exhaustive search on every scene of ``settings``, spread over worker processes."""
    counts = range(settings.n_min, settings.n_max + 1)
    jobs = [(OPTIMUM, n, [k], settings) for n in counts for k in range(settings.scenes)]
    return [r for batch in run_jobs(jobs, settings.workers, progress, _search_batch) for r in batch]


def optimum_summary(
    searched: list[Searched], episodes: list[Episode], methods: list[str]
) -> list[dict[str, Any]]:
    """Per object count (and ``n = "avg"``, the mean over counts): scenes, closed searches,
    the CPU seconds per search, the best plans' reduction against pick&place with its 95 %
    bootstrap interval (from :func:`mean_ci` of their costs; the optimum's when every search
    closed), the most any plan could reduce (from the lower bounds), and each method's
    reduction on the same scenes."""
    rows: list[dict[str, Any]] = []
    for n in sorted({s.n for s in searched}):
        mine = [s for s in searched if s.n == n]
        mean = {m: np.mean([e.time for e in episodes if e.method == m and e.n == n])
                for m in methods}  # fmt: skip
        base = mean[BASELINE]
        cost, lo, hi = mean_ci(np.array([s.cost for s in mine]))
        rows.append({
            "n": n, "scenes": len(mine), "closed": sum(s.closed for s in mine),
            "cpu_seconds_mean": float(np.mean([s.cpu_seconds for s in mine])),
            "best_plan_reduction": float(1 - cost / base),
            "best_plan_reduction_ci_low": float(1 - hi / base),
            "best_plan_reduction_ci_high": float(1 - lo / base),
            "reduction_bound": float(1 - np.mean([s.lower_bound for s in mine]) / base),
            **{f"{m}_reduction": float(1 - mean[m] / base) for m in methods if m != BASELINE},
        })  # fmt: skip
    avg: dict[str, Any] = {"n": "avg", "scenes": len(searched),
                           "closed": sum(s.closed for s in searched)}  # fmt: skip
    for key in rows[0]:
        if key not in avg:
            avg[key] = float(np.mean([r[key] for r in rows]))
    return [*rows, avg]


def write_optimum(
    searched: list[Searched], summary: list[dict[str, Any]], settings: Settings
) -> dict[str, Path]:
    """Write ``optimum.csv`` (per scene) and ``optimum_summary.csv`` (per count)."""
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"optimum": out / "optimum.csv", "optimum_summary": out / "optimum_summary.csv"}
    write_csv(paths["optimum"], [asdict(r) for r in searched])
    write_csv(paths["optimum_summary"], summary)
    return paths


def print_optimum(summary: list[dict[str, Any]], methods: list[str], console: Console) -> None:
    """The search on the terminal: per count, the closed searches, the best plans'
    reduction against pick&place, the bound on any plan's, and ``methods``' reductions on
    the same scenes."""
    others = [m for m in methods if m != BASELINE]
    table = Table(title="exhaustive search: reduction vs pick&place on the same scenes")
    for column in ("n", "closed", "CPU s/scene", "best plan (95% CI)", "bound", *others):
        table.add_column(column, justify="right")
    for r in summary:
        lo, hi = r["best_plan_reduction_ci_low"], r["best_plan_reduction_ci_high"]
        ci = f"{100 * lo:+.1f}..{100 * hi:+.1f}"
        table.add_row(
            str(r["n"]), f"{r['closed']}/{r['scenes']}", f"{r['cpu_seconds_mean']:.1f}",
            f"{100 * r['best_plan_reduction']:+.1f}% ({ci})", f"{100 * r['reduction_bound']:+.1f}%",
            *(f"{100 * r[f'{m}_reduction']:+.1f}%" for m in others),
        )  # fmt: skip
    console.print(table)


def budget_curve(by_budget: dict[int, list[Episode]]) -> list[dict[str, Any]]:
    """Per budget and object count (and ``n = "avg"``, the mean over counts): MCTS's mean
    completion time, its reduction against pick&place on the same scenes, and its CPU time
    per decision (ms)."""
    base = by_budget[0]
    counts = sorted({e.n for e in base})
    base_mean = {n: np.mean([e.time for e in base if e.n == n]) for n in counts}
    rows: list[dict[str, Any]] = []
    for budget in sorted(b for b in by_budget if b > 0):
        eps = by_budget[budget]
        mine = []
        for n in counts:
            at_n = [e for e in eps if e.n == n]
            mean = float(np.mean([e.time for e in at_n]))
            mine.append({
                "budget": budget, "n": n, "scenes": len(at_n), "time_mean": mean,
                "reduction_vs_pick_place": float(1 - mean / base_mean[n]),
                "decision_ms": 1000 * sum(e.decide_seconds for e in at_n)
                / sum(e.steps for e in at_n),
                "success_rate": float(np.mean([e.success for e in at_n])),
            })  # fmt: skip
        rows.extend(mine)
        rows.append({
            "budget": budget, "n": "avg", "scenes": len(eps),
            "time_mean": float(np.mean([r["time_mean"] for r in mine])),
            "reduction_vs_pick_place": float(np.mean([r["reduction_vs_pick_place"] for r in mine])),
            "decision_ms": float(np.mean([r["decision_ms"] for r in mine])),
            "success_rate": float(np.mean([e.success for e in eps])),
        })  # fmt: skip
    return rows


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
                "decision_ms": 1000 * sum(e.decide_seconds for e in eps)
                / max(sum(e.steps for e in eps), 1),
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


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` (dicts with the first one's keys) to ``path``, a header first."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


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
    write_csv(paths["episodes"], [asdict(e) for e in episodes])
    write_csv(paths["csv"], rows)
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


def plot_budget_curve(
    curve: list[dict[str, Any]], references: list[dict[str, Any]], path: Path
) -> None:
    """MCTS's average reduction against pick&place over CPU time per decision (both averaged
    over counts), one point per budget, with the other methods (``references``: rows of
    :func:`summarise` over the same scenes) as labelled points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    avg = [r for r in curve if r["n"] == "avg"]
    ax.plot(
        [r["decision_ms"] for r in avg],
        [100 * r["reduction_vs_pick_place"] for r in avg],
        marker="o",
        label="mcts",
    )
    for r in avg:
        ax.annotate(
            str(r["budget"]),
            (r["decision_ms"], 100 * r["reduction_vs_pick_place"]),
            textcoords="offset points",
            xytext=(4, -10),
            fontsize="small",
        )
    # The main run's MCTS is one of the curve's points already.
    methods = [m for m in dict.fromkeys(r["method"] for r in references)
               if m not in (BASELINE, "mcts")]  # fmt: skip
    for i, method in enumerate(methods):
        mine = [r for r in references if r["method"] == method]
        reduction = np.mean([r["reduction_vs_pick_place"] for r in mine])
        ms = np.mean([r["decision_ms"] for r in mine])
        ax.plot([ms], [100 * reduction], marker=MARKERS[(i + 1) % len(MARKERS)],
                linestyle="none", label=method)  # fmt: skip
    ax.set_xscale("log")
    ax.set_xlabel("CPU time per decision (ms, log scale)")
    ax.set_ylabel("reduction vs pick&place, avg over n (%)")
    ax.set_title("MCTS: quality against simulation budget (labels)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_budget_curve(
    curve: list[dict[str, Any]], references: list[dict[str, Any]], settings: Settings
) -> dict[str, Path]:
    """Write ``budget_curve.csv`` and ``budget_curve.png``."""
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"curve_csv": out / "budget_curve.csv", "curve_png": out / "budget_curve.png"}
    write_csv(paths["curve_csv"], curve)
    plot_budget_curve(curve, references, paths["curve_png"])
    return paths


def print_budget_curve(curve: list[dict[str, Any]], console: Console) -> None:
    """The curve on the terminal: per budget, the reduction at each count and on average,
    and the CPU time per decision."""
    counts = list(dict.fromkeys(r["n"] for r in curve))
    table = Table(title="MCTS budget: reduction vs pick&place, CPU ms per decision")
    table.add_column("budget", justify="right")
    for n in counts:
        table.add_column(f"n={n}", justify="right")
    table.add_column("ms/decision", justify="right")
    for budget in dict.fromkeys(r["budget"] for r in curve):
        mine = {r["n"]: r for r in curve if r["budget"] == budget}
        table.add_row(
            str(budget),
            *(f"{100 * mine[n]['reduction_vs_pick_place']:+.1f}%" for n in counts),
            f"{mine['avg']['decision_ms']:.1f}",
        )
    console.print(table)


def main(settings: Settings, progress: bool = True) -> dict[str, Path]:
    """Run, print, write."""
    console = Console()
    episodes = run(settings, progress)
    written = settings
    if settings.optimum_nodes:
        found = run_optimum(settings, progress)
        searched = [s for _, s in found]
        # Reduction bounds need the baseline's times; the methods' are compared on them.
        summary = optimum_summary(searched, episodes, settings.methods)
        episodes += [e for e, _ in found]
        written = replace(settings, methods=[*settings.methods, OPTIMUM])
    rows = summarise(episodes, written.methods)
    print_table(rows, written.methods, console)
    paths = write_outputs(episodes, rows, written)
    if settings.optimum_nodes:
        print_optimum(summary, settings.methods, console)
        paths |= write_optimum(searched, summary, settings)
    if settings.budgets:
        curve = budget_curve(run_budgets(settings, progress))
        print_budget_curve(curve, console)
        within = [e for e in episodes if e.scene < settings.budget_scenes]
        paths |= write_budget_curve(curve, summarise(within, settings.methods), settings)
    console.print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return paths
