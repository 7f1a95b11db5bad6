"""Distil a planner into the policy (DAgger), then fine-tune it with MaskablePPO.

    python -m agents.train configs/train/distill.toml   # any recipe with a [distill] table

A recipe whose ``[distill]`` table sets ``iterations`` > 0 trains here (``agents.train``'s
``main`` dispatches on it). The model is ``agents.train``'s MaskablePPO with the recipe's
policy, and the data comes from its training env, the Rust batch:

1. Iteration k resets the batch on seeds ``seed + SEED_STRIDE (k + 1) + i`` and steps it
   until ``distill.states`` states are collected. In each env, each step executes the
   teacher's action with probability ``beta_decay ** k`` (so the teacher alone at k = 0)
   and the student's deterministic masked action otherwise. Every visited state is labelled
   with the teacher's decision on the batch's observations (``Planner.decide_batch``, in
   Rust, in parallel across the envs), whoever acted. With ``distill.temperature`` or
   ``distill.push_weight`` > 0 the lookahead also gives its estimated completion time
   through every action (``LookaheadPolicy.predict_with_costs``).
2. The aggregated data of all iterations so far trains the policy for ``distill.epochs``
   passes: cross-entropy of the teacher's action under the masked logits (or, with a
   temperature, of the soft targets softmax(-cost / temperature) over the valid actions,
   which tell near-ties from real preferences), plus ``push_weight`` times the
   cross-entropy, in each state with a valid push, of the push the costs rank first under
   the logits of the valid pushes alone (which push to make is where a student misses the
   lookahead most, and a state where the teacher picks still ranks the pushes), plus
   ``vf_coef`` times the squared error of the value head against the discounted return
   actually observed, in the reward normaliser's units (``VecNormalize``'s running return
   statistics, updated while collecting), so that PPO starts with a critic of the right
   scale. States of episodes that were truncated or unfinished at the end of the iteration
   get no value target.
3. The distilled policy and its normaliser are saved to ``out/distilled/`` (a run directory
   ``agents.evaluate`` reads), then ``total_timesteps`` of MaskablePPO fine-tune it with
   ``agents.train.train`` resuming from there (checkpoints, held-out evaluation, TensorBoard),
   writing ``out/model.zip``. With ``total_timesteps = 0`` the distilled policy is the run's.

``out`` also gets ``distill.json`` (per iteration: the student's agreement with the teacher
on the new states before training on them, with costs also its agreement on the best
push, the losses, the collected episodes' mean completion time, the wall times) and
``dataset.npz`` (observations, masks, labels, raw rewards, ends of episodes, the iteration
of every state and, with costs, the costs). Deterministic per seed: torch
is seeded and runs ``torch_threads`` threads, the minibatches come from a seeded generator,
and the batch and planners are deterministic at any thread count.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.utils import get_action_masks
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from tqdm import tqdm

from agents.config import SEED_STRIDE, TrainConfig
from agents.train import CONFIG, MODEL, NORMALIZER, build, train
from forearm_push.policies import LookaheadPolicy, PlannerPolicy, make_policy

DISTILLED = "distilled"
LOG = "distill.json"
DATASET = "dataset.npz"
#: The per-state arrays of a Rollout, as collected and as saved (``costs`` too with soft targets).
FIELDS = ("obs", "masks", "labels", "rewards", "dones", "truncated")


@dataclass
class Rollout:
    """One iteration's states, time-major ``(steps, n_envs, ...)``: what the teacher
    decided in each, and what followed the action executed there."""

    obs: NDArray[np.float32]
    masks: NDArray[np.bool_]
    labels: NDArray[np.int64]
    rewards: NDArray[np.float64]
    dones: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    episode_seconds: list[float]
    # The teacher's estimated completion time through each action, for soft targets and
    # the push ranking.
    costs: NDArray[np.float64] | None = None


def uses_costs(config: TrainConfig) -> bool:
    """Whether the recipe fits the teacher's action costs (soft targets or push ranking)."""
    return config.distill.temperature > 0 or config.distill.push_weight > 0


def teacher_of(config: TrainConfig) -> PlannerPolicy:
    """The planner that labels the states, on the env's config."""
    d = config.distill
    return make_policy(d.teacher, config.env, config.seed, d.depth, d.beam, d.simulations)


def collect(
    model: MaskablePPO, env: VecEnv, teacher: PlannerPolicy, iteration: int,
    config: TrainConfig, rng: np.random.Generator, progress: bool = False,
) -> Rollout:  # fmt: skip
    """Iteration ``iteration``'s states, labelled by ``teacher`` (see the module doc)."""
    beta = config.distill.beta_decay**iteration
    env.seed(config.seed + SEED_STRIDE * (iteration + 1))
    obs = env.reset()
    steps = -(-config.distill.states // env.num_envs)
    with_costs = uses_costs(config)
    keys = FIELDS + ("costs",) * with_costs
    out: dict[str, list[Any]] = {k: [] for k in keys}
    seconds: list[float] = []
    for _ in tqdm(range(steps), desc=f"DAgger iteration {iteration}", disable=not progress):
        masks = get_action_masks(env)
        if with_costs:
            assert isinstance(teacher, LookaheadPolicy)
            labels, costs = teacher.predict_with_costs(obs)
            out["costs"].append(costs)
        else:
            labels, _ = teacher.predict(obs)
        actions = labels
        if beta < 1:
            student, _ = model.predict(obs, deterministic=True, action_masks=masks)
            actions = np.where(rng.random(env.num_envs) < beta, labels, student)
        out["obs"].append(obs)
        out["masks"].append(masks)
        out["labels"].append(labels)
        obs, rewards, dones, infos = env.step(actions)
        if isinstance(env, VecNormalize):
            rewards = env.get_original_reward()
        out["rewards"].append(np.asarray(rewards, dtype=np.float64))
        out["dones"].append(dones)
        out["truncated"].append([info.get("TimeLimit.truncated", False) for info in infos])
        seconds += [info["elapsed"] for info, done in zip(infos, dones, strict=True) if done]
    arrays = {k: np.asarray(v) for k, v in out.items()}
    return Rollout(**arrays, episode_seconds=seconds)


def value_targets(
    rollout: Rollout, env: VecEnv, gamma: float
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """The discounted return observed from every state, in the normaliser's units (in
    minus seconds without one), and whether it is known: the state's episode terminated
    within the rollout."""
    rewards = rollout.rewards
    if isinstance(env, VecNormalize):
        rewards = env.normalize_reward(rewards)
    targets = np.zeros(rewards.shape, dtype=np.float32)
    known = np.zeros(rewards.shape, dtype=bool)
    ret = np.zeros(rewards.shape[1])
    valid = np.zeros(rewards.shape[1], dtype=bool)
    for t in reversed(range(rewards.shape[0])):
        ended = rollout.dones[t]
        ret = np.where(ended, 0.0, ret)
        valid = np.where(ended, ~rollout.truncated[t], valid)
        ret = rewards[t] + gamma * ret
        targets[t], known[t] = ret, valid
    return targets, known


def fit(
    model: MaskablePPO, optimizer: torch.optim.Optimizer, rollouts: list[Rollout],
    env: VecEnv, config: TrainConfig, rng: np.random.Generator,
) -> dict[str, float]:  # fmt: skip
    """``distill.epochs`` passes over all ``rollouts``; the last pass's mean losses."""
    d, policy = config.distill, model.policy
    gamma = float(config.hyperparameters.get("gamma", 0.99))
    targets, known = zip(*(value_targets(r, env, gamma) for r in rollouts), strict=True)

    def flat(arrays: Any) -> torch.Tensor:
        return torch.as_tensor(np.concatenate([a.reshape(-1, *a.shape[2:]) for a in arrays]))

    obs = flat(r.obs for r in rollouts)
    masks = flat(r.masks for r in rollouts)
    labels = flat(r.labels for r in rollouts)
    returns, has_return = flat(targets), flat(known).float()
    soft = best_push = None
    push_valid = masks & torch.as_tensor(is_push(masks.shape[-1]))
    if uses_costs(config):
        costs = flat(r.costs for r in rollouts).numpy()
        if d.temperature > 0:
            soft = torch.as_tensor(soft_targets(costs, d.temperature))
        if d.push_weight > 0:
            best_push = torch.as_tensor(best_pushes(costs))
    policy.set_training_mode(True)
    for _ in range(d.epochs):
        sums = np.zeros(3)
        batches = 0
        order = torch.as_tensor(rng.permutation(len(obs)))
        for idx in order.split(d.batch_size):
            if soft is None and best_push is None:
                values, log_prob, _ = policy.evaluate_actions(
                    obs[idx], labels[idx], action_masks=masks[idx]
                )
                policy_loss = -log_prob.mean()
            else:
                # Torch's categorical holds normalised logits: log-probabilities.
                dist = policy.get_distribution(obs[idx], action_masks=masks[idx])
                values = policy.predict_values(obs[idx])
                log_probs = dist.distribution.logits
                if soft is None:
                    policy_loss = -log_probs.gather(1, labels[idx, None]).mean()
                else:
                    # Cross-entropy of the soft targets; masked actions have none, so their
                    # (very negative, finite) log-probabilities weigh nothing.
                    policy_loss = -(soft[idx] * log_probs).sum(-1).mean()
            push_loss = torch.zeros(())
            if best_push is not None and (has := best_push[idx] >= 0).any():
                # The log-probabilities renormalised over the valid pushes alone.
                among = torch.where(push_valid[idx][has], log_probs[has], -torch.inf)
                chosen = best_push[idx][has, None]
                push_loss = -torch.log_softmax(among, -1).gather(1, chosen).mean()
            weight = has_return[idx]
            value_loss = (weight * (values.flatten() - returns[idx]) ** 2).sum() / weight.sum(
            ).clamp(min=1)  # fmt: skip
            optimizer.zero_grad()
            (policy_loss + d.push_weight * push_loss + d.vf_coef * value_loss).backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), model.max_grad_norm)
            optimizer.step()
            sums += (policy_loss.item(), value_loss.item(), push_loss.item())
            batches += 1
    policy.set_training_mode(False)
    losses = {"policy_loss": sums[0] / batches, "value_loss": sums[1] / batches}
    if best_push is not None:
        losses["push_loss"] = sums[2] / batches
    return losses


def is_push(n_actions: int) -> NDArray[np.bool_]:
    """Which of the ``2 N`` actions are pushes: the upper half."""
    return np.arange(n_actions) >= n_actions // 2


def best_pushes(costs: NDArray[np.float64]) -> NDArray[np.int64]:
    """Per row of ``costs`` (states x actions), the action index of the push of least cost
    (the lowest index among equals), or -1 where no push is valid (every push infinite)."""
    pushes = np.where(is_push(costs.shape[-1]), costs, np.inf)
    best = pushes.argmin(axis=-1)
    return np.where(np.isfinite(pushes.min(axis=-1)), best, -1)


def push_agreement(model: MaskablePPO, rollout: Rollout) -> float:
    """Over ``rollout``'s states with a valid push, the share where the push the student's
    distribution ranks first is the one the teacher's costs rank first."""
    assert rollout.costs is not None
    obs = torch.as_tensor(rollout.obs.reshape(-1, rollout.obs.shape[-1]))
    masks = rollout.masks.reshape(-1, rollout.masks.shape[-1])
    best = best_pushes(rollout.costs.reshape(-1, rollout.costs.shape[-1]))
    with torch.no_grad():
        logits = model.policy.get_distribution(obs, action_masks=masks).distribution.logits
    pushes = np.where(masks & is_push(masks.shape[-1]), logits.numpy(), -np.inf)
    has = best >= 0
    return float(np.mean(pushes[has].argmax(axis=-1) == best[has]))


def soft_targets(costs: NDArray[np.float64], temperature: float) -> NDArray[np.float32]:
    """softmax(-cost / temperature) over each row's actions: the invalid ones (infinite
    cost) get 0, the cheapest the most; a row with no valid action gets 0 everywhere, so
    it adds nothing to the loss."""
    least = costs.min(axis=-1, keepdims=True)
    weights = np.exp(-(costs - np.where(np.isfinite(least), least, 0.0)) / temperature)
    total = weights.sum(axis=-1, keepdims=True)
    out = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0)
    return out.astype(np.float32)


def agreement(model: MaskablePPO, rollout: Rollout) -> float:
    """The share of ``rollout``'s states where the student's deterministic action is the
    teacher's."""
    obs = rollout.obs.reshape(-1, rollout.obs.shape[-1])
    masks = rollout.masks.reshape(-1, rollout.masks.shape[-1])
    actions, _ = model.predict(obs, deterministic=True, action_masks=masks)
    return float(np.mean(actions == rollout.labels.reshape(-1)))


def save_dataset(path: Path, rollouts: list[Rollout]) -> None:
    """Every state of ``rollouts``, flattened, with its iteration."""

    def flat(name: str) -> NDArray[Any]:
        return np.concatenate([
            (a := getattr(r, name)).reshape(-1, *a.shape[2:]) for r in rollouts
        ])  # fmt: skip

    names = FIELDS + ("costs",) * (rollouts[0].costs is not None)
    iteration = np.concatenate([np.full(r.labels.size, k) for k, r in enumerate(rollouts)])
    np.savez_compressed(path, iteration=iteration, **{n: flat(n) for n in names})


def distill(config: TrainConfig, progress: bool = True) -> MaskablePPO:
    """Run the recipe (see the module doc) and return the final model."""
    if not config.distill.iterations:
        raise ValueError("distill() needs a recipe whose [distill] table sets iterations > 0")
    start = time.perf_counter()
    torch.set_num_threads(config.torch_threads)
    out = Path(config.out)
    (out / DISTILLED).mkdir(parents=True, exist_ok=True)
    (out / CONFIG).write_text(config.to_json())
    model, env = build(config)
    assert isinstance(model, MaskablePPO)
    teacher = teacher_of(config)
    rng = np.random.default_rng(config.seed)
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=config.distill.learning_rate)
    rollouts: list[Rollout] = []
    log: list[dict[str, float]] = []
    for k in range(config.distill.iterations):
        tick = time.perf_counter()
        rollout = collect(model, env, teacher, k, config, rng, progress)
        collected = time.perf_counter()
        rollouts.append(rollout)
        entry = {
            "iteration": k, "states": int(rollout.labels.size),
            "agreement_before": agreement(model, rollout),
            "episodes": len(rollout.episode_seconds),
            "episode_seconds": float(np.mean(rollout.episode_seconds or [np.nan])),
        }  # fmt: skip
        if rollout.costs is not None:
            entry["push_agreement_before"] = push_agreement(model, rollout)
        entry |= fit(model, optimizer, rollouts, env, config, rng)
        if rollout.costs is not None:
            entry["push_agreement_after"] = push_agreement(model, rollout)
        entry |= {
            "agreement_after": agreement(model, rollout),
            "collect_s": collected - tick, "fit_s": time.perf_counter() - collected,
        }  # fmt: skip
        log.append(entry)
        # Written as it goes, to follow a long run.
        (out / LOG).write_text(json.dumps({"iterations": log}, indent=2))
        if progress:
            print(json.dumps(entry))
    model.save(out / DISTILLED / MODEL)
    (out / DISTILLED / CONFIG).write_text(config.to_json())
    if isinstance(env, VecNormalize):
        env.save(str(out / DISTILLED / NORMALIZER))
    save_dataset(out / DATASET, rollouts)
    distilled_s = time.perf_counter() - start
    if config.total_timesteps:
        model = train(config, resume=out / DISTILLED / MODEL, progress=progress)
    else:
        model.save(out / MODEL)
        if isinstance(env, VecNormalize):
            env.save(str(out / NORMALIZER))
    summary = {"iterations": log, "distill_s": distilled_s,
               "total_s": time.perf_counter() - start}  # fmt: skip
    (out / LOG).write_text(json.dumps(summary, indent=2))
    return model
