"""Training throughput: the Rust batch against DummyVecEnv over single envs, and the share of
training time spent in the environment.

    python -m agents.bench configs/train/maskable_ppo.toml [--steps 16384] [--json out.json]
    python -m agents.bench configs/train/rllib_ppo.toml     # RLlib, 1 and 2 env runners, vs SB3

Both runs train the config's algorithm and policy for the same number of steps with the same
seed; the environment's time is what its ``reset``, ``step`` and ``action_masks`` calls take,
measured by a wrapper around the vector env (the batch's parallel work happens inside them),
under the monitor and normaliser of training.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from typing import Any

import numpy as np
import torch
from rich.console import Console
from rich.table import Table
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from agents.algorithms import RLLIB_ALGORITHMS, algorithm_class
from agents.config import TrainConfig
from agents.train import hyperparameters, policy_spec, wrap
from forearm_push.config import load_config
from forearm_push.envs.sort import ForearmPushSortEnv
from forearm_push.sb3 import SortVecEnv


class EnvTimer(VecEnvWrapper):
    """Accumulates the wall time of every call into the wrapped env."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.seconds = 0.0

    def _timed(self, f: Any, *args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - start

    def reset(self) -> Any:
        return self._timed(self.venv.reset)

    def step_async(self, actions: np.ndarray) -> None:
        self._timed(self.venv.step_async, actions)

    def step_wait(self) -> Any:
        return self._timed(self.venv.step_wait)

    def env_method(self, method_name: str, *args: Any, **kwargs: Any) -> list[Any]:
        return self._timed(self.venv.env_method, method_name, *args, **kwargs)


def vector_env(config: TrainConfig, kind: str) -> VecEnv:
    """``kind`` "batch" (the Rust batch) or "dummy" (DummyVecEnv over single envs)."""
    env_config = load_config(config.env)
    if kind == "batch":
        return SortVecEnv(config.n_envs, env_config, threads=config.threads)
    return DummyVecEnv([lambda: ForearmPushSortEnv(env_config)] * config.n_envs)


def measure(config: TrainConfig, kind: str, steps: int) -> dict[str, float]:
    """Train ``steps`` steps on the ``kind`` env; steps/s and the env's share of the time."""
    torch.set_num_threads(config.torch_threads)
    timer = EnvTimer(vector_env(config, kind))
    env = wrap(config, timer, config.seed)
    policy, policy_kwargs = policy_spec(config)
    model = algorithm_class(config.algorithm)(
        policy, env, seed=config.seed, policy_kwargs=policy_kwargs, device="cpu",
        **hyperparameters(config),
    )  # fmt: skip
    start = time.perf_counter()
    model.learn(steps)
    total = time.perf_counter() - start
    return {
        "steps_per_s": model.num_timesteps / total,
        "env_share": timer.seconds / total,
        "seconds": total,
    }


def rllib(config: TrainConfig, steps: int, path: str | None) -> None:
    """RLlib with 1 and 2 env runners over the config's envs, and SB3's MaskablePPO on the
    same recipe in one batch."""
    from agents import rllib_train

    results = {f"rllib, {k} env runners": rllib_train.measure(config, k, steps) for k in (1, 2)}
    results["sb3 maskable_ppo, batch"] = measure(rllib_train.sb3_recipe(config), "batch", steps)
    envs = config.rllib.env_runners * config.n_envs
    table = Table(title=f"{config.policy.network}, {envs} envs, {steps} steps")
    for column in ("run", "env steps/s", "seconds"):
        table.add_column(column, justify="right")
    for name, r in results.items():
        table.add_row(name, f"{r['steps_per_s']:.0f}", f"{r['seconds']:.1f}")
    Console().print(table)
    if path:
        with open(path, "w") as f:
            json.dump(
                {"config": json.loads(config.to_json()), "steps": steps, **results}, f, indent=2
            )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m agents.bench", description=__doc__.split("\n")[0]
    )
    parser.add_argument("config", help="a configs/train/*.toml file")
    parser.add_argument("--steps", type=int, default=16_384, help="training steps per run")
    parser.add_argument("--n-envs", type=int, help="override n_envs")
    parser.add_argument("--json", help="also write the numbers here")
    args = parser.parse_args(argv)
    config = TrainConfig.from_toml(args.config)
    if config.algorithm in RLLIB_ALGORITHMS:
        rllib(config, args.steps, args.json)
        return
    if args.n_envs is not None:
        config = replace(config, n_envs=args.n_envs)
        config.validate()
    results = {kind: measure(config, kind, args.steps) for kind in ("batch", "dummy")}
    table = Table(title=f"{config.algorithm}, {config.n_envs} envs, {args.steps} steps")
    for column in ("env", "training steps/s", "env share of time", "seconds"):
        table.add_column(column, justify="right")
    for kind, r in results.items():
        table.add_row(
            kind, f"{r['steps_per_s']:.0f}", f"{100 * r['env_share']:.1f}%", f"{r['seconds']:.1f}"
        )
    speedup = results["batch"]["steps_per_s"] / results["dummy"]["steps_per_s"]
    Console().print(table)
    print(f"batch / DummyVecEnv: {speedup:.2f}x")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"config": args.config, "steps": args.steps, **results}, f, indent=2)


if __name__ == "__main__":
    main()
