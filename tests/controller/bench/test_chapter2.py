"""Reproduction of the thesis' chapter 2: PID baseline and the two
detuned static-friction compensators of section 2.3.2.

Thresholds are the thesis' statements, not our measurements: "errors of at least five
centimetres" (fig. 2-7), "error on the order of the task, five centimetres" (fig. 2-8),
"amplitude of about six and a half centimetres" (fig. 2-9, read as 6.5 +/- 1 cm), -10 %:
"stick slip limit cycles ... eliminated in the ramp and the step", +50 %: "tracking error
levels are about twenty centimetres for all three tasks".
"""

from __future__ import annotations

from functools import cache

import pytest

from controller.bench.closed_loop import Trace, run_closed_loop
from controller.bench.metrics import stick_episodes, summarize
from controller.law.params import ControllerParams
from controller.law.pid import PID
from controller.law.reference import Reference, task
from controller.law.static import StaticCompensator
from plant_emulator.plant.stepper import Plant


@cache
def run(task_name: str, controller: str, duration: float = 50.0) -> Trace:
    if controller == "pid":
        c = PID()
    else:
        c = StaticCompensator(ControllerParams(detune=float(controller)))
    return run_closed_loop(c, Plant(), Reference(task(task_name)), duration)


def test_pid_ramp_stick_slip() -> None:
    """Fig. 2-7: the ramp alternates stick and slip, errors of at least 5 cm."""
    tr = run("ramp", "pid")
    s = summarize(tr)
    episodes = [ep for ep in stick_episodes(tr) if ep[0] >= 25.0]
    assert s.max_abs_error_m >= 0.05
    assert len(episodes) >= 2, "repeated stick phases in the second half"
    assert 0.1 < s.stick_fraction < 0.95, "both stick and slip"


def test_pid_sine_stays_stuck() -> None:
    """Fig. 2-8: the mass essentially stays stuck, error of the order of the task."""
    s = summarize(run("sine", "pid"))
    assert s.stick_fraction > 0.9
    assert s.max_abs_error_m >= 0.04


def test_pid_step_hunts_with_steady_amplitude() -> None:
    """Fig. 2-9 (100 s): hunting about the set point with a steady 6.5 cm amplitude."""
    tr = run("step", "pid", 100.0)
    steady = [ep for ep in stick_episodes(tr) if ep[0] >= 40.0]
    assert len(steady) >= 3, "the limit cycle keeps going"
    amplitudes = [abs(ep[2]) for ep in steady]
    print("hunting amplitudes [cm]:", [round(a * 100, 2) for a in amplitudes])
    for a in amplitudes:
        assert a == pytest.approx(0.065, abs=0.01)
    signs = [ep[2] > 0 for ep in steady]
    assert any(signs) and not all(signs), "the mass overshoots to both sides"


@pytest.mark.parametrize("task_name", ["ramp", "step"])
def test_static_minus10_removes_stick_slip(task_name: str) -> None:
    """Section 2.3.2, fig. 2-10: with parameters -10 % no stick-slip on ramp and step."""
    tr = run(task_name, "-0.1")
    late = [ep for ep in stick_episodes(tr, min_duration=0.05) if ep[0] >= 10.0]
    assert late == [], f"stick phases after the transient: {late}"
    assert summarize(tr).max_abs_error_m < 0.02, "far below the PID's 5-6.5 cm"


def test_static_minus10_sine_improves() -> None:
    """Section 2.3.2: 'in the sinusoidal tasks, the error is 2 centimeters'."""
    s = summarize(run("sine", "-0.1"))
    assert s.max_abs_error_m == pytest.approx(0.02, abs=0.01)
    assert s.stick_fraction < 0.1


@pytest.mark.parametrize("task_name", ["ramp", "sine", "step"])
def test_static_plus50_errors_about_20cm(task_name: str) -> None:
    """Section 2.3.2: with +50 % 'tracking error levels are about twenty centimeters'."""
    s = summarize(run(task_name, "0.5"))
    assert s.max_abs_error_m == pytest.approx(0.20, abs=0.05)
