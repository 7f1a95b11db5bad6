"""The observation-design study: one MaskablePPO recipe trained on few objects with each
design in ``configs/train/study/``, then evaluated on every count, so the counts beyond
training measure how a design generalises over object counts.

    python -m agents.study [--seeds 0 1 2] [--scenes 20] [--out results/study]

Runs train two at a time (one core each); a finished run of the same config is reused.
The evaluation (``<out>/eval``, on ``agents.evaluate``'s held-out seed) is that command's.
The summary (``<out>/summary.json``) gives, per design and for the greedy planner, the
reduction against pick&place averaged over the trained counts and over the others (mean
and range over seeds), and the success rate.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from agents.config import TrainConfig
from agents.evaluate import SEED, evaluate
from agents.train import CONFIG, MODEL, train
from forearm_push import experiment

STUDY = Path(__file__).parent.parent / "configs" / "train" / "study"
DESIGNS = ("flat_mlp", "relative_mlp", "slot_attention")


def _train(config: TrainConfig) -> str:
    out = Path(config.out)
    done = (out / MODEL).is_file() and (out / CONFIG).is_file()
    if not done or (out / CONFIG).read_text() != config.to_json():
        train(config, progress=False)
    return config.out


def summary(
    rows: list[dict[str, Any]], runs: dict[str, list[str]], trained: range
) -> list[dict[str, Any]]:
    """Per design: reductions vs pick&place over trained and untrained counts (mean, min and
    max over seeds) and the success rate over all counts."""
    out = []
    for design, names in runs.items():
        inside, outside, success = [], [], []
        for name in names:
            mine = [r for r in rows if r["method"] == name]
            inside.append(
                np.mean([r["reduction_vs_pick_place"] for r in mine if r["n"] in trained])
            )
            beyond = [r["reduction_vs_pick_place"] for r in mine if r["n"] not in trained]
            outside.append(np.mean(beyond) if beyond else np.nan)
            success.append(np.mean([r["success_rate"] for r in mine]))
        out.append({
            "design": design, "seeds": len(names),
            "trained_n": [trained.start, trained.stop - 1],
            "reduction_trained": float(np.mean(inside)),
            "reduction_trained_range": [float(np.min(inside)), float(np.max(inside))],
            "reduction_untrained": float(np.mean(outside)),
            "reduction_untrained_range": [float(np.min(outside)), float(np.max(outside))],
            "success_rate": float(np.mean(success)),
        })  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m agents.study", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--scenes", type=int, default=20, help="evaluation scenes per count")
    parser.add_argument("--n-max", type=int, default=10, help="largest evaluated count")
    parser.add_argument("--out", default="results/study")
    args = parser.parse_args(argv)
    out = Path(args.out)
    configs = {
        (d, s): TrainConfig.from_toml(STUDY / f"{d}.toml", seed=s, out=str(out / f"{d}_s{s}"))
        for d in DESIGNS for s in args.seeds
    }  # fmt: skip
    with ProcessPoolExecutor(max_workers=2) as pool:
        dirs = dict(zip(configs, pool.map(_train, configs.values()), strict=True))
    low, high = configs[(DESIGNS[0], args.seeds[0])].env["n_objects"]
    if args.n_max <= high:
        parser.error(f"--n-max must exceed the trained counts {low}..{high}")
    settings = experiment.Settings(
        n_min=low, n_max=args.n_max, scenes=args.scenes, seed=SEED,
        methods=["pick_place", "greedy"], out=str(out / "eval"),
    )  # fmt: skip
    paths = evaluate(list(dirs.values()), settings)
    rows = json.loads(paths["json"].read_text())["rows"]
    runs = {d: [Path(dirs[(d, s)]).name for s in args.seeds] for d in DESIGNS}
    runs["greedy (planner)"] = ["greedy"]
    result = summary(rows, runs, range(low, high + 1))
    table = Table(title=f"trained on n = {low}..{high}: reduction of time vs pick&place")
    for column in ("design", f"n = {low}..{high}", f"n = {high + 1}..{args.n_max}", "success"):
        table.add_column(column, justify="right")
    for r in result:
        a, b = r["reduction_trained_range"], r["reduction_untrained_range"]
        table.add_row(
            r["design"],
            f"{100 * r['reduction_trained']:+.1f}% [{100 * a[0]:+.0f}, {100 * a[1]:+.0f}]",
            f"{100 * r['reduction_untrained']:+.1f}% [{100 * b[0]:+.0f}, {100 * b[1]:+.0f}]",
            f"{100 * r['success_rate']:.1f}%",
        )
    Console().print(table)
    (out / "summary.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
