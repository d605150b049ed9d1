"""`make baselines` (friction-hil baselines): the chapter 2 PID runs and their files."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.analysis.baselines import BASELINES
from controller.cli.main import main


def test_baselines_write_outputs_and_print_thesis_rows(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    assert main(["baselines", "--out", str(tmp_path), "--rate", "200"]) == 0
    out = capsys.readouterr().out
    for b in BASELINES:
        d = tmp_path / b.task
        header = (d / "trace.csv").read_text().splitlines()[0].split(",")
        assert header[:9] == ["t", "x", "v", "z", "xd", "vd", "u", "F", "xd_nom"]
        assert (d / "trace.png").read_bytes()[:4] == b"\x89PNG"
        assert (d / "summary.json").exists()
        assert f"fig {b.figure}: {b.thesis}" in out


def test_a_rate_that_is_not_positive_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["baselines", "--rate", "0"]) == 2
    assert "friction-hil baselines: error: --rate must be > 0" in capsys.readouterr().err
