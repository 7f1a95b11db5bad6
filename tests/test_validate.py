"""forearm-push validate: the recorded prediction and execution replay exactly, the in-goal
agreement is computed right, and the run is deterministic."""

from __future__ import annotations

import csv
import gzip
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from forearm_push import experiment as exp
from forearm_push import validate as val
from forearm_push.cli import main
from forearm_push.registration import SORT_V0

SETTINGS = exp.Settings(n_min=3, n_max=4, scenes=2, methods=["pick_place", "greedy"], workers=1)


def read_csv(path: Path) -> list[dict[str, str]]:
    with (gzip.open if path.suffix == ".gz" else open)(path, "rt", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return val.main(SETTINGS, tmp_path_factory.mktemp("validate"), progress=False)


def test_recorded_prediction_and_execution_replay(outputs: dict[str, Path]) -> None:
    rows = read_csv(outputs["pushes"])
    episodes = [e for e in read_csv(outputs["episodes"]) if e["execution"] == "3d"]
    assert {r["kind"] for r in rows} == {"pick", "push"}
    assert len(episodes) == 2 * 2 * 2
    steps: dict[tuple[str, int, int], dict[int, list[dict[str, str]]]] = {}
    for r in rows:
        key = (r["method"], int(r["n"]), int(r["scene"]))
        steps.setdefault(key, {}).setdefault(int(r["step"]), []).append(r)
    for e in episodes:
        n, k = int(e["n"]), int(e["scene"])
        assert e["invalid"] == "0"
        mine = steps[(e["method"], n, k)]
        assert sorted(mine) == list(range(1, int(e["steps"]) + 1))
        env = gym.make(SORT_V0, execution="3d", n_objects=[n, n])
        env.reset(seed=exp.scene_seed(SETTINGS, n, k))
        table: Any = env.unwrapped
        for step in sorted(mine):
            objects = mine[step]
            assert [int(r["object"]) for r in objects] == list(range(n))
            assert sum(r["role"] != "other" for r in objects) == 1
            action = int(objects[0]["action"])
            start = table.positions.copy()
            predicted = table.predict(action)["positions"]
            _, _, _, _, info = env.step(action)
            for i, r in enumerate(objects):
                assert (float(r["start_x"]), float(r["start_y"])) == tuple(start[i])
                assert (float(r["pred_x"]), float(r["pred_y"])) == tuple(predicted[i])
                assert (float(r["exec_x"]), float(r["exec_y"])) == tuple(table.positions[i])
                touched = {
                    f"{c['link']}:{c['motion']}" for c in info["contacts"] if c["object"] == i
                }
                assert set(r["contacts"].split()) == touched
            assert sum(r["exec_in_goal"] == "True" for r in objects) == info["sorted"]
        assert info["termination"] == e["termination"]


def test_summary_matches_the_rows(outputs: dict[str, Path]) -> None:
    summary = json.loads(outputs["summary"].read_text())
    rows = read_csv(outputs["pushes"])
    # In 2D, execution is the prediction's own computation.
    assert summary["check_2d_max_error_mm"] == 0
    pushes = summary["methods"]["all"]["pushes"]
    pushed = [1000 * float(r["error"]) for r in rows if r["role"] == "pushed"]
    assert pushes["count"] == len(pushed) > 0
    assert pushes["pushed_error_mm"]["median"] == pytest.approx(np.median(pushed))
    assert pushes["pushed_error_mm"]["max"] == pytest.approx(max(pushed))
    assert summary["methods"]["pick_place"]["pushes"]["count"] == 0
    for method in SETTINGS.methods:
        for execution in val.EXECUTIONS:
            ep = summary["methods"][method]["episodes"][execution]
            assert ep["episodes"] == 4 and sum(ep["terminations"].values()) == 4
            failed = 4 - ep["terminations"].get("success", 0)
            assert sum(ep["failures_by_last_action"].values()) == failed
    for execution in val.EXECUTIONS:
        base = summary["methods"]["pick_place"]["episodes"][execution]
        assert base["reduction_vs_pick_place"]["reduction"] in (0.0, None)
        assert base["reduction_vs_pick_place"]["episodes"] == base["terminations"].get("success", 0)
    assert outputs["png"].stat().st_size > 0


def record(pred_in: bool, exec_in: bool, role: str = "other", moved: bool = True) -> val.Record:
    return val.Record(
        "greedy", 3, 0, 1, 13, "push", 0, role, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        moved, False, pred_in, exec_in, "wrist_3_link:sweep wrist_3_link:lift",
    )  # fmt: skip


def test_in_goal_agreement_on_a_constructed_case() -> None:
    goals = np.array([[-0.4, 0.0], [-0.4, 0.3]])
    positions = np.array([[-0.4, 0.1], [-0.4, 0.1001], [-0.4, 0.25], [-0.4, 0.0]])
    colors = np.array([0, 0, 1, 1])
    assert val.in_goal(positions, colors, goals, 0.1).tolist() == [True, False, True, False]
    records = [
        record(True, True, "pushed"),
        record(True, False),
        record(False, True),
        record(False, False),
        record(False, False, moved=False),
    ]
    got = val.agreement(records)
    assert got == {
        "count": 5,
        "percent": 60.0,
        "predicted_in_executed_out": 1,
        "predicted_out_executed_in": 1,
    }
    summary = val.action_summary(records)["pushes"]
    assert summary["count"] == 1
    assert summary["in_goal_agreement"]["pushed"]["percent"] == 100.0
    assert summary["in_goal_agreement"]["others_moved"]["percent"] == pytest.approx(100 / 3)
    assert summary["others_moved"]["in_prediction"] == 3
    assert summary["contact_links"] == {"wrist_3_link": 1}
    assert summary["contact_motions"] == {"lift": 1, "sweep": 1}
    assert summary["contact_links_outside_sweep"] == {"wrist_3_link": 1}
    assert summary["with_contact_outside_sweep"] == 1


def test_the_pushed_error_splits_along_and_across_the_push() -> None:
    r = replace(record(True, True, "pushed"), pred_x=0.1, exec_x=0.06, exec_y=0.01)
    short, side = val._along_push([r, replace(r, pred_x=0.0005)])
    assert short == [pytest.approx(0.04)] and side == [pytest.approx(0.01)]


def test_a_second_run_writes_a_bit_identical_summary(
    outputs: dict[str, Path], tmp_path: Path
) -> None:
    again = val.main(replace(SETTINGS, workers=2), tmp_path, progress=False)
    assert again["summary"].read_bytes() == outputs["summary"].read_bytes()
    assert again["pushes"].read_bytes() == outputs["pushes"].read_bytes()


def test_the_command_line_runs_it(tmp_path: Path) -> None:
    args = ["validate", "--scenes", "1", "--n-min", "3", "--n-max", "3", "--methods", "greedy"]
    assert main([*args, "--out", str(tmp_path), "--no-progress", "--workers", "1"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert list(summary["methods"]) == ["greedy", "all"]
    assert summary["settings"]["scenes"] == 1
