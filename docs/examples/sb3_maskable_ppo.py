"""MaskablePPO (sb3-contrib) on the Rust batch env, then evaluated on held-out scenes.

``forearm_push.sb3.SortVecEnv`` answers ``env_method("action_masks")`` from the batch, so
MaskablePPO trains on it unchanged. The trained policy and random valid actions then run on
the same held-out scenes.

    pip install ".[sb3]"
    python docs/examples/sb3_maskable_ppo.py --timesteps 100000
"""

from __future__ import annotations

import argparse

import numpy as np
from sb3_contrib import MaskablePPO
from stable_baselines3.common.vec_env import VecMonitor

from forearm_push.experiment import Settings, describe, evaluate
from forearm_push.policies import RandomPolicy
from forearm_push.sb3 import SortVecEnv

# 3 to 6 objects, each slot with its offset from its own goal.
ENV = {"scene": {"n_objects": [3, 6]}, "task": {"state_layout": "goal_relative"}}


class Deterministic:
    """The trained model's most likely valid action, for ``forearm_push.experiment``."""

    uses_masks = True

    def __init__(self, model: MaskablePPO) -> None:
        self.model = model

    def predict(self, obs: np.ndarray, action_masks: np.ndarray, **_: object) -> tuple:
        return self.model.predict(obs, action_masks=action_masks, deterministic=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--timesteps", type=int, default=100_000, help="environment steps to train")
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--eval-scenes", type=int, default=20, help="held-out scenes per count")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    venv = VecMonitor(SortVecEnv(args.envs, ENV))
    n_steps = max(8, min(128, args.timesteps // args.envs))
    model = MaskablePPO("MlpPolicy", venv, n_steps=n_steps, batch_size=256, seed=args.seed)
    model.learn(args.timesteps)

    settings = Settings(config=ENV, n_min=3, n_max=6, scenes=args.eval_scenes, seed=2_000_000)
    for name, policy in (("sb3_maskable_ppo", Deterministic(model)), ("random", RandomPolicy(ENV))):
        print(describe(name, evaluate(policy, name, settings)))


if __name__ == "__main__":
    main()
