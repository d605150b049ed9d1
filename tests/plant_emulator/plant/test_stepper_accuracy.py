"""The compiled ROS3P stepper against scipy's Radau (rtol 1e-9) in the closed loop.

The requirement: within 1e-4 m in position over 50 s on each baseline task. Measured here
(2026-12-17, max |dx| on the stored 10 ms grid): ramp 1.25e-7 m, sine 2.0e-10 m, step
4.6e-7 m over 50 s; over 10 s: original LuGre h 4.1e-10, Lorentz Stribeck 5.2e-9, 10 Hz
actuator 5.8e-9, time-varying alpha1 1.5e-7, v0 +10 % 6.1e-10 m (on every tick, 12-14:
the same to two digits). A live Radau prefix equals the stored one to 0.0 m here. The
bound asserted is the requirement's; run with -s to print the measured errors.

The Radau runs are stored (`radau_reference.py`: 12 CPU minutes to recompute, every 10th
tick kept); the stepper runs live against them over the whole run, and Radau runs live
over the first second of each case against the stored prefix.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from scipy.optimize import brentq

from plant_emulator.plant.friction import f_steady, z_steady
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import Plant, PlantState
from tests.plant_emulator.plant import radau_reference
from tests.plant_emulator.plant.radau_reference import CASES, PREFIX_S, Case, case_id, load, run

BOUND_M = 1e-4  # position within 1e-4 m of Radau over 50 s
#: a live Radau prefix against the stored one: far below the stepper's measured errors
#: (>= 3e-10 m) and the bound, far above the rounding of one machine's BLAS against another's
PREFIX_M = 1e-11


def _live_prefix(case: Case) -> tuple[float, float]:
    """Max |x - x_stored|, |v - v_stored| of a live Radau run over the first PREFIX_S."""
    x, v = run(case, radau=True, duration=PREFIX_S)
    xs, vs = load(case)
    return float(np.max(np.abs(x - xs[:len(x)]))), float(np.max(np.abs(v - vs[:len(v)])))


@pytest.fixture(scope="module")
def prefixes() -> dict[Case, tuple[float, float]]:
    with ProcessPoolExecutor(max_workers=2) as pool:
        return dict(zip(CASES, pool.map(_live_prefix, CASES), strict=True))


IDS = [case_id(c) for c in CASES]


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_the_stored_reference_is_scipy_s(case: Case, prefixes) -> None:  # type: ignore[no-untyped-def]
    dx, dv = prefixes[case]
    print(f"{case}: live Radau over {PREFIX_S:g} s vs stored: |dx| {dx:.1e} m, |dv| {dv:.1e}")
    assert dx <= PREFIX_M and dv <= PREFIX_M * 1e2


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_position_matches_radau(case: Case) -> None:
    x, v = run(case, radau=False)
    xs, vs = load(case)
    assert len(x) == len(xs)
    dx, dv = float(np.max(np.abs(x - xs))), float(np.max(np.abs(v - vs)))
    print(f"{case}: max |dx| = {dx:.3e} m, max |dv| = {dv:.3e} m/s")
    assert dx < BOUND_M


def test_a_stored_reference_of_other_parameters_is_refused(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Each case has its own key, and a file whose key is not the case's is stale."""
    assert len({radau_reference.key(c) for c in CASES}) == len(CASES)
    case = CASES[0]
    with np.load(radau_reference.path(case)) as data:
        x, v = data["x"], data["v"]
    monkeypatch.setattr(radau_reference, "DIR", tmp_path)
    np.savez_compressed(radau_reference.path(case), x=x, v=v, key=np.array("0" * 16))
    with pytest.raises(ValueError, match="stale"):
        load(case)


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
