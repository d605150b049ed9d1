"""A command that needs an optional extra it does not have refuses before it runs: one
line naming the extra, exit 2, nothing written; the figures (``[plot]``) and a Dask
scheduler (``[cluster]``) each through one command."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.controller.cli.usage_error import usage_error


def test_a_figure_without_matplotlib(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    out = tmp_path / "sim"
    line = usage_error(capsys, ["simulate", "--task", "ramp", "--duration", "0.1", "--out",
                                str(out)], "")
    assert line == ("friction-hil simulate: error: trace.png needs the [plot] extra: pip "
                    "install 'friction-hil[plot]' (matplotlib is not installed)")
    assert not out.exists()


def test_a_scheduler_without_dask(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    out = tmp_path / "sweep"
    line = usage_error(capsys, ["sweep", "--task", "ramp", "--gamma", "1", "--pe-amplitude", "0",
                                "--duration", "0.1", "--scheduler", "tcp://127.0.0.1:9",
                                "--out", str(out)],
                       "")
    assert line == ("friction-hil sweep: error: --scheduler needs the [cluster] extra: pip "
                    "install 'friction-hil[cluster]' (distributed is not installed)")
    assert not (out / "sweep.csv").exists()
