"""The experiments offline against the plant library, through the wire model of
each drive profile, recover the true parameters. Tolerances: m, alpha0, b
within 5 %; alpha1, v0 within 10 %; sigma0 within 30 %. About 2 s per run, 8 s in all."""

from __future__ import annotations

import math

import pytest

from controller.analysis.identify_fit import identify
from controller.bench.identify_run import run_identification
from controller.law.experiments import Window, plan_experiments
from plant_emulator.plant.params import PlantParams

AXIS = PlantParams(m=2.5, alpha0=0.6, alpha1=0.9, v0=3e-3, b=1.2)
CARRIAGE = PlantParams(m=7.0, alpha0=2.0, alpha1=1.2, v0=2e-3, b=5.0, sigma0=3e5,
                       sigma1=600.0)
TOLERANCE = {"m": 0.05, "alpha0": 0.05, "b": 0.05, "alpha1": 0.10, "v0": 0.10,
             "sigma0": 0.30}


def rel(est: float, true: float) -> float:
    return abs(est / true - 1.0)


@pytest.mark.parametrize("profile", ["cia402", "friction-hil"])
@pytest.mark.parametrize("plant", [AXIS, CARRIAGE], ids=["axis", "carriage"])
def test_recovers_the_true_parameters(plant: PlantParams, profile: str) -> None:
    plan = plan_experiments(Window(force_limit=8.0))
    trace, _, info = run_identification(plan, plant, profile)
    r = identify(trace.columns, plan, info.delay, info.encoder)
    assert r.problems == []
    st = r.stribeck
    assert st is not None and r.shape == "gauss"  # the plant's shape wins
    assert r.fits["lorentz"].rms_residual > 10 * st.rms_residual
    got = {"m": r.mass.value, "alpha0": st.alpha0.value, "b": st.b.value,
           "alpha1": st.alpha1.value, "v0": st.v0.value, "sigma0": r.sigma0.value}
    for name, value in got.items():
        assert rel(value, getattr(plant, name)) < TOLERANCE[name], (name, value)
    # the intervals are intervals around the estimate, and cover the truth for the
    # steady-state parameters (sigma0's linearised model is biased by ~7 %, see README)
    for est, true in ((st.alpha0, plant.alpha0), (st.alpha1, plant.alpha1),
                      (st.v0, plant.v0), (st.b, plant.b)):
        assert est.low <= est.value <= est.high
        assert math.isfinite(est.half_width)
        assert est.low - 0.01 * true <= true <= est.high + 0.01 * true
    assert r.breakaway[1] == pytest.approx(plant.f_static, rel=0.05)
    assert abs(r.asymmetry()["alpha0"]) < 0.01  # a symmetric plant


def test_lorentz_plant_picks_the_lorentz_shape() -> None:
    plant = AXIS.with_(stribeck="lorentz")
    plan = plan_experiments(Window(force_limit=8.0))
    trace, _, info = run_identification(plan, plant, "cia402")
    r = identify(trace.columns, plan, info.delay, info.encoder)
    assert r.shape == "lorentz"
    assert rel(r.stribeck.v0.value, plant.v0) < 0.10


def test_coarse_encoder_skips_sigma0_and_says_so() -> None:
    from controller.bus.canopen.cia402 import AxisScaling

    plan = plan_experiments(Window(force_limit=8.0))
    coarse = AxisScaling(increments_per_m=100_000)  # 10 um
    trace, _, info = run_identification(plan, AXIS, "cia402", scaling=coarse)
    r = identify(trace.columns, plan, info.delay, info.encoder)
    assert r.sigma0 is None
    assert any("encoder (10 um" in p and "sigma0 not identified" in p for p in r.problems)
    assert rel(r.mass.value, AXIS.m) < 0.05  # the rest still identified


def test_force_limit_below_breakaway_names_what_was_reached() -> None:
    plan = plan_experiments(Window(force_limit=1.2))  # breakaway 1.5 N
    trace, _, info = run_identification(plan, AXIS, "cia402")
    r = identify(trace.columns, plan, info.delay, info.encoder)
    assert r.breakaway == {} and r.mass is None and r.sigma0 is None
    msg = [p for p in r.problems if p.startswith("no breakaway in the + direction")]
    assert msg and "1.14 N (95 % of the force limit 1.2 N)" in msg[0]


def test_ticks_the_controller_did_not_answer_are_left_out_not_spread() -> None:
    """A real-time record has no controller row for a tick the controller skipped (its
    columns nan in the merged trace): the holds that contain one stay steady, the fit
    the same. (A CiA 402 run at 1 kHz lost 2 of 12 holds to this, speeds nan.)"""
    plan = plan_experiments(Window(force_limit=8.0))
    trace, _, info = run_identification(plan, AXIS, "cia402")
    cols = {k: v.copy() for k, v in trace.columns.items()}
    gone = slice(1000, len(cols["t"]), 997)  # one tick in 997 (plus, below, a run of 30)
    for name in ("x_meas", "v_meas", "u", "xd", "vd"):
        cols[name][gone] = math.nan
        cols[name][15000:15030] = math.nan
    r = identify(cols, plan, info.delay, info.encoder)
    full = identify(trace.columns, plan, info.delay, info.encoder)
    assert r.problems == []
    assert len(r.points) == len(full.points) and all(p.steady for p in r.points)
    for a, b in zip(r.points, full.points, strict=True):
        assert a.speed == pytest.approx(b.speed, rel=1e-3)
        assert a.force == pytest.approx(b.force, rel=1e-3)
    assert rel(r.mass.value, AXIS.m) < TOLERANCE["m"]
    assert rel(r.sigma0.value, AXIS.sigma0) < TOLERANCE["sigma0"]
