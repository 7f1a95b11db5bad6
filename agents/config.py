"""Training configs (``configs/train/*.toml``): read, checked key by key before anything
trains, so a typo or a wrong type fails at once naming the key."""

from __future__ import annotations

import json
import os
import tomllib
import types
import typing
from dataclasses import asdict, dataclass, field
from typing import Any

from agents.algorithms import RLLIB_ALGORITHMS, hyperparameters_of
from forearm_push import ConfigError
from forearm_push.config import load_config

ALGORITHMS = ("maskable_ppo", "ppo", "dqn", *RLLIB_ALGORITHMS)
NETWORKS = ("mlp", "slot_attention")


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
        sections = {"policy": Policy, "normalize": Normalize, "eval": Eval, "rllib": Rllib}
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
        positive = {
            "n_envs": self.n_envs, "total_timesteps": self.total_timesteps,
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
