"""Fixed-step plant stepper: force held constant over the control period (zero-order hold).

The stiff dynamics (bristle rate sigma0 |v| / g(v) up to 1e5 1/s; a ~50 Hz presliding
oscillator at rest) are integrated inside each period by ROS3P, an L-stable order-3
Rosenbrock method with the exact Jacobian and embedded error control, compiled
(`_lugre.c`: the one text `ros3p.h` at one lane; `batch_stepper` runs it at eight).
Accuracy against scipy Radau at rtol 1e-9 is measured in
tests/plant_emulator/plant/test_stepper_accuracy.py; speed in benchmarks/bench_plant.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_emulator.plant import _lugre
from plant_emulator.plant.friction import friction_force
from plant_emulator.plant.layout import pack
from plant_emulator.plant.params import PlantParams


@dataclass(frozen=True, slots=True)
class PlantState:
    """Plant state: position x [m], velocity v [m/s], bristle deflection z [m], actuator
    output ua [N] (equals the command without actuator lag), time t [s], and h, the
    integrator's step-size proposal carried from the previous period (0: none yet)."""

    x: float = 0.0
    v: float = 0.0
    z: float = 0.0
    ua: float = 0.0
    t: float = 0.0
    h: float = 0.0


@dataclass(frozen=True, slots=True)
class StepperTolerances:
    """Error control per internal step: rtol, plus absolute tolerances per state."""

    rtol: float = 1e-8
    atol_x: float = 1e-10  # m
    atol_v: float = 1e-10  # m/s
    atol_z: float = 1e-13  # m (x sigma0 = 1e-8 N of bristle force)
    atol_ua: float = 1e-8  # N


def packed_params(p: PlantParams, tolerances: StepperTolerances | None = None
                  ) -> tuple[float, ...]:
    """The stepper's packed parameter set (the order of `layout.PARAMS`)."""
    tol = tolerances or StepperTolerances()
    return pack(
        m=p.m, alpha0=p.alpha0, alpha1=p.alpha1, v0=p.v0, b=p.b, sigma0=p.sigma0,
        sigma1=p.sigma1, vc=p.vc, lugre=p.h_kind == "lugre", lorentz=p.stribeck == "lorentz",
        a1amp=p.alpha1_amp, a1w=p.alpha1_rad_s, wa=2.0 * math.pi * p.actuator_hz,
        rtol=tol.rtol, atol_x=tol.atol_x, atol_v=tol.atol_v, atol_z=tol.atol_z,
        atol_ua=tol.atol_ua)


class Plant:
    """Unit mass with the thesis' dynamic friction, advanced in fixed ZOH steps."""

    def __init__(self, params: PlantParams | None = None,
                 tolerances: StepperTolerances | None = None) -> None:
        self.params = params or PlantParams()
        self._packed = packed_params(self.params, tolerances)
        self.steps = 0  # accepted internal steps, for benchmarks and diagnostics
        self.rejected = 0

    def friction(self, state: PlantState) -> float:
        """Friction force F = sigma0 z + sigma1 dz/dt + b v at `state` (eq. 2.4)."""
        return friction_force(self.params, state.v, state.z, state.t)

    def advance(self, state: PlantState, force: float, dt: float) -> PlantState:
        """State after `dt` seconds with the commanded `force` held constant (ZOH)."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if not math.isfinite(force):
            raise ValueError(f"force must be finite, got {force!r}")
        x, v, z, ua, t, h, ns, nr = _lugre.advance(
            self._packed, state.x, state.v, state.z, state.ua, state.t, force, dt, state.h)
        self.steps += ns
        self.rejected += nr
        return PlantState(x, v, z, ua, t, h)  # without actuator lag ua is the force
