"""MCTSPolicy: valid actions only, deterministic per seed, pure, batch equals single, budgets
checked, and no worse than greedy on fixed scenes."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import forearm_push
from forearm_push.experiment import Settings, run_episode
from forearm_push.policies import GreedyPolicy, MCTSPolicy, make_policy

ID = forearm_push.registration.SORT_V0


def episode(policy: MCTSPolicy, n: int, seed: int) -> tuple[list[int], dict[str, object]]:
    """The actions of one episode and its last info; every action checked against the mask."""
    env = gym.make(ID, n_objects=[n, n])
    obs, info = env.reset(seed=seed)
    actions: list[int] = []
    done = False
    while not done:
        action = int(policy.predict(obs)[0])
        assert env.unwrapped.action_masks()[action], f"masked action {action}"
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return actions, info


@pytest.mark.parametrize("n", [3, 6, 10])
def test_mcts_takes_only_valid_actions_and_sorts(n: int) -> None:
    policy = MCTSPolicy(simulations=30)
    for seed in range(3):
        _, info = episode(policy, n, seed)
        assert info["is_success"]


def test_mcts_is_deterministic_per_seed() -> None:
    first = [episode(MCTSPolicy(simulations=40, seed=7), 6, s)[0] for s in range(3)]
    again = [episode(MCTSPolicy(simulations=40, seed=7), 6, s)[0] for s in range(3)]
    assert first == again
    # Another seed is another search (shuffled ties, other place points); it may or may not
    # choose differently, but it too is reproducible.
    other = [episode(MCTSPolicy(simulations=40, seed=8), 6, s)[0] for s in range(3)]
    assert other == [episode(MCTSPolicy(simulations=40, seed=8), 6, s)[0] for s in range(3)]


def test_mcts_does_not_change_the_env() -> None:
    env = gym.make(ID, n_objects=[7, 7])
    obs, _ = env.reset(seed=11)
    table = env.unwrapped
    before = table.get_state().to_bytes()
    masks = table.action_masks()
    action = int(MCTSPolicy(env, simulations=60).predict(obs)[0])
    assert table.get_state().to_bytes() == before
    assert (table.action_masks() == masks).all()
    # And the env's future is the one it had: the same step gives the same table.
    twin = gym.make(ID, n_objects=[7, 7])
    twin.reset(seed=11)
    assert env.step(action)[1] == twin.step(action)[1]
    assert np.array_equal(table.positions, twin.unwrapped.positions)


def test_mcts_batch_equals_single_envs() -> None:
    env = gym.make(ID)
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])
    policy = MCTSPolicy(simulations=30, seed=2)
    batched, _ = policy.predict(obs)
    assert batched.dtype == np.int64 and batched.shape == (8,)
    assert batched.tolist() == [int(policy.predict(o)[0]) for o in obs]
    vector = gym.make_vec(ID, num_envs=4, vectorization_mode="vector_entry_point")
    vobs, _ = vector.reset(seed=3)
    assert MCTSPolicy(vector, simulations=30, seed=2).predict(vobs)[0].tolist() == [
        int(policy.predict(o)[0]) for o in vobs
    ]


@pytest.mark.parametrize(
    "bad", [0, -1, -(2**70), 10**9, 2**70, math.nan, math.inf, 2.5, True, "100", None]
)
def test_bad_budgets_raise_naming_the_value(bad: object) -> None:
    with pytest.raises(ValueError, match=rf"simulations = {re_value(bad)} is out of range"):
        MCTSPolicy(simulations=bad)  # type: ignore[arg-type]


def re_value(value: object) -> str:
    import re

    return re.escape(repr(value))


@pytest.mark.parametrize("name, bad", [("exploration", -1.0), ("exploration", math.nan),
                                       ("fpu_reduction", math.inf), ("rollout", -1),
                                       ("rollout", 65)])  # fmt: skip
def test_bad_constants_raise_naming_them(name: str, bad: float) -> None:
    with pytest.raises(ValueError, match=rf"{name} = {re_value(bad)} is out of range"):
        MCTSPolicy(**{name: bad})  # type: ignore[arg-type]


def test_the_core_checks_the_budget_too() -> None:
    from forearm_push._core import Config, Planner

    for bad in (0, -3, 100_001):
        with pytest.raises(ValueError, match=rf"mcts simulations = {bad} is out of range"):
            Planner(Config(), "mcts", simulations=bad)


def test_mcts_is_no_worse_than_greedy_on_fixed_scenes() -> None:
    # Mean over 10 scenes: MCTS plans completion time, greedy one step of heuristic, so the
    # gap is several seconds (about 6 s at n = 6 in the experiment); the mean is robust to
    # the odd scene where greedy's choice happens to be the better one.
    settings = Settings(n_min=6, n_max=6)
    mcts, greedy = MCTSPolicy(simulations=50), GreedyPolicy()
    times = {
        name: np.mean([run_episode(p, name, 6, k, settings).time for k in range(10)])
        for name, p in (("mcts", mcts), ("greedy", greedy))
    }
    assert times["mcts"] <= times["greedy"], times


def test_mcts_pickles_and_is_made_by_name() -> None:
    env = gym.make(ID)
    obs = np.stack([env.reset(seed=s)[0] for s in range(3)])
    policy = MCTSPolicy(simulations=20, seed=4, exploration=2.0)
    again = pickle.loads(pickle.dumps(policy))
    assert (again.simulations, again.seed, again.exploration) == (20, 4, 2.0)
    assert again.predict(obs)[0].tolist() == policy.predict(obs)[0].tolist()
    made = make_policy("mcts", simulations=20, seed=4)
    assert isinstance(made, MCTSPolicy) and made.simulations == 20
    assert repr(made) == "MCTSPolicy(simulations=20, seed=4)"


def test_mcts_rollouts_take_valid_actions() -> None:
    _, info = episode(MCTSPolicy(simulations=10, rollout=3), 5, 0)
    assert info["is_success"]


def wants_object_zero(obs: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, float]:
    """A stand-in for a learned model: done once object 0 (slot 0, red or blue) is in its
    goal, far from done otherwise; a prior on the actions of object 0."""
    slots = (len(obs) - 6) // 4
    goal = obs[4 * slots + 3 * int(obs[3] > 0.5) :][:3]
    done = np.hypot(*(obs[:2] - goal[:2])) <= goal[2]
    return np.where(valid % slots == 0, 5.0, 1.0), 0.0 if done else 1000.0


def test_a_python_evaluator_guides_the_search() -> None:
    env = gym.make(ID, n_objects=[5, 5])
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        policy = MCTSPolicy(env, simulations=30, evaluator=wants_object_zero)
        action = int(policy.predict(obs)[0])
        env.step(action)
        table = env.unwrapped
        offset = table.positions[0] - table.goals[table.colors[0]]
        assert np.hypot(*offset) <= table.goal_radius, f"seed {seed}: {action} leaves 0 unsorted"
    # Batched, the searches take turns in the callback and decide as one by one.
    batch = np.stack([env.reset(seed=s)[0] for s in range(4)])
    policy = MCTSPolicy(simulations=20, evaluator=wants_object_zero)
    assert policy.predict(batch)[0].tolist() == [int(policy.predict(o)[0]) for o in batch]


def test_evaluator_errors_surface() -> None:
    obs, _ = gym.make(ID).reset(seed=0)

    def broken(obs: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, None]:
        raise KeyError("model missing")

    with pytest.raises(KeyError, match="model missing"):
        MCTSPolicy(simulations=10, evaluator=broken).predict(obs)
    with pytest.raises(KeyError, match="model missing"):
        MCTSPolicy(simulations=10, evaluator=broken).predict(np.stack([obs, obs]))
    with pytest.raises(ValueError, match="priors for"):
        MCTSPolicy(simulations=10, evaluator=lambda o, v: ([1.0], None)).predict(obs)
    with pytest.raises(ValueError, match=r"must return \(priors, value\)"):
        MCTSPolicy(simulations=10, evaluator=lambda o, v: 3.0).predict(obs)
    with pytest.raises(TypeError, match="callable"):
        MCTSPolicy(evaluator=3)  # type: ignore[arg-type]
    # The planner is fine afterwards.
    policy = MCTSPolicy(simulations=10, evaluator=lambda o, v: (np.ones(len(v)), None))
    assert int(policy.predict(obs)[0]) == int(MCTSPolicy(simulations=10).predict(obs)[0])
