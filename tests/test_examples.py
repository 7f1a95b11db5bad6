"""The scripts of docs/examples run to the end on a tiny budget: they train, then evaluate the
trained policy and random valid actions on the same held-out scenes."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from forearm_push.experiment import Settings, describe, evaluate
from forearm_push.policies import RandomPolicy

EXAMPLES = Path(__file__).resolve().parent.parent / "docs" / "examples"
LINE = re.compile(
    r"^(\w+): (\d+\.\d) s mean completion time over (\d+) scenes, (\d+)% sorted, "
    r"(\d+) invalid actions$",
    re.MULTILINE,
)


@pytest.mark.parametrize(
    ("script", "budget"),
    [
        ("sb3_maskable_ppo.py", ["--timesteps", "256", "--envs", "2"]),
        ("torchrl_ppo.py", ["--frames", "256", "--batch", "128", "--envs", "2"]),
        ("cleanrl_ppo.py", ["--total-timesteps", "256", "--num-envs", "2", "--num-steps", "128"]),
    ],
)
def test_example_trains_and_evaluates(script: str, budget: list[str]) -> None:
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *budget, "--eval-scenes", "1"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    results = {m[0]: m[1:] for m in LINE.findall(run.stdout)}
    assert set(results) == {script.removesuffix(".py"), "random"}, run.stdout
    for time, scenes, _, invalid in results.values():
        assert float(time) > 0
        assert int(scenes) == 4  # one scene per count, n = 3..6
        assert int(invalid) == 0  # masks: never an invalid action
    # The random baseline ran on the held-out scenes: a pure function of their seeds and of
    # the observations (the examples' goal-relative state).
    env = {"task": {"state_layout": "goal_relative"}}
    settings = Settings(n_min=3, n_max=6, scenes=1, seed=2_000_000, config=env)
    assert describe("random", evaluate(RandomPolicy(env), "random", settings)) in run.stdout
