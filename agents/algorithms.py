"""The algorithms a training config can name, and the hyper-parameters each one takes.

SB3's are trained by ``agents.train``, RLlib's by ``agents.rllib_train`` on Ray
(``pip install ".[rllib]"``); ray is imported only when an RLlib algorithm is asked about.
"""

from __future__ import annotations

import inspect

from sb3_contrib import MaskablePPO
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.base_class import BaseAlgorithm

SB3_ALGORITHMS: dict[str, type[BaseAlgorithm]] = {
    "maskable_ppo": MaskablePPO, "ppo": PPO, "dqn": DQN,
}  # fmt: skip
RLLIB_ALGORITHMS = ("rllib_ppo",)

# Arguments the trainers set themselves (the env, the policy, logging), or that RLlib's new
# API stack rejects or derives from the recipe: never taken from a file.
SB3_RESERVED = frozenset({
    "self", "policy", "env", "seed", "tensorboard_log", "policy_kwargs", "verbose", "device",
    "_init_setup_model",
})  # fmt: skip
RLLIB_RESERVED = frozenset({
    "self", "kwargs", "model", "optimizer", "learner_class", "learner_connector",
    "learner_config_dict", "add_default_connectors_to_learner_pipeline", "train_batch_size",
    "num_sgd_iter", "vf_share_layers", "num_aggregator_actors_per_learner",
    "max_requests_in_flight_per_aggregator_actor", "max_requests_in_flight_per_sampler_worker",
})  # fmt: skip


def algorithm_class(name: str) -> type[BaseAlgorithm]:
    """The SB3 class of an algorithm name."""
    return SB3_ALGORITHMS[name]


def hyperparameters_of(name: str) -> tuple[dict[str, inspect.Parameter], frozenset[str]]:
    """The parameters algorithm ``name`` accepts, and those a config may not set."""
    if name in RLLIB_ALGORITHMS:
        from ray.rllib.algorithms.algorithm_config import AlgorithmConfig
        from ray.rllib.algorithms.ppo import PPOConfig

        # PPOConfig.training passes what it does not take on to AlgorithmConfig.training.
        params = dict(inspect.signature(AlgorithmConfig.training).parameters)
        params.update(inspect.signature(PPOConfig.training).parameters)
        return params, RLLIB_RESERVED
    return dict(inspect.signature(algorithm_class(name).__init__).parameters), SB3_RESERVED
