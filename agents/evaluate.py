"""Trained agents against the shipped policies on the same held-out scenes.

    python -m agents.evaluate agents/trained/maskable_ppo [more run directories, SB3 or RLlib]
        [--scenes 30] [--n-min 3] [--n-max 10] [--seed 2000000] [--out results/evaluate]

Scene k with n objects comes from seed ``seed + 1000 n + k`` for every method, as in
``forearm-push experiment``, and the output is the experiment's: a table, ``episodes.csv``,
``results.csv``, ``results.json`` and ``completion_time.png``. The default seed is far from
the training and periodic-evaluation seeds. The policies are the experiment's and MCTS (100
simulations). Agents run on the env config they were trained with; the planners on the
first agent's.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from rich.console import Console
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize
from tqdm import tqdm

from agents.algorithms import RLLIB_ALGORITHMS, algorithm_class
from agents.config import TrainConfig
from agents.train import CONFIG, MODEL, NORMALIZER
from forearm_push import experiment
from forearm_push.config import config_dict, load_config
from forearm_push.sb3 import SortVecEnv

SEED = 2_000_000
#: The shipped policies agents are compared with: the experiment's and MCTS.
METHODS = (*experiment.METHODS, "mcts")


class AgentPolicy:
    """A trained run directory (``model.zip``, ``train.json``, maybe ``vecnormalize.pkl``)
    as a policy: observations normalised as in training, MaskablePPO given the masks."""

    def __init__(self, run: str | Path) -> None:
        run = Path(run)
        for name in (MODEL, CONFIG):
            if not (run / name).is_file():
                raise FileNotFoundError(f"{str(run / name)!r} does not exist: not a trained run")
        self.name = run.name
        self.config = TrainConfig.from_dict(json.loads((run / CONFIG).read_text()))
        self.uses_masks = self.config.algorithm == "maskable_ppo"
        self.model: BaseAlgorithm = algorithm_class(self.config.algorithm).load(
            run / MODEL, device="cpu"
        )
        self.normalizer: VecNormalize | None = None
        if (run / NORMALIZER).is_file():
            venv = SortVecEnv(1, load_config(self.config.env))
            self.normalizer = VecNormalize.load(str(run / NORMALIZER), venv)
            self.normalizer.training = False

    def predict(
        self,
        observation: NDArray[np.float32],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
        action_masks: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[np.int64], Any]:
        obs = observation
        if self.normalizer is not None:
            obs = self.normalizer.normalize_obs(observation)
        kwargs = {"action_masks": action_masks} if self.uses_masks else {}
        action, state = self.model.predict(obs, state, episode_start, deterministic, **kwargs)
        return np.asarray(action, dtype=np.int64), state


def load_agent(run: str | Path) -> Any:
    """A run directory of ``agents.train`` as a policy: :class:`AgentPolicy` for SB3, or
    ``agents.rllib_train.RLlibAgent`` for RLlib (``train.json`` tells)."""
    config = Path(run) / CONFIG
    if config.is_file() and json.loads(config.read_text())["algorithm"] in RLLIB_ALGORITHMS:
        from agents.rllib_train import RLlibAgent

        return RLlibAgent(run)
    return AgentPolicy(run)


def comparable(configs: list[dict[str, Any]]) -> None:
    """Raise ``ValueError`` unless the env configs differ at most in the state layout (the
    same scenes and the same physics for everyone)."""

    def world(c: dict[str, Any]) -> dict[str, Any]:
        full = config_dict(load_config(c))
        full["task"].pop("state_layout")
        return full

    first = world(configs[0])
    for c in configs[1:]:
        if world(c) != first:
            raise ValueError(f"agents were trained on different tasks: {configs[0]} vs {c}")


def evaluate(
    runs: list[str | Path], settings: experiment.Settings, progress: bool = True
) -> dict[str, Path]:
    """Every agent and every method of ``settings`` on the same scenes; print and write the
    experiment's outputs to ``settings.out``."""
    torch.set_num_threads(1)
    agents = [load_agent(r) for r in runs]
    names = [a.name for a in agents]
    if len(set(names)) < len(names) or set(names) & set(experiment.NAMES):
        raise ValueError(f"agent directory names must be distinct and not policy names: {names}")
    comparable([a.config.env for a in agents])
    planners = replace(settings, config=agents[0].config.env)
    episodes = experiment.run(planners, progress) if settings.methods else []
    counts = range(settings.n_min, settings.n_max + 1)
    jobs = [(a, n, k) for a in agents for n in counts for k in range(settings.scenes)]
    for agent, n, k in tqdm(jobs, desc="agent episodes", disable=not progress):
        mine = replace(settings, config=agent.config.env)
        episodes.append(experiment.run_episode(agent, agent.name, n, k, mine))
    methods = [*settings.methods, *names]
    written = replace(planners, methods=methods)
    rows = experiment.summarise(episodes, methods)
    console = Console()
    experiment.print_table(rows, methods, console)
    paths = experiment.write_outputs(episodes, rows, written)
    console.print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m agents.evaluate", description=__doc__.split("\n")[0]
    )
    parser.add_argument("runs", nargs="+", help="trained run directories (of agents.train)")
    parser.add_argument("--scenes", type=int, default=30, help="scenes per object count")
    parser.add_argument("--n-min", type=int, default=3)
    parser.add_argument("--n-max", type=int, default=10)
    parser.add_argument("--seed", type=int, default=SEED, help="seed of scene 0 (held out)")
    parser.add_argument("--methods", nargs="*", default=list(METHODS), help="shipped policies")
    parser.add_argument("--workers", type=int, default=0, help="processes for the planners")
    parser.add_argument("--out", default="results/evaluate")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    settings = experiment.Settings(
        n_min=args.n_min, n_max=args.n_max, scenes=args.scenes, seed=args.seed,
        methods=args.methods, workers=args.workers, out=args.out,
    )  # fmt: skip
    settings.validate()
    evaluate(args.runs, settings, progress=not args.no_progress)


if __name__ == "__main__":
    main()
