"""Train an agent over the high-level actions from a ``configs/train/*.toml`` file.

    python -m agents.train configs/train/maskable_ppo.toml [--total-timesteps N] [--seed S]
        [--out DIR] [--resume results/train/maskable_ppo/checkpoints/model_100000_steps.zip]
    python -m agents.train configs/train/rllib_ppo.toml [--address auto]   # agents.rllib_train
    python -m agents.train configs/train/distill.toml   # [distill]: agents.distill, then PPO

MaskablePPO trains on the Rust batch (``forearm_push.sb3.SortVecEnv``) with the action masks;
PPO and DQN train on the same batch without them, so a masked action is executed as invalid
(no change, ``task.invalid_action_penalty`` seconds). ``out`` receives ``model.zip`` (and
``vecnormalize.pkl`` when normalising), ``train.json`` (the config as run), ``checkpoints/``,
``eval/`` (evaluations on held-out seeds, best model) and ``tb/`` (TensorBoard). A recipe
with a ``[distill]`` table first distils a planner into the policy (``agents.distill``);
``--resume`` then continues its MaskablePPO fine-tuning from a checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import torch
from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback
from stable_baselines3 import DQN
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from agents.algorithms import RLLIB_ALGORITHMS, algorithm_class
from agents.config import TrainConfig
from agents.networks import SlotPolicy
from forearm_push.config import config_dict, load_config
from forearm_push.sb3 import SortVecEnv

MODEL = "model.zip"
NORMALIZER = "vecnormalize.pkl"
CONFIG = "train.json"


def make_env(config: TrainConfig, n_envs: int, seed: int, training: bool = True) -> VecEnv:
    """The batch env of ``config``, wrapped as in training (see :func:`wrap`)."""
    return wrap(config, SortVecEnv(n_envs, load_config(config.env), threads=config.threads),
                seed, training)  # fmt: skip


def wrap(config: TrainConfig, venv: VecEnv, seed: int, training: bool = True) -> VecEnv:
    """``venv`` monitored, seeded, and normalised as configured (the rewards only while
    training)."""
    env: VecEnv = VecMonitor(venv)
    env.seed(seed)
    if config.normalize.observations or config.normalize.rewards:
        gamma = config.hyperparameters.get("gamma", 0.99)
        env = VecNormalize(
            env, training=training, norm_obs=config.normalize.observations,
            norm_reward=config.normalize.rewards and training, gamma=gamma,
        )  # fmt: skip
    return env


def policy_spec(config: TrainConfig) -> tuple[Any, dict[str, Any]]:
    """The policy class (or SB3 name) and its kwargs."""
    if config.policy.network == "slot_attention":
        p = config.policy
        slots = int(config_dict(load_config(config.env))["scene"]["max_objects"])
        kwargs = {"slots": slots, "embed_dim": p.embed_dim, "heads": p.heads, "layers": p.layers}
        return SlotPolicy, kwargs
    return "MlpPolicy", {"net_arch": list(config.policy.net_arch)}


class HeldOutEval(MaskableEvalCallback):
    """Evaluation on the same held-out episodes every time: the eval env is re-seeded before
    each evaluation. Without masking it evaluates PPO and DQN as well."""

    def __init__(self, eval_env: VecEnv, seed: int, **kwargs: Any) -> None:
        super().__init__(eval_env, **kwargs)
        self.seed = seed

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.eval_env.seed(self.seed)
        return super()._on_step()


def build(config: TrainConfig, resume: str | Path | None = None) -> tuple[BaseAlgorithm, VecEnv]:
    """The model and its training env: fresh, or loaded from a checkpoint (with the
    normaliser saved beside it, if any)."""
    env = make_env(config, config.n_envs, config.seed)
    cls = algorithm_class(config.algorithm)
    tb = str(Path(config.out) / "tb") if config.tensorboard else None
    if resume is not None:
        resume = Path(resume)
        if not resume.is_file():
            raise FileNotFoundError(f"checkpoint {str(resume)!r} does not exist")
        if isinstance(env, VecNormalize):
            env = VecNormalize.load(str(_saved_beside(resume, "vecnormalize")), env.venv)
        model = cls.load(resume, env=env, tensorboard_log=tb, device="cpu")
        if isinstance(model, DQN):
            model.load_replay_buffer(_saved_beside(resume, "replay_buffer"))
        # Loading re-seeds the env with the run's seed; move on to episodes not yet seen.
        env.seed(config.seed + model.num_timesteps)
        return model, env
    policy, policy_kwargs = policy_spec(config)
    model = cls(
        policy, env, seed=config.seed, tensorboard_log=tb, policy_kwargs=policy_kwargs,
        device="cpu", **hyperparameters(config),
    )  # fmt: skip
    return model, env


def hyperparameters(config: TrainConfig) -> dict[str, Any]:
    """The config's hyper-parameters as SB3 takes them (TOML arrays become tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in config.hyperparameters.items()}


def _saved_beside(checkpoint: Path, kind: str) -> Path:
    """What CheckpointCallback saves with a checkpoint (``kind`` "vecnormalize" or
    "replay_buffer"): ``model_<kind>_<k>_steps.pkl`` beside ``model_<k>_steps.zip``, or
    ``vecnormalize.pkl`` beside a final ``model.zip``."""
    steps = checkpoint.stem.removeprefix("model_")
    candidates = [checkpoint.with_name(f"model_{kind}_{steps}.pkl")]
    if kind == "vecnormalize":
        candidates.append(checkpoint.with_name(NORMALIZER))
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"no {kind} saved beside checkpoint {str(checkpoint)!r}")


def callbacks(config: TrainConfig) -> CallbackList:
    """Checkpoints and held-out evaluation, their frequencies in total env steps."""
    out = Path(config.out)
    eval_env = make_env(config, config.eval.n_envs, config.eval.seed, training=False)
    every = max(1, config.eval.freq // config.n_envs)
    common = {
        "n_eval_episodes": config.eval.episodes, "eval_freq": every,
        "best_model_save_path": str(out / "eval"), "log_path": str(out / "eval"),
        "deterministic": True, "verbose": 0,
    }  # fmt: skip
    masked = config.algorithm == "maskable_ppo"
    evaluation = HeldOutEval(eval_env, config.eval.seed, use_masking=masked, **common)
    checkpoints = CheckpointCallback(
        max(1, config.checkpoint_freq // config.n_envs), str(out / "checkpoints"),
        name_prefix="model", save_vecnormalize=True,
        save_replay_buffer=config.algorithm == "dqn",
    )  # fmt: skip
    return CallbackList([checkpoints, evaluation])


def train(
    config: TrainConfig, resume: str | Path | None = None, progress: bool = True
) -> BaseAlgorithm:
    """Train as configured and save the model, its normaliser and the config to ``out``."""
    torch.set_num_threads(config.torch_threads)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    model, env = build(config, resume)
    # Written first, so that the checkpoints of an interrupted run can be evaluated.
    (out / CONFIG).write_text(config.to_json())
    remaining = config.total_timesteps - (model.num_timesteps if resume else 0)
    model.learn(
        max(remaining, 0), callback=callbacks(config), progress_bar=progress,
        reset_num_timesteps=resume is None, tb_log_name=config.algorithm,
    )  # fmt: skip
    model.save(out / MODEL)
    if isinstance(env, VecNormalize):
        env.save(str(out / NORMALIZER))
    return model


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m agents.train", description=__doc__.split("\n")[0]
    )
    parser.add_argument("config", help="a configs/train/*.toml file")
    parser.add_argument("--total-timesteps", type=int, help="override total_timesteps")
    parser.add_argument("--out", help="override out")
    parser.add_argument("--seed", type=int, help="override seed")
    parser.add_argument("--resume", help="a checkpoint .zip (RLlib: directory) to continue from")
    parser.add_argument("--address", help="RLlib: the Ray cluster to join (auto, host:port)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    overrides = {
        key: value
        for key, value in (("total_timesteps", args.total_timesteps), ("out", args.out),
                           ("seed", args.seed))
        if value is not None
    }  # fmt: skip
    config = TrainConfig.from_toml(args.config, **overrides)
    if config.algorithm in RLLIB_ALGORITHMS:
        from agents import rllib_train

        path = rllib_train.train(config, args.resume, args.address, not args.no_progress)
        print(f"saved {path}")
        return
    if config.distill.iterations and args.resume is None:
        from agents import distill

        distill.distill(config, progress=not args.no_progress)
        print(f"saved {Path(config.out) / MODEL}")
        return
    train(config, args.resume, progress=not args.no_progress)
    print(f"saved {Path(config.out) / MODEL}")


if __name__ == "__main__":
    main()
