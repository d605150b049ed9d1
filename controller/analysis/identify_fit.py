"""Fit the thesis' friction model (eq. 2.4) to a record of the identification experiments
(`controller.law.experiments`), with scipy.optimize.least_squares.

Stages, each a least-squares fit with 95 % confidence intervals from the Jacobian and
the residual (cov = s^2 (J^T J)^-1, s^2 = RSS / (n - p), Student t):

1. breakaway: the force at which each ramp first moved the axis (static friction, sign);
2. the Stribeck curve: the steady force of each velocity hold, F_ss(v) = b v + alpha0 +
   alpha1 s(v / v0) with s = exp(-x^2) (Gauss, eq. 2.4) or 1 / (1 + x^2) (Lorentz,
   eq. 2.16), both fitted, the lower residual picked; each direction alone for asymmetry;
3. mass: m dv = (u - F_ss(v)) dt over short windows of the velocity-sine runs;
4. pre-sliding: the complex stiffness K = U / X of the small force sines at rest; with
   h(v) = vc (the thesis' modification, |v| <= vc) the bristle equation is linear, so
   K(w) = -m w^2 + j w b + (sigma0 + j w sigma1) j w / (j w + k), k = sigma0 vc / g(0):
   sigma0, sigma1 and k (hence vc) from the tones. Skipped, with the reason, when the
   encoder resolves the displacement with too few increments.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from controller.law.experiments import Plan

SHAPES = ("gauss", "lorentz")
#: The fewest encoder increments of pre-sliding amplitude the sigma0 fit accepts.
MIN_PRESLIDING_INCREMENTS = 5.0
#: A velocity hold counts as steady when its speed varies by less than this fraction.
STEADY_FRACTION = 0.2
MASS_WINDOW = 20  # ticks per window of the mass fit
#: A real-time record has no measurement for a tick the controller did not answer (nan in
#: the merged trace); a stage uses the measured ticks of a window, and only if they are at
#: least this share of it.
MIN_MEASURED = 0.9
#: alpha0 + alpha1 of the curve and the slow ramps' breakaway force agree this well.
BREAKAWAY_AGREEMENT = 0.15


@dataclass(frozen=True)
class Estimate:
    """A fitted value with its 95 % confidence interval and unit."""

    value: float
    low: float
    high: float
    unit: str

    @property
    def half_width(self) -> float:
        return 0.5 * (self.high - self.low)


@dataclass(frozen=True)
class StribeckPoint:
    direction: int
    speed: float  # measured mean |v| [m/s]
    force: float  # measured mean |u| [N]
    spread: float  # std(v) / |mean v|
    steady: bool


@dataclass(frozen=True)
class StribeckFit:
    shape: str
    alpha0: Estimate
    alpha1: Estimate
    v0: Estimate
    b: Estimate
    rms_residual: float  # N
    n_points: int

    def force(self, v: np.ndarray) -> np.ndarray:
        """|F_ss| at speeds |v| (sign applied by the caller)."""
        return steady_force(np.abs(v), self.alpha0.value, self.alpha1.value, self.v0.value,
                            self.b.value, self.shape)


@dataclass(frozen=True)
class PreslidingTone:
    hz: float
    amplitude_m: float
    increments: float
    stiffness_re: float
    stiffness_im: float


@dataclass(frozen=True)
class Identification:
    """Everything the record says about the axis; None where a stage could not run (its
    reason in `problems`)."""

    breakaway: dict[int, float]
    points: list[StribeckPoint]
    fits: dict[str, StribeckFit]
    shape: str | None
    by_direction: dict[int, StribeckFit]
    mass: Estimate | None
    mass_rms_residual: float
    presliding: list[PreslidingTone]
    sigma0: Estimate | None
    sigma1: Estimate | None
    vc: Estimate | None
    problems: list[str] = field(default_factory=list)

    @property
    def stribeck(self) -> StribeckFit | None:
        return self.fits.get(self.shape) if self.shape else None

    def asymmetry(self) -> dict[str, float]:
        """(+ - -) / mean of each Stribeck parameter and of the breakaway force [fraction]."""
        out: dict[str, float] = {}
        if len(self.breakaway) == 2:
            p, n = self.breakaway[1], self.breakaway[-1]
            out["breakaway"] = (p - n) / (0.5 * (p + n))
        if len(self.by_direction) == 2:
            for name in ("alpha0", "alpha1", "v0", "b"):
                p = getattr(self.by_direction[1], name).value
                n = getattr(self.by_direction[-1], name).value
                mean = 0.5 * (p + n)
                out[name] = (p - n) / mean if mean else float("nan")
        return out


def stribeck_shape(r: np.ndarray, shape: str) -> np.ndarray:
    return np.exp(-r * r) if shape == "gauss" else 1.0 / (1.0 + r * r)


def steady_force(v: np.ndarray, alpha0: float, alpha1: float, v0: float, b: float,
                 shape: str) -> np.ndarray:
    """F_ss for v > vc: b v + sign(v) (alpha0 + alpha1 s(v / v0)) (eq. 2.8, 2.16)."""
    return b * v + np.sign(v) * (alpha0 + alpha1 * stribeck_shape(v / v0, shape))


def _intervals(res: optimize.OptimizeResult, n: int) -> np.ndarray:
    """95 % half-widths of the parameters from the Jacobian and the residual."""
    p = res.x.size
    dof = n - p
    if dof <= 0:
        return np.full(p, np.inf)
    s2 = float(np.sum(res.fun ** 2)) / dof
    jtj = res.jac.T @ res.jac
    try:
        cov = np.linalg.pinv(jtj) * s2
    except np.linalg.LinAlgError:
        return np.full(p, np.inf)
    return stats.t.ppf(0.975, dof) * np.sqrt(np.maximum(np.diag(cov), 0.0))


def _est(value: float, half: float, unit: str) -> Estimate:
    return Estimate(float(value), float(value - half), float(value + half), unit)


# ------------------------------------------------------------------ the stages


def breakaway_forces(cols: dict[str, np.ndarray], plan: Plan) -> dict[int, float]:
    """The force at which each ramp saw the axis move (the program's own detection)."""
    out = {}
    for seg in plan.segments:
        if seg.kind != "ramp" or seg.end > len(cols["t"]):
            continue
        key = "fs_pos" if seg.direction > 0 else "fs_neg"
        value = float(cols[key][seg.end - 1]) if key in cols else math.nan
        if math.isfinite(value):
            out[seg.direction] = value
    return out


def stribeck_points(cols: dict[str, np.ndarray], plan: Plan,
                    u_applied: np.ndarray) -> list[StribeckPoint]:
    """Mean |force| and |speed| over each velocity hold's measuring window."""
    points = []
    v_all = cols["v_meas"]
    for seg in plan.segments:
        if seg.kind != "stribeck" or seg.end > len(v_all):
            continue
        p = seg.params
        start = seg.start + round((p["speed"] / p["accel"] + p["settle"]) / plan.dt)
        stop = start + round(p["measure"] / plan.dt)
        measured = np.isfinite(v_all[start:stop])  # not: ticks the controller skipped
        v = v_all[start:stop][measured]
        u = u_applied[start:stop][measured]
        if v.size < MIN_MEASURED * (stop - start):
            points.append(StribeckPoint(seg.direction, math.nan, math.nan, math.inf, False))
            continue
        mean_v = float(np.mean(v))
        spread = float(np.std(v) / abs(mean_v)) if mean_v else math.inf
        steady = (spread < STEADY_FRACTION and seg.direction * mean_v > 0
                  and abs(abs(mean_v) - p["speed"]) < STEADY_FRACTION * p["speed"])
        points.append(StribeckPoint(seg.direction, abs(mean_v), abs(float(np.mean(u))),
                                    spread, steady))
    return points


def fit_stribeck(points: list[StribeckPoint], shape: str) -> StribeckFit:
    """least_squares of F_ss(v) (eq. 2.8) to the steady points; ValueError if too few."""
    pts = [p for p in points if p.steady]
    if len(pts) < 5:
        raise ValueError(f"only {len(pts)} steady Stribeck points (5 needed)")
    v = np.array([p.speed for p in pts])
    f = np.array([p.force for p in pts])
    order = np.argsort(v)
    v, f = v[order], f[order]
    b0 = max(0.0, (f[-1] - f[-2]) / (v[-1] - v[-2])) if v[-1] > v[-2] else 0.0
    a00 = max(1e-6, f[-1] - b0 * v[-1])
    a10 = max(1e-6, f[0] - a00)
    excess = f - a00 - b0 * v
    below = np.nonzero(excess < 0.37 * a10)[0]
    v00 = float(v[below[0]]) if below.size else float(np.sqrt(v[0] * v[-1]))

    def residual(q: np.ndarray) -> np.ndarray:
        return steady_force(v, q[0], q[1], q[2], q[3], shape) - f

    x0 = np.array([a00, a10, v00, b0])
    res = optimize.least_squares(residual, x0, bounds=([0, 0, 1e-7, 0], [np.inf] * 4),
                                 x_scale=np.maximum(np.abs(x0), [1e-3, 1e-3, 1e-6, 1e-3]),
                                 xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
    half = _intervals(res, v.size)
    q = res.x
    return StribeckFit(shape, _est(q[0], half[0], "N"), _est(q[1], half[1], "N"),
                       _est(q[2], half[2], "m/s"), _est(q[3], half[3], "N s/m"),
                       float(np.sqrt(np.mean(res.fun ** 2))), int(v.size))


def fit_mass(cols: dict[str, np.ndarray], plan: Plan, u_applied: np.ndarray,
             friction: StribeckFit) -> tuple[Estimate, float]:
    """m from m (v[j+W] - v[j]) = sum dt (u - F_ss(v_mid)) over the velocity sines."""
    v_all = cols["v_meas"]
    dt = plan.dt
    dv_list, imp_list = [], []
    for seg in plan.segments:
        if seg.kind != "mass" or seg.end > len(v_all):
            continue
        p = seg.params
        start = seg.start + round(p["speed"] / p["accel"] / dt) + 10
        stop = seg.start + round((p["speed"] / p["accel"] + p["periods"] / p["hz"]) / dt)
        v = v_all[start:stop + 1]
        u = u_applied[start:stop]
        if v.size < 2 * MASS_WINDOW or np.any(seg.direction * v <= 0):
            continue
        v_mid = 0.5 * (v[:-1] + v[1:])
        net = u - np.sign(v_mid) * friction.force(v_mid)
        for j in range(0, v.size - 1 - MASS_WINDOW, MASS_WINDOW):
            if not np.all(np.isfinite(v[j:j + MASS_WINDOW + 1])):  # a tick not answered
                continue
            dv_list.append(v[j + MASS_WINDOW] - v[j])
            imp_list.append(dt * float(np.sum(net[j:j + MASS_WINDOW])))
    if len(dv_list) < 4:
        raise ValueError("no usable mass windows (the velocity sine never ran at speed)")
    dv, imp = np.array(dv_list), np.array(imp_list)
    res = optimize.least_squares(lambda q: q[0] * dv - imp,
                                 [float(dv @ imp / (dv @ dv))], bounds=([1e-9], [np.inf]))
    half = _intervals(res, dv.size)
    rms = float(np.sqrt(np.mean(res.fun ** 2)))
    return _est(res.x[0], half[0], "kg"), rms


def _lock_in(signal: np.ndarray, t: np.ndarray, w: float) -> complex:
    return complex(2.0 / t.size * np.sum(signal * np.exp(-1j * w * t)))


def presliding_tones(cols: dict[str, np.ndarray], plan: Plan, u_applied: np.ndarray
                     ) -> list[PreslidingTone]:
    """Complex stiffness U / X of each force sine (the first period dropped), the held
    force taken at the middle of its period (ZOH)."""
    x_all = cols["x_meas"]
    dt = plan.dt
    tones = []
    for seg in plan.segments:
        if seg.kind != "presliding" or seg.end > len(x_all):
            continue
        hz = seg.params["hz"]
        per = round(1.0 / hz / dt)
        start, stop = seg.start + per, seg.start + per * int(seg.params["periods"])
        k = np.arange(start, stop)
        measured = np.isfinite(x_all[start:stop])  # not: ticks the controller skipped
        if measured.sum() < MIN_MEASURED * k.size:
            continue
        t = k[measured] * dt
        x = x_all[start:stop][measured].astype(float)
        coef = np.polyfit(t - t[0], x, 1)
        x = x - np.polyval(coef, t - t[0])
        w = 2 * math.pi * hz
        xc = _lock_in(x, t, w)
        uc = _lock_in(u_applied[start:stop][measured], t + 0.5 * dt, w)
        kc = uc / xc if abs(xc) > 0 else complex(math.inf, 0)
        tones.append(PreslidingTone(hz, abs(xc), 0.0, kc.real, kc.imag))
    return tones


def fit_presliding(tones: list[PreslidingTone], m: float, b: float
                   ) -> tuple[Estimate, Estimate, Estimate]:
    """(sigma0 [N/m], sigma1 [N s/m], k [1/s]) from the tones' complex stiffness."""
    w = np.array([2 * math.pi * t.hz for t in tones])
    km = np.array([complex(t.stiffness_re, t.stiffness_im) for t in tones])

    def model(q: np.ndarray) -> np.ndarray:
        s0, s1, k = q
        jw = 1j * w
        return -m * w ** 2 + jw * b + (s0 + jw * s1) * jw / (jw + k)

    def residual(q: np.ndarray) -> np.ndarray:
        r = (model(q) - km) / np.abs(km)
        return np.concatenate([r.real, r.imag])

    kp = km + m * w ** 2 - 1j * w * b  # the bristle's share, sigma1 neglected
    k0 = max(1e-3, float(np.median(kp.imag / kp.real * w)))
    s00 = float(np.median(np.abs(kp) ** 2 / kp.real))
    x0 = np.array([max(s00, 1.0), 0.0 + 1e-3, k0])
    res = optimize.least_squares(residual, x0, bounds=([0, 0, 0], [np.inf] * 3),
                                 x_scale=np.maximum(np.abs(x0), [1.0, 1.0, 1e-2]),
                                 xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
    half = _intervals(res, 2 * w.size)
    q = res.x
    return (_est(q[0], half[0], "N/m"), _est(q[1], half[1], "N s/m"),
            _est(q[2], half[2], "1/s"))


def applied_force(cols: dict[str, np.ndarray], delay: int) -> np.ndarray:
    """The force the plant held over each interval: the record's own (u_applied) where
    it has one, else the command shifted by the profile's delay."""
    if "u_applied" in cols:
        return np.asarray(cols["u_applied"], dtype=float)
    u = np.asarray(cols["u"], dtype=float)
    if delay == 0:
        return u
    return np.concatenate([np.zeros(delay), u[:-delay]])


def identify(cols: dict[str, np.ndarray], plan: Plan, delay: int, encoder: float
             ) -> Identification:
    """All stages on one record; a stage that cannot run leaves its reason in problems
    (and what it would have fed, None)."""
    problems: list[str] = []
    n = len(cols["t"])
    if n < plan.ticks:
        problems.append(f"the record stops at t = {n * plan.dt:.3f} s of the plan's "
                        f"{plan.duration:.3f} s: the stages after it are missing")
    u_app = applied_force(cols, delay)
    brk = breakaway_forces(cols, plan)
    f_max = plan.window.force_max
    for d, name in ((1, "+"), (-1, "-")):
        ramp = [s for s in plan.segments if s.kind == "ramp" and s.direction == d]
        if ramp and ramp[0].end <= n and d not in brk:
            x = cols["x_meas"][ramp[0].start:ramp[0].end]
            moved = float(np.max(x) - np.min(x))
            problems.append(f"no breakaway in the {name} direction: the force ramp reached "
                            f"{f_max:.3g} N (95 % of the force limit "
                            f"{plan.window.force_limit:g} N) with the axis moving "
                            f"{moved * 1e6:.3g} um: the force limit is below the breakaway "
                            "force, or the axis cannot move (brake, drive not enabled)")
    points = stribeck_points(cols, plan, u_app)
    unmeasured = [p for p in points if not math.isfinite(p.speed)]
    if unmeasured:
        problems.append(f"{len(unmeasured)} of {len(points)} velocity holds lost more than "
                        f"{100 * (1 - MIN_MEASURED):.0f} % of their ticks (ticks the "
                        "controller did not answer); left out of the fit")
    unsteady = [p for p in points if not p.steady and math.isfinite(p.speed)]
    if unsteady:
        problems.append(f"{len(unsteady)} of {len(points)} velocity holds were not steady "
                        f"(speeds {', '.join(f'{p.speed * 1e3:.3g}' for p in unsteady)} mm/s:"
                        " stick-slip or the force limit); left out of the fit")
    fits: dict[str, StribeckFit] = {}
    by_dir: dict[int, StribeckFit] = {}
    shape = None
    for s in SHAPES:
        try:
            fits[s] = fit_stribeck(points, s)
        except ValueError as exc:
            problems.append(f"Stribeck curve ({s}): {exc}")
    best = None
    if fits:  # the shape with the lower residual
        best = shape = min(fits, key=lambda s: fits[s].rms_residual)
        below = [p for p in points if p.steady and p.speed < fits[best].v0.value]
        if len(below) < 2:
            problems.append(f"Stribeck curve: {len(below)} steady speed(s) below the fitted "
                            f"v0 = {fits[best].v0.value * 1e3:.3g} mm/s (2 needed): alpha1 "
                            "and v0 are not resolved (the velocity loop could not hold the "
                            "low speeds: raise the rate, or lower identify.v_lo)")
            shape = None
        f_static = fits[best].alpha0.value + fits[best].alpha1.value
        if shape and brk:
            fs = sum(brk.values()) / len(brk)
            if abs(f_static - fs) > BREAKAWAY_AGREEMENT * fs:
                problems.append(f"Stribeck curve: alpha0 + alpha1 = {f_static:.4g} N but the "
                                f"slow ramps broke away at {fs:.4g} N: the low speeds are not "
                                "resolved (unsteady holds?); alpha1 and v0 not identified")
                shape = None
        for d in (1, -1):
            with contextlib.suppress(ValueError):  # too few points in one direction
                by_dir[d] = fit_stribeck([p for p in points if p.direction == d], best)
    mass, mass_rms = None, math.nan
    if best:  # at the mass sines' speeds friction is alpha0 + b v, resolved either way
        try:
            mass, mass_rms = fit_mass(cols, plan, u_app, fits[best])
        except ValueError as exc:
            problems.append(f"mass: {exc}")
    tones = presliding_tones(cols, plan, u_app)
    tones = [PreslidingTone(t.hz, t.amplitude_m, t.amplitude_m / encoder, t.stiffness_re,
                            t.stiffness_im) for t in tones]
    sigma0 = sigma1 = vc = None
    if not tones:
        if len(brk) == 2:
            problems.append("pre-sliding: no force sine in the record")
        else:
            problems.append("pre-sliding: skipped (it needs the breakaway force of both "
                            "directions)")
    elif mass is None or best is None:
        problems.append("pre-sliding: skipped (it needs the mass and the Stribeck fit)")
    else:
        fewest = min(t.increments for t in tones)
        if fewest < MIN_PRESLIDING_INCREMENTS:
            problems.append(f"pre-sliding: the encoder ({encoder * 1e6:.3g} um an increment) "
                            f"resolves the pre-sliding displacement "
                            f"({min(t.amplitude_m for t in tones) * 1e6:.3g} um) with "
                            f"{fewest:.2g} increments, fewer than "
                            f"{MIN_PRESLIDING_INCREMENTS:g}: sigma0 not identified (the "
                            "compensator keeps its configured sigma0_hat)")
        else:
            st = fits[best]
            sigma0, sigma1, k = fit_presliding(tones, mass.value, st.b.value)
            g0 = st.alpha0.value + st.alpha1.value
            scale = g0 / sigma0.value if sigma0.value > 0 else math.nan
            vc = Estimate(k.value * scale, k.low * scale, k.high * scale, "m/s")
    return Identification(brk, points, fits, shape, by_dir, mass, mass_rms, tones, sigma0,
                          sigma1, vc, problems)
