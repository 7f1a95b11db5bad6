"""The sorting task as a Gymnasium environment."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from numpy.typing import NDArray

from forearm_push._core import SceneError, SortCore, TaskState
from forearm_push.config import ConfigLike, config_dict, load_config

ObsType = NDArray[np.float32] | NDArray[np.uint8] | dict[str, NDArray[Any]]

#: The keys ``reset(options=...)`` understands.
RESET_OPTIONS = ("scene",)


class ForearmPushSortEnv(gym.Env[ObsType, np.int64]):
    """
    ## Description

    A UR5 sorts red and blue cylinders into two circular goal regions, the task of Cosgun et
    al., "Embracing Contact: Pushing Multiple Objects with Robot's Forearm" (arXiv 1906.06866).
    Each step is one high-level action on one object: *pick* it and place it at a random free
    point of its goal region, or *push* it: sweep the forearm along a straight line toward the
    centre of its goal, moving it and whatever is in the way (rapier2d rigid-body physics with
    Coulomb table friction). The cost of an action is how long the arm takes to execute it,
    from a kinematic model of the UR5 (analytic IK from its URDF, time-optimal trapezoidal
    joint moves, fixed-speed Cartesian segments, gripper times). The paper's one-step greedy
    planner is ``forearm_push.policies.GreedyPolicy``.

    ## Action Space

    ``Discrete(2 N)`` with N = ``scene.max_objects`` slots (default 10):

    | Action      | Meaning                                                       |
    |-------------|---------------------------------------------------------------|
    | a < N       | pick(a): pick object a and place it in its goal region        |
    | N <= a < 2N | push(a - N): sweep the forearm through object a - N to its goal |

    An action is valid when its slot holds an object that is not yet sorted and the arm can
    execute it (IK at every waypoint, a free place point, a collision-free sweep start);
    ``action_masks()`` returns the valid set as a boolean array (True = valid), the form
    sb3-contrib's MaskablePPO reads; ``forearm_push.wrappers.ActionMaskObservation`` adds it to
    the observation, where TorchRL reads it.

    ## Observation Space

    ``Box(4 N + 6,)`` of float32: for each slot i, then each goal g (row 0 red, row 1 blue):

    | Num        | Observation                | Min                 | Max                 |
    |------------|----------------------------|---------------------|---------------------|
    | 4 i        | x of object i (m)          | table x min - 0.5   | table x max + 0.5   |
    | 4 i + 1    | y of object i (m)          | table y min - 0.5   | table y max + 0.5   |
    | 4 i + 2    | 1 if object i is red       | 0                   | 1                   |
    | 4 i + 3    | 1 if object i is blue      | 0                   | 1                   |
    | 4 N + 3 g  | x of goal g (m)            | as above            | as above            |
    | 4 N + 3 g + 1 | y of goal g (m)         | as above            | as above            |
    | 4 N + 3 g + 2 | radius of goal g (m)    | 0                   | ``scene.goal_radius`` |

    Empty slots are all zeros. Coordinates are in the robot base frame (z up, the arm reaches
    the workspace along -x); positions beyond the bounds (only objects fallen off the table)
    are clipped to them.

    With ``state_layout="goal_relative"`` (config ``task.state_layout``) each slot has 8
    entries, ``Box(8 N + 6,)``: the four above, then the object's offset from its own goal
    centre (dx, dy), that distance, and 1 if the object is sorted. The same features for every
    object whatever its colour or slot, which is what lets a policy shared across slots
    generalise over object counts (``agents/`` measures it). The goals stay at the end.

    With ``obs_mode="pixels"`` (config ``task.obs_mode``) the observation is instead the
    top-down image ``Box(0, 255, (render.pixel_height, render.pixel_width, 3), uint8)``
    (84 x 84 by default), and with ``"state+pixels"`` a ``Dict`` of both under ``"state"``
    and ``"pixels"``.

    ## Rewards

    Minus the action's duration in seconds, so the undiscounted return is minus the task
    completion time, the paper's metric. A masked action costs ``task.invalid_action_penalty``
    seconds (default 2). Failing never pays: the step that ends an episode "fallen",
    "stuck" or (in 3D) "toppled" also costs ``task.failure_penalty`` seconds per object
    unsorted before or after it (whichever are more). The default, ``"auto"``, is an upper
    bound on the duration of any pick&place, from the arm's limits alone
    (``forearm_push.robot.UR5().pick_time_bound()``, 31.9 s against about 9.5 s for a
    typical pick), so a failure returns less than finishing by pick&place from where the
    failing action was chosen; a number sets it, 0 turns it off.
    ``info["elapsed"]`` leaves the failure penalty out (a masked action's penalty is its
    duration, and counts). Optional terms, off by default:
    ``task.progress_weight`` times the decrease of the heuristic (sum of object-to-goal-centre
    distances, m), and ``task.success_bonus`` on success.

    ## Starting State

    ``reset`` draws the object count uniformly from ``scene.n_objects`` (default [3, 10]), half
    red and half blue (odd counts: the extra one either colour), object centres uniformly in
    the workspace rectangle (x in [-0.55, -0.25], y in [-0.30, 0.30]) at least 2 r apart and
    none inside its own goal, and the two goal centres in the same rectangle at least 0.30 m
    apart. ``reset(options={"scene": {"positions": (n, 2), "colors": (n,), "goals": (2, 2)}})``
    starts from that table instead, its coordinates rounded to float32 as every stored
    coordinate is, the precision of observations (colours 0 red, 1 blue; validated: overlaps, NaN,
    shapes and slot counts raise ``SceneError``, and so does a table already sorted or on
    which no action is valid). ``"scene"`` is the only option: another key raises
    ``ValueError`` naming it.

    ## Episode End

    1. Termination: every object is inside its goal region (``info["is_success"]``).
    2. Termination: an object left the table (``info["termination"] == "fallen"``).
    3. Termination: objects remain unsorted but no action is valid (``"stuck"``).
    4. Termination (``physics.execution = "3d"`` only): an object ended tipped over
       (``"toppled"``).
    5. Truncation: ``task.max_steps`` steps (default 40). The env truncates by itself, so
       ``gym.make`` adds no ``TimeLimit`` and ``gym.make(id, max_steps=K)`` runs K steps;
       ``spec.max_episode_steps`` reports ``task.max_steps``. A ``max_episode_steps`` given
       to ``gym.make`` adds a ``TimeLimit``, which can only shorten episodes.

    ## Arguments

    ```python
    import gymnasium as gym
    import forearm_push  # registers the ids

    env = gym.make("forearm_push/Sort-v0", config="my.toml", n_objects=[3, 6])
    ```

    | Parameter   | Type                    | Default | Description                              |
    |-------------|-------------------------|---------|------------------------------------------|
    | config      | path, dict, Config, None | None   | keys that differ from configs/paper.toml |
    | render_mode | "rgb_array", "human", None | None | top-down frames; human needs pygame |
    | defaults    | dict, None              | None    | keys beneath config and overrides (v1's) |
    | **overrides | any                     |         | ``key`` or ``section.key`` = value       |

    ``execution="3d"`` (``physics.execution``, default ``"2d"``) executes each step with the
    arm's URDF collision shapes along its joint trajectory in rapier3d, the objects
    cylinders of ``scene.object_height`` on a table; the observation is that outcome, while
    ``predict()`` and the planners keep the 2D model. ``[physics3d]`` holds its
    ``time_step``, ``solver_substeps``, ``topple_angle`` (degrees) and ``edge_rounding``
    (the cylinders' rounded edges, default 2 mm; 0 for sharp ones).

    A keyword that names no config key raises ``forearm_push.UnexpectedKeywordError``, a
    ``TypeError`` (as for any unexpected keyword argument) and a ``ConfigError``.

    ``info`` holds ``duration``, ``elapsed``, ``action_kind``, ``action_object``,
    ``action_valid``, ``objects_moved`` (and the indices ``moved``), ``sorted``,
    ``is_success``, ``termination``, for a valid pick its place point ``place``, for a
    valid push its sweep's ends ``sweep_start`` and ``sweep_end``, and, for an invalid
    action, ``invalid_reason``. A step
    executed in 3D adds ``contacts`` (dicts of ``link``, ``object``, ``motion``,
    ``segment``, ``time``; a pick's carried object is the link ``"picked_object"``),
    ``contacts_outside_sweep``, ``toppled``, ``fallen`` and ``missed_grasp``.

    On the unwrapped env: ``predict(action)`` (the outcome without changing anything),
    ``get_state()`` / ``set_state(state)`` (the whole state, generator included; snapshots
    pickle), and the table as ``positions``, ``colors``, ``goals``. The env pickles and
    deep-copies, wrapped by ``gym.make`` or not, and the copy continues bit-identically.

    ## Vectorized environment

    ``gym.make_vec("forearm_push/Sort-v0", num_envs=N, vectorization_mode="vector_entry_point")``
    returns ``forearm_push.vector.SortVectorEnv``: N tasks stepped in parallel in Rust,
    NEXT_STEP autoreset, ``action_masks()`` of shape (N, 2 N_slots), and env i seeded
    ``seed + i`` replaying exactly the single env reset with that seed. For
    stable-baselines3, ``forearm_push.sb3.SortVecEnv`` is the same batch with same-step
    autoreset.

    ## Versions

    ``forearm_push/Sort-v0`` pushes with the paper's abstraction: a 0.32 x 0.08 m block
    centred on the tool (``push.model = "paper"``). ``forearm_push/Sort-v1`` pushes with the
    arm's own geometry (``push.model = "arm"``): at each physics step the 2D pusher is the
    arm's collision shapes (forearm, wrist links, any gripper) inside the object-height band
    ``[0, scene.object_height]``, projected onto the table at the configuration of the
    IK-tracked sweep at that instant, one rapier2d body per link slice. The back-off and its
    1.25x clearance check, the sweep's end, the masks, ``predict()`` and the planners use
    that footprint. v1 sweeps in the pose ``forearm-push sweep-pose`` chose, which is the
    paper's (tool 0.07 m above the table, tool z along the push, tool x down): the poses
    that slant the forearm into the band tip the cylinders over in 3D, so the wrist cluster
    (``wrist_2_link``, ``wrist_3_link``) is what pushes. Both ids
    take the same arguments; ``forearm_push.registration.V1_OVERRIDES`` (and
    ``configs/v1.toml``) are what v1 changes, registered as its ``defaults``: a ``config``
    or an override that sets one of those keys wins.

    ## Version History

    * v0: Initial version (the paper's block pusher); its actions are collision-checked
      against the table and the base with the arm's URDF shapes.
    * v1: The arm's band-clipped footprint as the pusher, in the searched sweep pose; its
      pushes are planned on the IK branch their timed sweep executes.
    * v1: Redefined: the sweep pose is the paper's, since the search now screens poses in 3D
      and drops those whose pushes topple objects, so v1's earlier results and agents do not
      reproduce under this id. It was tool 0.03 m up, rolled -135 and tilted 60 degrees
      (``timing.push_height = 0.03``, ``timing.sweep_roll = -2.356194490192345``,
      ``timing.sweep_tilt = 1.0471975511965976`` restore it), which put the forearm in the
      band and tipped cylinders over in about half of its 3D pushes.
    * Both, ``execution="3d"`` only: the cylinders' edges rounded by 2 mm
      (``physics3d.edge_rounding = 0`` restores sharp ones) and far contact pairs skipped,
      for speed; 3D outcomes changed (2D unchanged).
    * Both, ``execution="3d"`` only: a 0.05 s step with 10 solver substeps (it was 0.02 s
      with 4; ``physics3d.time_step = 0.02`` and ``physics3d.solver_substeps = 4`` restore
      it), for speed; 3D outcomes changed (2D unchanged).
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 12}  # noqa: RUF012
    _spec: EnvSpec | None = None

    def __init__(
        self,
        config: ConfigLike = None,
        render_mode: str | None = None,
        defaults: Mapping[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        self.config = load_config(config, defaults=defaults, **overrides)
        self._core = SortCore(self.config)
        cfg = config_dict(self.config)
        self.slots: int = self._core.slots
        self.action_space = spaces.Discrete(2 * self.slots)
        low, high = self._core.obs_bounds()
        state_space = spaces.Box(low, high, dtype=np.float32)
        r = cfg["render"]
        pixel_space = spaces.Box(0, 255, (r["pixel_height"], r["pixel_width"], 3), np.uint8)
        self.obs_mode: str = cfg["task"]["obs_mode"]
        self.observation_space: spaces.Space[Any] = {
            "state": state_space,
            "pixels": pixel_space,
            "state+pixels": spaces.Dict({"state": state_space, "pixels": pixel_space}),
        }[self.obs_mode]
        self._goal_radius = float(cfg["scene"]["goal_radius"])
        self.max_steps: int = cfg["task"]["max_steps"]
        self._started = False
        self._window: Any = None

    @property
    def spec(self) -> EnvSpec | None:  # type: ignore[override]
        """The spec ``gym.make`` recorded. The env truncates by itself at ``task.max_steps``
        (it is registered without ``max_episode_steps``), so that is the step limit the spec
        reports."""
        return self._spec

    @spec.setter
    def spec(self, spec: EnvSpec | None) -> None:
        if spec is not None and spec.max_episode_steps is None:
            spec = dataclasses.replace(spec, max_episode_steps=self.max_steps)
        self._spec = spec

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsType, dict[str, Any]]:
        scene = check_options(options, RESET_OPTIONS).get("scene")
        super().reset(seed=seed)
        # The core's seed stream starts from np_random on a seeded (or the first) reset and
        # runs on by itself after that, so the batch env can replay it exactly.
        stream = None
        if seed is not None or not self._started:
            stream = stream_seed(self.np_random)
        if scene is None:
            self._core.reset(stream)
        else:
            self._core.reset_to(*_scene_arrays(scene), stream)
        self._started = True
        if self.render_mode == "human":
            self.render()
        return self._obs(), self._info()

    def step(self, action: Any) -> tuple[ObsType, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        index = self._action_index(action)
        if self.render_mode == "human":
            for frame in self._core.animate(index):
                self._show(frame)
        reward, terminated, truncated, info = self._core.step(index)
        del info["positions"]
        return self._obs(), reward, terminated, truncated, info

    def __getstate__(self) -> dict[str, Any]:
        """Pickles (and deep-copies) as its config, render mode, generators and the core's full
        state as snapshot bytes, so the copy continues bit-identically; a human-mode window is
        not carried over (the copy opens its own)."""
        state = self.__dict__.copy()
        state["_core"] = self._core.get_state()
        state["_window"] = None
        state.pop("_clock", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        snapshot = state.pop("_core")
        self.__dict__.update(state)
        self._core = SortCore(self.config)
        self._core.set_state(snapshot)

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        """``rgb_array``: the top-down frame (render.height, render.width, 3) uint8; ``human``:
        shows it in a window (needs pygame); ``None``: nothing."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        frame = self._core.render()
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._window = None

    def _show(self, frame: NDArray[np.uint8]) -> None:
        try:
            import pygame
        except ImportError as e:
            raise gym.error.DependencyNotInstalled(
                'render_mode="human" needs pygame: pip install "forearm_push[human]"'
            ) from e
        if self._window is None:
            pygame.init()
            pygame.display.init()
            self._window = pygame.display.set_mode(frame.shape[1::-1])
            self._clock = pygame.time.Clock()
        surface = pygame.surfarray.make_surface(frame.swapaxes(0, 1))
        self._window.blit(surface, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.metadata["render_fps"])

    def _obs(self) -> ObsType:
        if self.obs_mode == "state":
            return self._core.obs()
        if self.obs_mode == "pixels":
            return self._core.pixels()
        return {"state": self._core.obs(), "pixels": self._core.pixels()}

    def action_masks(self) -> NDArray[np.bool_]:
        """Boolean mask over the 2 N actions, True where the action is valid now."""
        return self._core.action_masks()

    def predict(self, action: Any) -> dict[str, Any]:
        """What ``action`` would do, without changing the environment: ``positions`` after
        it, ``duration``, ``action_valid``, ``action_kind``, ``action_object``,
        ``objects_moved`` and ``moved``, and the pick's ``place`` or the push's
        ``sweep_start`` and ``sweep_end``."""
        return self._core.predict(self._action_index(action))

    def animate(self, action: Any, frames: int = 12) -> list[NDArray[np.uint8]]:
        """Frames (render.height, render.width, 3) of ``action``, its sweep animated (frame k
        is the sweep cut at k / frames and settled), the last one its outcome; nothing
        changes. A pick gives one frame."""
        if frames < 1:
            raise ValueError(f"frames must be at least 1, got {frames}")
        return self._core.animate(self._action_index(action), frames)

    def get_state(self) -> TaskState:
        """A snapshot of the whole state (table, generator, counters) for ``set_state``."""
        return self._core.get_state()

    def set_state(self, state: TaskState) -> None:
        """Restore a snapshot taken by ``get_state``. The env is then started, even a new
        one: ``step`` goes on from the snapshot, and an unseeded ``reset()`` draws from its
        generator."""
        if not isinstance(state, TaskState):
            raise TypeError(f"state must come from get_state(), not {type(state).__name__}")
        self._core.set_state(state)
        self._started = True

    @property
    def positions(self) -> NDArray[np.float64]:
        """Object centres, shape (n, 2), m."""
        return self._core.positions

    @property
    def colors(self) -> NDArray[np.int64]:
        """Object colours, shape (n,): 0 red, 1 blue."""
        return self._core.colors

    @property
    def goals(self) -> NDArray[np.float64]:
        """Goal centres, shape (2, 2): row 0 red, row 1 blue."""
        return self._core.goals

    @property
    def heuristic(self) -> float:
        """Sum of each object's distance to its own goal centre, m (what greedy minimises)."""
        return self._core.heuristic

    @property
    def goal_radius(self) -> float:
        """Radius of both goal regions, m."""
        return self._goal_radius

    def _action_index(self, action: Any) -> int:
        a = np.asarray(action)
        # Converted through Python ints, so a huge value is out of range rather than wrapped.
        if a.shape == () and a.dtype.kind in "iu":
            index = int(a)
        elif a.shape == () and a.dtype.kind == "f" and float(a).is_integer():
            index = int(float(a))
        elif isinstance(action, int) and not isinstance(action, bool):
            index = action
        else:
            raise ValueError(f"action must be an integer in [0, {2 * self.slots}), got {action!r}")
        if not 0 <= index < 2 * self.slots:
            raise ValueError(f"action {index} is outside the action space [0, {2 * self.slots})")
        return index

    def _info(self) -> dict[str, Any]:
        return {
            "elapsed": self._core.elapsed,
            "sorted": self._core.sorted,
            "is_success": self._core.termination == "success",
            "termination": self._core.termination,
        }


def check_options(options: Mapping[str, Any] | None, known: Iterable[str]) -> dict[str, Any]:
    """``options`` as a dict, or a ``ValueError`` naming its first unknown key and the known
    ones (a typo would otherwise be ignored)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise TypeError(f"options must be a dict, not {type(options).__name__}")
    known = list(known)
    for key in options:
        if key not in known:
            listed = ", ".join(repr(k) for k in known) if known else "none"
            raise ValueError(f"unknown reset option {key!r} (known options: {listed})")
    return dict(options)


def stream_seed(np_random: np.random.Generator) -> int:
    """The core's seed stream seed, drawn from a Gymnasium ``np_random``."""
    return int(np_random.integers(0, 2**63))


def _scene_arrays(
    scene: dict[str, Any],
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    missing = {"positions", "colors", "goals"} - set(scene)
    if missing:
        raise SceneError(f"scene is missing {sorted(missing)}")
    unknown = set(scene) - {"positions", "colors", "goals"}
    if unknown:
        raise SceneError(f"scene has unknown keys {sorted(unknown)}")
    try:
        positions = np.asarray(scene["positions"], dtype=np.float64)
        goals = np.asarray(scene["goals"], dtype=np.float64)
        colors_raw = np.asarray(scene["colors"])
    except (TypeError, ValueError) as e:
        raise SceneError(f"scene arrays must be numeric: {e}") from None
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise SceneError(f"scene positions must have shape (n, 2), got {positions.shape}")
    if goals.shape != (2, 2):
        raise SceneError(f"scene goals must have shape (2, 2), got {goals.shape}")
    if colors_raw.shape != (positions.shape[0],):
        raise SceneError(
            f"scene colors must have shape ({positions.shape[0]},), got {colors_raw.shape}"
        )
    if colors_raw.size and not np.all(np.isin(colors_raw, [0, 1])):
        raise SceneError(f"scene colors must be 0 (red) or 1 (blue), got {colors_raw.tolist()}")
    return (
        np.ascontiguousarray(positions),
        colors_raw.astype(np.int64),
        np.ascontiguousarray(goals),
    )
