"""Sort-v1: the arm's footprint as the pusher, in the sweep pose the search chose."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from forearm_push import ConfigError, load_config
from forearm_push._core import UR5, SortCore
from forearm_push.cli import main
from forearm_push.config import config_dict
from forearm_push.registration import SORT_V0, SORT_V1, V1_OVERRIDES
from forearm_push.sweep_pose import FAILURE_LIMIT, WIDTH_TIE

ROOT = Path(__file__).resolve().parents[1]


def test_configs_v1_toml_holds_the_registered_overrides() -> None:
    table = tomllib.loads((ROOT / "configs" / "v1.toml").read_text())
    flat = {f"{s}.{k}": v for s, keys in table.items() for k, v in keys.items()}
    assert flat == V1_OVERRIDES
    v1 = config_dict(gym.make(SORT_V1).unwrapped.config)
    v0 = config_dict(gym.make(SORT_V0).unwrapped.config)
    assert v1["push"]["model"] == "arm" and v0["push"]["model"] == "paper"
    assert (v0["timing"]["sweep_roll"], v0["timing"]["sweep_tilt"]) == (0.0, 0.0)


def test_a_config_or_an_override_wins_over_sort_v1s_defaults(tmp_path: Path) -> None:
    mine = tmp_path / "my.toml"
    mine.write_text("[timing]\npush_height = 0.05\n")
    for config in (mine, str(mine), {"timing": {"push_height": 0.05}},
                   {"timing.push_height": 0.05}):  # fmt: skip
        cfg = config_dict(gym.make(SORT_V1, config=config).unwrapped.config)
        assert (cfg["timing"]["push_height"], cfg["push"]["model"]) == (0.05, "arm"), config
    for made in (
        gym.make(SORT_V1, push_height=0.05).unwrapped,
        gym.make_vec(SORT_V1, 2, vectorization_mode="vector_entry_point", push_height=0.05),
    ):
        cfg = config_dict(made.config)
        assert (cfg["timing"]["push_height"], cfg["push"]["model"]) == (0.05, "arm")
    for config in ({"push": {"model": "paper"}}, {"push.model": "paper"}):
        vec = gym.make_vec(SORT_V1, 2, vectorization_mode="vector_entry_point", config=config)
        assert config_dict(vec.config)["push"]["model"] == "paper"
    assert config_dict(gym.make(SORT_V1, model="paper").unwrapped.config)["push"]["model"] == (
        "paper"
    )
    # A Config holds every key: it is taken as it is.
    paper = config_dict(gym.make(SORT_V1, config=load_config()).unwrapped.config)
    assert paper == config_dict(load_config())


def test_the_arm_touches_one_object_where_the_block_sweeps_three() -> None:
    # Object 1 pushed along +y toward its goal; objects 0 and 2 beside its line, within the
    # block's 0.32 m but off the side of the arm's footprint that trails the tool.
    positions = np.array([[-0.28, -0.15], [-0.40, -0.15], [-0.22, -0.08]])
    colors = np.array([0, 1, 0])
    goals = np.array([[-0.40, -0.30], [-0.40, 0.20]])
    moved = {}
    for name, overrides in (("v0", {}), ("v1", V1_OVERRIDES)):
        core = SortCore(load_config(**overrides))
        core.reset_to(positions, colors, goals, 0)
        before = core.positions  # as stored: float32-rounded
        outcome = core.predict(core.slots + 1)
        assert outcome["action_valid"], outcome
        moved[name] = outcome["moved"]
        after = outcome["positions"]
        # The pushed object goes toward its goal either way.
        assert after[1, 1] - positions[1, 1] > 0.2
        if name == "v1":
            np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    assert moved == {"v0": [0, 1, 2], "v1": [1]}


def test_an_unknown_push_model_is_refused_by_name() -> None:
    with pytest.raises(ConfigError, match="model"):
        gym.make(SORT_V0, **{"push.model": "block"})


def test_sweep_pose_command_writes_its_report(tmp_path: Path) -> None:
    assert main(["sweep-pose", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "sweep_pose.json").read_text())
    chosen, paper = report["chosen"], report["paper"]
    assert (paper["roll"], paper["tilt"], paper["push_height"]) == (0.0, 0.0, 0.07)
    timing = config_dict(gym.make(SORT_V1).unwrapped.config)["timing"]
    assert chosen["push_height"] == timing["push_height"]
    assert math.isclose(chosen["roll"], timing["sweep_roll"], abs_tol=1e-12)
    assert math.isclose(chosen["tilt"], timing["sweep_tilt"], abs_tol=1e-12)
    # The paper's pose puts only the wrist cluster in the band.
    assert paper["forearm_pushes"] == 0 and "forearm_link" not in paper["links"]
    # The 3D screen: every pose wider than the chosen one by more than the tie tips cylinders
    # over (or drops them) in more of its pushes than the limit allows, the
    # slanted forearm poses in a fifth of them or more; the chosen pose does not.
    screened = [c for c in report["candidates"] if "screen" in c]
    assert len(screened) > 100
    wider = [c for c in screened if c["median_width"] > chosen["median_width"] + WIDTH_TIE]
    assert wider and all(c["screen"]["pushes"] >= 20 for c in wider)
    assert all(c["failure_rate"] > FAILURE_LIMIT for c in wider)
    forearm = [c for c in screened if c["forearm_pushes"] >= 100]
    assert forearm and all(c["failure_rate"] >= 0.2 for c in forearm)
    assert chosen["failure_rate"] <= FAILURE_LIMIT and chosen["screen"]["pushes"] >= 20
    assert (tmp_path / "sweep_pose.md").read_text().startswith("# The sweep pose of Sort-v1")
    committed = json.loads((ROOT / "docs" / "v1" / "sweep_pose.json").read_text())
    assert committed == report


def test_the_sweep_screen_counts_3d_pushes_and_refuses_bad_input() -> None:
    cfg = load_config()
    ur5 = UR5(cfg)
    upright = np.array([[0.07, 0.0, 0.0]])
    (screen,) = ur5.sweep_screen(upright, 1, cfg)
    assert screen["pushes"] > 0 and screen["failed"] == screen["toppled"] == 0
    assert screen["failure_rate"] == 0.0
    assert ur5.sweep_screen(upright, 0, cfg) == [
        {"pushes": 0, "toppled": 0, "fallen": 0, "failed": 0, "failure_rate": None}
    ]
    with pytest.raises(ValueError, match="scenes = -1"):
        ur5.sweep_screen(upright, -1, cfg)
    with pytest.raises(ValueError, match=r"candidates must be a finite \(k, 3\) array.*\[1, 2\]"):
        ur5.sweep_screen(np.zeros((1, 2)), 1, cfg)
    with pytest.raises(ValueError, match="candidates must be a finite"):
        ur5.sweep_screen(np.array([[0.07, math.nan, 0.0]]), 1, cfg)
