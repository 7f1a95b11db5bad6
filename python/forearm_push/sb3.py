"""The Rust batch env as a stable-baselines3 ``VecEnv`` (needs ``pip install
"forearm_push[sb3]"``): same-step autoreset, ``terminal_observation`` and
``TimeLimit.truncated`` in the infos, and ``env_method("action_masks")`` answered from the
batch's mask buffer, so sb3-contrib's MaskablePPO trains on it unchanged."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NoReturn

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

try:
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnv,
        VecEnvIndices,
        VecEnvObs,
        VecEnvStepReturn,
    )
except ImportError as e:
    raise ModuleNotFoundError(
        f'forearm_push.sb3 needs stable-baselines3 ({e}): pip install "forearm_push[sb3]"',
        name=e.name,
    ) from e

from forearm_push._core import Batch
from forearm_push.config import ConfigLike, load_config
from forearm_push.envs.sort import ForearmPushSortEnv, check_options
from forearm_push.vector import (
    TERMINATIONS,
    batch_obs,
    check_actions,
    refuse_pickling,
    seed_streams,
)

KINDS = ("pick", "push")


class SortVecEnv(VecEnv):
    """``num_envs`` sorting tasks stepped in parallel in Rust (``threads``: 0 = one per core).

    ``seed(s)`` then ``reset()`` gives env i the episodes of a single env reset with seed
    ``s + i``. Attributes set with ``set_attr`` are kept per env and read back by
    ``get_attr``; other names are read from a prototype single env (spaces, config). It
    takes no reset options: after ``set_options`` with any key, ``reset`` raises
    ``ValueError``, as ``SortVectorEnv.reset`` does.
    """

    def __init__(
        self, num_envs: int = 1, config: ConfigLike = None, threads: int = 0, **overrides: Any
    ) -> None:
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config = load_config(config, **overrides)
        self._batch = Batch(self.config, int(num_envs), threads, "same_step")
        self._prototype = ForearmPushSortEnv(self.config)
        self.obs_mode = self._prototype.obs_mode
        self._attrs: list[dict[str, Any]] = [{"render_mode": None} for _ in range(num_envs)]
        self._actions: NDArray[np.int64] | None = None
        self._started = False
        super().__init__(
            int(num_envs), self._prototype.observation_space, self._prototype.action_space
        )

    def reset(self) -> VecEnvObs:
        # Like SortVectorEnv, the batch takes no reset options (a given scene is a single
        # env's); set_options would otherwise be dropped silently.
        for options in self._options:
            check_options(options, ())
        self._batch.reset(seed_streams(list(self._seeds), self.num_envs, first=not self._started))
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return batch_obs(self._batch, self.obs_mode)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_actions(
            np.asarray(actions).reshape(-1), self.num_envs, int(self.action_space.n)
        )

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_async() must come before step_wait()")
        if not self._started:
            raise RuntimeError("call reset() before step()")
        self._batch.step(self._actions)
        self._actions = None
        rewards, terminated, truncated = self._batch.results()
        raw = self._batch.info()
        dones = terminated | truncated
        mode = self.obs_mode
        final = batch_obs(self._batch, mode, finals=True) if dones.any() else None
        infos: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            info = {
                "duration": float(raw["duration"][i]),
                "elapsed": float(raw["elapsed"][i]),
                "action_valid": bool(raw["action_valid"][i]),
                "action_kind": KINDS[raw["action_kind"][i]],
                "action_object": int(raw["action_object"][i]),
                "objects_moved": int(raw["objects_moved"][i]),
                "sorted": int(raw["sorted"][i]),
                "is_success": bool(raw["is_success"][i]),
                "termination": TERMINATIONS[raw["status"][i]],
            }
            if dones[i]:
                assert final is not None
                info["terminal_observation"] = (
                    {k: v[i] for k, v in final.items()} if isinstance(final, dict) else final[i]
                )
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos.append(info)
        return batch_obs(self._batch, mode), rewards.astype(np.float32), dones, infos

    def __getstate__(self) -> NoReturn:
        refuse_pickling(self)

    def close(self) -> None:
        """Nothing to release: the batch lives in this process."""

    def action_masks(self) -> NDArray[np.bool_]:
        """Masks of every env, shape (num_envs, 2 N), True where valid."""
        return self._batch.action_masks()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        out = []
        for i in self._get_indices(indices):
            if attr_name in self._attrs[i]:
                out.append(self._attrs[i][attr_name])
            else:
                out.append(getattr(self._prototype, attr_name))
        return out

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._get_indices(indices):
            self._attrs[i][attr_name] = value

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        if method_name == "action_masks":
            idx = list(self._get_indices(indices))
            return list(self._batch.action_masks()[idx])
        raise AttributeError(
            f"SortVecEnv has no per-env method {method_name!r}: only 'action_masks' is supported"
        )

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper[Any, Any, Any, Any]], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return list(self._batch.render_frames())
