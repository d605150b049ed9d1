"""The axis configuration file: units, unknown keys, flags over the file."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from controller.cli.axis_config import load_axis_config, quantity
from controller.cli.errors import CliError
from controller.cli.run import add_run_arguments, merged

EXAMPLE = Path(__file__).resolve().parents[3] / "docs" / "axis.toml"


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_run_arguments(p)
    return merged(p.parse_args(argv))


def test_quantities_with_units_and_prefixes() -> None:
    assert quantity("100 mm", "m", "x") == pytest.approx(0.1)
    assert quantity("1 kHz", "Hz", "x") == 1000.0
    assert quantity("350 ms", "s", "x") == pytest.approx(0.35)
    assert quantity("-2.5e-3 m/s", "m/s", "x") == -2.5e-3
    for bad, message in ((5, "missing unit"), ("5", "number and a unit"),
                         ("5 Nm", "unit 'Nm'"), ("inf N", "number and a unit"),
                         (True, "missing unit"), ([1], "expected a quantity")):
        with pytest.raises(CliError, match=message):
            quantity(bad, "N", "[safety] force_limit")


def test_the_example_file_reads_into_the_run_options() -> None:
    a = _parse(["--config", str(EXAMPLE)])
    assert (a.interface, a.channel, a.bitrate) == ("socketcan", "can0", 1_000_000)
    assert (a.drive, a.node_id, a.master_id) == ("cia402", 5, 127)
    assert (a.encoder, a.rated_torque, a.force_per_torque) == (10_000_000, 100, 100.0)
    assert (a.task, a.controller, a.arith, a.rate, a.duration) == ("sine", "adaptive",
                                                                  "float", 1000.0, 30.0)
    assert a.pe == ["0.01@2.0@0.0"]
    assert a.force_limit == 5.0 and a.x_min == pytest.approx(-0.15) and a.v_max == 0.5
    assert a.drive_heartbeat_timeout == pytest.approx(0.35)
    assert "controller.kp=3.0" in a.overrides


def test_flags_win_over_the_file() -> None:
    a = _parse(["--config", str(EXAMPLE), "--duration", "5", "--force-limit", "2",
                "--task", "step", "--set", "controller.kp=7", "--node-id", "9",
                "--pe", "0.02@5"])
    assert (a.duration, a.force_limit, a.task, a.node_id) == (5.0, 2.0, "step", 9)
    assert a.pe == ["0.02@5"]
    assert a.overrides[-1] == "controller.kp=7"  # applied after the file's


def test_without_a_file_the_defaults_hold_and_task_is_required() -> None:
    a = _parse(["--task", "ramp"])
    assert (a.drive, a.rate, a.controller, a.force_limit) == ("friction-hil", 1000.0, "pid",
                                                               100.0)
    with pytest.raises(CliError, match="--task is required"):
        _parse([])


@pytest.mark.parametrize(("text", "message"), [
    ("[safety]\nforce_limit = 5\n", "force_limit = 5: missing unit"),
    ("[safety]\nforce_limit_N = 5\n", "unknown key (write force_limit"),
    ("[safety]\nforce_limt = \"5 N\"\n", "force_limt: unknown key"),
    ("[axis]\nx = 1\n", "unknown section [axis]"),
    ("[drive]\nnode_id = \"5\"\n", "expected an integer"),
    ("[drive]\nencoder = \"0.3 um\"\n", "whole number of increments"),
    ("[controller.params]\nkp = 3\n", "kp = 3: missing unit"),
    ("[controller.params]\nkq = 3\n", "kq: unknown key"),
    ("[controller]\npe = [{ amplitude = \"1 cm\" }]\n", "frequency"),
    ("[safety\n", "not valid TOML"),
])
def test_bad_files_are_one_clear_error(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "axis.toml"
    path.write_text(text)
    with pytest.raises(CliError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_axis_config(path)
    with pytest.raises(CliError, match="cannot read"):
        load_axis_config(tmp_path / "missing.toml")


def test_the_eds_path_is_relative_to_the_file(tmp_path: Path) -> None:
    path = tmp_path / "axis.toml"
    path.write_text("[drive]\neds = \"drive.eds\"\n")
    assert load_axis_config(path)["eds"] == str(tmp_path / "drive.eds")


def test_a_python_can_config_file_replaces_the_bus_section() -> None:
    a = _parse(["--config", str(EXAMPLE), "--bus-config", "bus.conf"])
    assert (a.interface, a.channel, a.bitrate) == (None, None, None)
    assert a.node_id == 5  # the rest of the file still holds
