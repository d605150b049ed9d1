"""Internal-state observer compensator (eq. 2.20) and its exact exponential update."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from controller.law.base import RefSample
from controller.law.observer import ObserverCompensator, exact_step, observer_rate
from controller.law.params import ControllerParams
from plant_emulator.plant.friction import bristle_rate, friction_force
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState


def test_exact_step_matches_ode_solution() -> None:
    z0, c, phi, dt = 2e-6, 0.03, 1500.0, 1e-3
    sol = solve_ivp(lambda t, z: c - phi * z, (0, dt), [z0], method="Radau", rtol=1e-12,
                    atol=1e-18)
    assert exact_step(z0, c, phi, dt) == pytest.approx(sol.y[0, -1], rel=1e-9)


@given(st.floats(-1e-4, 1e-4), st.floats(-1.0, 1.0), st.floats(1e-3, 1e6))
def test_exact_step_is_monotone_between_start_and_steady_state(z: float, c: float,
                                                               phi: float) -> None:
    z1 = exact_step(z, c, phi, 1e-3)
    z_ss = c / phi
    lo, hi = min(z, z_ss), max(z, z_ss)
    assert lo - 1e-18 <= z1 <= hi + 1e-18


def test_exact_step_tends_to_euler_for_small_rate() -> None:
    assert exact_step(1e-6, 0.02, 1e-9, 1e-3) == pytest.approx(1e-6 + 1e-3 * 0.02, rel=1e-9)


def test_rate_matches_plant_and_is_invariant_to_common_scaling() -> None:
    p = PlantParams()
    for v in (0.0, 5e-5, -3e-4, 1e-3, 0.02):
        phi = observer_rate(v, p.sigma0, p.alpha0, p.alpha1, p.v0, p.vc)
        assert phi == pytest.approx(bristle_rate(p, v), rel=1e-14)
        assert observer_rate(v, 1.5 * p.sigma0, 1.5 * p.alpha0, 1.5 * p.alpha1, p.v0,
                             p.vc) == pytest.approx(phi, rel=1e-14)


def test_force_estimate_formula_and_ordering() -> None:
    p = ControllerParams(observer_scale=1.5)
    c = ObserverCompensator(p)
    c.z_hat = 4e-6
    x, v, ref = 0.0, 2e-3, RefSample(1e-3, 0.0, 0.0)
    phi = observer_rate(v, 1.5e5, 1.5, 0.75, p.v0, p.vc)
    zd = v + 10.0 * 1e-3 - phi * 4e-6
    f = 1.5e5 * 4e-6 + 1.5 * math.sqrt(1e5) * zd + 0.6 * v
    c.step(x, v, ref)
    assert c.last_f_hat == pytest.approx(f, rel=1e-12)
    assert c.z_hat == pytest.approx(exact_step(4e-6, v + 10.0 * 1e-3, phi, 1e-3), rel=1e-14)
    c.reset()
    assert c.z_hat == 0.0


@pytest.mark.parametrize("scale", [1.0, 1.5])
def test_observer_converges_to_true_z_open_loop(scale: float) -> None:
    """Open loop (force a sinusoid, xd = x so the k term is zero), plant z0 != z_hat0.

    The scale leaves the z_hat dynamics unchanged, so both scales converge. With v frozen
    over each 1 ms period the estimate lags briefly at break-away (v changes ~30 % within
    one period there): ~13 % of the z range for a few ms, ~1 % rms.
    """
    plant = Plant()
    obs = ObserverCompensator(ControllerParams(observer_scale=scale))
    s = PlantState(z=1.2e-5)
    dt = obs.dt
    z_err, z_abs = [], []
    for k in range(4000):
        t = k * dt
        s = PlantState(s.x, s.v, s.z, s.ua, t, s.h)
        obs.step(s.x, s.v, RefSample(s.x, s.v, 0.0))
        s = plant.advance(s, 2.0 * math.sin(2 * math.pi * 0.5 * t), dt)
        z_err.append(obs.z_hat - s.z)  # both at t_{k+1}
        z_abs.append(abs(s.z))
    err = np.abs(z_err)
    z_range = np.max(z_abs)
    assert err[0] > 0.5 * z_range  # starts wrong
    assert err[500] < 1e-6 * z_range  # converged while stuck (rate >= sigma0 vc / g)
    late = err[1000:]  # two break-aways and reversals
    assert np.sqrt(np.mean(late**2)) < 0.02 * z_range
    assert np.max(late) < 0.2 * z_range
    assert err[-1] < 1e-6 * z_range


def test_force_estimate_matches_plant_friction_when_converged() -> None:
    """Exact parameters, z_hat = z, k term zero: F_hat equals the plant's F."""
    p = PlantParams()
    obs = ObserverCompensator(ControllerParams(observer_scale=1.0))
    for v, z in ((3e-3, 1e-5), (-2e-5, -4e-6), (0.02, 1.0e-5)):
        obs.z_hat = z
        obs.step(0.0, v, RefSample(0.0, v, 0.0))
        assert obs.last_f_hat == pytest.approx(friction_force(p, v, z), rel=1e-12)


def test_observer_compensator_tracks_sine_with_detuned_parameters() -> None:
    """Chapter 2.3.2, fig. 2-11: +50 % parameters, errors well below the PID's ~5 cm."""
    from controller.bench.closed_loop import run_closed_loop
    from controller.law.reference import Reference, task

    tr = run_closed_loop(ObserverCompensator(), Plant(), Reference(task("sine")), 20.0)
    h = slice(len(tr["t"]) // 2, None)
    assert np.max(np.abs(tr["xd_nom"][h] - tr["x"][h])) < 0.01
