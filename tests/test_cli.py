"""The command line: demo and bench run end to end."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from forearm_push.cli import main, parser


def test_demo_runs_an_episode(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--seed", "3", "--n-objects", "4"]) == 0
    out = capsys.readouterr().out
    assert "completion time" in out and "objects" in out


def test_bench_writes_its_numbers(tmp_path: Path) -> None:
    path = tmp_path / "bench.json"
    args = ["bench", "--counts", "3", "--num-envs", "4", "--seconds", "0.05", "--json", str(path)]
    assert main(args) == 0
    result = json.loads(path.read_text())
    (row,) = result["rows"]
    assert row["n"] == 3
    for key, value in row.items():
        assert value > 0, key
    assert set(result["overheads"]) >= {"env_overhead_us", "vector_per_env_step_us_n64"}


def test_bench_measures_the_config_it_is_given(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "3d.toml"
    config.write_text('[physics]\nexecution = "3d"\n')
    path = tmp_path / "bench.json"
    args = ["bench", "--counts", "3", "--num-envs", "2", "--seconds", "0.05"]
    assert main([*args, "--config", str(config), "--json", str(path)]) == 0
    (row,) = json.loads(path.read_text())["rows"]
    assert all(value > 0 for value in row.values())
    # The envs are built from the file: a bad value in it is the user's error.
    bad = tmp_path / "bad.toml"
    bad.write_text('[physics]\nexecution = "4d"\n')
    assert "execution" in error_of([*args, "--config", str(bad)], capsys)


def error_of(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The one-line error of a user mistake; the exit code must be 2."""
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("forearm-push: error: "), err
    return err


def test_user_errors_print_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad_config = tmp_path / "bad.toml"
    bad_config.write_text("[scene]\nn_objectz = 3\n")
    bad_settings = tmp_path / "settings.toml"
    bad_settings.write_text("scenes = 'many'\n")
    cases = [
        (["render", "--out", "ep.avi"], "'ep.avi': write a .gif or an .mp4"),
        (["demo", "--config", str(tmp_path / "missing.toml")], "no such file"),
        (["demo", "--config", str(bad_config)], "unknown config key `scene.n_objectz`"),
        (["demo", "--n-objects", "11"], "scene.n_objects"),
        (["demo", "--seed", "-1"], "'-1' is not a non-negative integer"),
        (["experiment", "--scenes", "0"], "argument --scenes: '0' is not a positive integer"),
        (["experiment", "--n-min", "5", "--n-max", "3"], "need 1 <= n_min <= n_max"),
        (["experiment", "--settings", str(bad_settings)], "scenes = 'many': need an integer"),
        (["experiment", "--methods", "fastest"], "invalid choice: 'fastest'"),
        (["validate", "--scenes", "0"], "argument --scenes: '0' is not a positive integer"),
        (["validate", "--n-min", "5", "--n-max", "3"], "need 1 <= n_min <= n_max"),
        (["validate", "--methods", "fastest"], "invalid choice: 'fastest'"),
        (["validate", "--workers", "-2"], "'-2' is not a non-negative integer"),
        (["validate", "--config", str(bad_config)], "unknown config key `scene.n_objectz`"),
        (["validate", "--settings", str(bad_settings)], "scenes = 'many': need an integer"),
        (["bench", "--seconds", "0"], "'0' is not a positive number"),
        (["bench", "--json", str(tmp_path / "no" / "x.json")], "no such directory"),
        (["sort"], "invalid choice: 'sort'"),
    ]
    for argv, message in cases:
        assert message in error_of(argv, capsys), argv


def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    from forearm_push import __version__

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"forearm-push {__version__}\n"
    for command in (
        [],
        ["demo"],
        ["experiment"],
        ["validate"],
        ["crosscheck"],
        ["bench"],
        ["render"],
    ):
        with pytest.raises(SystemExit):
            main([*command, "--help"])
        out = capsys.readouterr().out
        assert "``" not in out and "`" not in out and ":class:" not in out, out
        if command:
            assert "(default: " in out
    # Every option of every command says what it does.
    (commands,) = [a for a in parser()._actions if isinstance(a, argparse._SubParsersAction)]
    for name, sub in commands.choices.items():
        for action in sub._actions:
            assert action.help, (name, action.dest)
    main_help = main_text(["experiment", "--help"], capsys)
    assert "scenes per object count (default: 30)" in main_help
    assert "100 scenes per object count, written to results/paper_scale" in main_help


def main_text(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit):
        main(argv)
    return " ".join(capsys.readouterr().out.split())


def test_bench_table_fits_80_columns(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from forearm_push.bench import TABLE_ROWS

    monkeypatch.setenv("COLUMNS", "80")
    assert main(["bench", "--counts", "3", "6", "10", "--num-envs", "2", "--seconds", "0.02"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert max(len(line) for line in lines) <= 80
    header = next(line for line in lines if "n = 3" in line)
    assert "n = 6" in header and "n = 10" in header
    for label, _, _ in TABLE_ROWS:
        row = next(line for line in lines if label.strip() in line)
        assert len(row.split("│")) == 6, f"{label!r} wrapped: {row}"


def test_async_bench_runs_when_workers_spawn() -> None:
    # "spawn" is macOS's default, and importing torchrl makes it the default anywhere.
    code = (
        "import multiprocessing as mp; mp.set_start_method('spawn');"
        "from forearm_push.bench import async_env; assert async_env(3, 2, 0.05) > 0"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
