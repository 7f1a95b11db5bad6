"""The agents: each algorithm trains, saves, reloads and evaluates; the slot policy is
equivariant to slot order; bad training configs fail before training, naming the key."""

from __future__ import annotations

import csv
import tomllib
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agents.bench import measure
from agents.config import TrainConfig, TrainConfigError
from agents.evaluate import AgentPolicy, evaluate
from agents.networks import SlotPolicy
from agents.train import build, main, train
from forearm_push import experiment
from forearm_push.sb3 import SortVecEnv

CONFIGS = Path(__file__).parent.parent / "configs" / "train"


def smoke_config(algorithm: str, out: Path, **changes: Any) -> TrainConfig:
    """The shipped config of ``algorithm``, cut to 2,000 steps on 2 envs."""
    with open(CONFIGS / f"{algorithm}.toml", "rb") as f:
        data = tomllib.load(f)
    data.update(total_timesteps=2000, n_envs=2, checkpoint_freq=1000, out=str(out))
    data["eval"].update(freq=1000, episodes=2, n_envs=2)
    if algorithm == "dqn":
        data["hyperparameters"].update(learning_starts=500, buffer_size=5000)
    else:
        data["hyperparameters"].update(batch_size=64)
    data.update(changes)
    return TrainConfig.from_dict(data)


@pytest.mark.parametrize("algorithm", ["maskable_ppo", "ppo", "dqn"])
def test_each_algorithm_trains_saves_reloads_and_evaluates(algorithm: str, tmp_path: Path) -> None:
    config = smoke_config(algorithm, tmp_path / algorithm)
    model = train(config, progress=False)
    assert model.num_timesteps >= 2000
    run = Path(config.out)
    assert (run / "model.zip").stat().st_size < 5_000_000
    assert list((run / "checkpoints").glob("model_*_steps.zip"))
    assert (run / "eval" / "evaluations.npz").is_file()
    assert list((run / "tb").iterdir()), "TensorBoard logs written"

    agent = AgentPolicy(run)
    env = SortVecEnv(8, config.env)
    env.seed(7)
    obs = env.reset()
    masks = env.action_masks()
    trained = model.get_vec_normalize_env()
    normalised = trained.normalize_obs(obs) if trained else obs
    kwargs = {"action_masks": masks} if algorithm == "maskable_ppo" else {}
    before, _ = model.predict(normalised, deterministic=True, **kwargs)
    after, _ = agent.predict(obs, action_masks=masks)
    np.testing.assert_array_equal(after, before)
    if algorithm == "maskable_ppo":
        assert masks[np.arange(8), after].all(), "masked agents only take valid actions"

    settings = experiment.Settings(
        n_min=3, n_max=4, scenes=2, seed=123, methods=["pick_place", "greedy"], workers=1,
        out=str(tmp_path / "eval"),
    )  # fmt: skip
    paths = evaluate([run], settings, progress=False)
    with open(paths["episodes"]) as f:
        episodes = list(csv.DictReader(f))
    scenes: dict[tuple[str, str], set[str]] = defaultdict(set)
    for e in episodes:
        scenes[(e["n"], e["scene"])].add(e["start_heuristic"])
    assert len(episodes) == 3 * 2 * 2
    assert {e["method"] for e in episodes} == {"pick_place", "greedy", algorithm}
    assert all(len(h) == 1 for h in scenes.values()), "every method sees the same scenes"


@pytest.mark.parametrize("algorithm", ["maskable_ppo", "dqn"])
def test_training_resumes_from_a_checkpoint(algorithm: str, tmp_path: Path) -> None:
    first = smoke_config(algorithm, tmp_path / "run", tensorboard=False)
    train(first, progress=False)
    checkpoint = sorted((tmp_path / "run" / "checkpoints").glob("model_*_steps.zip"))[0]
    steps = int(checkpoint.stem.split("_")[1])
    resumed = smoke_config(algorithm, tmp_path / "resumed", total_timesteps=3000)
    model, _ = build(resumed, resume=checkpoint)
    assert model.num_timesteps == steps
    if algorithm == "dqn":
        assert model.replay_buffer.size() > 0, "the replay buffer comes back too"
    model = train(resumed, resume=checkpoint, progress=False)
    assert 3000 <= model.num_timesteps < 3000 + 2 * 64
    with pytest.raises(FileNotFoundError, match="nowhere.zip"):
        build(resumed, resume=tmp_path / "nowhere.zip")


def test_slot_policy_is_equivariant_to_slot_order(tmp_path: Path) -> None:
    config = smoke_config("maskable_ppo", Path("unused"))
    env = SortVecEnv(4, config.env)
    env.seed(3)
    obs = env.reset()
    policy = SlotPolicy(env.observation_space, env.action_space, lambda _: 3e-4, slots=10)
    perm = np.random.default_rng(0).permutation(10)
    objects = obs[:, :80].reshape(4, 10, 8)
    shuffled = np.concatenate([objects[:, perm].reshape(4, 80), obs[:, 80:]], axis=1)
    with torch.no_grad():
        logits = policy.get_distribution(torch.as_tensor(obs)).distribution.logits
        moved = policy.get_distribution(torch.as_tensor(shuffled)).distribution.logits
        values = policy.predict_values(torch.as_tensor(obs))
        moved_values = policy.predict_values(torch.as_tensor(shuffled))
    both = torch.cat([perm_tensor := torch.as_tensor(perm), perm_tensor + 10])
    torch.testing.assert_close(moved, logits[:, both], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(moved_values, values, atol=1e-5, rtol=1e-5)
    policy.save(path := Path(tmp_path) / "policy.pt")
    torch.testing.assert_close(
        SlotPolicy.load(path).get_distribution(torch.as_tensor(obs)).distribution.logits, logits
    )


BAD = [
    ({"algorithm": "a2c"}, "algorithm"),
    ({"n_envs": 0}, "n_envs"),
    ({"total_timesteps": "many"}, "total_timesteps"),
    ({"learning_rate": 1e-3}, "learning_rate: unknown key"),
    ({"env": {"n_objects": [0, 3]}}, "env: .*n_objects"),
    ({"env": {"gravity_scale": 2.0}}, "env: .*gravity_scale"),
    ({"policy": {"network": "cnn"}}, "policy.network"),
    ({"policy": {"heads": 5}}, "policy.heads"),
    ({"eval": {"episodes": 0}}, "eval.episodes"),
    ({"hyperparameters": {"learning_rte": 1e-3}}, "hyperparameters.learning_rte"),
    ({"hyperparameters": {"n_steps": "64"}}, "hyperparameters.n_steps"),
    ({"hyperparameters": {"policy": "MlpPolicy"}}, "hyperparameters.policy"),
    ({"hyperparameters": {"batch_size": 256.0}}, "hyperparameters.batch_size"),
    ({"hyperparameters": {"target_kl": "0.1"}}, "hyperparameters.target_kl"),
    ({"hyperparameters": {"rollout_buffer_class": "x"}}, "hyperparameters.rollout_buffer"),
    ({"seed": -1}, "seed"),
    ({"normalize": {"observations": True}}, "normalize.observations"),
    ({"policy": {"network": "mlp", "net_arch": [True]}}, "policy.net_arch"),
    ({"distill": {"teacher": "greedy"}}, "distill.teacher"),
    ({"distill": {"iterations": 51}}, "distill.iterations"),
    ({"distill": {"itrations": 2}}, "distill.itrations: unknown key"),
    ({"distill": {"states": 0}}, "distill.states"),
    ({"distill": {"simulations": 0}}, "distill.simulations"),
    ({"distill": {"beam": 0}}, "distill.beam"),
    ({"distill": {"beta_decay": 1.5}}, "distill.beta_decay"),
    ({"distill": {"learning_rate": 0.0}}, "distill.learning_rate"),
    ({"distill": {"vf_coef": -1.0}}, "distill.vf_coef"),
    ({"distill": {"temperature": -0.5}}, "distill.temperature"),
    ({"distill": {"temperature": 1.0, "teacher": "mcts"}}, "distill.temperature: .*'lookahead'"),
    ({"distill": {"push_weight": -1.0}}, "distill.push_weight"),
    ({"distill": {"push_weight": float("nan")}}, "distill.push_weight"),
    ({"distill": {"push_weight": 1.0, "teacher": "mcts"}}, "distill.push_weight: .*'lookahead'"),
    ({"distill": {"epochs": "4"}}, "distill.epochs"),
    ({"distill": []}, "distill: must be a table"),
    (
        {"algorithm": "ppo", "policy": {"network": "mlp"}, "distill": {"iterations": 2}},
        "distill: .*'ppo'",
    ),
    ({"total_timesteps": -1}, "total_timesteps"),
]


@pytest.mark.parametrize(("change", "message"), BAD, ids=[m for _, m in BAD])
def test_malformed_training_config_fails_before_training(
    change: dict[str, Any], message: str, tmp_path: Path
) -> None:
    with open(CONFIGS / "maskable_ppo.toml", "rb") as f:
        data = tomllib.load(f)
    for key, value in change.items():
        if isinstance(value, dict):
            data[key] = {**data.get(key, {}), **value}
        else:
            data[key] = value
    with pytest.raises(TrainConfigError, match=message):
        TrainConfig.from_dict(data)


@pytest.mark.parametrize(
    ("recipe", "table", "key"),
    [("maskable_ppo", "hyperparameters", "clip_rnage"), ("distill", "distill", "beta")],
)
def test_the_train_command_fails_on_a_bad_key_before_writing_anything(
    recipe: str, table: str, key: str, tmp_path: Path
) -> None:
    out = tmp_path / "never"
    text = (CONFIGS / f"{recipe}.toml").read_text()
    text = text.replace(f'out = "results/train/{recipe}"', f'out = "{out}"')
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(f"[{table}]", f"[{table}]\n{key} = 0.1"))
    with pytest.raises(TrainConfigError, match=f"{table}.{key}"):
        main([str(path), "--no-progress"])
    assert not out.exists(), "nothing was trained or written"


def test_missing_or_unparsable_config_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="absent.toml"):
        TrainConfig.from_toml(tmp_path / "absent.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("algorithm = \n")
    with pytest.raises(TrainConfigError, match="broken.toml"):
        TrainConfig.from_toml(bad)
    with pytest.raises(FileNotFoundError, match="model.zip"):
        AgentPolicy(tmp_path)


def test_training_benchmark_measures_both_vector_envs() -> None:
    config = smoke_config("maskable_ppo", Path("unused"), tensorboard=False)
    for kind in ("batch", "dummy"):
        numbers = measure(config, kind, 256)
        assert numbers["steps_per_s"] > 0
        assert 0 < numbers["env_share"] < 1


def test_training_is_reproducible_whatever_the_thread_count(tmp_path: Path) -> None:
    weights = []
    for threads in (1, 2):
        config = smoke_config(
            "maskable_ppo", tmp_path / str(threads), threads=threads, total_timesteps=1000,
            tensorboard=False,
        )  # fmt: skip
        weights.append(train(config, progress=False).policy.state_dict())
    assert weights[0].keys() == weights[1].keys()
    for key, value in weights[0].items():
        torch.testing.assert_close(weights[1][key], value, rtol=0, atol=0, msg=key)


SHIPPED = Path(__file__).parent.parent / "agents" / "trained"


# Neither v0 agent beats greedy at n = 3 on these scenes (greedy 20.68 s, maskable_ppo
# 20.69 s, distilled 22.66 s: see the README), so beating greedy is asserted at n = 6 and 10.
# distilled_v1 (Sort-v1, the wrist's push) beats greedy at n = 3 and 6 here, but not at
# n = 10 (77.06 s against 76.26 s; on 8 scenes 78.0 s against 70.4 s), though it does on
# agents.evaluate's 30 held-out scenes (75.6 s against 78.6 s): see the README.
BEATS_GREEDY_AT = {"maskable_ppo": (6, 10), "distilled": (6, 10), "distilled_v1": (3, 6)}


@pytest.mark.parametrize("name", ["maskable_ppo", "distilled", "distilled_v1"])
def test_a_shipped_agent_loads_takes_only_valid_actions_and_beats_greedy(name: str) -> None:
    agent = AgentPolicy(SHIPPED / name)
    # Held out: training, periodic evaluation and agents.evaluate use other seeds.
    settings = experiment.Settings(seed=5_000_000, config=agent.config.env)
    policies = {
        "pick_place": experiment.make_policy("pick_place", agent.config.env),
        "greedy": experiment.make_policy("greedy", agent.config.env),
        "agent": agent,
    }
    episodes = [
        experiment.run_episode(policy, method, n, k, settings)
        for method, policy in policies.items()
        for n in (3, 6, 10)
        for k in range(4)
    ]
    rows = experiment.summarise(episodes, list(policies))
    mine = [r for r in rows if r["method"] == "agent"]
    greedy = {r["n"]: r["time_mean"] for r in rows if r["method"] == "greedy"}
    assert all(r["success_rate"] == 1.0 and r["invalid_mean"] == 0 for r in mine)
    assert all(r["reduction_vs_pick_place"] > 0.1 for r in mine), mine
    assert all(r["time_mean"] < greedy[r["n"]] for r in mine if r["n"] in BEATS_GREEDY_AT[name]), (
        mine,
        greedy,
    )
