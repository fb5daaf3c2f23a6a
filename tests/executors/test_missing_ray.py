"""Without the `ray` extra, `--executor ray` fails before any work with a message naming the
extra, and `--ray-address` alone is refused. No Ray session runs here: the import of ray is
made to fail, which must not reach the background threads of a live session."""

from __future__ import annotations

import builtins
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from converters.pipeline import convert_sources
from tests.converters.source_fixtures import make_fruit_dataset
from vtlog.errors import MissingExtraError
from vtlog.executors import ExecutorChoice
from vtlog_cli.main import cli


def test_without_ray_the_message_names_the_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    real_import = builtins.__import__

    def no_ray(name: str, *args: Any, **kwargs: Any) -> Any:
        if name.split(".")[0] == "ray":
            raise ImportError("no ray here")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    source = make_fruit_dataset(tmp_path / "fruit", {"apple": 1})
    with pytest.raises(MissingExtraError, match=r"pip install 'vtlog\[ray\]'"):
        convert_sources([source], tmp_path / "out", progress=False, executor=ExecutorChoice("ray"))
    assert not (tmp_path / "out").exists()
    result = CliRunner().invoke(
        cli, ["convert", str(source), "-o", str(tmp_path / "o"), "--ray-address", "auto"]
    )
    assert result.exit_code != 0 and "only applies with --executor ray" in result.output
    for command in (
        ["synth", "--kind", "fruit", "--episodes", "1", "-o", str(tmp_path / "synth")],
        [
            "train",
            "--task",
            "grasp",
            "--model",
            "vivit",
            "--data",
            str(tmp_path / "none"),
            "-o",
            str(tmp_path / "run"),
        ],
        [
            "noise",
            str(tmp_path / "none"),
            "--checkpoint",
            str(tmp_path / "ckpt"),
            "-o",
            str(tmp_path / "noise"),
        ],
        [
            "attention",
            str(tmp_path / "none"),
            "--checkpoint",
            str(tmp_path / "ckpt"),
            "-o",
            str(tmp_path / "att"),
        ],
    ):
        result = CliRunner().invoke(cli, [*command, "--executor", "ray"])
        assert result.exit_code != 0 and "pip install 'vtlog[ray]'" in result.output, (command, result.output)
    assert not (tmp_path / "synth").exists() and not (tmp_path / "run").exists()
