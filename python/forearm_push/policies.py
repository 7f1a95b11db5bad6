"""Planners shipped as policies, with stable-baselines3's ``predict`` signature.

Each policy rebuilds the table from the observation alone, so it works through any wrapper,
on one observation or a batch; the decisions run in Rust (a batch in parallel).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from forearm_push._core import Planner
from forearm_push.config import ConfigLike, load_config


class PlannerPolicy:
    """A core planner as a policy: ``predict(observation, state, episode_start,
    deterministic) -> (actions, state)``. Random choices are a pure function of ``seed`` and
    the observation, so single and batched calls agree. ``config`` must match the env's
    (the slots, the robot, the timing and the physics the planner predicts with)."""

    kind: str = ""

    def __init__(self, config: ConfigLike = None, seed: int = 0, **planner_args: int) -> None:
        self.config = load_config(config)
        self.seed = seed
        self._planner = Planner(self.config, self.kind, seed, **planner_args)

    def predict(
        self,
        observation: NDArray[np.float32],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.int64], Any]:
        obs = np.ascontiguousarray(observation, dtype=np.float32)
        if obs.ndim == 1:
            return np.asarray(self._planner.decide(obs), dtype=np.int64), state
        if obs.ndim == 2:
            return self._planner.decide_batch(obs), state
        raise ValueError(f"observation must have 1 or 2 dimensions, got shape {obs.shape}")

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

    def __init__(self, config: ConfigLike = None, seed: int = 0, order: str = "random") -> None:
        if order not in ("random", "greedy"):
            raise ValueError(f"order must be 'random' or 'greedy', not {order!r}")
        self.kind = "pick_place" if order == "random" else "pick_place_greedy"
        self.order = order
        super().__init__(config, seed)


class LookaheadPolicy(PlannerPolicy):
    """Beam search ``depth`` actions deep, keeping ``beam`` states per level, minimising the
    time spent plus an estimate of the time left (one cheapest pick per unsorted object)."""

    kind = "lookahead"

    def __init__(
        self, depth: int = 2, beam: int = 4, config: ConfigLike = None, seed: int = 0
    ) -> None:
        if depth < 1 or beam < 1:
            raise ValueError(f"depth and beam must be at least 1, got depth={depth}, beam={beam}")
        self.depth, self.beam = depth, beam
        super().__init__(config, seed, depth=depth, beam=beam)


NAMES = (
    "pick_place", "pick_place_greedy", "greedy", "time_aware_greedy", "lookahead", "random",
)  # fmt: skip


def make_policy(
    name: str, config: ConfigLike = None, seed: int = 0, depth: int = 2, beam: int = 3
) -> PlannerPolicy:
    """A shipped policy by name (one of ``NAMES``); ``depth`` and ``beam`` are lookahead's."""
    if name == "pick_place":
        return PickPlacePolicy(config, seed=seed, order="random")
    if name == "pick_place_greedy":
        return PickPlacePolicy(config, seed=seed, order="greedy")
    if name == "lookahead":
        return LookaheadPolicy(depth, beam, config, seed=seed)
    classes: dict[str, type[PlannerPolicy]] = {
        "greedy": GreedyPolicy,
        "time_aware_greedy": TimeAwareGreedyPolicy,
        "random": RandomPolicy,
    }
    if name not in classes:
        raise ValueError(f"unknown policy {name!r}: one of {list(NAMES)}")
    return classes[name](config, seed=seed)
