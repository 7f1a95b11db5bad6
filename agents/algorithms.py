"""The stable-baselines3 algorithms a training config can name."""

from __future__ import annotations

from sb3_contrib import MaskablePPO
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"maskable_ppo": MaskablePPO, "ppo": PPO, "dqn": DQN}


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """The SB3 class of an algorithm name."""
    return ALGORITHMS[name]
