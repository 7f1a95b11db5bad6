"""The Rust batch env as a Gymnasium ``VectorEnv``: ``gym.make_vec("forearm_push/Sort-v0",
num_envs=N, vectorization_mode="vector_entry_point")``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NoReturn

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from forearm_push._core import Batch
from forearm_push.config import ConfigLike, config_dict, load_config
from forearm_push.envs.sort import ForearmPushSortEnv, check_options, stream_seed

TERMINATIONS = np.array([None, "success", "fallen", "stuck", "toppled"], dtype=object)

INFO_KEYS = (
    "termination",
    "duration",
    "elapsed",
    "action_valid",
    "action_kind",
    "action_object",
    "objects_moved",
    "sorted",
    "is_success",
)
#: The keys of a reset's info, as the single env's ``reset`` gives them.
RESET_INFO_KEYS = ("elapsed", "sorted", "is_success", "termination")


def seed_streams(seed: int | list[int | None] | None, n: int, first: bool) -> list[int | None]:
    """The core seed stream of each env: env i seeded with ``seed + i`` (or ``seed[i]``) gets
    the stream that a single env ``reset(seed=seed + i)`` gets. An unseeded env continues its
    stream, or on the ``first`` reset starts one from fresh entropy, as a single env does."""
    if seed is None:
        seeds: list[int | None] = [None] * n
    elif isinstance(seed, int | np.integer):
        seeds = [int(seed) + i for i in range(n)]
    elif isinstance(seed, list | tuple | range | np.ndarray):
        seeds = list(seed)
    else:
        raise TypeError(
            f"seed must be an int, a list of ints (or None) per env, or None, not {seed!r}"
        )
    if len(seeds) != n:
        raise ValueError(f"got {len(seeds)} seeds for {n} envs")
    if first:
        fresh = np.random.SeedSequence().generate_state(n)
        seeds = [int(f) if s is None else s for s, f in zip(seeds, fresh, strict=True)]
    return [None if s is None else stream_seed(gym.utils.seeding.np_random(s)[0]) for s in seeds]


def batch_obs(batch: Batch, obs_mode: str, finals: bool = False) -> Any:
    """The batch's observations in ``obs_mode`` (``finals``: those that ended episodes)."""
    state = batch.final_obs() if finals else batch.obs()
    if obs_mode == "state":
        return state
    pixels = batch.pixels(finals)
    if obs_mode == "pixels":
        return pixels
    return {"state": state, "pixels": pixels}


def tile(frames: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Frames (n, h, w, 3) laid out on a near-square grid, blank cells black."""
    n, h, w, c = frames.shape
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    grid = np.zeros((rows * h, cols * w, c), dtype=np.uint8)
    for i, frame in enumerate(frames):
        r, k = divmod(i, cols)
        grid[r * h : (r + 1) * h, k * w : (k + 1) * w] = frame
    return grid


def refuse_pickling(env: object) -> NoReturn:
    """The ``TypeError`` of pickling a batch env, saying what pickles instead."""
    name = type(env).__name__
    raise TypeError(
        f"{name} does not pickle: its envs live in one Rust batch whose autoreset bookkeeping "
        f"has no snapshot. Pickle what builds it (its config pickles: {name}(n, config=env."
        "config)) or single envs, which pickle with their full state"
    )


def check_actions(actions: Any, n: int, n_actions: int) -> NDArray[np.int64]:
    """Actions as an int64 array of shape (n,), or a ``ValueError`` naming the problem."""
    a = np.asarray(actions)
    if a.shape != (n,):
        raise ValueError(f"actions must have shape ({n},), got {a.shape}")
    if a.dtype.kind not in "iu":
        raise ValueError(f"actions must be integers, got dtype {a.dtype}")
    bad = np.flatnonzero((a < 0) | (a >= n_actions))
    if bad.size:
        raise ValueError(
            f"action {a[bad[0]]} of env {bad[0]} is outside the action space [0, {n_actions})"
        )
    return a.astype(np.int64)


class SortVectorEnv(gym.vector.VectorEnv[Any, Any, Any]):
    """``num_envs`` sorting tasks stepped in parallel in Rust (``threads``: 0 = one per core).

    NEXT_STEP autoreset: the step after an episode ends starts the next one (its action is
    ignored, its reward 0, and every action is valid in that step's mask). ``infos`` are
    dicts of arrays with ``_key`` masks, as Gymnasium's vector envs give them: ``reset``
    reports each env's ``elapsed``, ``sorted``, ``is_success`` and ``termination`` (the single
    env's reset info), a step every key of the single env's step info, and an autoreset
    step, for the envs it reset, only the reset's keys. ``reset(seed=s)`` seeds env i with
    ``s + i``, giving exactly the episodes of single envs reset with those seeds. ``reset``
    takes no options.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": ["rgb_array"],
        "render_fps": ForearmPushSortEnv.metadata["render_fps"],
    }

    def __init__(
        self,
        num_envs: int = 1,
        config: ConfigLike = None,
        threads: int = 0,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        defaults: Mapping[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not one of [None, 'rgb_array']")
        self.config = load_config(config, defaults=defaults, **overrides)
        # gym.make_vec passes the registered step limit; like the TimeLimit wrapper of a
        # single env, the lower of it and task.max_steps truncates.
        limit = config_dict(self.config)["task"]["max_steps"]
        if max_episode_steps is not None and max_episode_steps < limit:
            self.config = load_config(self.config, max_steps=max_episode_steps)
        self.num_envs = int(num_envs)
        self._batch = Batch(self.config, self.num_envs, threads, "next_step")
        single = ForearmPushSortEnv(self.config)
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._n_actions = int(single.action_space.n)
        self.obs_mode = single.obs_mode
        self.render_mode = render_mode
        self._started = False

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        check_options(options, ())
        super().reset(seed=int(seed) if isinstance(seed, int | np.integer) else None)
        self._batch.reset(seed_streams(seed, self.num_envs, first=not self._started))
        self._started = True
        raw = self._batch.reset_info()
        # A reset always starts a running episode (the core rejects finished tables).
        raw["is_success"] = np.zeros(self.num_envs, dtype=bool)
        raw["termination"] = TERMINATIONS[np.zeros(self.num_envs, dtype=np.int64)]
        every = np.ones(self.num_envs, dtype=bool)
        infos = {}
        for key in RESET_INFO_KEYS:
            infos[key] = raw[key]
            infos[f"_{key}"] = every
        return batch_obs(self._batch, self.obs_mode), infos

    def step(
        self, actions: Any
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        self._batch.step(check_actions(actions, self.num_envs, self._n_actions))
        rewards, terminated, truncated = self._batch.results()
        raw = self._batch.info()
        stepped = ~raw["reset"]
        every = np.ones(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        raw["termination"] = TERMINATIONS[raw["status"]]
        for key in INFO_KEYS:
            infos[key] = raw[key]
            # An autoreset env reports its reset's info, the keys of RESET_INFO_KEYS.
            infos[f"_{key}"] = every if key in RESET_INFO_KEYS else stepped
        # The 3D execution's contact counts (physics.execution = "3d"; zeros under "2d").
        for key in ("n_contacts", "n_contacts_outside_sweep"):
            infos[key] = raw[key]
            infos[f"_{key}"] = stepped
        return batch_obs(self._batch, self.obs_mode), rewards, terminated, truncated, infos

    def __getstate__(self) -> NoReturn:
        refuse_pickling(self)

    def render(self) -> NDArray[np.uint8] | None:
        """``rgb_array``: every env's frame tiled on a near-square grid."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array'")
            return None
        return tile(self._batch.render_frames())

    def action_masks(self) -> NDArray[np.bool_]:
        """Masks of every env, shape (num_envs, 2 N), True where valid."""
        return self._batch.action_masks()

    def positions(self, i: int) -> NDArray[np.float64]:
        """Object centres of env ``i``."""
        return self._batch.positions(i)
