"""friction-hil CLI, run in-process through controller.cli.main.main."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest

from controller.bench.closed_loop import TRACE_COLUMNS
from controller.cli.main import main
from controller.law.params import ControllerParams
from plant_emulator.plant.params import PlantParams

PLANT_FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams))
CONTROLLER_FIELDS = tuple(f.name for f in dataclasses.fields(ControllerParams))

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
METRIC_KEYS = {"duration_s", "max_abs_error_m", "rms_error_m", "stick_fraction",
               "max_abs_force_n", "peak_force_n"}
SCENARIO_KEYS = {"task", "controller", "rate_hz", "pe", "overrides", "wall_time_s"}


def simulate_json(capsys: pytest.CaptureFixture[str], *extra: str) -> dict:
    """Run `simulate --json` and return the one object it prints."""
    argv = ["simulate", "--task", "step", "--duration", "2", "--json", *extra]
    assert main(argv) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert len(lines) == 1, out
    return json.loads(lines[0])


def fails(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """Run main, expect exit code 2 and nothing on stdout; return stderr."""
    assert main(list(argv)) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    return captured.err


def test_simulate_writes_csv_png_summary(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["simulate", "--task", "ramp", "--controller", "static", "--duration", "2",
                 "--rate", "500", "--pe", "0.01@2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "max |e|" in text and "trace.csv" in text

    with (out / "trace.csv").open() as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], rows[1:]
    assert tuple(header[:len(TRACE_COLUMNS)]) == TRACE_COLUMNS
    assert "f_hat" in header[len(TRACE_COLUMNS):]  # static compensator telemetry
    assert len(data) == 2 * 500
    assert all(len(r) == len(header) for r in data)
    t = [float(r[0]) for r in data]
    assert t[0] == 0.0 and t[1] == pytest.approx(0.002) and t[-1] == pytest.approx(1.998)

    assert (out / "trace.png").read_bytes()[:8] == PNG_MAGIC
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= METRIC_KEYS | SCENARIO_KEYS
    assert summary["pe"] == [{"amplitude": 0.01, "hz": 2.0, "phase": 0.0}]
    assert summary["rate_hz"] == 500.0


def test_json_prints_one_object(capsys: pytest.CaptureFixture[str]) -> None:
    s = simulate_json(capsys, "--pe", "0.02@5@0.5", "--pe", "0.001@10")
    assert set(s) >= METRIC_KEYS | SCENARIO_KEYS
    assert (s["task"], s["controller"], s["rate_hz"], s["overrides"]) == ("step", "pid",
                                                                          1000.0, {})
    assert s["pe"] == [{"amplitude": 0.02, "hz": 5.0, "phase": 0.5},
                       {"amplitude": 0.001, "hz": 10.0, "phase": 0.0}]
    assert s["n_steps"] == 2000 and s["duration_s"] == pytest.approx(2.0)
    assert s["wall_time_s"] > 0


def test_progress_goes_to_stderr_only(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--task", "sine", "--duration", "1", "--json", "--progress"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["task"] == "sine"
    assert "\r" in captured.err and "100%" in captured.err


def test_no_progress_when_not_a_tty(capsys: pytest.CaptureFixture[str]) -> None:
    simulate_json(capsys)
    assert capsys.readouterr().err == ""


def test_set_overrides_take_effect(capsys: pytest.CaptureFixture[str]) -> None:
    base = simulate_json(capsys)
    no_i = simulate_json(capsys, "--set", "controller.ki=0")
    assert no_i["overrides"] == {"controller.ki": 0.0}
    assert no_i["controller_params"]["ki"] == 0.0
    assert no_i["rms_error_m"] != base["rms_error_m"]

    stiff = simulate_json(capsys, "--set", "plant.sigma0=2e5", "--set", "plant.h_kind=lugre")
    assert stiff["overrides"] == {"plant.sigma0": 2e5, "plant.h_kind": "lugre"}
    assert stiff["plant_params"]["sigma0"] == 2e5


def test_static_detune(capsys: pytest.CaptureFixture[str]) -> None:
    tuned = simulate_json(capsys, "--controller", "static")
    detuned = simulate_json(capsys, "--controller", "static", "--set", "controller.detune=-0.1")
    assert detuned["controller_params"]["detune"] == -0.1
    assert detuned["rms_error_m"] != tuned["rms_error_m"]


def test_variant_then_set(capsys: pytest.CaptureFixture[str]) -> None:
    s = simulate_json(capsys, "--variant", "v0_plus10", "--set", "plant.b=0.5")
    assert s["variant"] == "v0_plus10"
    assert s["plant_params"]["v0"] == pytest.approx(1.1e-3)
    assert s["plant_params"]["b"] == 0.5


@pytest.mark.parametrize(("item", "name", "valid"), [
    ("plant.sigma2=1", "sigma2", PLANT_FIELDS),
    ("controller.kpp=1", "kpp", CONTROLLER_FIELDS),
])
def test_unknown_name_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                              item: str, name: str, valid: tuple[str, ...]) -> None:
    out = tmp_path / "run"
    err = fails(capsys, "simulate", "--task", "step", "--duration", "1", "--set", item,
                "--out", str(out))
    assert len(err.strip().splitlines()) == 1
    assert repr(name) in err
    assert all(v in err for v in valid)
    assert not out.exists()


@pytest.mark.parametrize(("item", "expected"), [
    ("plant.sigma0=abc", "plant.sigma0: 'abc' is not a float"),
    ("plant.sigma0=-1", "plant.sigma0 must be finite and > 0"),
    ("plant.h_kind=coulomb", "not one of 'thesis', 'lugre'"),
    ("controller.detune=-2", "detune must be > -1"),
    ("sigma0=2e5", "is not plant|controller.NAME=VALUE"),
    ("plant.sigma0", "is not plant|controller.NAME=VALUE"),
    ("motor.kp=1", "unknown scope 'motor'"),
])
def test_bad_set_exits_2_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        item: str, expected: str) -> None:
    out = tmp_path / "run"
    err = fails(capsys, "simulate", "--task", "step", "--duration", "1", "--set", item,
                "--out", str(out))
    assert err.startswith("friction-hil simulate: error: --set:")
    assert len(err.strip().splitlines()) == 1
    assert expected in err
    assert not out.exists()


@pytest.mark.parametrize("tone", ["0.01", "0.01@x", "0.01@0", "0.01@2@0@1", "nan@2"])
def test_bad_pe_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], tone: str) -> None:
    out = tmp_path / "run"
    err = fails(capsys, "simulate", "--task", "sine", "--duration", "1", f"--pe={tone}",
                "--out", str(out))
    assert "--pe" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("argv", [
    ["simulate", "--task", "step", "--duration", "0"],
    ["simulate", "--task", "step", "--duration", "1", "--rate", "-5"],
    ["simulate", "--task", "step", "--duration", "0.001", "--rate", "1000"],
])
def test_bad_duration_or_rate_exits_2(capsys: pytest.CaptureFixture[str],
                                      argv: list[str]) -> None:
    assert "error:" in fails(capsys, *argv)


@pytest.mark.parametrize("argv", [
    [],
    ["simulate", "--task", "circle", "--duration", "1"],
    ["simulate", "--task", "step", "--duration", "1", "--controller", "lqr"],
    ["simulate", "--task", "step"],
    ["simulate", "--task", "step", "--duration", "1", "--variant", "nope"],
])
def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    assert "error" in fails(capsys, *argv)


def test_out_is_a_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "file"
    target.write_text("keep")
    err = fails(capsys, "simulate", "--task", "step", "--duration", "1", "--out", str(target))
    assert "not a directory" in err
    assert target.read_text() == "keep"
