"""Adaptive compensator (eq. 3.10): equivalences, sign, discretisation, robust options."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.bench.closed_loop import run_closed_loop
from controller.law.adaptive import AdaptiveCompensator, adaptation_rate, project
from controller.law.base import RefSample
from controller.law.lyapunov import design
from controller.law.params import ControllerParams
from controller.law.reference import PersistentExcitation, Reference, Step, Tone, task
from controller.law.regressor import regressor
from controller.law.static import StaticCompensator
from plant_emulator.plant.stepper import Plant


@pytest.mark.parametrize("name", ["ramp", "sine", "step"])
def test_gamma_zero_true_estimates_equals_static_compensator(name: str) -> None:
    p = ControllerParams(gamma=0.0)
    ref = Reference(task(name), PersistentExcitation((Tone(0.01, 2.0),)))
    a = run_closed_loop(AdaptiveCompensator(p), Plant(), ref, 3.0)
    s = run_closed_loop(StaticCompensator(p), Plant(), ref, 3.0)
    assert np.array_equal(a["u"], s["u"])
    assert np.array_equal(a["x"], s["x"])
    assert np.all(a["b_hat"] == 0.4) and np.all(a["alpha1_hat"] == 0.5)


def test_positive_error_at_positive_velocity_raises_all_estimates() -> None:
    c = AdaptiveCompensator(ControllerParams(gamma=10.0))
    before = c.theta
    v = 1e-3  # = v0: all three regressor entries clearly > 0
    c.step(x=0.0, v=v, ref=RefSample(xd=0.002, vd=0.01, ad=0.0))
    assert all(after > b for after, b in zip(c.theta, before, strict=True))
    assert c.last_s > 0


def test_negative_velocity_with_lagging_mass_lowers_estimates_symmetrically() -> None:
    """Odd symmetry: mirrored state and error give mirrored w and s, same update."""
    up, down = AdaptiveCompensator(), AdaptiveCompensator()
    up.step(0.0, 1e-3, RefSample(0.002, 0.01, 0.0))
    down.step(0.0, -1e-3, RefSample(-0.002, -0.01, 0.0))
    assert up.theta == pytest.approx(down.theta, rel=1e-15)


def test_discrete_update_equals_analytic_euler_increment() -> None:
    p = ControllerParams(gamma=7.0, gamma_b=2.0, gamma_a0=0.5, gamma_a1=3.0, q1=2.0, q3=5.0)
    c = AdaptiveCompensator(p, dt=2e-3)
    ref = RefSample(0.013, 0.02, 0.1)
    x, v = 0.01, 4e-4
    theta0 = np.array(c.theta)
    u = c.step(x, v, ref)
    e = np.array([2e-3 * (ref.xd - x), ref.xd - x, ref.vd - v])  # first integral sample
    pb = design(p.kp, p.kd, p.ki, p.q_diag).p[2]
    w = np.array(regressor(v, p.v0, p.vc))
    gamma = np.array([14.0, 3.5, 21.0])
    expected = theta0 + 2e-3 * gamma * w * float(pb @ e)
    assert np.array(c.theta) == pytest.approx(expected, rel=1e-13, abs=1e-16)
    # the command used theta_k, not theta_{k+1}
    u_lin = ref.ad + p.kd * e[2] + p.kp * e[1] + p.ki * e[0]
    assert u == pytest.approx(u_lin + float(theta0 @ w), rel=1e-14)
    tele = c.telemetry()
    assert tele["s"] == pytest.approx(float(pb @ e), rel=1e-13)
    assert tele["integral"] == pytest.approx(e[0], rel=1e-15)


def test_initial_estimates_scale_and_reset() -> None:
    c = AdaptiveCompensator(ControllerParams(theta0_scale=1.5))
    assert c.theta == pytest.approx((0.6, 1.5, 0.75))
    c.step(0.0, 1e-3, RefSample(0.01, 0.02, 0.0))
    assert c.theta != pytest.approx((0.6, 1.5, 0.75))
    c.reset()
    assert c.theta == pytest.approx((0.6, 1.5, 0.75))
    assert c.pid.integral == 0.0


def test_projection_keeps_estimates_in_bounds_in_closed_loop() -> None:
    # Unprojected, this gain drives b_hat to about -45 during the 1 m step transient.
    kw = {"gamma": 1000.0, "theta_min": 0.0, "theta_max": 3.0}
    free = run_closed_loop(AdaptiveCompensator(ControllerParams(**kw)), Plant(),
                           Reference(Step(1.0)), 4.0)
    assert np.min(free["b_hat"]) < -1.0
    tr = run_closed_loop(AdaptiveCompensator(ControllerParams(projection=True, **kw)),
                         Plant(), Reference(Step(1.0)), 4.0)
    for name in ("b_hat", "alpha0_hat", "alpha1_hat"):
        assert np.all(tr[name] >= 0.0) and np.all(tr[name] <= 3.0)
    assert np.min(tr["b_hat"]) == 0.0  # the bound is active


@given(st.tuples(*[st.floats(-1e6, 1e6)] * 3), st.floats(-10, 0), st.floats(0.1, 10))
def test_project_is_a_clip(theta: tuple[float, float, float], lo: float, width: float) -> None:
    hi = lo + width
    out = project(theta, lo, hi)
    for o, t in zip(out, theta, strict=True):
        assert lo <= o <= hi
        assert o == t or o in (lo, hi)


def test_sigma_modification_leaks_towards_initial_estimate() -> None:
    theta, theta0 = (1.0, 2.0, 3.0), (0.4, 1.0, 0.5)
    rate = adaptation_rate(theta, (0.0, 0.0, 0.0), 0.0, (2.0, 2.0, 2.0), theta0, sigma_mod=0.1)
    assert rate == pytest.approx((-0.12, -0.2, -0.5))
    assert adaptation_rate(theta, (1.0, 1.0, 1.0), 0.5, (2.0,) * 3, theta0) == (1.0, 1.0, 1.0)


def test_dead_zone_stops_adaptation_for_small_s() -> None:
    w = (1.0, 1.0, 1.0)
    assert adaptation_rate((0.4, 1, 0.5), w, 0.009, (1,) * 3, (0.4, 1, 0.5),
                           dead_zone=0.01) == (0.0, 0.0, 0.0)
    assert adaptation_rate((0.4, 1, 0.5), w, 0.011, (1,) * 3, (0.4, 1, 0.5),
                           dead_zone=0.01) == pytest.approx((0.011,) * 3)


def test_telemetry_names() -> None:
    c = AdaptiveCompensator()
    c.step(0.0, 0.0, RefSample(0.0, 0.0, 0.0))
    assert set(c.telemetry()) == {"b_hat", "alpha0_hat", "alpha1_hat", "f_hat", "s",
                                  "integral"}


@pytest.mark.parametrize("kw, match", [
    ({"gamma": -1.0}, "gamma"), ({"q2": 0.0}, "q2"), ({"theta_min": 20.0}, "theta_min"),
    ({"projection": 1}, "projection"), ({"sigma_mod": math.nan}, "sigma_mod"),
    ({"observer_scale": 0.0}, "observer_scale"), ({"dead_zone": -1e-3}, "dead_zone"),
])
def test_params_validation(kw: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ControllerParams(**kw)  # type: ignore[arg-type]


def test_pe_keeps_step_estimates_bounded_and_removes_hunting() -> None:
    """Chapter 5.1.3 in miniature: step + 2 cm 5 Hz p.e., default gains, 40 s."""
    ref = Reference(Step(1.0), PersistentExcitation((Tone(0.02, 5.0),)))
    tr = run_closed_loop(AdaptiveCompensator(), Plant(), ref, 40.0)
    h = slice(30_000, None)  # the 1 rad/s PID settles the 1 m step in ~20 s
    assert np.max(np.abs(tr["xd"][h] - tr["x"][h])) < 0.005
    assert np.mean(np.abs(tr["v"][h]) < 1e-4) < 0.01
    for name in ("b_hat", "alpha0_hat", "alpha1_hat"):
        assert np.max(np.abs(tr[name])) < 5.0
