"""The Rust batch env behind Gymnasium's VectorEnv: same results as single envs, whatever
the thread count; NEXT_STEP autoreset; bad input."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from conftest import forked_exit_code

import forearm_push
from forearm_push._core import Batch
from forearm_push.vector import INFO_KEYS, SortVectorEnv

ID = forearm_push.registration.SORT_V0
N = 6


def actions_for(masks: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.choice(np.flatnonzero(m)) for m in masks], dtype=np.int64)


def encode(values: np.ndarray) -> bytes:
    """Info values as bytes: numbers as float64, termination strings by their repr."""
    if values.dtype == object and any(isinstance(v, str) or v is None for v in values):
        return repr(values.tolist()).encode()
    return np.asarray(values, dtype=np.float64).tobytes()


def run_vector(threads: int, steps: int, env_id: str = ID) -> list[tuple[bytes, ...]]:
    overrides = gym.spec(env_id).kwargs
    env = SortVectorEnv(N, threads=threads, max_episode_steps=40, **overrides)
    obs, _ = env.reset(seed=100)
    rng = np.random.default_rng(0)
    out = [(obs.tobytes(), env.action_masks().tobytes())]
    for _ in range(steps):
        obs, rew, term, trunc, info = env.step(actions_for(env.action_masks(), rng))
        out.append(
            (
                obs.tobytes(),
                rew.tobytes(),
                term.tobytes(),
                trunc.tobytes(),
                env.action_masks().tobytes(),
                *(encode(info[k]) for k in INFO_KEYS),
                info["_duration"].tobytes(),
            )
        )
    return out


def run_singles(steps: int, env_id: str = ID) -> list[tuple[bytes, ...]]:
    """N single envs seeded 100 + i, autoreset on the next step as NEXT_STEP says."""
    envs = [gym.make(env_id).unwrapped for _ in range(N)]
    obs = np.stack([e.reset(seed=100 + i)[0] for i, e in enumerate(envs)])
    masks = np.stack([e.action_masks() for e in envs])
    rng = np.random.default_rng(0)
    out = [(obs.tobytes(), masks.tobytes())]
    done = [False] * N
    for _ in range(steps):
        actions = actions_for(masks, rng)
        rows = []
        for i, e in enumerate(envs):
            if done[i]:
                o, _ = e.reset()
                info = {"duration": 0.0, "elapsed": 0.0, "action_valid": True, "action_kind": 0,
                        "action_object": 0, "objects_moved": 0, "sorted": e._core.sorted,
                        "is_success": False, "termination": None}  # fmt: skip
                rows.append((o, 0.0, False, False, info, False))
                done[i] = False
                continue
            o, r, te, tr, info = e.step(int(actions[i]))
            # The core's step limit, as the batch applies it: a step that terminates the
            # episode does not also truncate it.
            tr = tr or (not te and e._core.steps >= 40)
            info["action_kind"] = int(info["action_kind"] == "push")
            rows.append((o, r, te, tr, info, True))
            done[i] = te or tr
        obs = np.stack([r[0] for r in rows])
        masks = np.stack(
            [np.ones(20, bool) if done[i] else e.action_masks() for i, e in enumerate(envs)]
        )
        out.append(
            (
                obs.tobytes(),
                np.array([r[1] for r in rows], dtype=np.float64).tobytes(),
                np.array([r[2] for r in rows]).tobytes(),
                np.array([r[3] for r in rows]).tobytes(),
                masks.tobytes(),
                *(encode(np.array([r[4][k] for r in rows], dtype=object)) for k in INFO_KEYS),
                np.array([r[5] for r in rows]).tobytes(),
            )
        )
    return out


@pytest.mark.parametrize(("env_id", "steps"), [(ID, 500), (forearm_push.registration.SORT_V1, 200)])
def test_batch_matches_single_envs_bit_for_bit_on_any_thread_count(env_id: str, steps: int) -> None:
    one, two = run_vector(1, steps, env_id), run_vector(2, steps, env_id)
    assert one == two
    singles = run_singles(steps, env_id)
    assert len(singles) == len(one)
    for t, (a, b) in enumerate(zip(one, singles, strict=True)):
        assert a == b, f"step {t} differs"


@pytest.mark.parametrize("env_id", [ID, forearm_push.registration.SORT_V1])
def test_make_vec_gives_the_batch_env(env_id: str) -> None:
    env = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(env, SortVectorEnv)
    single = gym.make(env_id).unwrapped
    assert env.config == single.config
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, _info = env.reset(seed=0)
    assert obs.shape == (3, 46) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert env.action_masks().shape == (3, 20)
    action = env.action_space.sample()
    assert env.action_space.contains(action)


def test_next_step_autoreset() -> None:
    env = SortVectorEnv(2, n_objects=[3, 3])
    env.reset(seed=1)
    scene = [env.positions(i).copy() for i in range(2)]
    # Pick every object of env 0; env 1 does the same.
    for step in range(3):
        _, rew, term, _, info = env.step(np.array([step, step]))
    assert term.all() and info["is_success"].all() and (rew < 0).all()
    assert info["termination"].tolist() == ["success", "success"]
    obs, rew, term, _, info = env.step(np.array([0, 0]))
    assert not term.any() and (rew == 0).all() and not info["_duration"].any()
    assert env.action_masks()[:, :3].all()
    assert not np.array_equal(env.positions(0), scene[0]), "a new episode started"
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        (np.array([0, 1, 2]), "shape"),
        (np.array([[0, 1]]), "shape"),
        (np.array([0.0, 1.0]), "integers"),
        (np.array([0, 20]), "outside"),
        (np.array([-1, 0]), "outside"),
    ],
)
def test_bad_actions_raise_and_env_still_works(actions: np.ndarray, match: str) -> None:
    env = SortVectorEnv(2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    env.step(np.array([0, 0]))


def test_unseeded_envs_differ_and_numpy_seeds_work() -> None:
    env = SortVectorEnv(3)
    obs, _ = env.reset(seed=[None, None, None])
    assert len({o.tobytes() for o in obs}) == 3
    a, _ = SortVectorEnv(2).reset(seed=np.int64(5))
    b, _ = SortVectorEnv(2).reset(seed=5)
    np.testing.assert_array_equal(a, b)


def test_bad_num_envs_raise() -> None:
    for bad in (0, -2):
        with pytest.raises(ValueError, match="num_envs"):
            SortVectorEnv(bad)
    # Negative counts and indices name themselves (pyo3's OverflowError named nothing).
    with pytest.raises(ValueError, match=r"threads = -1 is out of range: >= 0"):
        SortVectorEnv(2, threads=-1)
    with pytest.raises(ValueError, match=r"n_envs = -1 is out of range: >= 0"):
        Batch(forearm_push.Config(), -1)
    env = SortVectorEnv(2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="env index -1 out of range"):
        env.positions(-1)


def test_pixel_observations_and_tiled_render() -> None:
    env = gym.make_vec(
        ID,
        num_envs=3,
        vectorization_mode="vector_entry_point",
        obs_mode="state+pixels",
        render_mode="rgb_array",
    )
    obs, _ = env.reset(seed=0)
    assert obs["state"].shape == (3, 46) and obs["pixels"].shape == (3, 84, 84, 3)
    assert env.observation_space.contains(obs)
    single = gym.make(ID, obs_mode="pixels")
    for i in range(3):
        o, _ = single.reset(seed=i)
        np.testing.assert_array_equal(obs["pixels"][i], o)
    grid = env.render()
    assert grid.shape == (2 * 256, 2 * 256, 3)
    obs, *_ = env.step(np.zeros(3, dtype=np.int64))
    assert env.observation_space.contains(obs)


def test_reset_info_is_the_single_envs_as_arrays_with_masks() -> None:
    env = SortVectorEnv(3)
    _, info = env.reset(seed=10)
    singles = [gym.make(ID).unwrapped.reset(seed=10 + i)[1] for i in range(3)]
    assert set(info) == {k for k in singles[0]} | {f"_{k}" for k in singles[0]}
    for key in singles[0]:
        assert info[key].tolist() == [s[key] for s in singles], key
        assert info[f"_{key}"].all(), key
    assert env.metadata["render_fps"] == gym.make(ID).metadata["render_fps"] == 12


def test_autoreset_step_reports_the_reset_keys() -> None:
    env = SortVectorEnv(2, n_objects=[3, 3])
    env.reset(seed=1)
    for step in range(3):
        env.step(np.array([step, 1]))  # env 0 picks all three; env 1 keeps going
    _, _, _, _, info = env.step(np.array([0, 2]))
    assert info["_duration"].tolist() == [False, True], "env 0 only reset"
    for key in ("elapsed", "sorted", "is_success", "termination"):
        assert info[f"_{key}"].all(), key
    assert info["elapsed"][0] == 0.0 and info["sorted"][0] == 0
    assert not info["is_success"][0] and info["termination"][0] is None


def test_unknown_reset_options_raise() -> None:
    env = SortVectorEnv(2)
    with pytest.raises(ValueError, match=r"unknown reset option 'scene' \(known options: none\)"):
        env.reset(seed=0, options={"scene": {}})
    env.reset(seed=0, options={})
    env.step(np.array([0, 0]))


def test_a_seed_that_is_no_int_nor_list_raises_naming_it() -> None:
    env = SortVectorEnv(2)
    with pytest.raises(TypeError, match=r"seed must be an int, a list .* not 1.5"):
        env.reset(seed=1.5)
    with pytest.raises(ValueError, match="got 3 seeds for 2 envs"):
        env.reset(seed=[0, 1, 2])
    first, _ = env.reset(seed=(4, 5))
    assert np.array_equal(first, env.reset(seed=[4, 5])[0])


def lockstep(
    wrap: Callable[[SortVectorEnv], gym.vector.VectorEnv], steps: int = 60
) -> tuple[SortVectorEnv, Any, list[tuple[Any, Any]]]:
    """The batch env bare and under ``wrap``, same seed and actions: (bare, wrapped) per step."""
    bare = SortVectorEnv(4, n_objects=[3, 4])
    wrapped = wrap(SortVectorEnv(4, n_objects=[3, 4]))
    rng = np.random.default_rng(0)
    pairs = [(bare.reset(seed=7), wrapped.reset(seed=7))]
    for _ in range(steps):
        masks = wrapped.unwrapped.action_masks()
        np.testing.assert_array_equal(masks, bare.action_masks())
        actions = actions_for(masks, rng)
        pairs.append((bare.step(actions), wrapped.step(actions)))
    return bare, wrapped, pairs


def test_record_episode_statistics_gives_the_completion_time() -> None:
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    _, wrapped, pairs = lockstep(RecordEpisodeStatistics)
    ended = 0
    lengths = np.zeros(4, dtype=int)
    for (_, _, term, trunc, info), (*_, winfo) in pairs[1:]:
        lengths += info["_duration"]
        done = term | trunc
        assert np.array_equal(winfo.get("_episode", np.zeros(4, bool)), done)
        if done.any():
            stats = winfo["episode"]
            # The return is minus the task completion time; the autoreset step adds nothing.
            np.testing.assert_allclose(stats["r"][done], -info["elapsed"][done])
            np.testing.assert_array_equal(stats["l"][done], lengths[done])
            lengths[done] = 0
            ended += int(done.sum())
    assert ended >= 8
    assert len(wrapped.return_queue) == ended


def test_normalize_observation_and_clip_reward_transform_the_batch() -> None:
    from gymnasium.wrappers.vector import ClipReward, NormalizeObservation

    _, wrapped, pairs = lockstep(lambda e: ClipReward(NormalizeObservation(e), -6.0, -1.0))
    norm = wrapped.env
    assert isinstance(norm, NormalizeObservation)
    assert norm.obs_rms.count > 60 * 4
    mean, std = norm.obs_rms.mean, np.sqrt(norm.obs_rms.var + norm.epsilon)
    (obs, *_), (wobs, *_) = pairs[-1]
    np.testing.assert_allclose(wobs, ((obs - mean) / std).astype(np.float32), rtol=1e-5, atol=1e-5)
    rewards = np.array([p[0][1] for p in pairs[1:]])
    wrewards = np.array([p[1][1] for p in pairs[1:]])
    np.testing.assert_array_equal(wrewards, np.clip(rewards, -6.0, -1.0))
    assert (rewards < -6.0).any() and (rewards > -1.0).any()  # both bounds were exercised
    assert wrapped.unwrapped.action_masks().shape == (4, 20)


def test_a_batch_steps_in_a_child_forked_after_it_stepped() -> None:
    """A batch's own pool does not survive fork either (its threads stay in the parent): a
    child stepping a batch its parent had built and stepped used to wait forever."""
    env = SortVectorEnv(num_envs=3, threads=2)
    env.reset(seed=0)
    actions = np.zeros(3, dtype=np.int64)
    env.step(actions)

    def step_again() -> None:
        env.reset(seed=1)
        env.step(actions)

    code = forked_exit_code(step_again)
    assert code == 0, f"the forked child's step: exit code {code}"
    env.step(actions)
