"""friction-hil identify offline: the report, the dry run and every refusal.
Five short offline identifications (~33 s simulated each): ~20 s of CPU, 70 s under load."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from controller.cli.axis_config import load_axis_config
from controller.cli.main import main

AXIS = ["--set", "plant.m=2.5", "--set", "plant.alpha0=0.6", "--set", "plant.alpha1=0.9",
         "--set", "plant.v0=3e-3", "--set", "plant.b=1.2"]
SHORT = ["--set", "identify.n_speeds=8", "--set", "identify.ramp_rate=4", "--set",
         "identify.rest=0.2"]
REPO = Path(__file__).resolve().parents[3]


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    return lines[-1]


def test_dry_run_prints_the_plan_and_moves_nothing(capsys: pytest.CaptureFixture[str]
                                                   ) -> None:
    assert main(["identify", "--dry-run", *AXIS]) == 0
    out = capsys.readouterr().out
    assert "stribeck" in out and "presliding" in out and "extent" in out
    assert out.rstrip().endswith("the plan fits the window (nothing moved: --dry-run)")


def test_dry_run_refuses_a_window_too_small(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", "--dry-run", "--x-min", "-0.002", "--x-max", "0.002"]) == 2
    cap = capsys.readouterr()
    line = one_error_line(cap.err)
    assert line.startswith("friction-hil identify: error: nothing moved: the window is too "
                           "small for the Stribeck curve")


def test_offline_identify_writes_the_report(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ident"
    assert main(["identify", "--drive", "cia402", *AXIS, *SHORT, "--out", str(out)]) == 0
    doc = json.loads((out / "identify.json").read_text(),
                     parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    par = doc["parameters"]
    for name, tol in (("m", 0.05), ("alpha0", 0.05), ("b", 0.05), ("alpha1", 0.1),
                      ("v0", 0.1), ("sigma0", 0.3)):
        p = par[name]
        assert abs(p["value"] / doc["truth"][name] - 1) < tol, name
        assert p["ci95"][0] <= p["value"] <= p["ci95"][1] and p["unit"]
    assert doc["design"]["params"]["kp"]["value"] == pytest.approx(7.5, rel=0.05)
    table = doc["friction_table"]["points"]
    assert len(table) == 31 and table[15] == [0.0, 0.0]
    md = (out / "identify.md").read_text()
    assert "| m | 2.5" in md and "| 2.5 |" in md  # the true value beside the fitted one
    for png in ("stribeck.png", "breakaway.png", "mass.png", "residuals.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    # the fragment is an axis file's [plant] and [controller.params]: run --config reads it
    axis = tmp_path / "axis.toml"
    axis.write_text((REPO / "docs" / "axis.toml").read_text().replace(
        "[controller.params]            # the gains (thesis eq. 2.17, 3.10), here the defaults\n"
        'kp = "3 N/m"\nkd = "6 N s/m"\nki = "4 N/(m s)"\ngamma = 10.0\n', "")
        + "\n" + (out / "identify.toml").read_text())
    values = load_axis_config(axis)
    assert any(item.startswith("controller.kp=7.5") for item in values["params"])
    assert any(item.startswith("plant.m=2.5") for item in values["plant"])
    assert "m       2.5 kg" in capsys.readouterr().out


def test_force_limit_below_breakaway_is_a_partial_result(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    out = tmp_path / "weak"
    assert main(["identify", *AXIS, *SHORT, "--force-limit", "1.2", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert ("no breakaway in the + direction: the force ramp reached 1.14 N (95 % of the "
            "force limit 1.2 N)") in err
    doc = json.loads((out / "identify.json").read_text())
    assert doc["status"] == "partial" and doc["parameters"]["m"] is None
    assert (out / "record.csv").stat().st_size > 1000  # the data taken is kept


def test_an_axis_that_does_not_move(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                    ) -> None:
    assert main(["identify", "--set", "plant.alpha0=500", *SHORT, "--out",
                 str(tmp_path / "stuck")]) == 1
    err = capsys.readouterr().err
    assert "no breakaway in the - direction" in err and "cannot move" in err


def test_coarse_encoder_skips_sigma0(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                     ) -> None:
    axis = tmp_path / "coarse.toml"
    axis.write_text('[drive]\nprofile = "cia402"\nencoder = "10 um"\n'
                    'rated_torque = "100 mN m"\nforce_per_torque = "100 N/(N m)"\n')
    out = tmp_path / "coarse"
    assert main(["identify", "--config", str(axis), *AXIS, *SHORT, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "the encoder (10 um an increment)" in err and "sigma0 not identified" in err
    doc = json.loads((out / "identify.json").read_text())
    assert doc["parameters"]["sigma0"] is None
    assert math.isclose(doc["parameters"]["m"]["value"], 2.5, rel_tol=0.05)


def test_start_outside_the_room_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["identify", "--x-start", "0.095", "--dry-run"]) == 2
    assert "nothing moved" in one_error_line(capsys.readouterr().err)
