"""PID with acceleration feed-forward (thesis eq. 2.17).

    uL = m xd'' + kd (xd' - v) + kp (xd - x) + ki integral(xd - x)    (m = params.mass, 1 in
                                                                       the thesis)

Discretised at the fixed period dt; the integral is a backward-rectangle sum that includes
the current sample (I_k = I_{k-1} + dt e_k), so a step in e acts on the integral at once.
"""

from __future__ import annotations

from controller.law.base import RefSample
from controller.law.params import ControllerParams


def clamp_symmetric(u: float, limit: float) -> float:
    """u limited to [-limit, limit] (the force limit of every compensator)."""
    return limit if u > limit else -limit if u < -limit else u


class PID:
    """Linear part of every compensator; alone it is the thesis' baseline controller (a)."""

    name = "pid"

    def __init__(self, params: ControllerParams | None = None, dt: float = 1e-3) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.params = params or ControllerParams()
        self.dt = dt
        self.integral = 0.0
        self.last_u_linear = 0.0

    def reset(self) -> None:
        self.integral = 0.0
        self.last_u_linear = 0.0

    def linear(self, x: float, v: float, ref: RefSample) -> float:
        """uL of eq. 2.17; advances the error integral by one period."""
        p = self.params
        ex = ref.xd - x
        self.integral += self.dt * ex
        u = p.mass * ref.ad + p.kd * (ref.vd - v) + p.kp * ex + p.ki * self.integral
        self.last_u_linear = u
        return u

    def step(self, x: float, v: float, ref: RefSample) -> float:
        return clamp_symmetric(self.linear(x, v, ref), self.params.force_limit)

    def telemetry(self) -> dict[str, float]:
        return {"integral": self.integral, "u_linear": self.last_u_linear}
