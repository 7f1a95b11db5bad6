"""The exhaustive search for an episode's best plan: exact on the env's own model, no worse
than any method on the experiment's scenes, and bad budgets named."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym
import pytest

from forearm_push._core import MAX_OPTIMUM_NODES, optimum
from forearm_push.cli import main
from forearm_push.registration import SORT_V0


def table(n: int, seed: int) -> gym.Env:
    env = gym.make(SORT_V0, n_objects=[n, n])
    env.reset(seed=seed)
    return env


def test_the_best_plan_replays_in_the_env_at_its_cost() -> None:
    for n, seed in [(3, 3000), (4, 4001)]:
        env = table(n, seed)
        t = env.unwrapped
        found = optimum(t.config, t.get_state())
        assert found["closed"] and found["lower_bound"] == found["cost"]
        assert found["termination"] == "success" and found["nodes"] >= 1
        for k, a in enumerate(found["plan"]):
            _, _, terminated, truncated, info = env.step(a)
            assert terminated == (k == len(found["plan"]) - 1) and not truncated
        assert info["is_success"] and info["elapsed"] == found["cost"]


def test_a_small_budget_gives_a_bracket() -> None:
    t = table(6, 6000).unwrapped
    exact = optimum(t.config, t.get_state())
    cut = optimum(t.config, t.get_state(), 3)
    assert exact["closed"] and not cut["closed"] and cut["nodes"] == 3
    assert cut["lower_bound"] < exact["cost"] <= cut["cost"]


def test_bad_budgets_and_ended_episodes_raise_naming_them() -> None:
    env = table(3, 3000)
    t = env.unwrapped
    for bad in (0, -1, MAX_OPTIMUM_NODES + 1):
        with pytest.raises(ValueError, match=f"max_nodes = {bad}"):
            optimum(t.config, t.get_state(), bad)
    for a in optimum(t.config, t.get_state())["plan"]:
        env.step(a)
    with pytest.raises(ValueError, match="episode has ended"):
        optimum(t.config, t.get_state())
    other = gym.make(SORT_V0, config={"scene": {"max_objects": 4}}, n_objects=[3, 3]).unwrapped
    with pytest.raises(ValueError, match="slots"):
        optimum(other.config, t.get_state())


def test_the_experiment_adds_the_optimum_on_the_same_scenes(tmp_path: Path) -> None:
    out = tmp_path / "opt"
    settings = tmp_path / "opt.toml"
    settings.write_text(
        'n_min = 3\nn_max = 4\nscenes = 2\nmethods = ["pick_place", "greedy", "lookahead", '
        f'"mcts"]\nmcts_simulations = 20\noptimum_nodes = 100000\nworkers = 1\nout = "{out}"\n'
    )
    assert main(["experiment", "--settings", str(settings), "--no-progress"]) == 0
    episodes = list(csv.DictReader((out / "episodes.csv").read_text().splitlines()))
    times: dict[tuple[str, str], dict[str, float]] = {}
    for e in episodes:
        times.setdefault((e["n"], e["scene"]), {})[e["method"]] = float(e["time"])
    assert len(times) == 4
    for scene, by_method in times.items():
        assert set(by_method) == {"pick_place", "greedy", "lookahead", "mcts", "optimum"}
        best = by_method.pop("optimum")
        assert all(best <= t for t in by_method.values()), (scene, best, by_method)
    searched = list(csv.DictReader((out / "optimum.csv").read_text().splitlines()))
    assert [(r["n"], r["scene"]) for r in searched] == [("3", "0"), ("3", "1"), ("4", "0"),
                                                         ("4", "1")]  # fmt: skip
    assert all(r["closed"] == "True" and r["lower_bound"] == r["cost"] for r in searched)
    summary = list(csv.DictReader((out / "optimum_summary.csv").read_text().splitlines()))
    assert [r["n"] for r in summary] == ["3", "4", "avg"]
    for r in summary:
        assert float(r["best_plan_reduction"]) == pytest.approx(float(r["reduction_bound"]))
        assert float(r["best_plan_reduction"]) >= float(r["mcts_reduction"])
        low, high = float(r["best_plan_reduction_ci_low"]), float(r["best_plan_reduction_ci_high"])
        assert low <= float(r["best_plan_reduction"]) <= high
    results = list(csv.DictReader((out / "results.csv").read_text().splitlines()))
    assert {r["method"] for r in results} >= {"optimum", "mcts"}
