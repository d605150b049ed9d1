"""Adaptive nonlinear friction compensator (thesis chapter 3, eq. 3.1-3.10).

    u          = uL + theta_hat . w(v)                         (eq. 3.2, 3.5)
    theta_hat' = Gamma w(v) s,   s = b_e^T P e                 (eq. 3.10, Gamma = I there)
(for a mass m, `ControllerParams.mass`: s = (b_e / m)^T P e with A of the gains over m,
controller/law/lyapunov.py)
    e          = [ integral(xd - x), xd - x, xd' - v ]         (eq. 3.1)

Discretisation (what firmware does): forward Euler at the period dt. At tick k the PID
advances its integral I_k = I_{k-1} + dt (xd_k - x_k) (so e1 is the PID's own state), the
command is computed with theta_k, and only then theta_{k+1} = theta_k + dt Gamma w(v_k) s_k.
The estimate therefore acts one period after the error that produced it, like in firmware.

Optional robust modifications (chapter 3.3.1 names them; all off by default):
    dead zone:   no adaptation while |s| <= dead_zone;
    sigma-mod.:  theta' = Gamma (w s - sigma_mod (theta - theta0)), leakage to the prior;
    projection:  theta_{k+1} clipped to [theta_min, theta_max] per component (for a
                 diagonal Gamma this is the Gamma^-1-weighted projection onto the box).

Default gains (ControllerParams): Gamma = 10 I, Q = I, so b_e^T P = [0.125, 0.679, 0.196]. The
thesis gives no numbers (chapter 5.1 only says Gamma and Q were tuned). In sliding, w ~ [v, +-1,
0] and the law adds about Gamma b_e^T P to the PID: +2 to kp, +6.8 to ki and 1.25 on a double
integral, comparable to kp = 3, ki = 4, so the loop keeps the thesis' ~1 rad/s bandwidth.
Larger Gamma q pushes b_hat and alpha0_hat negative in the step transient; alpha0_hat < 0 is
a chatter source inside the sat band (|v| < vc, where w2 = v / vc), and with Gamma Q of order
1e3..1e4 (e.g. Gamma = 30, q3 = 100 or Gamma = 1000, q3 = 10) the sampled loop diverges.
"""

from __future__ import annotations

from controller.law.base import RefSample
from controller.law.lyapunov import pb_row
from controller.law.params import ControllerParams
from controller.law.pid import PID, clamp_symmetric
from controller.law.regressor import regressor

Vec3 = tuple[float, float, float]


def lyapunov_error(pb: Vec3, integral: float, ex: float, ev: float) -> float:
    """s = b_e^T P e with e = [integral, ex, ev] (eq. 3.10)."""
    return pb[0] * integral + pb[1] * ex + pb[2] * ev


def adaptation_rate(theta: Vec3, w: Vec3, s: float, gamma: Vec3, theta0: Vec3,
                    sigma_mod: float = 0.0, dead_zone: float = 0.0) -> Vec3:
    """theta_hat' of eq. 3.10 with diagonal Gamma, optional sigma-modification and dead zone."""
    if abs(s) <= dead_zone:
        s = 0.0
    return (gamma[0] * (w[0] * s - sigma_mod * (theta[0] - theta0[0])),
            gamma[1] * (w[1] * s - sigma_mod * (theta[1] - theta0[1])),
            gamma[2] * (w[2] * s - sigma_mod * (theta[2] - theta0[2])))


def project(theta: Vec3, lo: float, hi: float) -> Vec3:
    """Componentwise clip of theta to [lo, hi]."""
    return (min(max(theta[0], lo), hi), min(max(theta[1], lo), hi), min(max(theta[2], lo), hi))


def euler_update(theta: Vec3, rate: Vec3, dt: float) -> Vec3:
    """theta_{k+1} = theta_k + dt theta'_k (forward Euler)."""
    return (theta[0] + dt * rate[0], theta[1] + dt * rate[1], theta[2] + dt * rate[2])


class AdaptiveCompensator:
    """PID plus the static friction estimate with adaptive parameters (eq. 3.10)."""

    name = "adaptive"

    def __init__(self, params: ControllerParams | None = None, dt: float = 1e-3) -> None:
        self.params = p = params or ControllerParams()
        self.dt = dt
        self.pid = PID(p, dt)
        self.pb = pb_row(p.kp, p.kd, p.ki, p.q_diag, p.mass)
        self.gamma = p.gamma_diag
        self.theta0 = p.theta0
        self.theta: Vec3 = self.theta0
        self.last_f_hat = 0.0
        self.last_s = 0.0

    def reset(self) -> None:
        self.pid.reset()
        self.theta = self.theta0
        self.last_f_hat = 0.0
        self.last_s = 0.0

    def step(self, x: float, v: float, ref: RefSample) -> float:
        p = self.params
        u_lin = self.pid.linear(x, v, ref)  # advances the integral: e1 = I_k
        w = regressor(v, p.v0, p.vc)
        th = self.theta
        f_hat = th[0] * w[0] + th[1] * w[1] + th[2] * w[2]
        s = lyapunov_error(self.pb, self.pid.integral, ref.xd - x, ref.vd - v)
        rate = adaptation_rate(th, w, s, self.gamma, self.theta0, p.sigma_mod, p.dead_zone)
        nxt = euler_update(th, rate, self.dt)
        self.theta = project(nxt, p.theta_min, p.theta_max) if p.projection else nxt
        self.last_f_hat = f_hat
        self.last_s = s
        return clamp_symmetric(u_lin + f_hat, p.force_limit)

    def telemetry(self) -> dict[str, float]:
        """Estimates after this tick's update (theta_{k+1}), F_hat and s of this tick."""
        b, a0, a1 = self.theta
        return {"b_hat": b, "alpha0_hat": a0, "alpha1_hat": a1, "f_hat": self.last_f_hat,
                "s": self.last_s, "integral": self.pid.integral}
