"""Masked PPO with TorchRL: its collector, GAE and clipped PPO loss on forearm_push.

The mask reaches TorchRL as the ``action_mask`` entry of the observation
(``forearm_push.wrappers.ActionMaskObservation``), which ``MaskedCategorical`` reads. Then the
trained policy and random valid actions are evaluated on the same held-out scenes.

    pip install ".[torchrl]"
    python docs/examples/torchrl_ppo.py --frames 60000
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import Compose, GymWrapper, RewardScaling, RewardSum, SerialEnv, TransformedEnv
from torchrl.modules import MLP, MaskedCategorical, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

import forearm_push
from forearm_push.experiment import Settings, describe, evaluate
from forearm_push.policies import RandomPolicy
from forearm_push.wrappers import ActionMaskObservation

# 3 to 6 objects, each slot with its offset from its own goal.
ENV = {"scene": {"n_objects": [3, 6]}, "task": {"state_layout": "goal_relative"}}


def make_env() -> GymWrapper:
    env = ActionMaskObservation(gym.make(forearm_push.registration.SORT_V0, config=ENV))
    return GymWrapper(env, categorical_action_encoding=True)


class MaskedArgmax:
    """The trained logits as an SB3-style policy, for ``forearm_push.experiment``."""

    uses_masks = True

    def __init__(self, logits: torch.nn.Module) -> None:
        self.logits = logits

    def predict(self, obs: np.ndarray, action_masks: np.ndarray, **_: object) -> tuple[int, None]:
        with torch.no_grad():
            logits = self.logits(torch.as_tensor(obs))
        logits[~torch.as_tensor(action_masks)] = -torch.inf
        return int(logits.argmax()), None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=60_000, help="environment steps to train")
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--batch", type=int, default=1024, help="frames per collector batch")
    p.add_argument("--eval-scenes", type=int, default=20, help="held-out scenes per count")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.manual_seed(args.seed)

    # RewardSum adds up the unscaled rewards: minus each episode's completion time.
    env = TransformedEnv(
        SerialEnv(args.envs, make_env), Compose(RewardSum(), RewardScaling(0, 0.1))
    )
    env.set_seed(args.seed)
    n_obs = env.observation_spec["observation"].shape[-1]
    n_actions = int(env.action_spec.space.n)
    logits = MLP(in_features=n_obs, out_features=n_actions, num_cells=[128, 128])
    actor = ProbabilisticActor(
        TensorDictModule(logits, in_keys=["observation"], out_keys=["logits"]),
        in_keys={"logits": "logits", "mask": "action_mask"},
        distribution_class=MaskedCategorical,
        spec=env.action_spec,
        return_log_prob=True,
    )
    critic = ValueOperator(MLP(in_features=n_obs, out_features=1, num_cells=[128, 128]))
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    batch = min(args.batch, args.frames)
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(batch), sampler=SamplerWithoutReplacement(), batch_size=256
    )
    collector = Collector(
        env,
        actor,
        frames_per_batch=batch,
        total_frames=args.frames,
        auto_register_policy_transforms=False,  # an MLP policy: no recurrent state to track
    )
    for i, data in enumerate(collector):
        for _ in range(4):  # epochs
            with torch.no_grad():
                advantage(data)
            buffer.extend(data.reshape(-1))
            for _ in range(max(1, batch // 256)):
                losses = loss(buffer.sample())
                total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                optim.step()
        collector.update_policy_weights_()
        ended = data["next", "episode_reward"][data["next", "done"]]
        if ended.numel():
            print(
                f"batch {i}: {-ended.mean():.1f} s mean completion time ({ended.numel()} episodes)"
            )
    collector.shutdown()

    settings = Settings(config=ENV, n_min=3, n_max=6, scenes=args.eval_scenes, seed=2_000_000)
    for name, policy in (("torchrl_ppo", MaskedArgmax(logits)), ("random", RandomPolicy(ENV))):
        print(describe(name, evaluate(policy, name, settings)))


if __name__ == "__main__":
    main()
