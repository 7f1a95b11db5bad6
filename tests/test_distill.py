"""The distillation recipe (agents.distill): it runs end to end and its run evaluates; the
labels are the teacher's decisions; soft targets follow the teacher's costs; the push
ranking trains the student's choice of push where the teacher picks; it is deterministic;
the value targets are the observed discounted returns; a bad [distill] key fails before
anything trains (the keys' bounds are in tests/test_agents.py's BAD)."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.utils import get_action_masks

from agents.config import TrainConfig, TrainConfigError
from agents.distill import (
    DATASET,
    DISTILLED,
    LOG,
    Rollout,
    agreement,
    best_pushes,
    distill,
    fit,
    push_agreement,
    soft_targets,
    teacher_of,
    value_targets,
)
from agents.evaluate import AgentPolicy, evaluate
from agents.train import build
from forearm_push import experiment
from forearm_push.sb3 import SortVecEnv

RECIPE = Path(__file__).parent.parent / "configs" / "train" / "distill.toml"


def tiny_data(out: Path, **changes: Any) -> dict[str, Any]:
    """The shipped recipe cut to 2 DAgger iterations of 96 states on 4 envs of n = 3..5
    and a fine-tuning of one PPO update."""
    with open(RECIPE, "rb") as f:
        data = tomllib.load(f)
    data.update(n_envs=4, total_timesteps=256, checkpoint_freq=256, out=str(out),
                tensorboard=False)  # fmt: skip
    data["env"]["n_objects"] = [3, 5]
    data["eval"].update(freq=256, episodes=2, n_envs=2)
    data["distill"].update(iterations=2, states=96, epochs=2, batch_size=32)
    data["hyperparameters"].update(batch_size=64)
    data.update(changes)
    return data


def tiny(out: Path, **changes: Any) -> TrainConfig:
    return TrainConfig.from_dict(tiny_data(out, **changes))


def test_the_recipe_runs_end_to_end_and_its_run_evaluates(tmp_path: Path) -> None:
    config = tiny(tmp_path / "run")
    model = distill(config, progress=False)
    run = Path(config.out)
    assert model.num_timesteps >= 256, "the fine-tuning ran"
    for d in (run, run / DISTILLED):
        assert {"model.zip", "train.json", "vecnormalize.pkl"} <= {p.name for p in d.iterdir()}
    log = json.loads((run / LOG).read_text())
    assert [e["states"] for e in log["iterations"]] == [96, 96]
    assert all(0 <= e["agreement_after"] <= 1 for e in log["iterations"])

    agent = AgentPolicy(run)
    env = SortVecEnv(8, config.env)
    env.seed(11)
    obs = env.reset()
    masks = env.action_masks()
    actions, _ = agent.predict(obs, action_masks=masks)
    assert masks[np.arange(8), actions].all(), "only valid actions"

    settings = experiment.Settings(
        n_min=3, n_max=4, scenes=2, seed=321, methods=["greedy"], workers=1,
        out=str(tmp_path / "eval"),
    )  # fmt: skip
    rows = json.loads(evaluate([run], settings, progress=False)["json"].read_text())["rows"]
    mine = [r for r in rows if r["method"] == "run"]
    assert len(mine) == 2 and all(r["invalid_mean"] == 0 for r in mine)


def test_the_labels_are_the_teachers_decisions(tmp_path: Path) -> None:
    config = tiny(tmp_path / "run", total_timesteps=0)
    distill(config, progress=False)
    data = np.load(Path(config.out) / DATASET)
    assert len(data["labels"]) == 192
    assert set(data["iteration"]) == {0, 1}
    teacher = teacher_of(config)
    labels, _ = teacher.predict(data["obs"])
    np.testing.assert_array_equal(data["labels"], labels)
    for i in range(0, 192, 37):
        assert data["labels"][i] == teacher.predict(data["obs"][i])[0]
    assert data["masks"][np.arange(192), data["labels"]].all(), "the teacher's actions are valid"


@pytest.mark.parametrize("key", ["temperature", "push_weight"])
def test_with_costs_the_dataset_holds_the_teachers_costs(key: str, tmp_path: Path) -> None:
    config = tiny(tmp_path / "run", total_timesteps=0)
    setattr(config.distill, key, 0.5)
    distill(config, progress=False)
    log = json.loads((Path(config.out) / LOG).read_text())["iterations"]
    assert all(0 <= e["push_agreement_after"] <= 1 for e in log)
    assert all(("push_loss" in e) == (key == "push_weight") for e in log)
    data = np.load(Path(config.out) / DATASET)
    teacher = teacher_of(config)
    labels, costs = teacher.predict_with_costs(data["obs"])
    np.testing.assert_array_equal(data["labels"], labels)
    np.testing.assert_array_equal(data["costs"], costs)
    np.testing.assert_array_equal(np.isfinite(costs), data["masks"])


def rollout_with_ties(env: Any, steps: int, rng: np.random.Generator) -> Rollout:
    """``steps`` states of ``env``'s envs under random valid actions, where the two
    lowest valid actions of every state cost 10 s and the other valid ones 14 s (a state
    with one valid action: that one 10 s); no value targets."""
    obs, masks = [env.reset()], [get_action_masks(env)]
    for _ in range(steps - 1):
        actions = [rng.choice(np.flatnonzero(m)) for m in masks[-1]]
        obs.append(env.step(np.array(actions))[0])
        masks.append(get_action_masks(env))
    o, m = np.stack(obs), np.stack(masks)
    costs = np.where(m, 14.0, np.inf)
    first_two = np.argsort(~m, axis=-1, kind="stable")[..., :2]
    np.put_along_axis(costs, first_two, 10.0, axis=-1)
    costs[~m] = np.inf
    shape = m.shape[:2]
    return Rollout(
        obs=o, masks=m, labels=first_two[..., 0], rewards=np.zeros(shape),
        dones=np.zeros(shape, bool), truncated=np.zeros(shape, bool), episode_seconds=[],
        costs=costs,
    )  # fmt: skip


def fitted(
    tmp_path: Path, make: Callable[[Any, int, np.random.Generator], Rollout], **distill: Any
) -> tuple[MaskablePPO, Rollout, dict[str, float]]:
    """The tiny recipe's student, with the ``[distill]`` keys ``distill``, fitted for 60
    epochs on ``make``'s rollout of 8 steps: the model, the rollout and the losses."""
    config = tiny(tmp_path / "run")
    for key, value in distill.items():
        setattr(config.distill, key, value)
    config.distill.epochs = 60
    model, env = build(config)
    rng = np.random.default_rng(0)
    rollout = make(env, 8, rng)
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=3e-3)
    return model, rollout, fit(model, optimizer, [rollout], env, config, rng)


@pytest.mark.parametrize("temperature", [0.0, 0.5])
def test_soft_targets_train_the_student_to_split_between_ties(
    temperature: float, tmp_path: Path
) -> None:
    model, rollout, _ = fitted(tmp_path, rollout_with_ties, temperature=temperature)
    obs = torch.as_tensor(rollout.obs.reshape(-1, rollout.obs.shape[-1]))
    masks = rollout.masks.reshape(-1, rollout.masks.shape[-1])
    with torch.no_grad():
        probs = model.policy.get_distribution(obs, action_masks=masks).distribution.probs
    two = masks.sum(-1) >= 2
    assert two.sum() >= 16, "enough states with a tie"
    first_two = np.argsort(~masks[two], axis=-1, kind="stable")[:, :2]
    p = np.take_along_axis(probs.numpy()[two], first_two, axis=-1).mean(0)
    if temperature:
        # Each tied action gets about half: the soft targets' split.
        assert np.all(np.abs(p - 0.5) < 0.15), p
    else:
        # The one-hot label is the lower of the two, and the student learns it alone.
        assert p[0] > 0.8 and p[1] < 0.15, p


def rollout_where_the_teacher_picks(env: Any, steps: int, rng: np.random.Generator) -> Rollout:
    """``steps`` states of ``env``'s envs under random valid actions, where the teacher
    chose the lowest valid pick (10 s) and the costs rank the highest valid push first
    (12 s, the other valid actions 14 s); no value targets."""
    rollout = rollout_with_ties(env, steps, rng)
    m = rollout.masks
    picks = m & (np.arange(m.shape[-1]) < m.shape[-1] // 2)
    costs = np.where(m, 14.0, np.inf)
    labels = np.argmax(picks, axis=-1)
    np.put_along_axis(costs, labels[..., None], 10.0, axis=-1)
    pushes = m & ~picks
    last_push = m.shape[-1] - 1 - np.argmax(pushes[..., ::-1], axis=-1)
    has_push = pushes.any(-1)
    costs = np.where(has_push[..., None] & (np.arange(m.shape[-1]) == last_push[..., None]),
                     12.0, costs)  # fmt: skip
    return replace(rollout, labels=labels, costs=costs)


def test_the_push_ranking_trains_the_students_push_where_the_teacher_picks(
    tmp_path: Path,
) -> None:
    ranked, losses = {}, {}
    for weight in (0.0, 1.0):
        model, rollout, losses[weight] = fitted(
            tmp_path, rollout_where_the_teacher_picks, push_weight=weight
        )
        masks = rollout.masks.reshape(-1, rollout.masks.shape[-1])
        assert (masks[:, masks.shape[-1] // 2 :].sum(-1) >= 2).sum() >= 16, "states with 2 pushes"
        ranked[weight] = push_agreement(model, rollout)
        # The teacher's own choice, a pick, is learnt either way.
        assert agreement(model, rollout) > 0.9, weight
    assert "push_loss" not in losses[0.0] and losses[1.0]["push_loss"] < 0.3, losses
    # Without the ranking, the pushes are ordered by whatever the picks' training left.
    assert ranked[1.0] > 0.9 and ranked[1.0] > ranked[0.0] + 0.2, ranked


def test_best_pushes_are_each_states_cheapest_valid_push() -> None:
    inf = np.inf
    costs = np.array([
        [9.0, inf, 12.0, 11.0],  # actions 0, 1 pick, 2, 3 push
        [9.0, 8.0, inf, inf],  # no valid push
        [inf, inf, 7.0, 7.0],  # a tie: the lower index
    ])  # fmt: skip
    np.testing.assert_array_equal(best_pushes(costs), [3, -1, 2])


def test_soft_targets_weigh_actions_by_cost() -> None:
    costs = np.array([[10.0, 11.0, np.inf, 10.0], [5.0, np.inf, np.inf, 25.0]])
    targets = soft_targets(costs, temperature=1.0)
    np.testing.assert_allclose(targets.sum(1), 1, rtol=1e-6)
    assert targets[0, 0] == targets[0, 3] > targets[0, 1] > targets[0, 2] == 0
    np.testing.assert_allclose(targets[0, 1] / targets[0, 0], np.exp(-1), rtol=1e-6)
    assert targets[1, 3] < 1e-8 and targets[1, 0] > 0.999
    # A row with no valid action weighs nothing (no NaN).
    np.testing.assert_array_equal(soft_targets(np.full((1, 3), np.inf), 1.0), 0)
    # Colder is closer to the one cheapest action.
    assert soft_targets(costs, temperature=0.1)[0, 1] < targets[0, 1]


def test_two_runs_of_the_recipe_give_identical_weights(tmp_path: Path) -> None:
    weights = []
    for threads in (1, 2):
        config = tiny(tmp_path / str(threads), threads=threads)
        distill(config, progress=False)
        model = MaskablePPO.load(Path(config.out) / "model.zip", device="cpu")
        weights.append(model.policy.state_dict())
    for key, value in weights[0].items():
        torch.testing.assert_close(weights[1][key], value, rtol=0, atol=0, msg=key)


def test_value_targets_are_the_discounted_returns_of_terminated_episodes() -> None:
    # Env 0: an episode of two steps, then one cut by the step limit. Env 1: one step,
    # then an episode still running at the end of the rollout.
    rewards = np.array([[-1.0, -2.0], [-3.0, -4.0], [-5.0, -6.0]])
    dones = np.array([[False, True], [True, False], [True, False]])
    truncated = np.array([[False, False], [False, False], [True, False]])
    rollout = Rollout(
        obs=np.zeros((3, 2, 1), np.float32), masks=np.ones((3, 2, 1), bool),
        labels=np.zeros((3, 2), np.int64), rewards=rewards, dones=dones, truncated=truncated,
        episode_seconds=[],
    )  # fmt: skip
    targets, known = value_targets(rollout, SortVecEnv(2), gamma=0.5)
    np.testing.assert_allclose(targets[:, 0], [-1 - 0.5 * 3, -3, -5])
    np.testing.assert_array_equal(known, [[True, True], [True, False], [False, False]])
    assert targets[0, 1] == -2


def test_without_distillation_zero_steps_is_an_error() -> None:
    data = tiny_data(Path("unused"), total_timesteps=0)
    data["distill"]["iterations"] = 0
    with pytest.raises(TrainConfigError, match="total_timesteps"):
        TrainConfig.from_dict(data)
