"""The compiled ROS3P stepper against scipy's Radau (rtol 1e-9) in the closed loop.

Issue 2: within 1e-4 m in position over 50 s on each baseline task. Measured here
(2026-12-14, max |dx| over the run): ramp 1.3e-7 m, sine 3.0e-10 m, step 4.6e-7 m over
50 s; over 10 s: original LuGre h 4.1e-10, Lorentz Stribeck 5.2e-9, 10 Hz actuator
5.8e-9, time-varying alpha1 1.5e-7, v0 +10 % 6.5e-10 m. The bound asserted is the
issue's; run with -s to print the measured errors.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from scipy.optimize import brentq

from controller.bench.closed_loop import run_closed_loop
from controller.law.pid import PID
from controller.law.reference import Reference, task
from plant_emulator.friction import f_steady, z_steady
from plant_emulator.params import PlantParams, variant
from plant_emulator.radau import RadauPlant
from plant_emulator.stepper import Plant, PlantState

BOUND_M = 1e-4  # issue 2: position within 1e-4 m of Radau over 50 s


def _pair(task_name: str, duration: float, plant_name: str = "nominal"
          ) -> tuple[float, float]:
    """Max |x - x_radau| and max |v - v_radau| of the PID loop on one task."""
    params = variant(plant_name)
    ours = run_closed_loop(PID(), Plant(params), Reference(task(task_name)), duration)
    ref = run_closed_loop(PID(), RadauPlant(params), Reference(task(task_name)), duration)
    return (float(np.max(np.abs(ours["x"] - ref["x"]))),
            float(np.max(np.abs(ours["v"] - ref["v"]))))


CASES = [("ramp", 50.0, "nominal"), ("sine", 50.0, "nominal"), ("step", 50.0, "nominal"),
         ("ramp", 10.0, "lugre_h"), ("ramp", 10.0, "lorentz_stribeck"),
         ("step", 10.0, "actuator_10hz"), ("ramp", 10.0, "alpha1_varying"),
         ("step", 10.0, "v0_plus10")]


@pytest.fixture(scope="module")
def errors() -> dict[tuple[str, float, str], tuple[float, float]]:
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = pool.map(_pair, *zip(*CASES, strict=True))
        return dict(zip(CASES, results, strict=True))


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[2]}-{c[1]:g}s" for c in CASES])
def test_position_matches_radau(case: tuple[str, float, str],
                                errors: dict[tuple[str, float, str], tuple[float, float]]
                                ) -> None:
    dx, dv = errors[case]
    print(f"{case}: max |dx| = {dx:.3e} m, max |dv| = {dv:.3e} m/s")
    assert dx < BOUND_M


def test_sub_static_force_settles_on_the_creep_branch() -> None:
    """Under a constant force below F_static the thesis' model (h = vc inside |v| <= vc)
    does not stop dead: it settles where F_ss(v) = u on the linear branch |v| < vc
    (eq. 2.9 with sat(v) = v / vc), i.e. a creep at v ~ vc u / g(0). The stepper must
    land on that equilibrium, not drift off it."""
    p = PlantParams()
    plant = Plant(p)
    s = PlantState()
    u = 1.0
    for _ in range(20000):  # 20 s >> 1 / phi(0) = g / (sigma0 vc) = 0.15 s
        s = plant.advance(s, u, 1e-3)
    v_creep = brentq(lambda v: f_steady(p, v) - u, 1e-12, p.vc)
    assert abs(s.v) < p.vc
    assert s.v == pytest.approx(v_creep, rel=1e-6)
    assert s.z == pytest.approx(z_steady(p, v_creep), rel=1e-6)
