"""Internal-state (z) observer compensator (thesis chapter 2.3.2, eq. 2.20).

    z_hat' = v - phi_hat(v) z_hat + k (xd - x),   phi_hat(v) = sigma0 h(v) / g_hat(v)
    F_hat  = sigma0 z_hat + sigma1 z_hat' + b v,   u = uL + F_hat
    g_hat(v) = alpha0 + alpha1 exp(-(v/v0)^2),     h(v) = max(|v|, vc)

All five friction parameters are the controller's beliefs times `observer_scale`
(thesis: +50 %, i.e. 1.5). Scaling sigma0 and g by the same factor leaves phi_hat, hence the
z_hat dynamics, unchanged; the detuning shows in F_hat.

Discretisation. The observer is stiff: phi_hat reaches sigma0 |v| / g ~ 1e4..1e5 1/s, so
forward Euler at dt = 1 ms (phi dt up to 100) is unstable. With v and xd - x frozen over the
period (they are samples, held like the command), the ODE is linear in z_hat with constant
coefficients, z_hat' = c - phi z_hat, c = v_k + k (xd_k - x_k), whose exact solution is

    z_hat(t_k + dt) = z_ss + (z_hat_k - z_ss) exp(-phi dt),   z_ss = c / phi,

written as z_{k+1} = z_k - (z_ss - z_k) expm1(-phi dt) (no cancellation as phi dt -> 0, where
it tends to Euler's z_k + dt c). It is unconditionally stable and exact for frozen inputs
(phi >= sigma0 vc / g_max > 0 with the thesis' h). Order at tick k: F_hat_k from z_k and the
right-hand side z_hat'_k = c_k - phi_k z_k at the sample; then z_{k+1}.
"""

from __future__ import annotations

import math

from controller.law.base import RefSample
from controller.law.params import ControllerParams
from controller.law.pid import PID, clamp_symmetric


def observer_rate(v: float, sigma0: float, alpha0: float, alpha1: float, v0: float,
                  vc: float) -> float:
    """phi_hat(v) = sigma0 h(v) / g_hat(v) with h = max(|v|, vc) (eq. 2.4)."""
    r = v / v0
    g = alpha0 + alpha1 * math.exp(-r * r)
    return sigma0 * max(abs(v), vc) / g


def exact_step(z: float, c: float, phi: float, dt: float) -> float:
    """Exact solution after dt of z' = c - phi z with c, phi constant (phi > 0)."""
    z_ss = c / phi
    return z - (z_ss - z) * math.expm1(-phi * dt)


class ObserverCompensator:
    """PID plus the friction force built from an internal-state observer (eq. 2.20)."""

    name = "observer"

    def __init__(self, params: ControllerParams | None = None, dt: float = 1e-3) -> None:
        self.params = p = params or ControllerParams()
        self.dt = dt
        self.pid = PID(p, dt)
        k = p.observer_scale
        self.b = k * p.b_hat
        self.alpha0 = k * p.alpha0_hat
        self.alpha1 = k * p.alpha1_hat
        self.sigma0 = k * p.sigma0_hat
        self.sigma1 = k * p.sigma1_hat
        self.z_hat = 0.0
        self.last_z_dot = 0.0
        self.last_f_hat = 0.0

    def reset(self) -> None:
        self.pid.reset()
        self.z_hat = 0.0
        self.last_z_dot = 0.0
        self.last_f_hat = 0.0

    def step(self, x: float, v: float, ref: RefSample) -> float:
        p = self.params
        u_lin = self.pid.linear(x, v, ref)
        phi = observer_rate(v, self.sigma0, self.alpha0, self.alpha1, p.v0, p.vc)
        c = v + p.observer_k * (ref.xd - x)
        z = self.z_hat
        z_dot = c - phi * z
        f_hat = self.sigma0 * z + self.sigma1 * z_dot + self.b * v
        self.z_hat = exact_step(z, c, phi, self.dt)
        self.last_z_dot = z_dot
        self.last_f_hat = f_hat
        return clamp_symmetric(u_lin + f_hat, p.force_limit)

    def telemetry(self) -> dict[str, float]:
        """z_hat after this tick's update, z_hat' and F_hat of this tick, PID integral."""
        return {"z_hat": self.z_hat, "z_hat_dot": self.last_z_dot, "f_hat": self.last_f_hat,
                "integral": self.pid.integral}
