"""The command line: demo and bench run end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from forearm_push.cli import main


def test_demo_runs_an_episode(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--seed", "3", "--n-objects", "4"]) == 0
    out = capsys.readouterr().out
    assert "completion time" in out and "objects" in out


def test_bench_writes_its_numbers(tmp_path: Path) -> None:
    path = tmp_path / "bench.json"
    args = ["bench", "--counts", "3", "--num-envs", "4", "--seconds", "0.05", "--json", str(path)]
    assert main(args) == 0
    result = json.loads(path.read_text())
    (row,) = result["rows"]
    assert row["n"] == 3
    for key, value in row.items():
        assert value > 0, key
    assert set(result["overheads"]) >= {"env_overhead_us", "vector_per_env_step_us_n64"}
