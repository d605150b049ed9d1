"""Reference integration of the plant with scipy's stiff solvers, for validating the stepper.

Each control period is integrated separately with the force held constant (ZOH), exactly
the timing model of `Plant.advance`, so the two can be compared step by step.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from plant_emulator.plant.friction import bristle_rate
from plant_emulator.plant.params import PlantParams
from plant_emulator.plant.stepper import PlantState


def rhs(t: float, y: np.ndarray, u: float, p: PlantParams) -> list[float]:
    """Right-hand side of the plant (eq. 2.4) with optional first-order actuator."""
    _, v, z, ua = y
    force = ua if p.actuator_hz > 0.0 else u
    zd = v - bristle_rate(p, v, t) * z
    friction = p.sigma0 * z + p.sigma1 * zd + p.b * v
    uad = 2.0 * math.pi * p.actuator_hz * (u - ua) if p.actuator_hz > 0.0 else 0.0
    return [v, (force - friction) / p.m, zd, uad]


class RadauPlant:
    """Drop-in for `Plant.advance` that integrates with solve_ivp (Radau or BDF)."""

    def __init__(self, params: PlantParams | None = None, rtol: float = 1e-9,
                 atol: tuple[float, float, float, float] = (1e-12, 1e-12, 1e-14, 1e-10),
                 method: str = "Radau") -> None:
        self.params = params or PlantParams()
        self.rtol = rtol
        self.atol = np.asarray(atol)
        self.method = method
        self._first_step: float | None = None

    def advance(self, state: PlantState, force: float, dt: float) -> PlantState:
        y0 = [state.x, state.v, state.z, state.ua]
        sol = solve_ivp(rhs, (state.t, state.t + dt), y0, method=self.method,
                        args=(force, self.params), rtol=self.rtol, atol=self.atol,
                        first_step=self._first_step)
        if not sol.success:
            raise RuntimeError(f"{self.method} failed at t={state.t}: {sol.message}")
        x, v, z, ua = sol.y[:, -1]
        if self.params.actuator_hz == 0.0:
            ua = force
        last_step = float(sol.t[-1] - sol.t[-2]) if len(sol.t) > 1 else dt
        self._first_step = min(dt, last_step)
        return PlantState(float(x), float(v), float(z), float(ua), state.t + dt)
