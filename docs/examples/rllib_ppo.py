"""RLlib PPO with action masks on the Rust batch (pip install "forearm_push[rllib]").

    python docs/examples/rllib_ppo.py [--iterations 20] [--address auto]

Two env runners each step one batch of 8 envs, the masks in their observations; the masked
slot-attention module never samples an invalid action. Then the greedy policy of the trained
module runs a few episodes beside pick&place on the same scenes.
"""

from __future__ import annotations

import argparse

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from forearm_push import experiment
from forearm_push.rllib import ENV, MaskedSlotAttention, ModulePolicy, rllib_env_config

TASK = {"n_objects": [3, 4], "state_layout": "goal_relative"}

parser = argparse.ArgumentParser()
parser.add_argument("--iterations", type=int, default=20)
parser.add_argument("--address", help="a running Ray cluster; default: start Ray here")
args = parser.parse_args()
if args.address:
    ray.init(address=args.address)
else:
    ray.init(
        address="local", num_cpus=2, object_store_memory=200 * 1024**2, include_dashboard=False
    )

config = (
    PPOConfig()
    .environment(ENV, env_config={"env": TASK, "threads": 1, "reward_scale": 0.1})
    .env_runners(num_env_runners=2, num_envs_per_env_runner=8, **rllib_env_config())
    .training(
        train_batch_size_per_learner=1024,
        minibatch_size=256,
        num_epochs=5,
        lr=3e-4,
        entropy_coeff=0.01,
        vf_clip_param=1000.0,
        grad_clip=0.5,
    )
    .rl_module(rl_module_spec=RLModuleSpec(module_class=MaskedSlotAttention))
    .debugging(seed=0)
)
algo = config.build_algo()
for i in range(args.iterations):
    stats = algo.train()["env_runners"]
    print(f"iteration {i + 1}: mean episode return {stats['episode_return_mean']:.2f}")

# The trained module as an SB3-style policy, on the experiment's scenes.
policy = ModulePolicy(algo.get_module())
baseline = experiment.make_policy("pick_place", TASK)
settings = experiment.Settings(seed=2_000_000, config=TASK)
for name, agent in (("pick_place", baseline), ("rllib_ppo", policy)):
    episodes = [
        experiment.run_episode(agent, name, n, k, settings) for n in (3, 4) for k in range(3)
    ]
    mean = sum(e.time for e in episodes) / len(episodes)
    invalid = sum(e.invalid for e in episodes)
    print(f"{name}: {mean:.1f} s per task over {len(episodes)} scenes, {invalid} invalid actions")
algo.stop()
ray.shutdown()
