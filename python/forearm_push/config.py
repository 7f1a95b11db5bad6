"""Loading a validated configuration from the default, a TOML file, a dict and overrides."""

from __future__ import annotations

import functools
import os
import tomllib
from collections.abc import Mapping
from typing import Any

from forearm_push._core import Config, ConfigError

ConfigLike = Config | str | os.PathLike[str] | Mapping[str, Any] | None


class UnexpectedKeywordError(ConfigError, TypeError):
    """A keyword override that names no config section or key.

    A ``TypeError``, as Python raises for any unexpected keyword argument, so that callers
    which try an optional keyword and drop it on that error work (TorchRL's ``GymEnv`` passes
    ``frameskip`` to ``gym.make``); and a :class:`ConfigError`, as every other config mistake.
    """

    __module__ = "forearm_push"


def load_config(
    config: ConfigLike = None, *, defaults: Mapping[str, Any] | None = None, **overrides: Any
) -> Config:
    """Build a :class:`Config`.

    ``config`` is ``None`` (the paper's setup, embedded), a path to a TOML file holding the
    keys that differ, a mapping of sections (``{"scene": {"n_objects": [3, 5]}}``) or of
    ``"section.key"`` entries, or a ``Config``. ``overrides`` apply last; a bare key
    (``velocity_scaling=0.3``) names the one section that has it. ``defaults`` (``"section.key"``
    entries; an env id's, as Sort-v1's) apply beneath both: each only where neither
    ``config`` nor ``overrides`` sets its key, and never under a ``Config``, which sets
    every key. Unknown keys, NaN and out-of-range values raise
    :class:`forearm_push.ConfigError` naming the key; an override that names no key raises
    :class:`UnexpectedKeywordError`, which is also a ``TypeError``; a missing file raises
    ``FileNotFoundError``.
    """
    for key in overrides:
        if key not in _config_keys():
            raise UnexpectedKeywordError(
                f"got an unexpected keyword argument {key!r}: unknown config key `{key}` "
                "(configs/paper.toml lists them)"
            )
    path: str | None = None
    entries: list[tuple[str, Any]] = []
    if isinstance(config, Config):
        entries.extend(tomllib.loads(config.to_toml()).items())
    elif isinstance(config, str | os.PathLike):
        path = os.fspath(config)
    elif isinstance(config, Mapping):
        entries.extend(config.items())
    elif config is not None:
        raise TypeError(
            f"config must be a path, a mapping or a Config, not {type(config).__name__}"
        )
    entries.extend(overrides.items())
    if defaults:
        given = _keys_given(config, entries)
        entries[:0] = [(k, v) for k, v in defaults.items() if k not in given]
    return Config(path, entries)


def _keys_given(config: ConfigLike, entries: list[tuple[str, Any]]) -> set[str]:
    """The ``section.key`` names that ``config`` and ``entries`` (its own and the
    overrides) set: every key for a ``Config``."""
    paper = _paper()
    if isinstance(config, Config):
        return {f"{section}.{key}" for section, table in paper.items() for key in table}
    pairs = list(entries)
    if isinstance(config, str | os.PathLike):
        try:
            with open(config, "rb") as f:
                pairs.extend(tomllib.load(f).items())
        except (OSError, ValueError):
            pass  # The core reports the missing or malformed file.
    given = set()
    for name, value in pairs:
        if isinstance(value, Mapping):  # a whole section
            given.update(f"{name}.{key}" for key in value)
        elif "." in name:
            given.add(name)
        else:  # a bare key: the sections that have it
            given.update(f"{section}.{name}" for section, table in paper.items() if name in table)
    return given


@functools.cache
def _paper() -> dict[str, Any]:
    """The paper's config, every section and key (read, never changed)."""
    return tomllib.loads(Config.paper_toml())


@functools.cache
def _config_keys() -> frozenset[str]:
    """Every name an override may use: a section, ``section.key``, or a bare key."""
    paper = _paper()
    return frozenset(paper) | {
        name
        for section, table in paper.items()
        for key in table
        for name in (key, f"{section}.{key}")
    }


def config_dict(config: Config) -> dict[str, Any]:
    """Every key of ``config`` as nested dicts."""
    return tomllib.loads(config.to_toml())
