"""Regression vector of the static friction estimator (thesis eq. 2.18, 3.4).

    w(v) = [ v, sat(v), sat(v) exp(-(v/v0)^2) ],   F_hat = theta_hat . w(v)

`sat` is the controller's own copy of eq. 2.5 (the plant emulator has the model's; the
controller knows the equation, not the plant), checked equal to it by the tests.
"""

from __future__ import annotations

import math


def sat(v: float, vc: float) -> float:
    """Saturation (eq. 2.5): sign(v) for |v| > vc, v / vc otherwise."""
    if v > vc:
        return 1.0
    if v < -vc:
        return -1.0
    return v / vc


def regressor(v: float, v0: float, vc: float) -> tuple[float, float, float]:
    """w(v) for theta = [b, alpha0, alpha1]."""
    s = sat(v, vc)
    r = v / v0
    return (v, s, s * math.exp(-r * r))


def static_friction_estimate(theta: tuple[float, float, float] | list[float], v: float,
                             v0: float, vc: float) -> float:
    """F_hat = theta . w(v) (eq. 2.18 with sat in place of sign)."""
    w0, w1, w2 = regressor(v, v0, vc)
    return theta[0] * w0 + theta[1] * w1 + theta[2] * w2
