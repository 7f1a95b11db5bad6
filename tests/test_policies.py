"""The planners as policies: the paper's choices on hand-built tables, completion on random
scenes, and single vs batched agreement."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import numpy as np
import pytest
from conftest import forked_exit_code

import forearm_push
from forearm_push._core import Planner
from forearm_push.envs.sort import ForearmPushSortEnv
from forearm_push.policies import (
    GreedyPolicy,
    LookaheadPolicy,
    MCTSPolicy,
    PickPlacePolicy,
    PlannerPolicy,
    RandomPolicy,
    TimeAwareGreedyPolicy,
)
from forearm_push.wrappers import ActionMaskObservation

ID = forearm_push.registration.SORT_V0


def sorted_mask(env: ForearmPushSortEnv) -> np.ndarray:
    goals = env.goals[env.colors]
    return np.linalg.norm(env.positions - goals, axis=1) <= env.goal_radius


def test_greedy_pushes_when_one_sweep_sorts_three(env: ForearmPushSortEnv) -> None:
    scene = {
        "positions": [[-0.52, -0.07], [-0.52, 0.0], [-0.52, 0.07]],
        "colors": [0, 0, 0],
        "goals": [[-0.30, 0.0], [-0.45, -0.35]],
    }
    obs, _ = env.reset(options={"scene": scene})
    action, _ = GreedyPolicy().predict(obs)
    assert action >= env.slots, f"greedy chose pick({action}) over a push"
    _, _, terminated, _, info = env.step(int(action))
    assert info["objects_moved"] == 3
    assert sorted_mask(env).all() and terminated and info["is_success"]


def test_greedy_picks_when_a_push_would_scatter(env: ForearmPushSortEnv) -> None:
    # Two blue objects sit sorted in the corridor of the red object's sweep.
    scene = {
        "positions": [[-0.58, 0.0], [-0.42, -0.04], [-0.42, 0.04]],
        "colors": [0, 1, 1],
        "goals": [[-0.20, 0.0], [-0.42, 0.0]],
    }
    obs, _ = env.reset(options={"scene": scene})
    push = env.predict(env.slots)
    assert push["action_valid"] and set(push["moved"]) == {0, 1, 2}, "the sweep hits both"
    action, _ = GreedyPolicy().predict(obs)
    assert action == 0, f"greedy chose {action}, not pick(0)"


def run_batch(policy: PlannerPolicy, n: int, seeds: range) -> list[dict[str, object]]:
    """Episodes on many envs at once, decided as one batch per step."""
    envs = [gym.make(ID, n_objects=[n, n]) for _ in seeds]
    obs = np.stack([e.reset(seed=s)[0] for e, s in zip(envs, seeds, strict=True)])
    live = list(range(len(envs)))
    results: list[dict[str, object]] = [{"invalid": 0, "steps": 0} for _ in envs]
    while live:
        actions, _ = policy.predict(obs[live])
        still = []
        for i, a in zip(live, actions, strict=True):
            o, _, terminated, truncated, info = envs[i].step(int(a))
            obs[i] = o
            results[i]["steps"] = int(results[i]["steps"]) + 1  # type: ignore[call-overload]
            results[i]["invalid"] = int(results[i]["invalid"]) + (not info["action_valid"])  # type: ignore[call-overload]
            if terminated or truncated:
                results[i]["success"] = info["is_success"]
                results[i]["termination"] = info["termination"]
            else:
                still.append(i)
        live = still
    return results


PLANNERS = [
    GreedyPolicy(),
    TimeAwareGreedyPolicy(),
    PickPlacePolicy(order="random"),
    PickPlacePolicy(order="greedy"),
    LookaheadPolicy(depth=2, beam=2),
]


@pytest.mark.parametrize("policy", PLANNERS, ids=lambda p: p.kind)
@pytest.mark.parametrize("n", range(3, 11))
def test_every_planner_completes_random_scenes(policy: PlannerPolicy, n: int) -> None:
    results = run_batch(policy, n, range(100))
    failures = [r for r in results if not r.get("success") or r["invalid"]]
    assert not failures, f"{len(failures)} of 100 failed, e.g. {failures[:3]}"
    if policy.kind.startswith("pick_place"):
        assert all(r["steps"] == n for r in results), "pick&place takes exactly n steps"


@pytest.mark.parametrize("n", [3, 10])
def test_random_policy_only_takes_valid_actions(n: int) -> None:
    # Random actions undo each other's progress, so they need not finish within the step
    # limit; they must never be invalid, and every episode must end.
    results = run_batch(RandomPolicy(seed=1), n, range(100))
    assert all(r["invalid"] == 0 for r in results)
    assert all("success" in r for r in results)


@pytest.mark.parametrize(
    "policy", [GreedyPolicy(), PickPlacePolicy(seed=3), RandomPolicy(seed=5)], ids=lambda p: p.kind
)
def test_single_and_batched_decisions_agree(policy: PlannerPolicy) -> None:
    env = gym.make(ID)
    obs = np.stack([env.reset(seed=s)[0] for s in range(16)])
    batched, _ = policy.predict(obs)
    single = [int(policy.predict(o)[0]) for o in obs]
    assert batched.dtype == np.int64 and batched.shape == (16,)
    assert batched.tolist() == single


@pytest.mark.parametrize(
    "policy", [GreedyPolicy(), MCTSPolicy(simulations=10)], ids=["greedy", "mcts"]
)
def test_a_policy_shared_between_threads_decides_as_alone(policy: PlannerPolicy) -> None:

    env = gym.make(ID, n_objects=[4, 4])
    obs = [env.reset(seed=s)[0] for s in range(12)]
    alone = [int(policy.predict(o)[0]) for o in obs]
    with ThreadPoolExecutor(4) as pool:
        shared = [int(a[0]) for a in pool.map(policy.predict, obs)]
    assert shared == alone


def test_a_finished_table_gets_no_action_and_no_search() -> None:
    """A NEXT_STEP vector env shows a failed episode's last observation, where an object
    may be off the table: every planner answers 0 (no action), MCTS included, in a batch
    beside running tables too."""
    env = gym.make(ID, n_objects=[4, 4])
    obs, _ = env.reset(seed=0)
    fallen = obs.copy()
    fallen[0] = -1.5  # object 0 beyond the table's edge
    for policy in [*PLANNERS, MCTSPolicy(env, simulations=10)]:
        actions, _ = policy.predict(np.stack([obs, fallen]))
        assert actions[1] == 0 and int(policy.predict(fallen)[0]) == 0, policy.kind
        assert actions[0] == int(policy.predict(obs)[0]), policy.kind
    lookahead = LookaheadPolicy(env, depth=2, beam=3)
    action, costs = lookahead.predict_with_costs(fallen)
    assert action == 0 and np.isinf(costs).all()


def test_the_lookaheads_costs_rank_its_choice_first_and_only_valid_actions() -> None:
    env = gym.make(ID, n_objects=[6, 6])
    obs, masks = [], []
    for s in range(6):
        obs.append(env.reset(seed=s)[0])
        masks.append(env.unwrapped.action_masks())
    policy = LookaheadPolicy(depth=2, beam=3)
    actions, costs = policy.predict_with_costs(np.stack(obs))
    assert actions.tolist() == policy.predict(np.stack(obs))[0].tolist()
    assert costs.shape == (6, env.action_space.n)
    np.testing.assert_array_equal(np.isfinite(costs), np.stack(masks))
    np.testing.assert_array_equal(costs[np.arange(6), actions], costs.min(axis=1))
    dearer = np.isfinite(costs) & (costs > costs.min(axis=1, keepdims=True))
    assert dearer.any(axis=1).all(), "each table has an action that costs more"
    one, one_costs = policy.predict_with_costs(obs[2])
    assert one == actions[2]
    np.testing.assert_array_equal(one_costs, costs[2])
    with pytest.raises(ValueError, match="only the lookahead planner has action costs"):
        Planner(GreedyPolicy().config, "greedy").decide_batch_with_costs(np.stack(obs))
    bad = np.stack(obs)
    bad[3, 5] = np.nan
    with pytest.raises(ValueError, match="entry 5 is not finite"):
        policy.predict_with_costs(bad)
    empty = policy.predict_with_costs(np.zeros((0, bad.shape[1]), np.float32))
    assert empty[0].shape == (0,) and empty[1].shape == (0, env.action_space.n)


def test_planners_read_the_goal_relative_layout_alike() -> None:
    relative = {"state_layout": "goal_relative"}
    obs_a = np.stack([gym.make(ID).reset(seed=s)[0] for s in range(8)])
    obs_r = np.stack([gym.make(ID, **relative).reset(seed=s)[0] for s in range(8)])
    decided, _ = GreedyPolicy().predict(obs_a)
    assert GreedyPolicy(relative).predict(obs_r)[0].tolist() == decided.tolist()
    with pytest.raises(ValueError, match=r"state observation, \(86,\) or \(batch, 86\)"):
        GreedyPolicy(relative).predict(obs_a)


def test_policies_work_through_wrappers() -> None:
    env = gym.wrappers.RecordEpisodeStatistics(gym.make(ID, n_objects=[4, 4]))
    obs, _ = env.reset(seed=0)
    policy = GreedyPolicy()
    done = False
    info: dict[str, object] = {}
    while not done:
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    assert info["is_success"]
    assert info["episode"]["r"] == pytest.approx(-info["elapsed"])  # type: ignore[index]


def test_bad_policy_arguments_raise() -> None:
    with pytest.raises(ValueError, match="order"):
        PickPlacePolicy(order="sideways")
    with pytest.raises(ValueError, match="depth"):
        LookaheadPolicy(depth=0)
    with pytest.raises(ValueError, match=r"state observation.*float32 of shape \(7,\)"):
        GreedyPolicy().predict(np.zeros(7, dtype=np.float32))
    obs = np.zeros(46, dtype=np.float32)
    obs[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        GreedyPolicy().predict(obs)


def test_policies_take_an_env_wrapped_or_not() -> None:
    relative = gym.make(ID, state_layout="goal_relative", n_objects=[5, 5])
    obs, _ = relative.reset(seed=3)
    expected, _ = GreedyPolicy(config={"state_layout": "goal_relative"}).predict(obs)
    wrapped = gym.wrappers.RecordEpisodeStatistics(relative)
    vector = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                          state_layout="goal_relative", n_objects=[5, 5])  # fmt: skip
    for env in (relative, relative.unwrapped, wrapped, vector):
        policy = GreedyPolicy(env)
        assert policy.config == relative.unwrapped.config
        assert policy.predict(obs)[0] == expected
    assert LookaheadPolicy(relative, depth=1, beam=2).predict(obs)[0] >= 0
    assert PickPlacePolicy(relative, order="greedy").predict(obs)[0] < relative.unwrapped.slots
    with pytest.raises(TypeError, match="not both"):
        GreedyPolicy(relative, config={"state_layout": "goal_relative"})
    with pytest.raises(TypeError, match="forearm_push env"):
        GreedyPolicy(gym.make("CartPole-v1"))


@pytest.mark.parametrize("obs_mode", ["pixels", "state+pixels"])
def test_policies_say_they_need_the_state_observation(obs_mode: str) -> None:
    env = gym.make(ID, obs_mode=obs_mode)
    with pytest.raises(ValueError, match="plans on the state observation.*obs_mode='state'"):
        GreedyPolicy(env)
    obs, _ = env.reset(seed=0)
    policy = GreedyPolicy(config={"obs_mode": obs_mode})
    if obs_mode == "pixels":
        with pytest.raises(ValueError, match=r"state observation.*uint8.*\(84, 84, 3\).*pixel"):
            policy.predict(obs)
        with pytest.raises(ValueError, match="pixel"):
            policy.predict(np.stack([obs, obs]))
    else:
        with pytest.raises(TypeError, match=r"not a dict.*observation\['state'\]"):
            policy.predict(obs)
        assert policy.predict(obs["state"])[0] == GreedyPolicy().predict(obs["state"])[0]
        masked = ActionMaskObservation(gym.make(ID))
        with pytest.raises(TypeError, match=r"not a dict.*observation\['observation'\]"):
            GreedyPolicy().predict(masked.reset(seed=0)[0])
    for bad in (np.zeros(45, np.float32), np.zeros((2, 47)), np.array(["a"] * 46)):
        with pytest.raises(ValueError, match=r"state observation, \(46,\) or \(batch, 46\)"):
            policy.predict(bad)


def test_policies_pickle_and_decide_alike() -> None:
    import copy
    import pickle

    env = gym.make(ID)
    obs = np.stack([env.reset(seed=s)[0] for s in range(6)])
    for policy in (GreedyPolicy(env), PickPlacePolicy(seed=4), LookaheadPolicy(depth=1, beam=2),
                   RandomPolicy(seed=9)):  # fmt: skip
        for again in (pickle.loads(pickle.dumps(policy)), copy.deepcopy(policy)):
            assert type(again) is type(policy) and again.config == policy.config
            assert again.predict(obs)[0].tolist() == policy.predict(obs)[0].tolist()


def _greedy_decision() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=3)
    GreedyPolicy().predict(obs)
    GreedyPolicy().predict(np.stack([obs, obs]))


def test_a_planner_decides_in_a_forked_child_after_its_parent_did() -> None:
    """rayon's global pool does not survive fork: a child forked after its parent ran a
    planner (multiprocessing's default on Linux, the experiment's worker processes) used to
    wait forever on its first decision, and on its first batch of decisions."""
    _greedy_decision()
    code = forked_exit_code(_greedy_decision)
    assert code == 0, f"the forked child's decision: exit code {code}"
