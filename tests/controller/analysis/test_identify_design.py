"""The loop designed for an identified axis (controller/analysis/identify_design.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller.analysis.identify_design import design_for, friction_scale, loop_params
from controller.bench.metrics import max_abs_error_cmd
from controller.bench.scenario import Scenario, run_scenario
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from plant_emulator.plant.params import PlantParams

TASKS = (("ramp", Tone(0.01, 2.0)), ("sine", Tone(0.01, 2.0)), ("step", Tone(0.02, 5.0)))


def _run(task: str, tone: Tone, plant: PlantParams, params: ControllerParams,
         duration: float = 50.0):
    return run_scenario(Scenario(task, "adaptive", duration=duration, pe=(tone,),
                                 plant=plant, params=params))


def test_on_the_thesis_plant_the_rules_give_the_thesis_loop() -> None:
    p = loop_params(PlantParams())
    thesis = ControllerParams()
    assert friction_scale(PlantParams()) == 1.0
    assert {k: p[k] for k in ("kp", "kd", "ki", "mass", "gamma", "b_hat", "alpha0_hat",
                              "alpha1_hat", "v0", "vc")} == \
        {k: getattr(thesis, k) for k in ("kp", "kd", "ki", "mass", "gamma", "b_hat",
                                         "alpha0_hat", "alpha1_hat", "v0", "vc")}


@pytest.mark.parametrize(("task", "tone"), TASKS[::2])
def test_on_the_thesis_plant_with_every_force_scaled_by_m_the_loop_is_the_thesis_loop(
        task: str, tone: Tone) -> None:
    """An axis m = 2.5 times the thesis' in mass and in every force (alpha0, alpha1, b,
    sigma0, sigma1): the designed gains (kp = 3 m, ..., gamma = 10 m kappa with kappa =
    m, s = (b_e / m)^T P e) make x(t) the thesis' to rounding and u m times it. (With
    gamma = 10 m instead, the step's x differed by 28 cm.)"""
    m, base = 2.5, PlantParams()
    scaled = base.with_(m=m * base.m, alpha0=m * base.alpha0, alpha1=m * base.alpha1,
                        b=m * base.b, sigma0=m * base.sigma0, sigma1=m * base.sigma1)
    params = dataclasses.replace(ControllerParams(), **loop_params(scaled))
    assert params.gamma == pytest.approx(10.0 * m * m)
    ref, _ = _run(task, tone, base, ControllerParams(), 20.0)
    got, _ = _run(task, tone, scaled, params, 20.0)
    assert np.max(np.abs(got["x"] - ref["x"])) < 1e-9
    assert np.max(np.abs(got["u"] - m * ref["u"])) < 1e-6 * np.max(np.abs(got["u"]))


def test_the_designed_loop_tracks_the_issues_axis_better_than_the_thesis_loop_its_plant(
        ) -> None:
    """Identified through the CiA 402 wire model (offline), the axis m = 2.5 kg, alpha0
    = 0.6 N, alpha1 = 0.9 N, v0 = 3 mm/s, b = 1.2 N s/m: the designed loop's tracking
    error xd - x (thesis eq. 3.1, xd with the p.e.) over the second half of each task is
    no larger, max and rms, than the thesis design's on the thesis' plant, and the
    thesis' defaults on this axis are more than 3 times worse to the nominal path."""
    from controller.analysis.identify_fit import identify
    from controller.bench.identify_run import run_identification
    from controller.law.experiments import Window, plan_experiments

    axis = PlantParams().with_(m=2.5, alpha0=0.6, alpha1=0.9, v0=3e-3, b=1.2)
    plan = plan_experiments(Window(force_limit=8.0))
    trace, _, info = run_identification(plan, axis, "cia402")
    designed = design_for(identify(trace.columns, plan, info.delay, info.encoder)
                          ).controller_params()
    for task, tone in TASKS:
        ref_trace, ref = _run(task, tone, PlantParams(), ControllerParams())
        got_trace, got = _run(task, tone, axis, designed)
        _, naive = _run(task, tone, axis, ControllerParams())
        assert max_abs_error_cmd(got_trace) <= max_abs_error_cmd(ref_trace), task
        assert got.metrics.rms_error_cmd_m <= ref.metrics.rms_error_cmd_m, task
        assert 3 * got.metrics.max_abs_error_m < naive.metrics.max_abs_error_m, task
        assert 3 * got.metrics.rms_error_m < naive.metrics.rms_error_m, task


def test_the_tracking_benchmark_prints_its_tables() -> None:
    """benchmarks/identify_tracking.py (the README's tables), shortened to 10 s."""
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[3]
    res = subprocess.run([sys.executable, "benchmarks/identify_tracking.py", "--duration",
                          "10", "--sensitivity"], cwd=repo, capture_output=True, text=True,
                         timeout=600, check=False)
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "designed gamma 25" in out
    assert out.count("| identified design, this axis |") == 2
    assert "the loop's own error xd - x" in out
    rows = [line for line in out.splitlines() if line.startswith("| thesis design")]
    assert len(rows) == 2 and all(len(r.split("|")) == 9 for r in rows)
    assert out.count(": 0.8: ") == 2 and out.count("1.2: ") == 2
