"""The experiment command end to end on a tiny setting."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest

from forearm_push.cli import main
from forearm_push.experiment import METHODS, Settings, describe, evaluate, run
from forearm_push.policies import GreedyPolicy


def test_experiment_writes_valid_outputs(tmp_path: Path) -> None:
    out = tmp_path / "exp"
    code = main([
        "experiment", "--scenes", "2", "--n-min", "3", "--n-max", "4",
        "--workers", "2", "--out", str(out), "--no-progress",
    ])  # fmt: skip
    assert code == 0
    rows = list(csv.DictReader((out / "results.csv").read_text().splitlines()))
    assert {(r["method"], r["n"]) for r in rows} == {(m, str(n)) for m in METHODS for n in (3, 4)}
    for r in rows:
        assert float(r["time_ci_low"]) <= float(r["time_mean"]) <= float(r["time_ci_high"])
        assert float(r["success_rate"]) == 1.0
    episodes = list(csv.DictReader((out / "episodes.csv").read_text().splitlines()))
    assert len(episodes) == len(METHODS) * 2 * 2
    pp = [e for e in episodes if e["method"] == "pick_place"]
    assert all(int(e["picks"]) == int(e["n"]) and int(e["pushes"]) == 0 for e in pp)
    summary = json.loads((out / "results.json").read_text())
    assert set(summary["average_reduction_vs_pick_place"]) == set(METHODS) - {"pick_place"}
    png = (out / "completion_time.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_same_scenes_for_every_method(tmp_path: Path) -> None:
    import gymnasium as gym

    from forearm_push.experiment import scene_seed
    from forearm_push.registration import SORT_V0

    settings = Settings()
    tables = []
    for _ in range(2):
        env = gym.make(SORT_V0, n_objects=[5, 5]).unwrapped
        env.reset(seed=scene_seed(settings, 5, 1))
        tables.append(env.positions.tobytes())
    assert tables[0] == tables[1]


def test_bad_settings_fail_naming_the_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("scenes = 3\nscenez = 4\n")
    with pytest.raises(ValueError, match="scenez"):
        Settings.from_toml(path)
    path.write_text("n_min = 5\nn_max = 3\n")
    with pytest.raises(ValueError, match="n_min"):
        Settings.from_toml(path)


def test_shipped_settings_files_are_valid() -> None:
    root = Path(__file__).resolve().parents[1] / "configs" / "experiments"
    assert Settings.from_toml(root / "default.toml") == Settings()
    paper = Settings.from_toml(root / "paper_scale.toml")
    assert paper.scenes == 100 and paper.methods == Settings().methods
    mcts = Settings.from_toml(root / "mcts.toml")
    assert mcts.scenes == 100 and "mcts" in mcts.methods and mcts.budgets
    assert "mcts" not in Settings().methods, "the default experiment stays fast"
    for name in ("optimum.toml", "optimum_large.toml"):
        optimum = Settings.from_toml(root / name)
        assert optimum.optimum_nodes and optimum.seed == mcts.seed and "mcts" in optimum.methods


@pytest.mark.parametrize("text, key", [("mcts_simulations = 0", "mcts_simulations"),
                                       ("budgets = [10, -1]", "budgets"),
                                       ("budgets = 10", "budgets"),
                                       ("budget_scenes = 0", "budget_scenes"),
                                       ("optimum_nodes = -1", "optimum_nodes"),
                                       ("optimum_nodes = 2.5", "optimum_nodes"),
                                       ("optimum_nodes = 1000000000", "optimum_nodes"),
                                       ('optimum_nodes = 9\nmethods = ["greedy"]',
                                        "optimum_nodes")])  # fmt: skip
def test_bad_mcts_settings_fail_naming_the_key(tmp_path: Path, text: str, key: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(ValueError, match=key):
        Settings.from_toml(path)


def test_budget_curve_is_written(tmp_path: Path) -> None:
    out = tmp_path / "curve"
    code = main([
        "experiment", "--scenes", "2", "--n-min", "3", "--n-max", "4", "--methods",
        "pick_place", "mcts", "--budgets", "5", "20", "--workers", "1", "--out", str(out),
        "--no-progress",
    ])  # fmt: skip
    assert code == 0
    rows = list(csv.DictReader((out / "budget_curve.csv").read_text().splitlines()))
    assert [(r["budget"], r["n"]) for r in rows] == [
        (b, n) for b in ("5", "20") for n in ("3", "4", "avg")
    ]
    for r in rows:
        assert float(r["decision_ms"]) > 0 and float(r["success_rate"]) == 1.0
        assert 0 < float(r["reduction_vs_pick_place"]) < 1
    # The budget of the main run's mcts (100) is not the curve's: its episodes are its own.
    episodes = list(csv.DictReader((out / "episodes.csv").read_text().splitlines()))
    assert {e["method"] for e in episodes} == {"pick_place", "mcts"}
    assert (out / "budget_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_runs_a_policy_on_the_experiment_scenes() -> None:
    settings = Settings(n_min=3, n_max=4, scenes=2, methods=["greedy"], workers=1)
    episodes = evaluate(GreedyPolicy(), "greedy", settings)
    assert episodes == run(settings, progress=False)
    assert [(e.n, e.scene) for e in episodes] == [(3, 0), (3, 1), (4, 0), (4, 1)]
    mean = sum(e.time for e in episodes) / 4
    assert describe("greedy", episodes) == (
        f"greedy: {mean:.1f} s mean completion time over 4 scenes, 100% sorted, 0 invalid actions"
    )


@pytest.mark.parametrize(
    "folder, settings_file",
    [
        ("docs/experiment", "results.json"),
        ("docs/experiment/v1", "results.json"),
        ("docs/experiment/mcts", "results.json"),
        ("docs/validate/v0", "summary.json"),
        ("docs/validate/v1", "summary.json"),
    ],
)
def test_the_shipped_results_are_what_the_code_gives(
    folder: str, settings_file: str, tmp_path: Path
) -> None:
    # The first two scenes of every count, rerun with the shipped run's settings, give its
    # episodes bit for bit (the validation's under both executions, with their endings):
    # a change that moves the results must regenerate them.
    from forearm_push import validate

    root = Path(__file__).resolve().parents[1]
    shipped = json.loads((root / folder / settings_file).read_text())["settings"]
    known = {f.name for f in dataclasses.fields(Settings)}
    shipped = {k: v for k, v in shipped.items() if k in known}
    config = shipped["config"] and str(root / shipped["config"])
    settings = Settings(**{**shipped, "scenes": 2, "config": config, "out": str(tmp_path)})
    if settings_file == "summary.json":
        runs = validate.run(settings, progress=False)
        ended = [(r.execution, r.episode, r.termination) for r in runs]
    else:
        ended = [("", e, "") for e in run(settings, progress=False)]
    got = {(x, e.method, e.n, e.scene): (e, end) for x, e, end in ended}
    with open(root / folder / "episodes.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(r["scene"]) < 2]
    counts = settings.n_max - settings.n_min + 1
    executions = len({x for x, _, _ in ended})
    assert len(got) == len(rows) == len(settings.methods) * counts * 2 * executions
    for r in rows:
        key = (r.get("execution", ""), r["method"], int(r["n"]), int(r["scene"]))
        e, termination = got[key]
        saved = (float(r["start_heuristic"]), float(r["time"]), r["success"] == "True",
                 int(r["picks"]), int(r["pushes"]), int(r["invalid"]), int(r["steps"]),
                 r.get("termination", ""))  # fmt: skip
        assert (e.start_heuristic, e.time, e.success, e.picks, e.pushes, e.invalid, e.steps,
                termination) == saved, key  # fmt: skip
