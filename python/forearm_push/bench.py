"""``forearm-push bench``: rollout throughput of the single env, the Rust batch env on 1 and
2 threads, Gymnasium's ``AsyncVectorEnv`` over the single env, and the greedy planner; with
``--soak STEPS``, a leak test instead: that many env steps with the process's resident memory
sampled as they run."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table

from forearm_push._core import TaskState
from forearm_push.config import ConfigLike
from forearm_push.policies import GreedyPolicy
from forearm_push.registration import SORT_V0
from forearm_push.vector import SortVectorEnv


def random_valid(masks: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniformly random valid action per row of ``masks``."""
    return np.asarray((rng.random(masks.shape) * masks).argmax(axis=-1), dtype=np.int64)


def rate(run: Callable[[], int], seconds: float) -> float:
    """Calls ``run`` (which returns how many steps it took) for about ``seconds``; steps/s."""
    run()  # warm up
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        steps += run()
    return steps / elapsed


def single_env(n: int, seconds: float, config: ConfigLike = None) -> float:
    env = gym.make(SORT_V0, config=config, n_objects=[n, n]).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def run() -> int:
        _, _, terminated, truncated, _ = env.step(int(random_valid(env.action_masks(), rng)))
        if terminated or truncated:
            env.reset()
        return 1

    return rate(run, seconds)


def batch_env(
    n: int,
    num_envs: int,
    threads: int,
    seconds: float,
    obs_mode: str = "state",
    config: ConfigLike = None,
) -> float:
    env = SortVectorEnv(num_envs, config, threads=threads, n_objects=[n, n], obs_mode=obs_mode)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def run() -> int:
        env.step(random_valid(env.action_masks(), rng))
        return num_envs

    return rate(run, seconds)


def async_env(n: int, num_envs: int, seconds: float, config: ConfigLike = None) -> float:
    # make_vec hands the workers the env's spec, whose entry point imports forearm_push: a
    # worker started by "spawn" (macOS, or after importing torchrl) has no registry otherwise.
    env = gym.make_vec(
        SORT_V0,
        num_envs,
        vectorization_mode="async",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP},
        config=config,
        n_objects=[n, n],
    )
    try:
        env.reset(seed=0)
        rng = np.random.default_rng(0)

        def run() -> int:
            masks = np.stack(env.call("action_masks"))
            env.step(random_valid(masks, rng))
            return num_envs

        return rate(run, seconds)
    finally:
        env.close()


def overheads(seconds: float, config: ConfigLike = None) -> dict[str, float]:
    """Microseconds per step of the Python layers on a masked action (the core does nothing
    but charge the penalty), against the core's own call."""
    env = gym.make(SORT_V0, config=config, n_objects=[3, 3]).unwrapped
    env.reset(seed=0)
    empty = env.slots - 1  # an empty slot: always masked
    core_rate = rate(lambda: (env._core.step(empty), 1)[1], seconds)
    env_rate = rate(lambda: (env.step(empty), 1)[1], seconds)
    vec = SortVectorEnv(64, config, n_objects=[3, 3], max_steps=10**6)
    vec.reset(seed=0)
    actions = np.full(64, empty, dtype=np.int64)
    vec_rate = rate(lambda: (vec.step(actions), 64)[1], seconds)
    return {
        "core_step_us": 1e6 / core_rate,
        "env_step_us": 1e6 / env_rate,
        "env_overhead_us": 1e6 / env_rate - 1e6 / core_rate,
        "vector_per_env_step_us_n64": 1e6 / vec_rate,
    }


def greedy(n: int, batch: int, seconds: float, config: ConfigLike = None) -> tuple[float, float]:
    """Greedy decisions/s, one observation at a time and as a batch."""
    env = gym.make(SORT_V0, config=config, n_objects=[n, n])
    obs = np.stack([env.reset(seed=s)[0] for s in range(batch)])
    policy = GreedyPolicy()
    single = rate(lambda: (policy.predict(obs[0]), 1)[1], seconds)
    batched = rate(lambda: (policy.predict(obs), batch)[1], seconds)
    return single, batched


#: The printed table, one measurement per row and one object count per column, so it
#: fits 80 columns: (label, key, format).
TABLE_ROWS = (
    ("single env, steps/s", "single_env_steps_per_s", "{:.0f}"),
    ("batch, 1 thread, steps/s", "batch_1_thread_steps_per_s", "{:.0f}"),
    ("batch, 2 threads, steps/s", "batch_2_threads_steps_per_s", "{:.0f}"),
    ("  2 threads / 1 thread", "thread_scaling", "{:.2f}x"),
    ("batch, 2 threads, pixels, steps/s", "batch_2_threads_pixels_steps_per_s", "{:.0f}"),
    ("  pixels / state", "pixels_vs_state", "{:.2f}x"),
    ("AsyncVectorEnv, 2 workers, steps/s", "async_2_workers_steps_per_s", "{:.0f}"),
    ("  batch / AsyncVectorEnv", "batch_vs_async", "{:.2f}x"),
    ("greedy decisions/s", "greedy_decisions_per_s", "{:.0f}"),
    ("greedy decisions/s, batched", "greedy_batched_decisions_per_s", "{:.0f}"),
)


def rss_mib() -> float:
    """The process's resident set size now (MiB), from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def soak_single(
    steps: int, rng: np.random.Generator, trace: list[tuple[int, float]], **overrides: Any
) -> None:
    """Random valid and invalid actions on one env, with resets, snapshots restored and
    snapshots round-tripped through bytes; (steps, RSS) into ``trace`` every 1000 steps."""
    env = gym.make(SORT_V0, max_steps=10**6, **overrides).unwrapped
    env.reset(seed=int(rng.integers(2**31)))
    snapshots: list[Any] = []
    for k in range(1, steps + 1):
        masks = env.action_masks()
        if rng.random() < 0.5 and masks.any():
            action = int(rng.choice(np.flatnonzero(masks)))
        else:
            action = int(rng.integers(env.action_space.n))
        _, _, terminated, truncated, _ = env.step(action)
        roll = rng.random()
        if terminated or truncated or roll < 0.01:
            env.reset()
        elif roll < 0.05:
            snapshots = [*snapshots[-7:], TaskState.from_bytes(env.get_state().to_bytes())]
        elif roll < 0.07 and snapshots:
            env.set_state(snapshots[int(rng.integers(len(snapshots)))])
        if k % 1000 == 0:
            trace.append((k, rss_mib()))


def soak_batch(
    steps: int,
    num_envs: int,
    rng: np.random.Generator,
    trace: list[tuple[int, float]],
    **overrides: Any,
) -> None:
    """Random valid and invalid actions on a batch (autoresets, and now and then a reset of
    every env); (env steps, RSS) into ``trace`` about every 1000 env steps."""
    env = SortVectorEnv(num_envs, threads=2, **overrides)
    env.reset(seed=int(rng.integers(2**31)))
    every = max(1, 1000 // num_envs)
    for k in range(1, steps // num_envs + 1):
        masks = env.action_masks()
        actions = np.where(
            rng.random(num_envs) < 0.5,
            random_valid(masks, rng),
            rng.integers(0, masks.shape[1], num_envs),
        )
        env.step(actions)
        if rng.random() < 0.005:
            env.reset(seed=int(rng.integers(2**31)))
        if k % every == 0:
            trace.append((k * num_envs, rss_mib()))


def soak(steps: int, num_envs: int = 16, seed: int = 0, **overrides: Any) -> dict[str, Any]:
    """``steps`` env steps, half on one env and half on a batch of ``num_envs`` (env config
    ``overrides``), with RSS (MiB) sampled every 1000 steps; the growth is measured after a
    warm-up of the first tenth of each half (allocators and caches filling up)."""
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {"steps": steps, "num_envs": num_envs}
    half = steps // 2
    for name in ("single", "batch"):
        trace: list[tuple[int, float]] = [(0, rss_mib())]
        start = time.perf_counter()
        if name == "single":
            soak_single(half, rng, trace, **overrides)
        else:
            soak_batch(half, num_envs, rng, trace, **overrides)
        seconds = time.perf_counter() - start
        warm = next(r for k, r in trace if k >= half // 10)
        out[name] = {
            "steps": half,
            "seconds": seconds,
            "steps_per_s": half / seconds,
            "rss_start_mib": trace[0][1],
            "rss_after_warmup_mib": warm,
            "rss_end_mib": trace[-1][1],
            "rss_max_mib": max(r for _, r in trace),
            "growth_after_warmup_mib": trace[-1][1] - warm,
            "trace": trace,
        }
    return out


def soak_main(
    steps: int, num_envs: int, json_path: str | None, config: ConfigLike = None
) -> dict[str, Any]:
    """Run the soak on the env config ``config``, print its table, optionally write JSON."""
    result = soak(steps, num_envs, config=config)
    table = Table(title=f"soak: {steps} env steps (RSS in MiB)")
    for title in ("part", "steps", "steps/s", "start", "after warm-up", "end", "max", "growth"):
        table.add_column(title, justify="right")
    for name in ("single", "batch"):
        r = result[name]
        table.add_row(
            name,
            str(r["steps"]),
            f"{r['steps_per_s']:.0f}",
            *(
                f"{r[k]:.1f}"
                for k in (
                    "rss_start_mib",
                    "rss_after_warmup_mib",
                    "rss_end_mib",
                    "rss_max_mib",
                    "growth_after_warmup_mib",
                )
            ),
        )
    console = Console()
    console.print(table)
    if json_path:
        Path(json_path).write_text(json.dumps(result, indent=2))
        console.print(f"wrote {json_path}")
    return result


def main(
    counts: list[int],
    num_envs: int,
    seconds: float,
    json_path: str | None,
    config: ConfigLike = None,
) -> dict[str, Any]:
    """Measure on the env config ``config`` (e.g. a TOML file with ``physics.execution =
    "3d"``; default the paper's), print a table, optionally write JSON."""
    rows = []
    for n in counts:
        one = batch_env(n, num_envs, 1, seconds, config=config)
        two = batch_env(n, num_envs, 2, seconds, config=config)
        pixels = batch_env(n, num_envs, 2, seconds, obs_mode="pixels", config=config)
        g1, gb = greedy(n, num_envs, seconds, config)
        rows.append({
            "n": n,
            "single_env_steps_per_s": single_env(n, seconds, config),
            "batch_1_thread_steps_per_s": one,
            "batch_2_threads_steps_per_s": two,
            "thread_scaling": two / one,
            "batch_2_threads_pixels_steps_per_s": pixels,
            "pixels_vs_state": pixels / two,
            "async_2_workers_steps_per_s": async_env(n, 2, seconds, config),
            "greedy_decisions_per_s": g1,
            "greedy_batched_decisions_per_s": gb,
        })  # fmt: skip
    for r in rows:
        r["batch_vs_async"] = r["batch_2_threads_steps_per_s"] / r["async_2_workers_steps_per_s"]
    result = {"num_envs": num_envs, "rows": rows, "overheads": overheads(seconds, config)}
    table = Table(title=f"random valid actions, batch of {num_envs} envs")
    table.add_column("what")
    for r in rows:
        table.add_column(f"n = {r['n']}", justify="right")
    for label, key, form in TABLE_ROWS:
        table.add_row(label, *(form.format(r[key]) for r in rows))
    console = Console()
    console.print(table)
    for k, v in result["overheads"].items():
        console.print(f"{k}: {v:.2f}")
    if json_path:
        Path(json_path).write_text(json.dumps(result, indent=2))
        console.print(f"wrote {json_path}")
    return result
