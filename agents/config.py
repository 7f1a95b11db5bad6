"""Training configs (``configs/train/*.toml``): read, checked key by key before anything
trains, so a typo or a wrong type fails at once naming the key."""

from __future__ import annotations

import json
import math
import os
import tomllib
import types
import typing
from dataclasses import asdict, dataclass, field
from typing import Any

from agents.algorithms import RLLIB_ALGORITHMS, hyperparameters_of
from forearm_push import ConfigError
from forearm_push.config import load_config
from forearm_push.policies import MAX_SIMULATIONS

ALGORITHMS = ("maskable_ppo", "ppo", "dqn", *RLLIB_ALGORITHMS)
NETWORKS = ("mlp", "slot_attention")
TEACHERS = ("lookahead", "mcts")
# DAgger iteration k collects from seeds seed + SEED_STRIDE (k + 1) + env index: at most
# MAX_ITERATIONS of them stay below the periodic evaluation's and agents.evaluate's seeds.
MAX_ITERATIONS = 50
SEED_STRIDE = 10_000


class TrainConfigError(ValueError):
    """A training config key is unknown, missing or has a bad value."""


@dataclass
class Policy:
    """``[policy]``: the network."""

    network: str = "mlp"
    net_arch: list[int] = field(default_factory=lambda: [128, 128])
    embed_dim: int = 64
    heads: int = 4
    layers: int = 2


@dataclass
class Normalize:
    """``[normalize]``: VecNormalize of observations and of rewards (by the running std of
    the discounted return)."""

    observations: bool = False
    rewards: bool = True


@dataclass
class Eval:
    """``[eval]``: periodic evaluation on held-out seeds, the same episodes every time."""

    freq: int = 20_000
    episodes: int = 40
    n_envs: int = 4
    seed: int = 1_000_000


@dataclass
class Rllib:
    """``[rllib]``: the Ray side of an RLlib run (``n_envs`` is then the envs of each env
    runner, ``threads`` their batch's threads)."""

    env_runners: int = 2
    cpus_per_env_runner: int = 1
    # RLlib has no reward normaliser: rewards (minus seconds) are multiplied by this.
    reward_scale: float = 0.1
    # A running cluster's address ("auto" or "host:port"); empty: start Ray on this machine.
    address: str = ""


@dataclass
class Distill:
    """``[distill]``: DAgger distillation of a planner into the policy before the MaskablePPO
    fine-tuning (``agents.distill``); ``iterations = 0`` trains by RL alone."""

    iterations: int = 0
    teacher: str = "lookahead"
    # The teacher's budget: the lookahead's depth and beam, MCTS's simulations.
    depth: int = 2
    beam: int = 3
    simulations: int = 100
    # Labelled states collected per iteration, over all envs.
    states: int = 4000
    # The share of envs that execute the teacher's action at iteration k is beta_decay ** k
    # (all of them at k = 0), the others the student's.
    beta_decay: float = 0.5
    # Passes over the aggregated data after each iteration, in minibatches of batch_size.
    epochs: int = 4
    batch_size: int = 256
    learning_rate: float = 1e-3
    # Weight of the value regression (on the normalised discounted returns) in the loss.
    vf_coef: float = 0.5
    # Soft targets (the lookahead only): above 0, the student fits softmax(-cost /
    # temperature) over the valid actions, the teacher's estimated completion time through
    # each (s), instead of the one action it chose. 0 fits the choice.
    temperature: float = 0.0
    # Weight of the push-ranking loss (the lookahead only): above 0, in every state with a
    # valid push, the student's distribution over the valid pushes alone also fits the push
    # the teacher's costs rank first, whichever action the teacher chose there.
    push_weight: float = 0.0


@dataclass
class TrainConfig:
    """A whole training run."""

    algorithm: str = "maskable_ppo"
    seed: int = 0
    n_envs: int = 8
    threads: int = 0
    torch_threads: int = 1
    total_timesteps: int = 100_000
    checkpoint_freq: int = 50_000
    out: str = "results/train/run"
    tensorboard: bool = True
    env: dict[str, Any] = field(default_factory=dict)
    policy: Policy = field(default_factory=Policy)
    normalize: Normalize = field(default_factory=Normalize)
    eval: Eval = field(default_factory=Eval)
    rllib: Rllib = field(default_factory=Rllib)
    distill: Distill = field(default_factory=Distill)
    hyperparameters: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str], **overrides: Any) -> TrainConfig:
        """Read ``path``; ``overrides`` replace top-level keys (e.g. ``total_timesteps``)."""
        if not os.path.isfile(path):
            raise FileNotFoundError(f"training config {os.fspath(path)!r} does not exist")
        with open(path, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as e:
                raise TrainConfigError(f"{os.fspath(path)}: {e}") from e
        data.update(overrides)
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Build and validate; raises :class:`TrainConfigError` naming the first bad key."""
        sections = {
            "policy": Policy, "normalize": Normalize, "eval": Eval, "rllib": Rllib,
            "distill": Distill,
        }  # fmt: skip
        values = _fields(cls, {k: v for k, v in data.items() if k not in sections}, "")
        for name, section in sections.items():
            raw = data.get(name, {})
            if not isinstance(raw, dict):
                raise TrainConfigError(f"{name}: must be a table, got {raw!r}")
            values[name] = section(**_fields(section, raw, f"{name}."))
        config = cls(**values)
        config.validate()
        return config

    def to_json(self) -> str:
        """The config as JSON, which :meth:`from_dict` reads back."""
        return json.dumps(asdict(self), indent=2)

    def validate(self) -> None:
        """Check values and their combinations, and the env overrides and hyper-parameters
        against what they feed."""
        if self.algorithm not in ALGORITHMS:
            raise TrainConfigError(f"algorithm: {self.algorithm!r} is not one of {ALGORITHMS}")
        # A distilled policy may ship without fine-tuning.
        if self.total_timesteps < (0 if self.distill.iterations else 1):
            raise TrainConfigError(
                f"total_timesteps: must be at least 1 (0 with [distill]), "
                f"got {self.total_timesteps}"
            )
        positive = {
            "n_envs": self.n_envs,
            "torch_threads": self.torch_threads, "checkpoint_freq": self.checkpoint_freq,
            "eval.freq": self.eval.freq, "eval.episodes": self.eval.episodes,
            "eval.n_envs": self.eval.n_envs, "policy.embed_dim": self.policy.embed_dim,
            "policy.heads": self.policy.heads, "policy.layers": self.policy.layers,
            "rllib.env_runners": self.rllib.env_runners,
            "rllib.cpus_per_env_runner": self.rllib.cpus_per_env_runner,
        }  # fmt: skip
        for key, value in positive.items():
            if value < 1:
                raise TrainConfigError(f"{key}: must be at least 1, got {value}")
        for key, value in (("seed", self.seed), ("eval.seed", self.eval.seed)):
            if value < 0:
                raise TrainConfigError(f"{key}: must be >= 0, got {value}")
        if self.threads < 0:
            raise TrainConfigError(f"threads: must be >= 0 (0 = one per core), got {self.threads}")
        if self.policy.network not in NETWORKS:
            raise TrainConfigError(
                f"policy.network: {self.policy.network!r} is not one of {NETWORKS}"
            )
        if self.algorithm in RLLIB_ALGORITHMS:
            self._check_rllib()
        self._check_distill()
        if self.policy.network == "slot_attention":
            if self.algorithm not in ("maskable_ppo", *RLLIB_ALGORITHMS):
                raise TrainConfigError(
                    f"policy.network: 'slot_attention' needs algorithm 'maskable_ppo' or "
                    f"{RLLIB_ALGORITHMS}, not {self.algorithm!r}"
                )
            if self.normalize.observations:
                raise TrainConfigError(
                    "normalize.observations: the slot-attention policy reads the raw colour "
                    "flags and goals; set it to false"
                )
            if self.policy.embed_dim % self.policy.heads:
                raise TrainConfigError(
                    f"policy.heads: {self.policy.heads} does not divide embed_dim "
                    f"{self.policy.embed_dim}"
                )
        if not self.policy.net_arch or any(
            isinstance(w, bool) or not isinstance(w, int) or w < 1 for w in self.policy.net_arch
        ):
            raise TrainConfigError(
                f"policy.net_arch: need a list of positive widths, got {self.policy.net_arch}"
            )
        try:
            load_config(self.env)
        except ConfigError as e:
            raise TrainConfigError(f"env: {e}") from e
        self._check_hyperparameters()

    def _check_rllib(self) -> None:
        if not self.rllib.reward_scale > 0:
            raise TrainConfigError(
                f"rllib.reward_scale: must be > 0, got {self.rllib.reward_scale}"
            )
        if self.normalize.observations or self.normalize.rewards:
            raise TrainConfigError(
                "normalize: RLlib runs normalise nothing (rllib.reward_scale scales the "
                "rewards); set normalize.observations and normalize.rewards to false"
            )

    def _check_distill(self) -> None:
        d = self.distill
        if not 0 <= d.iterations <= MAX_ITERATIONS:
            raise TrainConfigError(
                f"distill.iterations: must be in [0, {MAX_ITERATIONS}], got {d.iterations}"
            )
        if d.iterations and self.algorithm != "maskable_ppo":
            raise TrainConfigError(
                f"distill: a distilled policy is fine-tuned by 'maskable_ppo', "
                f"not {self.algorithm!r}"
            )
        if d.iterations and self.normalize.observations:
            raise TrainConfigError(
                "normalize.observations: the teacher labels the raw observations the student "
                "learns from; set it to false with [distill]"
            )
        if d.teacher not in TEACHERS:
            raise TrainConfigError(f"distill.teacher: {d.teacher!r} is not one of {TEACHERS}")
        positive = {
            "distill.depth": d.depth, "distill.beam": d.beam,
            "distill.simulations": d.simulations, "distill.states": d.states,
            "distill.epochs": d.epochs, "distill.batch_size": d.batch_size,
        }  # fmt: skip
        for key, value in positive.items():
            if value < 1:
                raise TrainConfigError(f"{key}: must be at least 1, got {value}")
        if d.simulations > MAX_SIMULATIONS:
            raise TrainConfigError(
                f"distill.simulations: must be at most {MAX_SIMULATIONS}, got {d.simulations}"
            )
        if not 0 <= d.beta_decay <= 1:
            raise TrainConfigError(f"distill.beta_decay: must be in [0, 1], got {d.beta_decay}")
        if not (math.isfinite(d.learning_rate) and d.learning_rate > 0):
            raise TrainConfigError(
                f"distill.learning_rate: must be a finite number > 0, got {d.learning_rate}"
            )
        for key, value in (
            ("vf_coef", d.vf_coef), ("temperature", d.temperature), ("push_weight", d.push_weight)
        ):  # fmt: skip
            if not (math.isfinite(value) and value >= 0):
                raise TrainConfigError(f"distill.{key}: must be a finite number >= 0, got {value}")
        for key, value in (("temperature", d.temperature), ("push_weight", d.push_weight)):
            if value and d.teacher != "lookahead":
                raise TrainConfigError(
                    f"distill.{key}: needs the teacher 'lookahead' (the one with action "
                    f"costs), not {d.teacher!r}"
                )

    def _check_hyperparameters(self) -> None:
        params, reserved = hyperparameters_of(self.algorithm)
        for key, value in self.hyperparameters.items():
            if key not in params or key in reserved:
                allowed = sorted(set(params) - reserved)
                raise TrainConfigError(
                    f"hyperparameters.{key}: not a {self.algorithm} hyper-parameter "
                    f"(one of {allowed})"
                )
            accepted = _kinds(params[key].annotation)
            if _kind(value) not in accepted and not (
                _kind(value) == "integer" and "float" in accepted
            ):
                wanted = " or ".join(sorted(accepted)) or "nothing a TOML file can hold"
                raise TrainConfigError(f"hyperparameters.{key}: expected {wanted}, got {value!r}")


TOML_KINDS = {bool: "boolean", int: "integer", float: "float", str: "string",
              list: "array", tuple: "array", dict: "table"}  # fmt: skip


def _kind(value: Any) -> str | None:
    """The TOML kind of a value."""
    return TOML_KINDS.get(type(value))


def _kinds(annotation: Any) -> set[str]:
    """The TOML kinds a parameter annotation admits (schedules, classes and None cannot come
    from a file)."""
    members = typing.get_args(annotation) if typing.get_origin(annotation) in (
        typing.Union, types.UnionType) else (annotation,)  # fmt: skip
    return {
        TOML_KINDS[typing.get_origin(m) or m]
        for m in members
        if (typing.get_origin(m) or m) in TOML_KINDS
    }


def _fields(cls: type, data: dict[str, Any], prefix: str) -> dict[str, Any]:
    """The entries of ``data`` that are fields of ``cls``, type-checked against its
    defaults."""
    defaults = cls()
    known = set(cls.__dataclass_fields__)
    out = {}
    for key, value in data.items():
        if key not in known:
            raise TrainConfigError(f"{prefix}{key}: unknown key (one of {sorted(known)})")
        expected = getattr(defaults, key)
        if isinstance(expected, bool) != isinstance(value, bool) or not isinstance(
            value, type(expected) if not isinstance(expected, float) else int | float
        ):
            raise TrainConfigError(
                f"{prefix}{key}: expected {type(expected).__name__}, got {value!r}"
            )
        out[key] = value
    return out
