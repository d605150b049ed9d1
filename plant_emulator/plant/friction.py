"""The thesis' dynamic friction model (eq. 2.4-2.9, 2.16), scalar functions of velocity.

    dz/dt = v - sigma0 h(v) z / g(v)
    F     = sigma0 z + sigma1 dz/dt + b v
"""

from __future__ import annotations

import math

from plant_emulator.plant.params import PlantParams


def sat(v: float, vc: float) -> float:
    """Saturation (eq. 2.5): sign(v) for |v| > vc, v / vc otherwise."""
    if v > vc:
        return 1.0
    if v < -vc:
        return -1.0
    return v / vc


def stribeck_shape(v: float, v0: float, kind: str = "gauss") -> float:
    """Stribeck decay: exp(-(v/v0)^2) (eq. 2.4) or 1 / (1 + (v/v0)^2) (eq. 2.16)."""
    r = v / v0
    if kind == "gauss":
        return math.exp(-r * r)
    return 1.0 / (1.0 + r * r)


def alpha1_at(p: PlantParams, t: float) -> float:
    """alpha1(t) = alpha1 + alpha1_amp cos(alpha1_rad_s t) (chapter 5.3 variant)."""
    if p.alpha1_amp == 0.0:
        return p.alpha1
    return p.alpha1 + p.alpha1_amp * math.cos(p.alpha1_rad_s * t)


def g(p: PlantParams, v: float, t: float = 0.0) -> float:
    """g(v) = alpha0 + alpha1 s(v/v0), the steady-state friction level (eq. 2.4)."""
    return p.alpha0 + alpha1_at(p, t) * stribeck_shape(v, p.v0, p.stribeck)


def h(p: PlantParams, v: float) -> float:
    """h(v) = max(|v|, vc) (thesis modification, eq. 2.4) or |v| (original LuGre)."""
    a = abs(v)
    if p.h_kind == "lugre":
        return a
    return a if a > p.vc else p.vc


def bristle_rate(p: PlantParams, v: float, t: float = 0.0) -> float:
    """phi(v) = sigma0 h(v) / g(v), so that dz/dt = v - phi(v) z."""
    return p.sigma0 * h(p, v) / g(p, v, t)


def z_dot(p: PlantParams, v: float, z: float, t: float = 0.0) -> float:
    """Bristle deflection rate (eq. 2.4)."""
    return v - bristle_rate(p, v, t) * z


def friction_force(p: PlantParams, v: float, z: float, t: float = 0.0) -> float:
    """F = sigma0 z + sigma1 dz/dt + b v (eq. 2.4)."""
    return p.sigma0 * z + p.sigma1 * z_dot(p, v, z, t) + p.b * v


def z_steady(p: PlantParams, v: float, t: float = 0.0) -> float:
    """Steady-state deflection z_ss(v) = v g(v) / (sigma0 h(v)) (eq. 2.6-2.7)."""
    return v / bristle_rate(p, v, t)


def f_steady(p: PlantParams, v: float, t: float = 0.0) -> float:
    """Steady-state friction F_ss(v) = b v + sigma0 z_ss(v) (eq. 2.8-2.9).

    With h = max(|v|, vc) this is b v + sat(v) g(v); with the original LuGre h = |v| it is
    b v + sign(v) g(v).
    """
    if v == 0.0:
        return 0.0
    return p.b * v + p.sigma0 * z_steady(p, v, t)
