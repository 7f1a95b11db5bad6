"""RLlib on the Rust batch: the masked Dict observation, per-runner seeding, the masked
modules, and PPO on a local Ray cluster of 3 nodes (training, checkpoint, evaluation, the
train command, the docs example). Needs ``pip install ".[rllib]"``; scripts/test.sh runs
these in a second venv, since ray 2.60 pins gymnasium 1.2.2."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

if os.environ.get("FOREARM_PUSH_REQUIRE_RAY"):
    import ray  # scripts/test.sh: these tests must run, not skip
else:
    ray = pytest.importorskip(
        "ray", reason="ray[rllib] is not installed: pip install '.[rllib]' (scripts/test.sh does)"
    )
import torch
from ray.cluster_utils import Cluster
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from agents.config import TrainConfig, TrainConfigError
from agents.evaluate import evaluate
from agents.rllib_train import CHECKPOINT, CONFIG, ppo_config, sb3_recipe
from agents.train import main
from forearm_push import experiment
from forearm_push.registration import SORT_V0
from forearm_push.rllib import (
    MaskedMLP,
    MaskedSlotAttention,
    ModulePolicy,
    make_env,
)
from forearm_push.vector import SortVectorEnv

ROOT = Path(__file__).parent.parent
ENV = {"n_objects": [3, 5], "state_layout": "goal_relative"}
MB = 1024**2


def valid_actions(masks: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.choice(np.flatnonzero(m)) for m in masks], dtype=np.int64)


def test_env_observes_the_batch_masks_in_a_dict() -> None:
    env = make_env({"num_envs": 4, "env": ENV, "reward_scale": 0.1})
    plain = SortVectorEnv(4, ENV, threads=1)
    obs, _ = env.reset(seed=3)
    state, _ = plain.reset(seed=[3 * 4 + i for i in range(4)])
    rng = np.random.default_rng(0)
    ended = False
    for _ in range(40):
        assert obs in env.observation_space
        np.testing.assert_array_equal(obs["action_mask"], env.action_masks().astype(np.float32))
        np.testing.assert_array_equal(obs["observations"], state)
        actions = valid_actions(obs["action_mask"] > 0, rng)
        obs, rewards, terminated, truncated, _ = env.step(actions)
        state, plain_rewards, *_ = plain.step(actions)
        np.testing.assert_allclose(rewards, 0.1 * plain_rewards)
        if (terminated | truncated).any():
            ended = True
            # The next step resets those envs and ignores their action: all are allowed.
            assert obs["action_mask"][terminated | truncated].all()
    assert ended


def test_runner_seed_blocks_replay_single_envs_and_never_overlap() -> None:
    """RLlib resets runner w with seed + w; env i then replays the single env with seed
    (seed + w) * num_envs + i, so runners never share episodes."""
    n = 3
    first: dict[int, list[bytes]] = {}
    for runner_seed in (1, 2):
        env = make_env({"num_envs": n, "env": ENV})
        obs, _ = env.reset(seed=runner_seed)
        again, _ = make_env({"num_envs": n, "env": ENV}).reset(seed=runner_seed)
        np.testing.assert_array_equal(obs["observations"], again["observations"])
        for i in range(n):
            single = gym.make(SORT_V0, config=ENV)
            expected, _ = single.reset(seed=runner_seed * n + i)
            np.testing.assert_array_equal(obs["observations"][i], expected)
        first[runner_seed] = [row.tobytes() for row in obs["observations"]]
    assert not set(first[1]) & set(first[2])


def test_bad_env_config_is_named() -> None:
    with pytest.raises(ValueError, match="num_env"):
        make_env({"num_env": 2})
    with pytest.raises(ValueError, match="not 'pixels'"):
        make_env({"env": {"obs_mode": "pixels"}})
    with pytest.raises(ValueError, match="reward_scale"):
        make_env({"reward_scale": 0.0})


@pytest.mark.parametrize("module_class", [MaskedMLP, MaskedSlotAttention])
def test_modules_sample_only_valid_actions(module_class: type) -> None:
    env = make_env({"num_envs": 16, "env": ENV})
    module = RLModuleSpec(
        module_class=module_class,
        observation_space=env.single_observation_space,
        action_space=env.single_action_space,
        model_config={"net_arch": [32, 32], "embed_dim": 16, "heads": 2, "layers": 1},
    ).build()
    obs, _ = env.reset(seed=0)
    batch = {Columns.OBS: {k: torch.as_tensor(v) for k, v in obs.items()}}
    with torch.no_grad():
        out = module.forward_exploration(batch)
        values = module.compute_values({Columns.OBS: batch[Columns.OBS]})
    dist = module.get_exploration_action_dist_cls().from_logits(out[Columns.ACTION_DIST_INPUTS])
    for _ in range(20):
        actions = dist.sample().numpy()
        assert obs["action_mask"][np.arange(16), actions].all()
    assert values.shape == (16,)
    policy = ModulePolicy(module)
    greedy, _ = policy.predict(obs["observations"], action_masks=obs["action_mask"] > 0)
    assert obs["action_mask"][np.arange(16), greedy].all()


def test_slot_module_is_equivariant_to_slot_order() -> None:
    env = make_env({"num_envs": 4, "env": ENV})
    module = RLModuleSpec(
        module_class=MaskedSlotAttention,
        observation_space=env.single_observation_space,
        action_space=env.single_action_space,
    ).build()
    obs, _ = env.reset(seed=1)
    perm = np.random.default_rng(0).permutation(10)
    objects = obs["observations"][:, :80].reshape(4, 10, 8)
    shuffled = np.concatenate([objects[:, perm].reshape(4, 80), obs["observations"][:, 80:]], 1)
    both = np.concatenate([perm, perm + 10])
    with torch.no_grad():
        logits, moved = (
            module.forward_inference(
                {
                    Columns.OBS: {
                        "observations": torch.as_tensor(o),
                        "action_mask": torch.ones(4, 20),
                    }
                }
            )[Columns.ACTION_DIST_INPUTS]
            for o in (obs["observations"], shuffled)
        )
    torch.testing.assert_close(moved, logits[:, both], atol=1e-5, rtol=1e-5)


def test_rllib_config_errors_name_the_key() -> None:
    with open(ROOT / "configs" / "train" / "rllib_ppo.toml", "rb") as f:
        base = tomllib.load(f)
    for change, message in [
        ({"hyperparameters": {"lr": "fast"}}, "hyperparameters.lr"),
        ({"hyperparameters": {"n_steps": 64}}, "hyperparameters.n_steps"),
        ({"rllib": {"env_runners": 0}}, "rllib.env_runners"),
        ({"rllib": {"reward_scale": -1.0}}, "rllib.reward_scale"),
        ({"normalize": {"rewards": True}}, "normalize"),
    ]:
        data = {**base, **{k: {**base[k], **v} for k, v in change.items()}}
        with pytest.raises(TrainConfigError, match=message):
            TrainConfig.from_dict(data)


def test_the_benchmark_compares_sb3_on_the_same_recipe() -> None:
    rllib = TrainConfig.from_toml(ROOT / "configs" / "train" / "rllib_ppo.toml")
    sb3 = sb3_recipe(rllib)
    assert (sb3.algorithm, sb3.n_envs, sb3.policy, sb3.env) == (
        "maskable_ppo", 16, rllib.policy, rllib.env,
    )  # fmt: skip
    h = rllib.hyperparameters
    assert sb3.hyperparameters["n_steps"] * sb3.n_envs == h["train_batch_size_per_learner"]
    assert sb3.hyperparameters["batch_size"] == h["minibatch_size"]
    assert sb3.hyperparameters["n_epochs"] == h["num_epochs"]
    assert sb3.hyperparameters["learning_rate"] == h["lr"]


def small_config(out: Path, **changes: Any) -> TrainConfig:
    """The shipped recipe cut to 2 runners of 4 envs and 256-step iterations."""
    with open(ROOT / "configs" / "train" / "rllib_ppo.toml", "rb") as f:
        data = tomllib.load(f)
    data.update(n_envs=4, total_timesteps=512, checkpoint_freq=256, out=str(out), env=ENV)
    data["eval"].update(freq=512, episodes=3)
    data["hyperparameters"].update(
        train_batch_size_per_learner=256, minibatch_size=128, num_epochs=2
    )
    data.update(changes)
    return TrainConfig.from_dict(data)


@pytest.fixture(scope="module")
def cluster() -> Iterator[Cluster]:
    """Three Ray nodes of one CPU each on this machine, this process connected."""
    nodes = Cluster(
        initialize_head=True,
        head_node_args={
            "num_cpus": 1,
            "object_store_memory": 100 * MB,
            "include_dashboard": False,
        },
    )
    for _ in range(2):
        nodes.add_node(num_cpus=1, object_store_memory=100 * MB)
    nodes.wait_for_nodes()
    ray.init(address=nodes.address, log_to_driver=False)
    yield nodes
    ray.shutdown()
    nodes.shutdown()


def weights(algo: Any) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in algo.get_module().state_dict().items()}


def test_ppo_trains_with_masks_on_a_three_node_cluster(cluster: Cluster, tmp_path: Path) -> None:
    config = small_config(tmp_path / "rllib_ppo")
    run = Path(config.out)
    runs = []
    for attempt in range(2):
        algo = ppo_config(config).build_algo()
        nodes = algo.env_runner_group.foreach_env_runner(
            lambda runner: ray.get_runtime_context().get_node_id(), local_env_runner=False
        )
        results = [algo.train() for _ in range(2)]
        runs.append((nodes, results[-1]["env_runners"], weights(algo)))
        if attempt == 0:
            algo.save_to_path((run / CHECKPOINT).resolve())
        # The cluster's 3 CPUs hold one algorithm's 2 env runners at a time.
        algo.stop()
    (nodes, stats, trained), (_, stats_again, trained_again) = runs
    assert len(nodes) == 2 and nodes[0] != nodes[1], "the 2 env runners are on 2 nodes"
    assert stats["num_env_steps_sampled_lifetime"] >= 512
    assert stats["num_episodes_lifetime"] > 0
    assert stats["invalid_actions"] == 0, "the masks keep every sampled action valid"
    # Same seed, same cluster: the second run sampled and learned exactly the same.
    assert stats_again["episode_return_mean"] == stats["episode_return_mean"]
    for key, value in trained.items():
        torch.testing.assert_close(trained_again[key], value, rtol=0, atol=0, msg=key)

    (run / CONFIG).write_text(config.to_json())
    reloaded = ModulePolicy.from_checkpoint(run / CHECKPOINT).module.state_dict()
    for key, value in trained.items():
        torch.testing.assert_close(reloaded[key], value, rtol=0, atol=0, msg=key)
    settings = experiment.Settings(
        n_min=3, n_max=4, scenes=2, seed=123, methods=["pick_place"], workers=1,
        out=str(tmp_path / "eval"),
    )  # fmt: skip
    paths = evaluate([run], settings, progress=False)
    with open(paths["episodes"]) as f:
        episodes = [e for e in csv.DictReader(f) if e["method"] == "rllib_ppo"]
    assert len(episodes) == 4
    assert all(e["invalid"] == "0" for e in episodes)
    assert all(int(e["picks"]) + int(e["pushes"]) == int(e["steps"]) for e in episodes)


def test_the_train_command_joins_the_cluster(cluster: Cluster, tmp_path: Path) -> None:
    text = (ROOT / "configs" / "train" / "rllib_ppo.toml").read_text()
    for old, new in {
        "n_envs = 8": "n_envs = 4", "checkpoint_freq = 50_000": "checkpoint_freq = 256",
        "freq = 25_000": "freq = 256", "episodes = 48": "episodes = 2",
        "train_batch_size_per_learner = 1024": "train_batch_size_per_learner = 256",
        "minibatch_size = 256": "minibatch_size = 128", "num_epochs = 5": "num_epochs = 1",
    }.items():  # fmt: skip
        assert old in text
        text = text.replace(old, new)
    (path := tmp_path / "small.toml").write_text(text)
    run = tmp_path / "run"
    main([str(path), "--address", cluster.address, "--total-timesteps", "256", "--out",
          str(run), "--no-progress"])  # fmt: skip
    assert (run / CHECKPOINT / "learner_group").is_dir()
    assert list((run / "checkpoints").iterdir())
    assert list((run / "tb").iterdir()), "TensorBoard logs written"
    record = json.loads((run / "eval" / "evaluations.json").read_text())[-1]
    assert record["invalid_per_episode"] == 0 and record["steps"] >= 256


def test_the_docs_example_runs() -> None:
    # The example starts its own Ray, not the cluster of the fixture (which sets RAY_ADDRESS).
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"} | {"PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(ROOT / "docs" / "examples" / "rllib_ppo.py"), "--iterations", "1"],
        capture_output=True, text=True, env=env, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    agent = next(line for line in done.stdout.splitlines() if line.startswith("rllib_ppo:"))
    assert agent.endswith(" 0 invalid actions"), agent
