"""RLlib PPO on Ray from a ``configs/train/*.toml`` file whose algorithm is ``rllib_ppo``;
``python -m agents.train`` dispatches here (needs ``pip install ".[agents,rllib]"``).

    python -m agents.train configs/train/rllib_ppo.toml [--address auto | host:6379]

Every env runner steps one Rust batch of ``n_envs`` envs with the masks in its observation
(``forearm_push.rllib``); the learner runs in this process. ``out`` receives ``train.json``
(the config as run), ``checkpoint/`` (the final ``Algorithm`` checkpoint), ``checkpoints/``,
``eval/`` (the held-out evaluations, ``evaluations.json``, and the best checkpoint) and
``tb/`` (TensorBoard). ``python -m agents.evaluate`` reads the run directory.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.utils.metrics import NUM_ENV_STEPS_SAMPLED_LIFETIME
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from agents.config import TrainConfig
from forearm_push import experiment
from forearm_push.config import config_dict, load_config
from forearm_push.rllib import ENV, MODULES, ModulePolicy, load_module, rllib_env_config

CONFIG = "train.json"
CHECKPOINT = "checkpoint"


# Training arguments that the recipe does not set: the network is [policy], the rest are
# deprecated, old-stack or code rather than values.
class ActionStats(RLlibCallback):
    """Per finished episode: its invalid actions (also summed over the run), success and
    completion time, from the env's infos."""

    def on_episode_end(self, *, episode: Any, metrics_logger: Any, **kwargs: Any) -> None:
        infos = episode.get_infos()
        invalid = sum(not info.get("action_valid", True) for info in infos)
        metrics_logger.log_value("invalid_actions_per_episode", invalid, reduce="mean")
        metrics_logger.log_value("invalid_actions", invalid, reduce="lifetime_sum")
        metrics_logger.log_value("success_rate", float(infos[-1]["is_success"]), reduce="mean")
        metrics_logger.log_value("completion_time", infos[-1]["elapsed"], reduce="mean")


def ppo_config(config: TrainConfig, env_runners: int | None = None) -> PPOConfig:
    """RLlib's PPO as ``config`` says (``env_runners`` overrides ``rllib.env_runners``)."""
    policy = config.policy
    model_config: dict[str, Any] = (
        {"net_arch": list(policy.net_arch)} if policy.network == "mlp"
        else {"embed_dim": policy.embed_dim, "heads": policy.heads, "layers": policy.layers}
    )  # fmt: skip
    env_config = {"env": config.env, "threads": config.threads,
                  "reward_scale": config.rllib.reward_scale}  # fmt: skip
    return (
        PPOConfig()
        .environment(ENV, env_config=env_config)
        .env_runners(
            num_env_runners=config.rllib.env_runners if env_runners is None else env_runners,
            num_envs_per_env_runner=config.n_envs,
            num_cpus_per_env_runner=config.rllib.cpus_per_env_runner,
            **rllib_env_config(),
        )
        .learners(num_learners=0)
        .training(**config.hyperparameters)
        .rl_module(
            rl_module_spec=RLModuleSpec(
                module_class=MODULES[policy.network], model_config=model_config
            )
        )
        .callbacks(ActionStats)
        .debugging(seed=config.seed)
    )


def connect(address: str | None) -> bool:
    """Join the cluster at ``address`` (or start a new Ray here, even if one runs already);
    False if this process was connected already."""
    if ray.is_initialized():
        return False
    ray.init(address=address or "local", include_dashboard=False)
    return True


def held_out(policy: ModulePolicy, config: TrainConfig) -> dict[str, float]:
    """``eval.episodes`` greedy episodes on held-out scenes (from ``eval.seed``, spread over
    the trained object counts), the same ones every time: mean completion time, success
    rate and invalid actions per episode."""
    n_min, n_max = config_dict(load_config(config.env))["scene"]["n_objects"]
    counts = n_max - n_min + 1
    settings = experiment.Settings(seed=config.eval.seed, config=config.env)
    episodes = [
        experiment.run_episode(policy, "agent", n_min + k % counts, k // counts, settings)
        for k in range(config.eval.episodes)
    ]
    return {
        "completion_time": float(np.mean([e.time for e in episodes])),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "invalid_per_episode": float(np.mean([e.invalid for e in episodes])),
    }


def scalars(tree: dict[str, Any], prefix: str = "") -> dict[str, float]:
    """The numbers of a nested result dict, keyed by their path."""
    out: dict[str, float] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(scalars(value, f"{prefix}{key}/"))
        elif isinstance(value, int | float | np.number) and not isinstance(value, bool):
            out[f"{prefix}{key}"] = float(value)
    return out


def train(
    config: TrainConfig,
    resume: str | Path | None = None,
    address: str | None = None,
    progress: bool = True,
) -> Path:
    """Train as configured, on the cluster at ``address`` (or ``rllib.address``, or a Ray
    started here, or the one this process is connected to), checkpointing and evaluating
    on the way; returns the final checkpoint, ``out/checkpoint``."""
    torch.set_num_threads(config.torch_threads)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / CONFIG).write_text(config.to_json())
    started = connect(address or config.rllib.address)
    try:
        algo = ppo_config(config).build_algo()
        if resume is not None:
            if not Path(resume).is_dir():
                raise FileNotFoundError(f"checkpoint {str(resume)!r} does not exist")
            algo.restore_from_path(Path(resume).resolve())
        writer = SummaryWriter(str(out / "tb")) if config.tensorboard else None
        evaluations: list[dict[str, float]] = []
        steps = 0
        next_checkpoint, next_eval = config.checkpoint_freq, config.eval.freq
        bar = tqdm(total=config.total_timesteps, desc="env steps", disable=not progress)
        while steps < config.total_timesteps:
            result = algo.train()
            bar.update(int(result[NUM_ENV_STEPS_SAMPLED_LIFETIME]) - steps)
            steps = int(result[NUM_ENV_STEPS_SAMPLED_LIFETIME])
            if writer is not None:
                for key, value in scalars(result).items():
                    writer.add_scalar(key, value, steps)
            if steps >= next_checkpoint:
                algo.save_to_path((out / "checkpoints" / f"step_{steps}").resolve())
                next_checkpoint = (steps // config.checkpoint_freq + 1) * config.checkpoint_freq
            if steps >= next_eval:
                record = {"steps": steps, **held_out(ModulePolicy(algo.get_module()), config)}
                best = min((e["completion_time"] for e in evaluations), default=np.inf)
                evaluations.append(record)
                (out / "eval").mkdir(exist_ok=True)
                (out / "eval" / "evaluations.json").write_text(json.dumps(evaluations, indent=2))
                if record["completion_time"] < best:
                    algo.save_to_path((out / "eval" / "best").resolve())
                if writer is not None:
                    for key, value in record.items():
                        writer.add_scalar(f"held_out/{key}", value, steps)
                next_eval = (steps // config.eval.freq + 1) * config.eval.freq
        bar.close()
        algo.save_to_path((out / CHECKPOINT).resolve())
        if writer is not None:
            writer.close()
        algo.stop()
        return out / CHECKPOINT
    finally:
        if started:
            ray.shutdown()


def measure(config: TrainConfig, env_runners: int, steps: int) -> dict[str, float]:
    """Train ``steps`` env steps with ``env_runners`` runners sharing the config's envs
    (``rllib.env_runners * n_envs``); env steps/s over the ``train()`` calls (not the
    start-up)."""
    envs = config.rllib.env_runners * config.n_envs
    if envs % env_runners:
        raise ValueError(f"{envs} envs do not split over {env_runners} env runners")
    config = replace(config, n_envs=envs // env_runners)
    torch.set_num_threads(config.torch_threads)
    started = connect(config.rllib.address)
    try:
        algo = ppo_config(config, env_runners).build_algo()
        sampled, seconds = 0, 0.0
        while sampled < steps:
            start = time.perf_counter()
            sampled = int(algo.train()[NUM_ENV_STEPS_SAMPLED_LIFETIME])
            seconds += time.perf_counter() - start
        algo.stop()
    finally:
        if started:
            ray.shutdown()
    return {"steps_per_s": sampled / seconds, "seconds": seconds, "steps": sampled}


def sb3_recipe(config: TrainConfig) -> TrainConfig:
    """The same recipe for SB3's MaskablePPO on the batch: all the runners' envs in one
    batch, the same network and PPO settings."""
    h = config.hyperparameters
    envs = config.rllib.env_runners * config.n_envs
    names = {"lr": "learning_rate", "minibatch_size": "batch_size", "num_epochs": "n_epochs",
             "gamma": "gamma", "lambda_": "gae_lambda", "entropy_coeff": "ent_coef",
             "clip_param": "clip_range", "grad_clip": "max_grad_norm"}  # fmt: skip
    hyperparameters = {sb3: h[key] for key, sb3 in names.items() if key in h}
    hyperparameters["n_steps"] = h.get("train_batch_size_per_learner", 4000) // envs
    data = json.loads(config.to_json())
    data.update(algorithm="maskable_ppo", n_envs=envs, threads=0, rllib={},
                hyperparameters=hyperparameters)  # fmt: skip
    return TrainConfig.from_dict(data)


class RLlibAgent(ModulePolicy):
    """An RLlib run directory (``train.json``, ``checkpoint/``) as a policy for
    ``agents.evaluate``."""

    def __init__(self, run: str | Path) -> None:
        run = Path(run)
        for name in (CONFIG, CHECKPOINT):
            if not (run / name).exists():
                raise FileNotFoundError(f"{str(run / name)!r} does not exist: not a trained run")
        self.name = run.name
        self.config = TrainConfig.from_dict(json.loads((run / CONFIG).read_text()))
        super().__init__(load_module(run / CHECKPOINT))
