"""The ``forearm-push`` command line.

A user error (a bad value, a missing file, a bad config, an unsupported output format)
prints one line, ``forearm-push: error: ...``, and exits with code 2; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table

from forearm_push import ConfigError, SceneError, UrdfError, __version__, video
from forearm_push import experiment as exp
from forearm_push import mujoco_check as mjc
from forearm_push.policies import NAMES
from forearm_push.registration import SORT_V0

PROG = "forearm-push"
DESCRIPTION = (
    "The tabletop sorting task of Cosgun et al., 'Embracing Contact: Pushing Multiple "
    "Objects with Robot's Forearm', as a Gymnasium environment with a Rust core: run an "
    "episode, the paper's experiment, the 2D push model against 3D execution, the "
    "throughput benchmark, the sweep-pose search, or render an episode."
)

#: What a user can get wrong; anything else raised is a bug and keeps its traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (
    ConfigError,
    SceneError,
    UrdfError,
    exp.SettingsError,
    FileNotFoundError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
    gym.error.DependencyNotInstalled,
)


class Parser(argparse.ArgumentParser):
    """Argparse with the one-line error format of the whole command."""

    def error(self, message: str) -> NoReturn:
        fail(f"{message} (see {self.prog} --help)")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default, unless it has none worth showing (None, a flag's False):
    those options say in their help what applies instead."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def fail(message: str) -> NoReturn:
    """Print ``forearm-push: error: message`` and exit with code 2."""
    print(f"{PROG}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def checked(convert: Callable[[str], Any], rule: str) -> Callable[[str], Any]:
    """An argparse type: ``convert``, and ``rule`` in the error when it raises."""

    def parse(text: str) -> Any:
        try:
            return convert(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not {rule}") from None

    parse.__name__ = rule
    return parse


def _at_least(low: int) -> Callable[[str], int]:
    def convert(text: str) -> int:
        value = int(text)
        if value < low:
            raise ValueError(text)
        return value

    return convert


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0 or value == float("inf"):
        raise ValueError(text)
    return value


def _existing_file(text: str) -> str:
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"no such file: {text!r}")
    return text


def _video_path(text: str) -> str:
    try:
        video.check_path(Path(text))
    except (ValueError, gym.error.DependencyNotInstalled) as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _json_path(text: str) -> str:
    parent = Path(text).parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"no such directory: {str(parent)!r}")
    return text


POSITIVE = checked(_at_least(1), "a positive integer")
NON_NEGATIVE = checked(_at_least(0), "a non-negative integer")
POSITIVE_FLOAT = checked(_positive_float, "a positive number")
CONFIG_HELP = "env config TOML holding the keys that differ from configs/paper.toml"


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


def experiment_settings(args: argparse.Namespace, names: Sequence[str]) -> exp.Settings:
    """The experiment settings from a file (or the defaults), ``--paper-scale``, and the
    flags ``names`` that were given."""
    settings = exp.Settings.from_toml(args.settings) if args.settings else exp.Settings()
    if args.paper_scale:
        settings.scenes = exp.PAPER_SCALE_SCENES
        settings.out = exp.PAPER_SCALE_OUT
    for name in names:
        value = getattr(args, name)
        if value is not None:
            setattr(settings, name, value)
    return settings


def experiment(args: argparse.Namespace) -> int:
    """Run the experiment with settings from a file, the defaults, and the flags."""
    names = ("scenes", "n_min", "n_max", "methods", "budgets", "workers", "out", "config")
    exp.main(experiment_settings(args, names), progress=not args.no_progress)
    return 0


def crosscheck(args: argparse.Namespace) -> int:
    """Run the MuJoCo cross-check and print its summary."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        raise gym.error.DependencyNotInstalled(
            "crosscheck needs MuJoCo: pip install mujoco (or the test extra)"
        ) from None
    if args.n_min > args.n_max:
        fail(f"--n-min {args.n_min} is above --n-max {args.n_max}")
    sample = mjc.Sample(
        n_min=args.n_min, n_max=args.n_max, scenes=args.scenes, seed=args.seed,
        pushes=args.pushes, picks=args.picks, config=args.config, out=args.out,
    )  # fmt: skip
    summary = mjc.crosscheck(sample, progress=not args.no_progress)
    table = Table(title=f"rapier3d vs MuJoCo ({summary['wall_s']:.0f} s)")
    for column in ("kind", "actions", "own median / p90 / max (mm)", "others median / p90 (mm)",
                   "in-goal agree", "contact sets equal", "toppled r / m"):  # fmt: skip
        table.add_column(column)
    for kind in ("push", "pick"):
        if kind not in summary:
            continue
        s = summary[kind]
        own, others = s["own_object_difference_m"], s["other_moved_objects_difference_m"]
        table.add_row(
            kind,
            str(s["actions"]),
            " / ".join(f"{1e3 * own[k]:.1f}" for k in ("median", "p90", "max")),
            " / ".join(f"{1e3 * others[k]:.1f}" for k in ("median", "p90"))
            if others["count"]
            else "-",
            f"{s['in_goal_agreement']:.1%}",
            f"{s['contact_sets_equal']:.1%}",
            f"{s['toppled_rapier']} / {s['toppled_mujoco']}",
        )
    Console().print(table)
    Console().print(f"wrote {args.out}/summary.json, pairs.csv, agreement.png")
    return 0


def validate(args: argparse.Namespace) -> int:
    """Run the validation on the experiment's scenes, settings as for ``experiment``."""
    from forearm_push import validate as val

    settings = experiment_settings(
        args, ("scenes", "n_min", "n_max", "methods", "workers", "config")
    )
    if args.mcts:
        settings.methods = [*settings.methods, "mcts"]
    elif args.methods is None:
        settings.methods = [m for m in settings.methods if m != "mcts"]
    settings.methods = list(dict.fromkeys(settings.methods))
    out = Path(args.out) if args.out else val.default_out(settings.config)
    val.main(settings, out, progress=not args.no_progress)
    return 0


def scene_arguments(p: argparse.ArgumentParser, paper_scale_out: str) -> None:
    """The options that choose the experiment's scenes and methods; ``paper_scale_out`` ends
    the help of ``--paper-scale``."""
    p.add_argument(
        "--settings",
        type=_existing_file,
        default=None,
        help="experiment TOML (default: the settings of configs/experiments/default.toml)",
    )
    p.add_argument(
        "--paper-scale",
        action="store_true",
        help=f"{exp.PAPER_SCALE_SCENES} scenes per object count{paper_scale_out}",
    )
    p.add_argument(
        "--scenes",
        type=POSITIVE,
        default=None,
        help=f"scenes per object count (default: {exp.Settings.scenes})",
    )
    p.add_argument(
        "--n-min",
        type=POSITIVE,
        default=None,
        help=f"fewest objects (default: {exp.Settings.n_min})",
    )
    p.add_argument(
        "--n-max", type=POSITIVE, default=None, help=f"most objects (default: {exp.Settings.n_max})"
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=None,
        choices=NAMES,
        metavar="METHOD",
        help=f"methods to run, of {', '.join(NAMES)} (default: {' '.join(exp.METHODS)})",
    )


def parser() -> Parser:
    """The argument parser of ``forearm-push``."""
    top = Parser(prog=PROG, description=DESCRIPTION, formatter_class=HelpFormatter)
    top.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help: str) -> Parser:
        p: Parser = sub.add_parser(name, help=help, description=help, formatter_class=HelpFormatter)
        return p

    p_demo = command("demo", "one episode of random valid actions, printed step by step")
    p_demo.add_argument("--seed", type=NON_NEGATIVE, default=0, help="scene seed")
    p_demo.add_argument(
        "--n-objects", type=POSITIVE, default=None, help="objects (default: the config's)"
    )
    p_demo.add_argument("--config", type=_existing_file, default=None, help=CONFIG_HELP)

    p_exp = command(
        "experiment", "the paper's experiment: every method on the same scenes, n = 3..10"
    )
    scene_arguments(p_exp, f", written to {exp.PAPER_SCALE_OUT}")
    p_exp.add_argument(
        "--budgets",
        type=POSITIVE,
        nargs="*",
        default=None,
        metavar="SIMULATIONS",
        help="also MCTS's time/quality curve at these simulation budgets, on the first "
        "budget_scenes scenes per count (none given: no curve; default: the settings')",
    )
    p_exp.add_argument(
        "--workers", type=NON_NEGATIVE, default=None, help="processes (default: 0, one per core)"
    )
    p_exp.add_argument("--out", default=None, help=f"output folder (default: {exp.Settings.out})")
    p_exp.add_argument("--config", type=_existing_file, default=None, help=CONFIG_HELP)
    p_exp.add_argument("--no-progress", action="store_true", help="no progress bar")

    p_val = command(
        "validate",
        "how real is the push: every method on the experiment's scenes with 2D prediction "
        "and 3D execution, against 2D execution",
    )
    scene_arguments(p_val, " (the output folder stays --out's)")
    p_val.add_argument(
        "--mcts", action="store_true", help="also MCTS (slow; left out of the settings' methods)"
    )
    p_val.add_argument(
        "--workers", type=NON_NEGATIVE, default=None, help="processes (default: 0, one per core)"
    )
    p_val.add_argument(
        "--out",
        default=None,
        help="output folder (default: docs/validate/<the config file's stem>, or "
        "docs/validate/v0 without --config)",
    )
    p_val.add_argument("--config", type=_existing_file, default=None, help=CONFIG_HELP)
    p_val.add_argument("--no-progress", action="store_true", help="no progress bar")

    p_bench = command("bench", "rollout and planner throughput")
    p_bench.add_argument(
        "--counts", type=POSITIVE, nargs="+", default=[3, 6, 10], help="object counts"
    )
    p_bench.add_argument("--num-envs", type=POSITIVE, default=64, help="envs in the batch")
    p_bench.add_argument(
        "--seconds", type=POSITIVE_FLOAT, default=2.0, help="seconds per measurement"
    )
    p_bench.add_argument(
        "--json", type=_json_path, default=None, help="also write the numbers here"
    )
    p_bench.add_argument("--config", type=_existing_file, default=None, help=CONFIG_HELP)
    p_bench.add_argument(
        "--soak",
        type=POSITIVE,
        default=None,
        metavar="STEPS",
        help="instead, a leak test: STEPS env steps (half single, half batched), RSS sampled",
    )

    p_cross = command(
        "crosscheck",
        "the 3D execution (rapier3d) against MuJoCo on the valid pushes (and a few picks) of "
        "the experiment's reset states (needs pip install mujoco)",
    )
    p_cross.add_argument(
        "--scenes", type=POSITIVE, default=mjc.Sample.scenes, help="scenes per object count"
    )
    p_cross.add_argument("--n-min", type=POSITIVE, default=mjc.Sample.n_min, help="fewest objects")
    p_cross.add_argument("--n-max", type=POSITIVE, default=mjc.Sample.n_max, help="most objects")
    p_cross.add_argument(
        "--seed", type=NON_NEGATIVE, default=mjc.Sample.seed, help="the experiment's seed"
    )
    p_cross.add_argument(
        "--pushes", type=NON_NEGATIVE, default=mjc.Sample.pushes, help="valid pushes per table"
    )
    p_cross.add_argument(
        "--picks", type=NON_NEGATIVE, default=mjc.Sample.picks, help="valid picks per table"
    )
    p_cross.add_argument("--out", default=mjc.Sample.out, help="output folder")
    p_cross.add_argument("--config", type=_existing_file, default=None, help=CONFIG_HELP)
    p_cross.add_argument("--no-progress", action="store_true", help="no progress bar")

    p_sweep = command(
        "sweep-pose",
        "search the sweep pose (tool height, roll, tilt) that puts the most of the arm into "
        "the object band without tipping the objects in 3D, and report which links touch",
    )
    p_sweep.add_argument("--out", default="docs/v1", help="output folder")
    p_sweep.add_argument("--config", type=_existing_file, default=None, help=CONFIG_HELP)

    p_render = command("render", "an animation of one episode, sweeps animated")
    p_render.add_argument("--policy", default="greedy", choices=NAMES, help="the policy to run")
    p_render.add_argument("--seed", type=NON_NEGATIVE, default=0, help="scene seed")
    p_render.add_argument(
        "--n-objects", type=POSITIVE, default=None, help="objects (default: the config's)"
    )
    p_render.add_argument(
        "--out", type=_video_path, default="episode.gif", help=".gif, or .mp4 with imageio"
    )
    p_render.add_argument("--fps", type=POSITIVE_FLOAT, default=12.0, help="frames per second")
    p_render.add_argument("--config", type=_existing_file, default=None, help=CONFIG_HELP)
    return top


def run(args: argparse.Namespace) -> int:
    """Run the parsed command."""
    if args.command == "render":
        path = video.main(args.policy, args.seed, args.out, args.config, args.fps, args.n_objects)
        Console().print(f"wrote {path}")
        return 0
    if args.command == "bench":
        from forearm_push import bench

        if args.soak is not None:
            bench.soak_main(args.soak, args.num_envs, args.json, args.config)
        else:
            bench.main(args.counts, args.num_envs, args.seconds, args.json, args.config)
        return 0
    if args.command == "crosscheck":
        return crosscheck(args)
    if args.command == "sweep-pose":
        from forearm_push import sweep_pose

        report = sweep_pose.main(args.config, Path(args.out))
        c = report.chosen
        Console().print(
            f"chosen: push_height {c['push_height']:.2f} m, roll {c['roll_deg']:.0f} deg, "
            f"tilt {c['tilt_deg']:.0f} deg: median contact {100 * c['median_width']:.1f} cm "
            f"across, {c['feasible']}/{c['pushes']} pushes feasible; wrote {args.out}"
        )
        return 0
    if args.command == "demo":
        return demo(args.seed, args.n_objects, args.config)
    if args.command == "validate":
        return validate(args)
    return experiment(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``forearm-push`` and ``python -m forearm_push``."""
    args = parser().parse_args(argv)
    try:
        return run(args)
    except USER_ERRORS as e:
        fail(str(e))
