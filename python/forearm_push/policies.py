"""Planners shipped as policies, with stable-baselines3's ``predict`` signature.

Each policy rebuilds the table from the observation alone, so it works through any wrapper,
on one observation or a batch; the decisions run in Rust (a batch in parallel). A policy is
built for an env (``GreedyPolicy(env)``, wrapped or not, single or vectorized) or a config
(``GreedyPolicy(config="my.toml")``), and plans on the state observation (``obs_mode =
"state"``).
"""

from __future__ import annotations

import math
import numbers
import os
import threading
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from forearm_push._core import Config, Planner
from forearm_push.config import ConfigLike, load_config


def planning_config(env: Any, config: ConfigLike, policy: str) -> Config:
    """The config a policy plans with: that of ``env`` (anything whose ``unwrapped`` holds a
    forearm_push ``config``: an env, wrapped or not, or a vector env), or ``config``; ``env``
    may also be a config itself. Raises ``ValueError`` when the env's observations are not the
    state vector, and ``TypeError`` on something that is neither an env nor a config."""
    if env is None or isinstance(env, Config | str | os.PathLike | Mapping):
        if env is not None and config is not None:
            raise TypeError(f"{policy}: give a config positionally or as config=, not both")
        return load_config(config if env is None else env)
    if config is not None:
        raise TypeError(f"{policy}: give an env or a config, not both")
    base = getattr(env, "unwrapped", env)
    env_config = getattr(base, "config", None)
    if not isinstance(env_config, Config):
        raise TypeError(
            f"{policy} takes a forearm_push env (wrapped or not) or a config, "
            f"not {type(env).__name__}"
        )
    obs_mode = getattr(base, "obs_mode", "state")
    if obs_mode != "state":
        raise ValueError(
            f"{policy} plans on the state observation, but this env's observations are "
            f"obs_mode={obs_mode!r}: make the env with obs_mode='state'"
        )
    return env_config


class PlannerPolicy:
    """A core planner as a policy: ``predict(observation, state, episode_start,
    deterministic) -> (actions, state)``. Random choices are a pure function of ``seed`` and
    the observation, so single and batched calls agree. ``env`` (or ``config``) sets the
    slots, robot, timing and physics the planner predicts with, which must be the env's.
    Policies pickle (as their config, kind, seed and arguments), and may be shared between
    threads: their calls take turns."""

    kind: str = ""

    def __init__(
        self,
        env: Any = None,
        seed: int = 0,
        *,
        config: ConfigLike = None,
        **planner_args: Any,
    ) -> None:
        self.config = planning_config(env, config, type(self).__name__)
        self.seed = seed
        self._planner_args = planner_args
        self._planner = Planner(self.config, self.kind, seed, **planner_args)
        self._obs_len: int = self._planner.obs_len
        # The core planner is not reentrant (pyo3 would raise "Already mutably borrowed"):
        # only the calls under this lock touch it.
        self._lock = threading.Lock()

    def predict(
        self,
        observation: NDArray[np.float32],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.int64], Any]:
        """The action for one state observation ``(obs_len,)``, or the actions for a batch
        ``(B, obs_len)``. A table whose episode is over (the last observation of a failed
        episode, which a NEXT_STEP vector env shows) has no action: 0, unsearched. A dict or
        pixel observation raises ``TypeError`` or ``ValueError`` saying the planners need the
        state observation."""
        obs = self._state_observation(observation)
        with self._lock:
            if obs.ndim == 1:
                return np.asarray(self._planner.decide(obs), dtype=np.int64), state
            return self._planner.decide_batch(obs), state

    def _state_observation(self, observation: Any) -> NDArray[np.float32]:
        name, length = type(self).__name__, self._obs_len
        if isinstance(observation, Mapping):
            # A "state+pixels" env's dict holds it at "state", ActionMaskObservation's at
            # "observation".
            key = next((k for k in ("state", "observation") if k in observation), "state")
            raise TypeError(
                f"{name} plans on the state observation, not a dict (keys "
                f"{sorted(observation)}): pass observation[{key!r}]"
            )
        obs = np.asarray(observation)
        if obs.dtype.kind in "fiu" and obs.ndim in (1, 2) and obs.shape[-1] == length:
            # Beyond float32 is infinite, which the planner rejects as not finite.
            with np.errstate(over="ignore"):
                return np.ascontiguousarray(obs, dtype=np.float32)
        hint = ""
        if obs.ndim >= 3 or obs.dtype == np.uint8:
            hint = " (a pixel observation? make the env with obs_mode='state')"
        raise ValueError(
            f"{name} plans on the state observation, ({length},) or (batch, {length}) floats, "
            f"got {obs.dtype} of shape {obs.shape}{hint}"
        )

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_planner"], state["_lock"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._planner = Planner(self.config, self.kind, self.seed, **self._planner_args)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(seed={self.seed})"


class GreedyPolicy(PlannerPolicy):
    """The paper's one-step greedy planner: the valid pick or push whose predicted table has
    the lowest sum of object-to-goal distances (a picked object counts 0)."""

    kind = "greedy"


class TimeAwareGreedyPolicy(PlannerPolicy):
    """Greedy on heuristic decrease per second of predicted duration."""

    kind = "time_aware_greedy"


class RandomPolicy(PlannerPolicy):
    """A uniformly random valid action."""

    kind = "random"


class PickPlacePolicy(PlannerPolicy):
    """Pick&place only: ``order="random"`` (the paper's baseline) or ``"greedy"`` (the pick
    that lowers the heuristic most)."""

    def __init__(
        self, env: Any = None, seed: int = 0, order: str = "random", *, config: ConfigLike = None
    ) -> None:
        if order not in ("random", "greedy"):
            raise ValueError(f"order must be 'random' or 'greedy', not {order!r}")
        self.kind = "pick_place" if order == "random" else "pick_place_greedy"
        self.order = order
        super().__init__(env, seed, config=config)


class LookaheadPolicy(PlannerPolicy):
    """Beam search ``depth`` actions deep, keeping ``beam`` states per level, minimising the
    time spent plus an estimate of the time left (one cheapest pick per unsorted object)."""

    kind = "lookahead"

    def __init__(
        self,
        env: Any = None,
        depth: int = 2,
        beam: int = 4,
        seed: int = 0,
        *,
        config: ConfigLike = None,
    ) -> None:
        if depth < 1 or beam < 1:
            raise ValueError(f"depth and beam must be at least 1, got depth={depth}, beam={beam}")
        self.depth, self.beam = depth, beam
        super().__init__(env, seed, config=config, depth=depth, beam=beam)

    def predict_with_costs(
        self, observation: NDArray[np.float32]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """:meth:`predict`'s actions with the search's estimated completion time (s) through
        each action, for one state observation (an action and ``(action_space,)`` costs) or
        a batch (``(B,)`` and ``(B, action_space)``): infinite for the invalid actions,
        least for the chosen one. An action whose nodes the beam dropped costs its estimate
        when dropped (never less than the chosen one's), so costs rank the actions without
        all being completion times of plans the search finished."""
        obs = self._state_observation(observation)
        with self._lock:
            actions, costs = self._planner.decide_batch_with_costs(np.atleast_2d(obs))
        return (actions[0], costs[0]) if obs.ndim == 1 else (actions, costs)


#: Most MCTS simulations per decision (the core's bound: minutes of search at n = 10).
MAX_SIMULATIONS = 100_000
#: Longest greedy rollout from an MCTS leaf (the core's bound).
MAX_ROLLOUT = 64


def _integer(name: str, value: Any, low: int, high: int) -> int:
    """``value`` as an integer in ``[low, high]``, or ``ValueError`` naming it."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if ok and low <= int(value) <= high:
        return int(value)
    raise ValueError(f"{name} = {value!r} is out of range: need an integer in [{low}, {high}]")


def _constant(name: str, value: Any) -> float:
    """``value`` as a finite number >= 0, or ``ValueError`` naming it."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok and math.isfinite(value) and value >= 0:
        return float(value)
    raise ValueError(f"{name} = {value!r} is out of range: need a finite number >= 0")


#: An MCTS guide: (observation, valid actions) -> (a prior weight per valid action, the
#: seconds left or None).
Evaluator = Callable[[NDArray[np.float32], NDArray[np.int64]], tuple[Any, float | None]]


class MCTSPolicy(PlannerPolicy):
    """Monte Carlo tree search (PUCT) over the valid picks and pushes, ``simulations`` node
    expansions per decision, minimising the completion time: the time spent plus the cost of
    finishing by pick&place from the leaf (failures pay ``task.failure_penalty``). Subtrees
    whose leaves all ended the episode close, and the search stops if the whole tree does.
    ``exploration`` is PUCT's constant on normalised values and ``fpu_reduction`` how much
    worse than its parent's best an unvisited child counts (larger: deeper before wider).
    ``rollout`` runs the paper's greedy planner that many steps from each new node before the
    pick&place estimate (slower, and no better in the experiment: see the README).

    ``evaluator(obs, valid) -> (priors, value)``, a learned model say, guides the search
    instead of the uniform prior and the pick&place estimate: it gets each new node's state
    observation (float32) and its valid actions (int64), and returns one non-negative weight
    per valid action and the seconds it estimates finishing takes (or ``None`` for the
    pick&place estimate). It must be deterministic for decisions to stay so; it is called
    with the GIL held, so a batch's searches take turns in it, and what it raises, predict
    raises."""

    kind = "mcts"

    def __init__(
        self,
        env: Any = None,
        simulations: int = 100,
        seed: int = 0,
        *,
        config: ConfigLike = None,
        exploration: float = 4.0,
        fpu_reduction: float = 0.25,
        rollout: int = 0,
        evaluator: Evaluator | None = None,
    ) -> None:
        if evaluator is not None and not callable(evaluator):
            raise TypeError(f"evaluator must be callable, not {type(evaluator).__name__}")
        self.simulations = _integer("simulations", simulations, 1, MAX_SIMULATIONS)
        self.rollout = _integer("rollout", rollout, 0, MAX_ROLLOUT)
        self.exploration = _constant("exploration", exploration)
        self.fpu_reduction = _constant("fpu_reduction", fpu_reduction)
        super().__init__(
            env,
            seed,
            config=config,
            simulations=self.simulations,
            exploration=self.exploration,
            fpu_reduction=self.fpu_reduction,
            rollout=self.rollout,
            evaluator=evaluator,
        )

    def __repr__(self) -> str:
        return f"MCTSPolicy(simulations={self.simulations}, seed={self.seed})"


NAMES = (
    "pick_place", "pick_place_greedy", "greedy", "time_aware_greedy", "lookahead", "mcts",
    "random",
)  # fmt: skip


def make_policy(
    name: str,
    config: ConfigLike = None,
    seed: int = 0,
    depth: int = 2,
    beam: int = 3,
    simulations: int = 100,
) -> PlannerPolicy:
    """A shipped policy by name (one of ``NAMES``); ``depth`` and ``beam`` are lookahead's,
    ``simulations`` MCTS's budget."""
    if name == "mcts":
        return MCTSPolicy(simulations=simulations, config=config, seed=seed)
    if name == "pick_place":
        return PickPlacePolicy(config=config, seed=seed, order="random")
    if name == "pick_place_greedy":
        return PickPlacePolicy(config=config, seed=seed, order="greedy")
    if name == "lookahead":
        return LookaheadPolicy(depth=depth, beam=beam, config=config, seed=seed)
    classes: dict[str, type[PlannerPolicy]] = {
        "greedy": GreedyPolicy,
        "time_aware_greedy": TimeAwareGreedyPolicy,
        "random": RandomPolicy,
    }
    if name not in classes:
        raise ValueError(f"unknown policy {name!r}: one of {list(NAMES)}")
    return classes[name](config=config, seed=seed)
