"""The Gymnasium contract, determinism, snapshots and the task's rules."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import forearm_push
from forearm_push import InvalidActionError, SceneError
from forearm_push.envs.sort import ForearmPushSortEnv

ID = forearm_push.registration.SORT_V0
#: Both registered versions, for the contract tests v1 must pass as v0 does.
VERSIONS = [forearm_push.registration.SORT_V0, forearm_push.registration.SORT_V1]


def random_valid(env: ForearmPushSortEnv, rng: np.random.Generator) -> int:
    return int(rng.choice(np.flatnonzero(env.action_masks())))


@pytest.mark.parametrize("env_id", VERSIONS)
def test_check_env_passes_without_warnings(env_id: str) -> None:
    # Made outside: gym.make calls Sort-v0 "out of date" beside Sort-v1 (registration.py).
    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def test_spaces_follow_the_slots(env: ForearmPushSortEnv) -> None:
    assert env.action_space == gym.spaces.Discrete(20)
    assert env.observation_space.shape == (46,)
    assert env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=1)
    n = len(env.positions)
    assert 3 <= n <= 10
    np.testing.assert_allclose(obs[: 4 * n].reshape(n, 4)[:, :2], env.positions, atol=1e-6)
    assert np.all(obs[4 * n : 40] == 0.0), "empty slots are zeros"
    np.testing.assert_allclose(obs[40:].reshape(2, 3)[:, :2], env.goals, atol=1e-6)
    assert np.all(obs[40:].reshape(2, 3)[:, 2] == np.float32(0.15))
    colors = obs[: 4 * n].reshape(n, 4)[:, 2:]
    np.testing.assert_array_equal(colors.argmax(axis=1), env.colors)
    to_goal = np.linalg.norm(env.positions - env.goals[env.colors], axis=1)
    assert env.heuristic == pytest.approx(to_goal.sum(), rel=1e-12)


def test_goal_relative_layout_adds_offsets_to_the_own_goal() -> None:
    env = gym.make(ID, state_layout="goal_relative").unwrapped
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (86,)
    absolute = gym.make(ID).unwrapped
    obs, _ = env.reset(seed=4)
    base, _ = absolute.reset(seed=4)
    n = len(env.positions)
    slots = obs[:80].reshape(10, 8)
    np.testing.assert_array_equal(slots[:, :4], base[:40].reshape(10, 4))
    np.testing.assert_array_equal(obs[80:], base[40:])
    own = env.goals[env.colors]
    np.testing.assert_allclose(slots[:n, 4:6], env.positions - own, atol=1e-6)
    np.testing.assert_allclose(slots[:n, 6], np.linalg.norm(env.positions - own, axis=1), atol=1e-6)
    assert np.all(slots[n:] == 0.0)
    for _ in range(3):
        obs, *_ = env.step(int(np.flatnonzero(env.action_masks())[0]))
    slots = obs[:80].reshape(10, 8)
    inside = np.linalg.norm(env.positions - env.goals[env.colors], axis=1) <= 0.15
    np.testing.assert_array_equal(slots[:n, 7], inside)
    assert slots[:n, 7].any(), "three picks sorted something"


def rollout(seed: int, steps: int, env_id: str = ID) -> list[tuple[object, ...]]:
    env = gym.make(env_id).unwrapped
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out: list[tuple[object, ...]] = [(obs.tobytes(),)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(random_valid(env, rng))
        out.append((obs.tobytes(), reward, terminated, truncated, repr(sorted(info.items()))))
        if terminated or truncated:
            obs, _ = env.reset()
            out.append((obs.tobytes(),))
    return out


@pytest.mark.parametrize("env_id", VERSIONS)
def test_same_seed_same_rollout_bit_for_bit(env_id: str) -> None:
    a, b = rollout(3, 200, env_id), rollout(3, 200, env_id)
    assert a == b
    assert a != rollout(4, 200, env_id)


@pytest.mark.parametrize("env_id", VERSIONS)
def test_state_snapshot_gives_identical_futures(env_id: str) -> None:
    env = gym.make(env_id).unwrapped
    env.reset(seed=11)
    rng = np.random.default_rng(0)
    env.step(random_valid(env, rng))
    state = env.get_state()
    actions = []
    first = []
    for _ in range(6):
        if env._core.termination is not None:
            break
        a = random_valid(env, rng)
        actions.append(a)
        first.append(env.step(a)[0].tobytes())
    env.set_state(state)
    again = [env.step(a)[0].tobytes() for a in actions]
    assert first == again


@pytest.mark.parametrize("env_id", VERSIONS)
def test_predict_matches_step_and_changes_nothing(env_id: str) -> None:
    env = gym.make(env_id).unwrapped
    env.reset(seed=5)
    n = env.slots
    for a in np.flatnonzero(env.action_masks())[::3]:
        before = env.positions.copy()
        outcome = env.predict(int(a))
        np.testing.assert_array_equal(env.positions, before)
        state = env.get_state()
        _, reward, _, _, info = env.step(int(a))
        np.testing.assert_array_equal(env.positions, outcome["positions"])
        assert reward == -outcome["duration"] == -info["duration"]
        assert info["action_kind"] == ("pick" if a < n else "push")
        env.set_state(state)


def test_pick_places_the_object_in_its_goal(env: ForearmPushSortEnv) -> None:
    env.reset(seed=2)
    i = 0
    _, reward, _, _, info = env.step(i)
    assert info["action_valid"] and info["action_kind"] == "pick"
    goal = env.goals[env.colors[i]]
    assert np.linalg.norm(env.positions[i] - goal) <= env.goal_radius
    assert info["moved"] == [i]
    # Two gripper seconds plus joint and Cartesian moves.
    assert reward < -2.0
    others = np.delete(env.positions, i, axis=0)
    assert np.all(np.linalg.norm(others - env.positions[i], axis=1) >= 2 * 0.03 + 0.04 - 1e-9)


def test_sorted_objects_are_masked_and_success_ends_the_episode(env: ForearmPushSortEnv) -> None:
    env.reset(seed=8)
    n = len(env.positions)
    terminated = False
    info: dict[str, object] = {}
    for i in range(n):
        assert env.action_masks()[i], f"pick({i}) should be valid"
        _, _, terminated, _, info = env.step(i)
        mask = env.action_masks()
        if not terminated:
            assert not mask[i] and not mask[env.slots + i]
    assert terminated and info["is_success"] and info["termination"] == "success"
    assert info["sorted"] == n


def test_random_episodes_stay_in_bounds() -> None:
    env = gym.make(ID).unwrapped
    rng = np.random.default_rng(0)
    low, high = env.observation_space.low, env.observation_space.high
    for episode in range(1000):
        obs, _ = env.reset(seed=episode)
        done = False
        while not done:
            assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
            obs, reward, terminated, truncated, _ = env.step(random_valid(env, rng))
            assert np.isfinite(reward) and reward < 0
            done = terminated or truncated
            if not terminated:
                x, y = env.positions[:, 0], env.positions[:, 1]
                assert np.all((x >= -1.0) & (x <= 0.0) & (y >= -0.8) & (y <= 0.8))
        assert np.all((low <= obs) & (obs <= high))


def test_action_outside_the_space_raises_and_env_still_works(env: ForearmPushSortEnv) -> None:
    env.reset(seed=0)
    for bad in (-1, 20, 2.5, "3", np.array([1, 2])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    env.step(0)


def test_masked_action_is_penalised_by_default(env: ForearmPushSortEnv) -> None:
    env.reset(seed=0)
    n = len(env.positions)
    before = env.positions.copy()
    _, reward, terminated, _, info = env.step(n)  # pick of an empty slot (n < 10)
    assert not info["action_valid"] and "no object" in info["invalid_reason"]
    assert reward == -2.0 and not terminated
    np.testing.assert_array_equal(env.positions, before)


def test_masked_action_raises_when_configured() -> None:
    env = gym.make(ID, invalid_action="raise").unwrapped
    env.reset(seed=0)
    n = len(env.positions)
    with pytest.raises(InvalidActionError, match="no object"):
        env.step(n)
    _, _, _, _, info = env.step(0)
    assert info["action_valid"]


GOOD = {
    "positions": [[-0.45, 0.0], [-0.35, 0.1]],
    "colors": [0, 1],
    "goals": [[-0.3, -0.2], [-0.5, 0.2]],
}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"positions": [[-0.45, 0.0], [-0.45, 0.03]]}, "overlap"),
        ({"positions": [[-0.45, np.nan], [-0.35, 0.1]]}, "not finite"),
        ({"positions": [-0.45, 0.0, -0.35, 0.1]}, "shape"),
        ({"goals": [[-0.3, -0.2]]}, "shape"),
        ({"colors": [0, 2]}, "colors"),
        ({"colors": [0]}, "shape"),
        ({"positions": [[-0.5 + 0.07 * i, -0.3] for i in range(11)], "colors": [0] * 11}, "slots"),
    ],
)
def test_bad_scenes_raise_naming_the_problem(
    env: ForearmPushSortEnv, change: dict[str, object], match: str
) -> None:
    with pytest.raises(SceneError, match=match):
        env.reset(options={"scene": {**GOOD, **change}})
    obs, _ = env.reset(options={"scene": GOOD})
    np.testing.assert_allclose(env.positions, GOOD["positions"])
    assert env.observation_space.contains(obs)


def test_finished_tables_are_rejected_and_foreign_states_refused(env: ForearmPushSortEnv) -> None:
    solved = {"positions": [[-0.3, -0.2], [-0.5, 0.2]], "colors": [0, 1], "goals": GOOD["goals"]}
    with pytest.raises(SceneError, match="already sorted"):
        env.reset(options={"scene": solved})
    env.reset(seed=0)
    small = ForearmPushSortEnv(max_objects=3, n_objects=[3, 3])
    small.reset(seed=0)
    with pytest.raises(ValueError, match="slots"):
        small.set_state(env.get_state())
    assert small.action_masks().shape == (6,)


def test_bad_config_raises_naming_the_key() -> None:
    with pytest.raises(forearm_push.ConfigError, match="velocity_scalin"):
        gym.make(ID, config={"timing": {"velocity_scalin": 0.3}})
    with pytest.raises(forearm_push.ConfigError, match=r"physics\.dt"):
        gym.make(ID, dt=float("nan"))
    with pytest.raises(forearm_push.ConfigError, match="nope"):
        gym.make(ID, nope=1)
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        gym.make(ID, config="missing.toml")
    env = gym.make(ID, n_objects=[4, 4]).unwrapped
    env.reset(seed=0)
    assert len(env.positions) == 4


@pytest.mark.parametrize("key", ["frameskip", "timing.velocity_scalin", "nosection.dt"])
def test_unknown_keyword_is_a_type_error_as_in_python(key: str) -> None:
    # TorchRL's GymEnv passes frameskip and drops it on exactly this TypeError.
    with pytest.raises(TypeError, match=f"unexpected keyword argument '{key}'") as e:
        gym.make(ID, **{key: 4})
    assert isinstance(e.value, forearm_push.UnexpectedKeywordError)
    assert isinstance(e.value, forearm_push.ConfigError)
    with pytest.raises(TypeError, match=f"unexpected keyword argument '{key}'"):
        gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", **{key: 4})


def test_typos_inside_a_config_and_bad_values_stay_value_errors(tmp_path: object) -> None:
    from pathlib import Path

    path = Path(str(tmp_path)) / "c.toml"
    path.write_text("[timing]\nvelocity_scalin = 0.3\n")
    for bad in (
        lambda: gym.make(ID, config={"timing.velocity_scalin": 0.3}),
        lambda: gym.make(ID, config={"timing": {"velocity_scalin": 0.3}}),
        lambda: gym.make(ID, config=str(path)),
        lambda: gym.make(ID, velocity_scaling=-1.0),
        lambda: gym.make(ID, **{"timing": {"velocity_scalin": 0.3}}),
    ):
        with pytest.raises(forearm_push.ConfigError, match="velocity_scalin") as e:
            bad()
        assert not isinstance(e.value, TypeError)
    # Every spelling of a known key is accepted as a keyword.
    env = gym.make(ID, **{"scene.n_objects": [3, 3], "timing": {"velocity_scaling": 1.0}}).unwrapped
    env.reset(seed=0)
    assert len(env.positions) == 3


def test_config_file_overrides_the_default(tmp_path: object) -> None:
    from pathlib import Path

    path = Path(str(tmp_path)) / "c.toml"
    path.write_text("[scene]\nn_objects = [5, 5]\n[timing]\nvelocity_scaling = 1.0\n")
    slow = gym.make(ID).unwrapped
    fast = gym.make(ID, config=str(path)).unwrapped
    fast.reset(seed=0)
    assert len(fast.positions) == 5
    scene = {"positions": fast.positions, "colors": fast.colors, "goals": fast.goals}
    slow.reset(options={"scene": scene})
    fast.reset(options={"scene": scene})
    assert slow.predict(0)["duration"] > fast.predict(0)["duration"]


def test_unknown_reset_options_raise_naming_the_key(env: ForearmPushSortEnv) -> None:
    env.reset(seed=0)
    before = env.positions.copy()
    with pytest.raises(
        ValueError, match=r"unknown reset option 'scenes' \(known options: 'scene'\)"
    ):
        env.reset(options={"scenes": GOOD})
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(options=[("scene", GOOD)])  # type: ignore[arg-type]
    np.testing.assert_array_equal(env.positions, before)
    env.step(0)
    env.reset(options={"scene": GOOD})
    np.testing.assert_allclose(env.positions, GOOD["positions"])


def masked_steps(env: gym.Env) -> int:
    """Steps until the episode ends, taking a masked action (pick of an empty slot) each
    time, so nothing but the step limit ends it."""
    env.reset(seed=0)
    empty = env.unwrapped.slots - 1
    for step in range(1, 1000):
        _, _, terminated, truncated, _ = env.step(empty)
        assert not terminated
        if truncated:
            return step
    raise AssertionError("the episode never ended")


def test_max_steps_sets_the_step_limit_through_gym_make() -> None:
    few = {"n_objects": [3, 3]}
    assert masked_steps(gym.make(ID, **few)) == 40
    assert gym.make(ID).spec.max_episode_steps == 40
    env = gym.make(ID, max_steps=60, **few)
    assert masked_steps(env) == 60
    assert env.spec.max_episode_steps == 60
    # gym.make's own max_episode_steps adds a TimeLimit, which can only shorten episodes.
    short = gym.make(ID, max_episode_steps=10, **few)
    assert masked_steps(short) == 10 and short.spec.max_episode_steps == 10
    # An env made again from the spec keeps the limit.
    assert masked_steps(gym.make(env.spec)) == 60
    stats = gym.wrappers.RecordEpisodeStatistics(gym.make(ID, max_steps=25, **few))
    stats.reset(seed=0)
    info: dict[str, Any] = {}
    truncated = False
    while not truncated:
        _, _, _, truncated, info = stats.step(9)
    assert info["episode"]["l"] == 25
    vec = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", max_steps=60)
    vec.reset(seed=0)
    for step in range(1, 61):
        _, _, terminated, truncated, _ = vec.step(np.full(2, 9))
        assert not terminated.any() and truncated.all() == (step == 60)
    limited = gym.make(ID, max_steps=60).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(limited, skip_render_check=True)


def test_exceptions_live_in_forearm_push_and_pickle() -> None:
    import pickle

    for cls in (forearm_push.ConfigError, SceneError, InvalidActionError, forearm_push.UrdfError):
        assert cls.__module__ == "forearm_push" and issubclass(cls, ValueError)
        assert repr(cls) == f"<class 'forearm_push.{cls.__name__}'>"
        again = pickle.loads(pickle.dumps(cls("message")))
        assert type(again) is cls and str(again) == "message"


@pytest.mark.parametrize(
    ("nested", "dotted", "message"),
    [
        (
            {"scene": {"n_objectz": 3}},
            {"scene.n_objectz": 3},
            "unknown config key `scene.n_objectz`",
        ),
        (
            {"scnee": {"n_objects": [3, 3]}},
            {"scnee.n_objects": [3, 3]},
            "unknown config key `scnee.n_objects`",
        ),
        (
            {"scene": {"n_objects": "x"}},
            {"scene.n_objects": "x"},
            'config key `scene.n_objects`: invalid type: string "x", expected an array of length 2',
        ),
        (
            {"task": {"max_steps": 1.5}},
            {"task.max_steps": 1.5},
            "config key `task.max_steps`: invalid type: floating point `1.5`, expected usize",
        ),
        (
            {"task": {"obs_mode": "pix"}},
            {"task.obs_mode": "pix"},
            "config key `task.obs_mode`: unknown variant `pix`, expected one of `state`, "
            "`pixels`, `state+pixels`",
        ),
    ],
)
def test_config_errors_read_the_same_however_the_key_is_given(
    nested: dict[str, Any], dotted: dict[str, Any], message: str, tmp_path: Path
) -> None:
    ((section, entries),) = nested.items()
    ((key, value),) = entries.items()
    path = tmp_path / "bad.toml"
    path.write_text(f"[{section}]\n{key} = {json.dumps(value)}\n")
    for make in (
        lambda: gym.make(ID, config=nested),
        lambda: gym.make(ID, config=dotted),
        lambda: gym.make(ID, config=str(path)),
    ):
        with pytest.raises(forearm_push.ConfigError) as raised:
            make()
        assert str(raised.value) == message
    # As keyword arguments, an unknown key is also Python's unexpected-keyword TypeError.
    with pytest.raises(forearm_push.ConfigError) as raised:
        gym.make(ID, **dotted)
    if raised.type is forearm_push.UnexpectedKeywordError:
        assert f"got an unexpected keyword argument '{section}.{key}'" in str(raised.value)
    assert message in str(raised.value)


def future_of(env: gym.Env, actions: list[int]) -> list[bytes]:
    """Everything the env returns for ``actions``, resetting unseeded when an episode ends."""
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append(
            obs.tobytes() + np.float64(reward).tobytes() + repr(sorted(info.items())).encode()
        )
        if terminated or truncated:
            obs, info = env.reset()
            out.append(obs.tobytes() + repr(sorted(info.items())).encode())
    return out


@pytest.mark.parametrize("wrapped", [False, True])
def test_a_pickled_env_continues_bit_identically(wrapped: bool) -> None:
    import copy
    import pickle

    env = gym.make(ID, render_mode="rgb_array", max_steps=12, velocity_scaling=0.4)
    if not wrapped:
        env = env.unwrapped
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(3):
        env.step(random_valid(env.unwrapped, rng))
    env.step(19)  # a masked one
    actions = [random_valid(env.unwrapped, rng)] + [int(a) for a in rng.integers(0, 20, 40)]
    copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for clone in copies:
        assert type(clone) is type(env) and clone.unwrapped is not env.unwrapped
        assert clone.unwrapped.config == env.unwrapped.config
        assert clone.render_mode == "rgb_array" and clone.spec == env.spec
        np.testing.assert_array_equal(clone.render(), env.render())
    expected = future_of(env, actions)
    for clone in copies:
        assert future_of(clone, actions) == expected
    clone = copies[0]
    assert clone.unwrapped.get_state().to_bytes() == env.unwrapped.get_state().to_bytes()


def test_vector_envs_refuse_pickling_saying_why() -> None:
    import copy
    import pickle

    from forearm_push.vector import SortVectorEnv

    env = SortVectorEnv(2)
    for dump in (pickle.dumps, copy.deepcopy):
        with pytest.raises(TypeError, match="SortVectorEnv does not pickle.*config pickles"):
            dump(env)
    assert pickle.loads(pickle.dumps(env.config)) == env.config


def test_action_mask_observation_carries_the_mask() -> None:
    from forearm_push.wrappers import ActionMaskObservation

    env = ActionMaskObservation(gym.make(ID, n_objects=[3, 3]))
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    done = False
    while not done:
        assert env.observation_space.contains(obs)
        np.testing.assert_array_equal(obs["observation"], env.unwrapped._obs())
        np.testing.assert_array_equal(obs["action_mask"], env.unwrapped.action_masks())
        obs, _, terminated, truncated, info = env.step(
            rng.choice(np.flatnonzero(obs["action_mask"]))
        )
        done = terminated or truncated
    assert info["is_success"]
    # The episode is over: no action is valid, and the mask says all, so samplers stay defined.
    assert not env.unwrapped.action_masks().any()
    assert obs["action_mask"].all()
    assert gym.make(env.spec).observation_space == env.observation_space  # recreated from spec
