"""``friction-hil compare`` (controller.cli.compare): files, JSON and its input errors."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from controller.cli.compare import add_subparser, cmd_compare
from controller.cli.errors import CliError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="friction-hil")
    add_subparser(parser.add_subparsers(dest="command", required=True))
    return parser


def test_cli_compare_writes_json_and_png(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    args = _parser().parse_args(["compare", "--task", "sine", "--pe", "0.01@2",
                                 "--duration", "2", "--out", str(tmp_path), "--json"])
    assert args.func(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["task"] == "sine" and summary["pe"][0]["hz"] == 2.0
    assert (tmp_path / "compare.png").read_bytes()[:8] == PNG_MAGIC
    assert json.loads((tmp_path / "compare.json").read_text())["shadow"] == summary["shadow"]
    args = _parser().parse_args(["compare", "--task", "ramp", "--duration", "1"])
    assert cmd_compare(args) == 0
    assert "budget" in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["--duration", "-1"], "--duration"), (["--pe", "1@x"], "AMP@HZ"),
    (["--pe", "0.01@900"], "Nyquist"),
])
def test_cli_compare_errors(argv: list[str], match: str) -> None:
    args = _parser().parse_args(["compare", "--task", "ramp", *argv])
    with pytest.raises(CliError, match=match):
        cmd_compare(args)
