"""Fixed static-friction compensator (thesis eq. 2.18-2.19, chapter 2.3.2, controller (b)).

    u = uL + theta . w(v),   theta = (1 + detune) [b, alpha0, alpha1]
"""

from __future__ import annotations

from controller.law.base import RefSample
from controller.law.params import ControllerParams
from controller.law.pid import PID, clamp_symmetric
from controller.law.regressor import static_friction_estimate


class StaticCompensator:
    """PID plus a fixed (possibly detuned) static friction estimate."""

    name = "static"

    def __init__(self, params: ControllerParams | None = None, dt: float = 1e-3) -> None:
        self.params = params or ControllerParams()
        self.dt = dt
        self.pid = PID(self.params, dt)
        self.theta = self.params.theta_nominal
        self.last_f_hat = 0.0

    def reset(self) -> None:
        self.pid.reset()
        self.last_f_hat = 0.0

    def step(self, x: float, v: float, ref: RefSample) -> float:
        p = self.params
        f_hat = static_friction_estimate(self.theta, v, p.v0, p.vc)
        self.last_f_hat = f_hat
        return clamp_symmetric(self.pid.linear(x, v, ref) + f_hat, p.force_limit)

    def telemetry(self) -> dict[str, float]:
        return {**self.pid.telemetry(), "f_hat": self.last_f_hat}
