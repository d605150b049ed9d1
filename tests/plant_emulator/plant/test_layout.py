"""The layouts shared with the compiled stepper (plant_emulator.plant.layout): the header
the C side reads is what gen_layout.py renders from them, and a parameter set is packed
by name, complete."""

from __future__ import annotations

import runpy
from pathlib import Path

import pytest

from plant_emulator.plant import _lugre, gen_layout
from plant_emulator.plant.layout import PARAM_NAMES, pack
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState, packed_params

ROOT = Path(__file__).resolve().parents[3]


def test_the_committed_header_is_what_the_generator_renders() -> None:
    mod = runpy.run_path(str(ROOT / "plant_emulator" / "plant" / "gen_layout.py"))
    assert mod["main"](["--check"]) == 0
    text = gen_layout.HEADER.read_text()
    assert f"#define ROS3P_NPARAMS {len(PARAM_NAMES)}\n" in text
    for i, name in enumerate(PARAM_NAMES):
        assert f"#define ROS3P_P_{name.upper()} {i} " in text


def test_pack_orders_by_name_and_refuses_a_missing_or_unknown_field() -> None:
    values = {name: float(i) for i, name in enumerate(reversed(PARAM_NAMES))}
    assert pack(**values) == tuple(values[n] for n in PARAM_NAMES)
    del values["wa"]
    with pytest.raises(ValueError, match=r"missing \['wa'\], unknown \[\]"):
        pack(**values)
    with pytest.raises(ValueError, match=r"unknown \['hmin'\]"):
        pack(**dict.fromkeys(PARAM_NAMES, 1.0), hmin=1e-12)


def test_the_one_scenario_entry_checks_the_parameter_count() -> None:
    q = packed_params(PlantParams())
    with pytest.raises(ValueError, match=f"params: {len(q) - 1} values, expected {len(q)}"):
        _lugre.advance(q[:-1], 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1e-3, 0.0)


def test_a_diverging_plant_names_the_period_start() -> None:
    with pytest.raises(FloatingPointError, match=r"plant integration diverged at t=0\.125$"):
        Plant().advance(PlantState(t=0.125), 1e308, 1e-3)
