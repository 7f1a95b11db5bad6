"""TorchRL takes the env unchanged: GymEnv builds it, its specs check, rollouts match the
Gymnasium env, and the action mask reaches TorchRL's ActionMask transform and MaskedCategorical."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import ActionMask, GymEnv, GymWrapper, SerialEnv, TransformedEnv, check_env_specs
from torchrl.modules import MaskedCategorical, ProbabilisticActor

import forearm_push
from forearm_push.wrappers import ActionMaskObservation

ID = forearm_push.registration.SORT_V0


def masked_env(**overrides: object) -> GymWrapper:
    return GymWrapper(
        ActionMaskObservation(gym.make(ID, **overrides)), categorical_action_encoding=True
    )


def taken_were_valid(data: object) -> torch.Tensor:
    """For each step of a rollout, whether its action was valid under its own mask."""
    action = data["action"]  # type: ignore[index]
    if action.shape != data["action_mask"].shape[:-1]:  # type: ignore[index]
        action = action.argmax(-1)  # one-hot encoding
    return data["action_mask"].gather(-1, action.unsqueeze(-1)).squeeze(-1)  # type: ignore[index]


def test_gym_env_builds_and_passes_check_env_specs() -> None:
    env = GymEnv(ID)  # passes frameskip, drops it on the env's TypeError
    assert env.wrapper_frame_skip == 1
    check_env_specs(env, seed=0)
    data = env.rollout(10)
    assert (data["next", "reward"] < 0).all()


def test_rollout_matches_the_gymnasium_env() -> None:
    env = GymEnv(ID, categorical_action_encoding=True)
    env.set_seed(3)  # resets with seed 3; the next reset continues that stream
    td = env.reset()
    reference = gym.make(ID)
    reference.reset(seed=3)
    obs, _ = reference.reset()
    np.testing.assert_array_equal(td["observation"].numpy(), obs)
    rng = np.random.default_rng(0)
    done = False
    while not done:
        action = int(rng.choice(np.flatnonzero(reference.unwrapped.action_masks())))
        td["action"] = torch.tensor(action)
        td = env.step(td)
        obs, reward, terminated, truncated, _ = reference.step(action)
        np.testing.assert_array_equal(td["next", "observation"].numpy(), obs)
        assert td["next", "reward"].item() == pytest.approx(reward, rel=1e-6)
        assert td["next", "terminated"].item() == terminated
        done = terminated or truncated
        td = td["next"]


@pytest.mark.parametrize("seed", range(4))
def test_action_mask_transform_samples_only_valid_actions(seed: int) -> None:
    env = TransformedEnv(masked_env(n_objects=[3, 4]), ActionMask())
    check_env_specs(env, seed=seed)
    data = env.rollout(80, break_when_any_done=False)  # several episodes, resets included
    assert data["next", "done"].sum() >= 3
    assert taken_were_valid(data).all()


def test_masked_policy_takes_only_valid_actions_in_batched_collection() -> None:
    env = SerialEnv(3, lambda: masked_env(n_objects=[3, 4]))
    env.set_seed(0)
    n_obs = env.observation_spec["observation"].shape[-1]
    logits = TensorDictModule(
        torch.nn.Linear(n_obs, int(env.action_spec.space.n)),
        in_keys=["observation"],
        out_keys=["logits"],
    )
    actor = ProbabilisticActor(
        logits,
        in_keys={"logits": "logits", "mask": "action_mask"},
        distribution_class=MaskedCategorical,
        spec=env.action_spec,
        return_log_prob=True,
    )
    collector = Collector(
        env, actor, frames_per_batch=60, total_frames=120, auto_register_policy_transforms=False
    )
    batches = list(collector)
    collector.shutdown()
    for data in batches:
        assert data["next", "done"].any()  # partial resets happened
        assert taken_were_valid(data).all()
        assert torch.isfinite(data["action_log_prob"]).all()


# GymWrapper renames a dict observation's "state" to "observation".
@pytest.mark.parametrize(
    ("mode", "keys", "masked_keys"),
    [
        ("pixels", {"pixels"}, {"observation", "action_mask"}),
        ("state+pixels", {"observation", "pixels"}, {"observation", "pixels", "action_mask"}),
    ],
)
def test_pixel_observations(mode: str, keys: set[str], masked_keys: set[str]) -> None:
    env = GymEnv(ID, obs_mode=mode)
    check_env_specs(env, seed=0)
    assert set(env.observation_spec.keys()) == keys
    assert env.observation_spec["pixels"].shape == (84, 84, 3)
    masked = TransformedEnv(masked_env(obs_mode=mode), ActionMask())
    check_env_specs(masked, seed=0)
    assert set(masked.observation_spec.keys()) == masked_keys
