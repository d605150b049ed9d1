"""What a first-time user meets: a negative p.e. amplitude, the
node's own program name in its errors, axis-file values named with their file, every
unit of a dimension, the README's variant list."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli.axis_config import load_axis_config, quantity
from controller.cli.errors import CliError
from controller.cli.main import main
from plant_emulator.plant.params import VARIANTS

REPO = Path(__file__).resolve().parents[3]


def test_a_negative_pe_amplitude_is_a_value(capsys: pytest.CaptureFixture[str]) -> None:
    """`--pe -0.01@2` failed in argparse (only `--pe=-0.01@2` worked)."""
    assert main(["simulate", "--task", "ramp", "--duration", "0.2", "--pe", "-0.01@2",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pe"][0]["amplitude"] == -0.01


def test_the_node_names_itself_in_its_errors() -> None:
    """`python -m controller run` said `friction-hil run: error: ...` when no CiA 402 drive
    answered (5 s wait for a boot-up on a python-can virtual bus with no drive)."""
    res = subprocess.run([sys.executable, "-m", "controller", "run", "--task", "ramp",
                          "--duration", "1", "--drive", "cia402", "--node-id", "5",
                          "--interface", "virtual", "--channel", "ux-no-drive"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 2
    errors = [line for line in res.stderr.splitlines() if "error:" in line]
    assert errors and all(line.startswith("python -m controller run: error:")
                          for line in errors), res.stderr


@pytest.mark.parametrize(("key", "value"), [("task", "rampp"), ("compensator", "pdi")])
def test_a_bad_name_in_the_axis_file_names_the_file(tmp_path: Path, key: str,
                                                    value: str) -> None:
    path = tmp_path / "axis.toml"
    path.write_text(f"[controller]\n{key} = \"{value}\"\n")
    with pytest.raises(CliError, match=re.escape(f"{path}: [controller] {key} = "
                                                 f"'{value}': unknown {key}; known: ")):
        load_axis_config(path)


def test_gains_take_every_unit_of_their_dimension(tmp_path: Path) -> None:
    """`kp = "3 N/mm"` was refused although lengths accept mm."""
    assert quantity("3 N/mm", "N/m", "kp") == pytest.approx(3000.0)
    assert quantity("6 N ms/mm", "N s/m", "kd") == pytest.approx(6.0)
    assert quantity("4 mN/(mm s)", "N/(m s)", "ki") == pytest.approx(4.0)
    assert quantity("20 mm/ms", "m/s", "v") == pytest.approx(20.0)
    path = tmp_path / "axis.toml"
    path.write_text("[controller.params]\nkp = \"3 N/mm\"\n")
    assert load_axis_config(path)["params"] == ["controller.kp=3000.0"]
    with pytest.raises(CliError, match="unit 'N s/mm' is not one of N/m, "):
        quantity("3 N s/mm", "N/m", "kp")


def test_the_readme_lists_every_variant() -> None:
    readme = (REPO / "README.md").read_text()
    listed = readme.split("`--variant` picks a robustness variant", 1)[1].split(".\n")[0]
    assert [v for v in VARIANTS if v != "nominal" and f"`{v}`" not in listed] == []
