"""The command line: demo and bench run end to end."""

from __future__ import annotations

import json
import subprocess
import sys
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


def test_async_bench_runs_when_workers_spawn() -> None:
    # "spawn" is macOS's default, and importing torchrl makes it the default anywhere.
    code = (
        "import multiprocessing as mp; mp.set_start_method('spawn');"
        "from forearm_push.bench import async_env; assert async_env(3, 2, 0.05) > 0"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
