"""CleanRL-style masked PPO in one file: torch and the Gymnasium vector API, no RL library.

The Rust batch env comes from ``gym.make_vec``; its masks from ``envs.unwrapped.action_masks()``,
through Gymnasium's vector wrappers. It autoresets on the NEXT_STEP (Gymnasium's default): the
step after an episode ends only starts the next one, so that step is left out of the loss.
The trained policy and random valid actions then run on the same held-out scenes.

    python docs/examples/cleanrl_ppo.py --total-timesteps 60000
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

import forearm_push
from forearm_push.experiment import Settings, describe, evaluate
from forearm_push.policies import RandomPolicy

# 3 to 6 objects, each slot with its offset from its own goal.
ENV = {"scene": {"n_objects": [3, 6]}, "task": {"state_layout": "goal_relative"}}


def mlp(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, 128), nn.Tanh(), nn.Linear(128, 128), nn.Tanh(),
                         nn.Linear(128, n_out))  # fmt: skip


class Agent(nn.Module):
    uses_masks = True  # forearm_push.experiment passes action_masks= to predict

    def __init__(self, n_obs: int, n_actions: int) -> None:
        super().__init__()
        self.actor, self.critic = mlp(n_obs, n_actions), mlp(n_obs, 1)

    def dist(self, obs: torch.Tensor, mask: torch.Tensor) -> Categorical:
        logits = self.actor(obs).masked_fill(~mask, torch.finfo(torch.float32).min)
        return Categorical(logits=logits)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def predict(self, obs: np.ndarray, action_masks: np.ndarray, **_: object) -> tuple[int, None]:
        with torch.no_grad():
            d = self.dist(torch.as_tensor(obs), torch.as_tensor(action_masks))
        return int(d.probs.argmax()), None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--total-timesteps", type=int, default=60_000)
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--num-steps", type=int, default=128, help="steps per env per rollout")
    p.add_argument("--eval-scenes", type=int, default=20, help="held-out scenes per count")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    gamma, lam, clip, epochs, minibatch = 0.99, 0.95, 0.2, 4, 256
    torch.manual_seed(a.seed)

    envs = gym.make_vec(forearm_push.registration.SORT_V0, num_envs=a.num_envs,
                        vectorization_mode="vector_entry_point", config=ENV)  # fmt: skip
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    n_obs, n_actions = envs.single_observation_space.shape[0], int(envs.single_action_space.n)
    agent = Agent(n_obs, n_actions)
    optim = torch.optim.Adam(agent.parameters(), lr=3e-4, eps=1e-5)

    T, N = a.num_steps, a.num_envs
    obs = torch.zeros((T, N, n_obs))
    masks = torch.zeros((T, N, n_actions), dtype=torch.bool)
    actions, logps, rewards, dones, values, real = (torch.zeros((T, N)) for _ in range(6))
    next_obs, _ = envs.reset(seed=a.seed)
    next_done = np.zeros(N, dtype=bool)
    for update in range(max(1, a.total_timesteps // (T * N))):
        completion = []
        for t in range(T):
            obs[t] = torch.as_tensor(next_obs)
            masks[t] = torch.as_tensor(envs.unwrapped.action_masks())
            real[t] = torch.as_tensor(~next_done, dtype=torch.float32)  # False: an autoreset step
            with torch.no_grad():
                d = agent.dist(obs[t], masks[t])
                actions[t] = d.sample()
                logps[t], values[t] = d.log_prob(actions[t]), agent.value(obs[t])
            next_obs, r, term, trunc, info = envs.step(actions[t].long().numpy())
            next_done = term | trunc
            rewards[t], dones[t] = torch.as_tensor(0.1 * r), torch.as_tensor(next_done)
            if "episode" in info:
                completion.extend(-info["episode"]["r"][info["_episode"]])

        with torch.no_grad():  # generalised advantage estimation, cut at episode ends
            advantages, last = torch.zeros((T, N)), torch.zeros(N)
            next_value = agent.value(torch.as_tensor(next_obs))
            for t in reversed(range(T)):
                nv = next_value if t == T - 1 else values[t + 1]
                live = 1.0 - dones[t]
                last = rewards[t] + gamma * nv * live - values[t] + gamma * lam * live * last
                advantages[t] = last
            returns = advantages + values

        keep = real.flatten().nonzero().squeeze(-1)
        b_obs, b_masks = obs.flatten(0, 1)[keep], masks.flatten(0, 1)[keep]
        b_act, b_logp = actions.flatten()[keep], logps.flatten()[keep]
        b_adv, b_ret = advantages.flatten()[keep], returns.flatten()[keep]
        for _ in range(epochs):
            for mb in torch.randperm(len(keep)).split(minibatch):
                d = agent.dist(b_obs[mb], b_masks[mb])
                ratio = (d.log_prob(b_act[mb]) - b_logp[mb]).exp()
                adv = (b_adv[mb] - b_adv[mb].mean()) / (b_adv[mb].std() + 1e-8)
                pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip, 1 + clip)).mean()
                v_loss = 0.5 * (agent.value(b_obs[mb]) - b_ret[mb]).pow(2).mean()
                loss = pg + 0.5 * v_loss - 0.01 * d.entropy().mean()
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
                optim.step()
        if completion:
            print(f"update {update}: {np.mean(completion):.1f} s mean completion time "
                  f"({len(completion)} episodes)")  # fmt: skip

    settings = Settings(config=ENV, n_min=3, n_max=6, scenes=a.eval_scenes, seed=2_000_000)
    for name, policy in (("cleanrl_ppo", agent), ("random", RandomPolicy(ENV))):
        print(describe(name, evaluate(policy, name, settings)))


if __name__ == "__main__":
    main()
