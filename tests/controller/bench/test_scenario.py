"""One scenario (controller.bench.scenario): the control law split off for the node, the
run and its typed summary."""

from __future__ import annotations

import dataclasses

import pytest

from controller.bench.scenario import Scenario, run_scenario
from controller.fixed.registry import ControlSpec
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from controller.runtime.records import json_text
from plant_emulator.plant.params import variant


def test_the_control_law_is_the_scenario_without_its_plant() -> None:
    s = Scenario("ramp", "adaptive", 3.0, 500.0, (Tone(0.01, 2.0),), variant("v0_plus10"),
                 ControllerParams(gamma=5.0), "v0_plus10", {"controller.gamma": 5.0}, "fixed")
    assert s.control == ControlSpec("ramp", "adaptive", 500.0, (Tone(0.01, 2.0),),
                                    ControllerParams(gamma=5.0), "fixed")
    assert s.n_steps == 1500
    with pytest.raises(ValueError, match="no fixed-point twin"):
        Scenario("ramp", "pid", arith="fixed")


def test_run_gives_the_trace_and_a_summary_whose_json_keeps_its_keys() -> None:
    s = Scenario("step", "static", 1.0, pe=(Tone(0.02, 5.0),))
    trace, summary = run_scenario(s)
    assert len(trace["t"]) == summary.n_steps == 1000
    data = summary.to_json()
    assert list(data)[:7] == ["task", "controller", "variant", "arith", "rate_hz", "pe",
                              "overrides"]
    assert data["pe"] == [{"amplitude": 0.02, "hz": 5.0, "phase": 0.0}]
    assert data["rms_error_m"] == summary.metrics.rms_error_m
    assert data["plant_params"] == dataclasses.asdict(s.plant)
    assert "NaN" not in json_text(summary)


def test_same_scenario_same_trace() -> None:
    s = Scenario("sine", "adaptive", 0.5)
    a, _ = run_scenario(s)
    b, _ = run_scenario(s)
    assert all((a[n] == b[n]).all() for n in a.names)
