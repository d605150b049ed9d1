"""`friction-hil sweep`, `pe` and `reproduce` through the command line (small runs)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from controller.cli.main import main


def test_sweep_writes_table_and_heatmap(tmp_path: Path) -> None:
    out = tmp_path / "sw"
    rc = main(["sweep", "--task", "sine", "--duration", "4", "--gamma", "1,10",
               "--pe-amplitude", "0,0.01", "--workers", "2", "--out", str(out)])
    assert rc == 0
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert [(float(r["gamma"]), float(r["pe_amplitude_m"])) for r in rows] == [
        (1.0, 0.0), (1.0, 0.01), (10.0, 0.0), (10.0, 0.01)]
    # the p.e. shows in the error to the nominal trajectory
    assert float(rows[1]["max_abs_error_m"]) > float(rows[0]["max_abs_error_m"])
    assert (out / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(("flags", "named"), [
    (["--controller", "pid"], "--controller pid"),
    (["--pe", "0.02@5"], "--pe 0.02@5"),
    (["--set", "controller.gamma=5"], "--set controller.gamma=5"),
    (["--pe-hz", "0"], "--pe-hz"),
])
def test_sweep_refuses_the_flags_its_grid_would_ignore(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], named: str
) -> None:
    """`--controller pid` ran the adaptive compensator, `--pe 0.02@5` was
    dropped while sweep.csv said pe_hz 2.0; now each is one line, exit 2, nothing run."""
    out = tmp_path / "sw"
    assert main(["sweep", "--task", "sine", "--duration", "1", "--gamma", "1",
                 "--pe-amplitude", "0", *flags, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert named in err and len(err.strip().splitlines()) == 1
    assert not (out / "sweep.csv").exists()


def test_sweep_rejects_bad_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "--task", "sine", "--duration", "1", "--gamma", "1,x",
                 "--out", str(tmp_path / "x")]) == 2
    assert "comma-separated" in capsys.readouterr().err


def test_pe_verdict_of_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A constant-velocity ramp has a rank-one regressor (not exciting); the same ramp
    with p.e. is exciting (definition 3.3.1)."""
    levels = {}
    for name, pe in (("plain", []), ("pe", ["--pe", "0.01@2"])):
        d = tmp_path / name
        assert main(["simulate", "--task", "ramp", "--controller", "adaptive",
                     "--duration", "6", *pe, "--out", str(d), "--json"]) == 0
        capsys.readouterr()
        assert main(["pe", str(d / "trace.csv"), "--window", "1", "--json"]) == 0
        levels[name] = json.loads(capsys.readouterr().out)["trace"]
    assert not levels["plain"]["sufficiently_exciting"]
    assert levels["pe"]["sufficiently_exciting"]
    assert levels["pe"]["min_level"] > 100 * max(levels["plain"]["min_level"], 1e-12)


def test_pe_design_is_reported_infeasible(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["pe", "--design", "ramp", "--pe", "0.01@2", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["section_4_6"]
    assert r["feasible"] is False
    assert r["eps0_required_bounded_only"] > r["eps0_max_possible"]
    # say which conditions fail and what would satisfy them
    assert [w.split(" fails")[0] for w in r["why_infeasible"][:3]] == [
        "condition (i)", "condition (ii)", "step 1"]


def test_pe_design_of_the_ramp_without_pe(capsys: pytest.CaptureFixture[str]) -> None:
    """Constant velocity: the step 1 bound is absent, not a division by zero."""
    assert main(["pe", "--design", "ramp"]) == 0
    out = capsys.readouterr().out
    assert "INFEASIBLE" in out and "delta0_max" in out and "inf" in out
    assert "  - condition (i) fails" in out and "step 1 fails" not in out


def test_pe_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["pe", str(tmp_path / "missing.csv")]) == 2
    assert "no trace file" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x\n0,0\n")
    assert main(["pe", str(bad)]) == 2
    assert "lacks column" in capsys.readouterr().err


def test_reproduce_one_case_writes_report(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    assert main(["reproduce", "--only", "t2_pid", "--out", str(out), "--workers", "1"]) == 0
    text = (out / "report.md").read_text()
    assert "| [t2_pid](t2_pid.png) | fig 2-8 |" in text
    assert "reproduced" in text
    assert (out / "t2_pid.png").exists()


def test_reproduce_unknown_case(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--only", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown case" in capsys.readouterr().err
