"""Fuzzing the public API with hypothesis: scenes, configs, actions, snapshots and policy
observations. Bad input may only raise the documented exceptions (``ValueError`` and its
subclasses ``ConfigError``, ``SceneError``, ``InvalidActionError``; ``TypeError`` for the
wrong kind of object), never crash, hang or panic, and the env works normally afterwards.

``CI=true`` runs a fixed set of examples (hypothesis' derandomize), so CI is reproducible.
"""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import forearm_push
from forearm_push import Config, ConfigError, SceneError
from forearm_push._core import TaskState
from forearm_push.config import config_dict, load_config
from forearm_push.envs.sort import ForearmPushSortEnv
from forearm_push.policies import GreedyPolicy, LookaheadPolicy, MCTSPolicy, RandomPolicy
from forearm_push.vector import SortVectorEnv

ID = forearm_push.registration.SORT_V0

settings.register_profile(
    "fuzz",
    max_examples=int(os.environ.get("FUZZ_EXAMPLES", "60")),
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.register_profile("fuzz-ci", parent=settings.get_profile("fuzz"), derandomize=True)
settings.load_profile("fuzz-ci" if os.environ.get("CI") else "fuzz")

PAPER = config_dict(Config())
KEYS = sorted(f"{section}.{key}" for section, table in PAPER.items() for key in table)

numbers = st.one_of(
    st.integers(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e-300, 1e300, -1e300, math.nan, math.inf, 2**63, -(2**63) - 1]),
)
leaves = st.one_of(numbers, st.booleans(), st.text(max_size=8), st.none())
values = st.recursive(
    leaves,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=6,
)


def usable(env: ForearmPushSortEnv) -> None:
    """A normal reset and step still work."""
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    _, reward, *_ = env.step(int(np.flatnonzero(env.action_masks())[0]))
    assert reward < 0


@pytest.fixture(scope="module")
def shared() -> ForearmPushSortEnv:
    return ForearmPushSortEnv()


@given(entries=st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=12), values, max_size=4))
def test_fuzzed_configs_build_or_raise_config_errors(entries: dict[str, Any]) -> None:
    try:
        config = load_config(entries)
    except (ValueError, TypeError) as e:
        # ConfigError for keys and values; ValueError for a value with no TOML form.
        assert isinstance(e, ConfigError) or "config key" in str(e), repr(e)
        return
    assert load_config(config) is not config and config_dict(load_config(config)) == config_dict(
        config
    )


def around(low: float, high: float) -> st.SearchStrategy[float]:
    """Floats in [low, high] at millimetre resolution: a denormal goal radius, say, rounds
    to 0 in the float32 observation bounds, which Gymnasium's checker warns about."""
    return st.integers(round(low * 1000), round(high * 1000)).map(lambda v: v / 1000)


# Values around the defaults that still build an env and leave every loop short; the
# loop-count bounds themselves are the core config's tests.
NEAR_DEFAULT = {
    "scene.n_objects": st.tuples(st.integers(-1, 12), st.integers(-1, 12)).map(list),
    "scene.max_objects": st.integers(-1, 70),
    "scene.object_radius": around(-0.01, 0.2),
    "scene.goal_radius": around(-0.1, 0.4),
    "scene.workspace_x": st.tuples(around(-0.8, -0.1), around(-0.8, -0.1)).map(list),
    "timing.velocity_scaling": around(-0.5, 2.0),
    "timing.cartesian_speed": around(-0.1, 1.0),
    "push.pusher_length": around(-0.1, 0.8),
    "physics.friction": around(-1.0, 3.0),
    "task.invalid_action_penalty": around(-5.0, 10.0),
    "task.max_steps": st.integers(-5, 60),
    "task.invalid_action": st.sampled_from(["raise", "penalize", "ignore"]),
}


@given(
    entries=st.fixed_dictionaries({}, optional=NEAR_DEFAULT),
    seed=st.integers(0, 2**32),
)
def test_fuzzed_envs_run_or_refuse_their_config(entries: dict[str, Any], seed: int) -> None:
    try:
        env = gym.make(ID, config=entries).unwrapped
    except ConfigError:
        return
    try:
        env.reset(seed=seed)
    except SceneError:
        return  # no table of this config could be sampled
    for _ in range(3):
        valid = np.flatnonzero(env.action_masks())
        if valid.size == 0:
            break
        _, reward, terminated, truncated, _ = env.step(int(valid[0]))
        assert np.isfinite(reward)
        if terminated or truncated:
            break


coordinates = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.floats(-0.7, 0.1)
arrays = st.one_of(
    hnp.arrays(
        np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=12), elements=coordinates
    ),
    hnp.arrays(np.int64, hnp.array_shapes(max_dims=2, max_side=12), elements=st.integers(-3, 3)),
    st.lists(st.floats(-0.6, 0.0), max_size=12).map(
        lambda v: [v[i : i + 2] for i in range(0, len(v), 2)]
    ),
    values,
)


@given(
    scene=st.fixed_dictionaries(
        {}, optional={"positions": arrays, "colors": arrays, "goals": arrays, "extra": values}
    ),
    other=st.dictionaries(st.text(max_size=8), values, max_size=2),
)
def test_fuzzed_scenes_start_or_raise_scene_errors(
    shared: ForearmPushSortEnv, scene: dict[str, Any], other: dict[str, Any]
) -> None:
    try:
        shared.reset(options={"scene": scene, **other})
    except ValueError:  # SceneError for the table, ValueError for an unknown option
        pass
    else:
        valid = np.flatnonzero(shared.action_masks())
        assert valid.size, "a started table has a valid action"
        shared.step(int(valid[-1]))
    usable(shared)


actions = st.one_of(
    st.integers(-(2**70), 2**70),
    st.integers(-3, 25),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=3),
    st.none(),
    hnp.arrays(hnp.scalar_dtypes(), hnp.array_shapes(min_dims=0, max_dims=2, max_side=3)),
    st.lists(st.integers(0, 19), max_size=3),
)


@given(action=actions)
def test_fuzzed_actions_step_or_raise_value_errors(shared: ForearmPushSortEnv, action: Any) -> None:
    shared.reset(seed=0)
    try:
        _, reward, *_ = shared.step(action)
    except ValueError:
        pass
    else:
        assert np.isfinite(reward)
    usable(shared)


@pytest.fixture(scope="module")
def vector() -> SortVectorEnv:
    return SortVectorEnv(3, threads=1)


@given(actions=actions | hnp.arrays(np.int64, 3, elements=st.integers(-2, 22)))
def test_fuzzed_batch_actions_step_or_raise_value_errors(
    vector: SortVectorEnv, actions: Any
) -> None:
    vector.reset(seed=0)
    try:
        vector.step(actions)
    except ValueError:
        pass
    vector.reset(seed=1)
    _, rewards, *_ = vector.step(np.zeros(3, dtype=np.int64))
    assert np.all(rewards < 0)


snapshots = st.one_of(
    values,
    st.binary(max_size=64),
    st.sampled_from([3, 10, 20]).map(
        lambda slots: ForearmPushSortEnv(max_objects=slots, n_objects=[3, 3]).get_state()
    ),
)


@given(state=snapshots)
def test_fuzzed_snapshots_restore_or_raise(shared: ForearmPushSortEnv, state: Any) -> None:
    shared.reset(seed=0)
    try:
        shared.set_state(state)
    except (TypeError, ValueError):
        pass
    usable(shared)


def snapshot_bytes() -> bytes:
    env = ForearmPushSortEnv(n_objects=[4, 4])
    env.reset(seed=3)
    env.step(0)
    return env.get_state().to_bytes()


SNAPSHOT = snapshot_bytes()


@given(
    edits=st.lists(
        st.tuples(st.integers(0, len(SNAPSHOT) - 1), st.integers(0, 255)), min_size=1, max_size=4
    ),
    cut=st.integers(0, len(SNAPSHOT)),
)
def test_corrupted_snapshot_bytes_load_or_raise(
    shared: ForearmPushSortEnv, edits: list[tuple[int, int]], cut: int
) -> None:
    data = bytearray(SNAPSHOT)
    for index, value in edits:
        data[index] = value
    try:
        state = TaskState.from_bytes(bytes(data[:cut] if cut < 8 else data))
        shared.set_state(state)
        for action in range(2 * shared.slots):
            _, _, terminated, truncated, _ = shared.step(action)
            if terminated or truncated:
                break
    except (ValueError, RuntimeError):  # RuntimeError: stepping an episode that is over
        pass
    usable(shared)


POLICIES = [
    GreedyPolicy(), RandomPolicy(seed=1), LookaheadPolicy(depth=1, beam=2),
    MCTSPolicy(simulations=8),
]  # fmt: skip


@given(
    observation=st.one_of(
        hnp.arrays(
            np.float32,
            st.sampled_from([(46,), (2, 46), (45,), (84, 84, 3), (1, 1, 46), ()]),
            elements=st.floats(-2.0, 2.0, width=32)
            # float32-exact extremes: hypothesis rejects values the dtype would round
            | st.sampled_from(
                [np.nan, np.inf, *(float(np.float32(v)) for v in (1e30, -1e30, 1e-30))]
            ),
        ),
        hnp.arrays(hnp.scalar_dtypes(), st.sampled_from([(46,), (2, 46)])),
        st.dictionaries(st.sampled_from(["state", "pixels"]), arrays, max_size=2),
        values,
    ),
    policy=st.sampled_from(POLICIES),
)
def test_fuzzed_observations_decide_or_raise(observation: Any, policy: Any) -> None:
    try:
        actions, _ = policy.predict(observation)
    except (TypeError, ValueError):
        return
    assert np.all((0 <= actions) & (actions < 20))
