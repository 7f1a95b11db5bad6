"""The ``forearm-push`` command line."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table

from forearm_push.policies import NAMES
from forearm_push.registration import SORT_V0


def demo(seed: int, n_objects: int | None, config: str | None) -> int:
    """Run one episode with random valid actions and print each step."""
    overrides = {} if n_objects is None else {"n_objects": [n_objects, n_objects]}
    env = gym.make(SORT_V0, config=config, **overrides)
    _, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    table = Table(
        title=f"random valid actions, seed {seed}, {len(env.unwrapped.positions)} objects"
    )
    for column in ("step", "action", "object", "moved", "duration (s)", "sorted"):
        table.add_column(column, justify="right")
    done, step = False, 0
    while not done:
        mask = env.unwrapped.action_masks()
        action = int(rng.choice(np.flatnonzero(mask)))
        _, _, terminated, truncated, info = env.step(action)
        step += 1
        table.add_row(
            str(step),
            info["action_kind"],
            str(info["action_object"]),
            str(info["objects_moved"]),
            f"{info['duration']:.2f}",
            f"{info['sorted']}/{len(env.unwrapped.positions)}",
        )
        done = terminated or truncated
    console = Console()
    console.print(table)
    outcome = info["termination"] or "truncated"
    console.print(f"{outcome}: completion time {info['elapsed']:.2f} s in {step} steps")
    return 0


def experiment(args: argparse.Namespace) -> int:
    """Run the experiment with settings from a file, the defaults, and the flags."""
    from forearm_push import experiment as exp

    settings = exp.Settings.from_toml(args.settings) if args.settings else exp.Settings()
    if args.paper_scale:
        settings.scenes = exp.PAPER_SCALE_SCENES
        settings.out = "results/paper_scale"
    for name in ("scenes", "n_min", "n_max", "methods", "workers", "out", "config"):
        value = getattr(args, name)
        if value is not None:
            setattr(settings, name, value)
    exp.main(settings, progress=not args.no_progress)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``forearm-push`` and ``python -m forearm_push``."""
    parser = argparse.ArgumentParser(prog="forearm-push", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_demo = sub.add_parser("demo", help="one episode of random valid actions, step by step")
    p_demo.add_argument("--seed", type=int, default=0)
    p_demo.add_argument("--n-objects", type=int, default=None)
    p_demo.add_argument("--config", default=None, help="TOML file of keys that differ")
    p_exp = sub.add_parser(
        "experiment", help="the paper's experiment: every method on the same scenes, n = 3..10"
    )
    p_exp.add_argument(
        "--settings",
        default=None,
        help="experiment TOML (default: configs/experiments/default.toml)",
    )
    p_exp.add_argument("--paper-scale", action="store_true", help="100 scenes per object count")
    p_exp.add_argument("--scenes", type=int, default=None, help="scenes per object count")
    p_exp.add_argument("--n-min", type=int, default=None)
    p_exp.add_argument("--n-max", type=int, default=None)
    p_exp.add_argument("--methods", nargs="+", default=None, choices=NAMES)
    p_exp.add_argument("--workers", type=int, default=None, help="processes (0: one per core)")
    p_exp.add_argument("--out", default=None, help="output folder")
    p_exp.add_argument("--config", default=None, help="env config TOML of keys that differ")
    p_exp.add_argument("--no-progress", action="store_true")
    p_bench = sub.add_parser("bench", help="rollout and planner throughput")
    p_bench.add_argument("--counts", type=int, nargs="+", default=[3, 6, 10])
    p_bench.add_argument("--num-envs", type=int, default=64)
    p_bench.add_argument("--seconds", type=float, default=2.0, help="per measurement")
    p_bench.add_argument("--json", default=None, help="write the numbers here")
    p_render = sub.add_parser("render", help="an animation of one episode, sweeps animated")
    p_render.add_argument("--policy", default="greedy", choices=NAMES)
    p_render.add_argument("--seed", type=int, default=0)
    p_render.add_argument("--n-objects", type=int, default=None)
    p_render.add_argument("--out", default="episode.gif", help=".gif, or .mp4 with imageio")
    p_render.add_argument("--fps", type=float, default=12.0)
    p_render.add_argument("--config", default=None, help="TOML file of keys that differ")
    args = parser.parse_args(argv)
    if args.command == "render":
        from forearm_push import video

        path = video.main(args.policy, args.seed, args.out, args.config, args.fps, args.n_objects)
        Console().print(f"wrote {path}")
        return 0
    if args.command == "bench":
        from forearm_push import bench

        bench.main(args.counts, args.num_envs, args.seconds, args.json)
        return 0
    if args.command == "demo":
        return demo(args.seed, args.n_objects, args.config)
    if args.command == "experiment":
        return experiment(args)
    parser.error(f"unknown command {args.command}")
    return 2
