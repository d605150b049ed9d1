"""Persistent excitation of the regression vector (definition 3.3.1) and the computable
quantities of the thesis' p.e. design procedure (section 4.6, theorem 4.6.1, appendices B, H).

Two p.e. measures over a trace of w(v(t)) = [v, sat(v), sat(v) exp(-(v/v0)^2)]:

* `gram_levels`: for sliding windows of width delta0, M = integral of w w^T dt (3x3) and
  level = lambda_min(M) / delta0, the usual quadratic form of p.e.
  (min over unit r of the mean of (w . r)^2);
* `integral_level`: the thesis' literal form (def. 3.3.1, eq. 4.62): on every interval
  [t1, t1 + T0] and for every unit r, some subinterval [t2, t2 + delta0] has
  |integral w^T r dtau| >= eps0 T0. The largest such eps0 is the inradius of the
  symmetric convex hull of the subinterval integrals m(t2), divided by T0 (its support
  function max_t2 |m(t2) . r| is minimised over r at a facet normal), computed exactly
  with a convex hull.

Section 4.6 (theorem 4.6.1) is an iteration over (eps0, delta0, k) whose inputs are the
bounds below. T_OD (lemma 4.2.2) needs the time T(eps1, delta_s) of [16], which the thesis
does not give in closed form, so functions that need it take it as an argument. The test of
condition (i) and the lower bound on the required p.e. level are computable a priori;
`section_4_6_report` evaluates them (see the module-level numbers in the report).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError

from controller.law.lyapunov import LyapunovDesign, lyapunov_p


def regressor_array(v: np.ndarray, v0: float, vc: float) -> np.ndarray:
    """w(v) of eq. 3.3 for an array of velocities, shape (n, 3)."""
    v = np.asarray(v, dtype=float)
    s = np.clip(v / vc, -1.0, 1.0)
    return np.column_stack([v, s, s * np.exp(-(v / v0) ** 2)])


def _steps(t: np.ndarray) -> np.ndarray:
    """Rectangle weights dt_i = t_{i+1} - t_i (last sample gets the previous step)."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be a strictly increasing 1-D array of >= 2 samples")
    d = np.diff(t)
    return np.append(d, d[-1])


def _cumulative(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """C[i] = sum_{j < i} f_j dt_j (left rectangles), shape (n + 1, ...)."""
    dt = _steps(t)
    g = f * dt.reshape((-1,) + (1,) * (f.ndim - 1))
    return np.concatenate([np.zeros((1, *f.shape[1:])), np.cumsum(g, axis=0)])


@dataclass(frozen=True)
class PELevels:
    """Per-window p.e. levels: window start times and levels (same length)."""

    t_start: np.ndarray
    levels: np.ndarray

    def verdict(self, eps0: float) -> PEVerdict:
        return pe_verdict(self.levels, eps0)


@dataclass(frozen=True)
class PEVerdict:
    """min level over the windows and whether it reaches eps0 (def. 3.3.1)."""

    min_level: float
    eps0: float
    sufficiently_exciting: bool


def pe_verdict(levels: np.ndarray, eps0: float) -> PEVerdict:
    """sufficiently_exciting = min(levels) >= eps0."""
    if len(levels) == 0:
        raise ValueError("no complete window in the trace")
    m = float(np.min(levels))
    return PEVerdict(m, eps0, m >= eps0)


def _window_count(t: np.ndarray, width: float) -> int:
    """Samples per window of `width` seconds on the (uniform-ish) grid of t."""
    dt = float(np.median(np.diff(t)))
    n = round(width / dt)
    if n < 1 or n > len(t):
        raise ValueError(f"window {width!r} s does not fit the trace (dt {dt!r}, n {len(t)})")
    return n


def gram_levels(t: np.ndarray, v: np.ndarray, delta0: float, v0: float = 1e-3,
                vc: float = 1e-4, stride: float | None = None) -> PELevels:
    """lambda_min(integral_{window} w w^T dt) / delta0 over sliding windows of width delta0.

    stride (seconds) between window starts defaults to delta0 / 10.
    """
    t = np.asarray(t, dtype=float)
    _steps(t)  # strictly increasing, >= 2 samples: else no window is defined
    w = regressor_array(v, v0, vc)
    n = _window_count(t, delta0)
    step = max(1, _window_count(t, stride) if stride else n // 10)
    c = _cumulative(t, w[:, :, None] * w[:, None, :])
    starts = np.arange(0, len(t) - n + 1, step)
    mats = c[starts + n] - c[starts]
    levels = np.linalg.eigvalsh(mats)[:, 0] / delta0
    return PELevels(t[starts], np.maximum(levels, 0.0))


def inradius(points: np.ndarray) -> float:
    """min over unit r of max_j |p_j . r| = inradius of conv(+-p_j); 0 if degenerate."""
    pts = np.asarray(points, dtype=float)
    sym = np.vstack([pts, -pts])
    if np.linalg.matrix_rank(sym, tol=1e-12 * max(1.0, float(np.max(np.abs(sym))))) < \
            sym.shape[1]:
        return 0.0
    try:
        hull = ConvexHull(sym)
    except QhullError:
        return 0.0
    return float(max(0.0, np.min(-hull.equations[:, -1])))


def integral_level(t: np.ndarray, v: np.ndarray, T0: float, delta0: float,
                   v0: float = 1e-3, vc: float = 1e-4, stride: float | None = None,
                   sub_stride: float | None = None) -> PELevels:
    """Thesis p.e. degree (def. 3.3.1, eq. 4.62) for each interval [t1, t1 + T0].

    level(t1) = min_{|r|=1} max_{t2 in [t1, t1+T0-delta0]} |integral_{t2}^{t2+delta0} w^T r|
                / T0.
    stride: spacing of t1 (default T0 / 4); sub_stride: spacing of t2 (default delta0 / 20).
    """
    if not 0 < delta0 <= T0:
        raise ValueError(f"need 0 < delta0 <= T0, got delta0={delta0!r}, T0={T0!r}")
    t = np.asarray(t, dtype=float)
    w = regressor_array(v, v0, vc)
    c = _cumulative(t, w)
    n_big = _window_count(t, T0)
    n_sub = _window_count(t, delta0)
    step = max(1, _window_count(t, stride) if stride else n_big // 4)
    sub = max(1, _window_count(t, sub_stride) if sub_stride else n_sub // 20)
    starts = np.arange(0, len(t) - n_big + 1, step)
    levels = []
    for s in starts:
        t2 = np.arange(s, s + n_big - n_sub + 1, sub)
        m = c[t2 + n_sub] - c[t2]
        levels.append(inradius(m) / T0)
    return PELevels(t[starts], np.asarray(levels))


# ---------------------------------------------------------------------------------------
# Section 4.6: computable bounds of the p.e. design procedure
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DisturbanceBounds:
    """Bounds on the unestimated friction F_unest = nu + d(v) (eq. 3.17-3.18, app. B).

    eps_max: max |z - z_ss| (B.3); nu_max [N]: bounded part; d_max [N s/m]: Lipschitz
    coefficient, |d| <= d_max |v| <= d_max (v_d_max + |e|).
    """

    eps_max: float
    nu_max: float
    d_max: float


def disturbance_bounds(alpha0: float, alpha1: float, sigma0: float, sigma1: float,
                       vc: float, z0: float = 0.0) -> DisturbanceBounds:
    """Appendix A-B bounds for exact parameter knowledge (min = max).

    z_ss,max = (alpha0 + alpha1) / sigma0 (A.3); eps_max = 2 max(|z0|, z_ss,max) (B.3).
    With z = z_ss + eps and h sat = v, F - F_ss = sigma0 eps (1 - sigma1 h(v) / g(v))
    (B.2), and h(v) <= vc + |v|, g >= alpha0 give (B.4)
        nu_max = sigma0 eps_max (1 + sigma1 vc / alpha0),  d_max = sigma0 sigma1 eps_max / alpha0.
    """
    z_ss_max = (alpha0 + alpha1) / sigma0
    eps_max = 2.0 * max(abs(z0), z_ss_max)
    nu_max = sigma0 * eps_max * (1.0 + sigma1 * vc / alpha0)
    d_max = sigma0 * sigma1 * eps_max / alpha0
    return DisturbanceBounds(eps_max, nu_max, d_max)


@dataclass(frozen=True)
class LyapunovMargins:
    """Condition (i) of theorem 4.4.1 / 4.6.1 and the gain gamma' of property 4.3.1.

    k2 = lambda_Pmax b_max d_max (4.77); lambda'_Q = lambda_Qmin - 2 k2 (3.16, 4.105);
    gamma' = 2 lambda_Pmax / lambda'_Q (4.52), inf if condition (i) fails.
    """

    lambda_q_min: float
    lambda_p_min: float
    lambda_p_max: float
    k2: float
    lambda_q_prime: float
    gamma_prime: float

    @property
    def condition_i(self) -> bool:
        """A, P, Q chosen so that lambda'_Q > 0 (theorem 4.4.1 (i))."""
        return self.lambda_q_prime > 0.0


def lyapunov_margins(design: LyapunovDesign, d_max: float, b_max: float = 1.0
                     ) -> LyapunovMargins:
    """Evaluate condition (i) for a Lyapunov design and a Lipschitz bound d_max."""
    lp_min, lp_max = design.lambda_p
    lq = design.lambda_q_min
    k2 = lp_max * b_max * d_max
    lqp = lq - 2.0 * k2
    gp = 2.0 * lp_max / lqp if lqp > 0 else math.inf
    return LyapunovMargins(lq, lp_min, lp_max, k2, lqp, gp)


def decay_rate(a: np.ndarray) -> float:
    """alpha(A) = -max Re lambda(A): for every Q, lambda_Qmin / lambda_Pmax <= 2 alpha(A)
    (V = e^T P e decays at least at rate lambda_Qmin / lambda_Pmax, the slowest mode at
    2 alpha), so condition (i) needs alpha(A) > b_max d_max whatever Q is."""
    return float(-np.max(np.linalg.eigvals(a).real))


def best_rate_ratio(a: np.ndarray, starts: int = 8, seed: int = 0,
                    progress: Callable[[float], None] | None = None) -> float:
    """Numerical sup over Q > 0 of lambda_Qmin / lambda_Pmax (<= 2 alpha(A)).

    Searched over P = L L^T directly (Q = -(A^T P + P A)); a lower bound of the sup.
    """
    rng = np.random.default_rng(seed)
    n = a.shape[0]
    iu = np.tril_indices(n)

    at, jitter = a.T, 1e-12 * np.eye(n)
    qp = np.empty((2, n, n))  # Q and P, one eigvalsh call for both (the search's cost)

    def neg_ratio(x: np.ndarray) -> float:
        lo = np.zeros((n, n))
        lo[iu] = x
        p = lo @ lo.T + jitter
        qp[0] = -(at @ p + p @ a)
        qp[1] = p
        ev = np.linalg.eigvalsh(qp)
        return -float(ev[0, 0] / ev[1, -1])

    best = -math.inf
    x0 = np.linalg.cholesky(lyapunov_p(a, np.eye(n)))[iu]
    for k in range(starts):
        x = x0 if k == 0 else rng.normal(size=len(x0))
        # the baseline's converging starts take 300..2400 iterations; one that has not
        # converged by 4000 wanders where P is near singular (one start of the baseline
        # spent 150k evaluations, 90 % of the search, there to reach a ratio < 0)
        r = minimize(neg_ratio, x, method="Nelder-Mead",
                     options={"maxiter": 4000, "xatol": 1e-10, "fatol": 1e-12})
        best = max(best, -float(r.fun))
        if progress is not None:
            progress((k + 1) / starts)
    return best


def required_pe_level(gamma_prime: float, v_prime_max: float, delta: float = 0.0,
                      delta_eff: float = 0.0) -> float:
    """Condition (ii): eps0 > gamma' v'_max + delta + delta_eff (4.63); delta, delta_eff >= 0,
    so gamma' v'_max is a lower bound."""
    return gamma_prime * v_prime_max + delta + delta_eff


def v_prime_max(bounds: DisturbanceBounds, v_d_max: float, b_max: float = 1.0) -> float:
    """v'_max = b_max (nu_max + d_max v_d_max) (3.16, 3.22)."""
    return b_max * (bounds.nu_max + bounds.d_max * v_d_max)


def max_pe_level(v_max: float) -> float:
    """Upper bound on any eps0 of eq. 4.62: |integral w . r| <= delta0 |w|_max <= T0 |w|_max,
    |w| <= sqrt(v_max^2 + 2) (sat and sat e^.. are bounded by 1)."""
    return math.sqrt(v_max * v_max + 2.0)


def f_p_min(v_max: float, v0: float, vc: float) -> float:
    """min over p = 2, 3 and vc <= |v| <= v_max of |f_p(v)|: sat -> 1, sat exp(-(v/v0)^2)
    -> exp(-(v_max/v0)^2) (notation (4.106); 0 in floating point once v_max >~ 27 v0)."""
    if not v_max >= vc:
        raise ValueError(f"need v_max >= vc, got {v_max!r} < {vc!r}")
    return min(1.0, math.exp(-(v_max / v0) ** 2))


def _check_vdot(vdot_max: float) -> None:
    if not vdot_max >= 0.0:
        raise ValueError(f"vdot_max must be >= 0, got {vdot_max!r}")


def max_subinterval_width(fpmin: float, vdot_max: float) -> float:
    """Step 1 (4.107, H.7): delta0 < f_pmin / vdot_max; no limit (inf) when the velocity
    never changes (vdot_max = 0, e.g. the ramp without p.e.)."""
    _check_vdot(vdot_max)
    return fpmin / vdot_max if vdot_max > 0.0 else math.inf


def max_scaling_factor(fpmin: float, vdot_max: float, eps0: float, t_od: float) -> float:
    """Step 3 (4.111, H.8): k < f_pmin^2 / (vdot_max eps0 T_OD), and k < 1."""
    _check_vdot(vdot_max)
    if vdot_max == 0.0:
        return 1.0
    return min(1.0, fpmin * fpmin / (vdot_max * eps0 * t_od))


def pe_degree_ok(eps0: float, k: float, k_eff: float, gamma_prime: float,
                 v_prime: float) -> bool:
    """Step 4 (4.112): eps0 (1 - k - k_eff) > gamma' v'_max."""
    return eps0 * (1.0 - k - k_eff) > gamma_prime * v_prime


@dataclass(frozen=True)
class Section46Report:
    """The a-priori computable part of theorem 4.6.1 for one controller / plant / task."""

    bounds: DisturbanceBounds
    margins: LyapunovMargins
    alpha_a: float
    best_ratio: float
    ratio_needed: float
    v_prime: float
    eps0_required_lipschitz: float
    eps0_required_bounded_only: float
    eps0_max_possible: float
    fpmin: float
    delta0_max: float

    @property
    def feasible(self) -> bool:
        """Condition (i) holds and the required eps0 is below what any w can reach."""
        return self.margins.condition_i and self.eps0_required_lipschitz < self.eps0_max_possible


def why_infeasible(r: Section46Report, v0: float) -> list[str]:
    """One line per condition of the section 4.6 procedure that fails, with its numbers
    and what would satisfy it (empty when feasible and step 1 leaves a width)."""
    m = r.margins
    v_max = math.sqrt(max(0.0, r.eps0_max_possible ** 2 - 2.0))  # max_pe_level inverted
    lines = []
    if not m.condition_i:
        lines.append(
            f"condition (i) fails: lambda'_Q = lambda_Qmin - 2 lambda_Pmax b_max d_max = "
            f"{m.lambda_q_prime:.4g} < 0; it needs lambda_Qmin / lambda_Pmax > 2 b_max d_max = "
            f"{r.ratio_needed:.4g} /s, the best Q reaches {r.best_ratio:.4g} /s (at most "
            f"2 alpha(A) = {2 * r.alpha_a:.4g} /s with these gains). No p.e. changes this: "
            f"it needs gains whose closed loop decays faster than b_max d_max = "
            f"{r.ratio_needed / 2:.4g} /s "
            f"(alpha(A) now {r.alpha_a:.4g} /s), or a plant with a smaller Lipschitz bound "
            "d_max = sigma0 sigma1 eps_max / alpha0")
    if not r.eps0_required_lipschitz < r.eps0_max_possible:
        need = r.eps0_required_bounded_only
        v_need = math.sqrt(max(0.0, need * need - 2.0))
        lines.append(
            f"condition (ii) fails: eps0 > gamma' v'_max = {r.eps0_required_lipschitz:.4g}"
            + (" (gamma' infinite while (i) fails)" if not m.condition_i else "")
            + f"; even without the Lipschitz part eps0 > {need:.4g}, and no regressor w "
            f"reaches more than sqrt(v_max^2 + 2) = {r.eps0_max_possible:.4g} at v_max = "
            f"{v_max:.4g} m/s: {need:.4g} needs v_max >= {v_need:.4g} m/s (a p.e. tone of "
            f"amplitude A at f Hz adds 2 pi f A)")
    if not r.delta0_max > 0.0:
        lines.append(
            f"step 1 fails: delta0 < f_pmin / vdot_max = {r.delta0_max:.4g} s, as f_pmin = "
            f"exp(-(v_max / v0)^2) = {r.fpmin:.3g} at v_max = {v_max / v0:.0f} v0; it needs "
            f"v_max within a few v0 (5 v0 = {5 * v0:.3g} m/s: f_pmin = {math.exp(-25):.2g})"
            + (", against the v_max (ii) needs" if lines else ""))
    if lines and not m.condition_i:
        lines.append("no p.e. amplitude or frequency satisfies the procedure here; measure "
                     "the p.e. level of a run instead (friction-hil pe TRACE.csv)")
    return lines


def section_4_6_report(design: LyapunovDesign, alpha0: float, alpha1: float, sigma0: float,
                       sigma1: float, v0: float, vc: float, v_d_max: float, v_max: float,
                       vdot_max: float, z0: float = 0.0,
                       progress: Callable[[float], None] | None = None) -> Section46Report:
    """Evaluate conditions (i), (ii) lower bound and step 1 of theorem 4.6.1.

    eps0_required_bounded_only drops the Lipschitz part (d_max = 0) and uses the best
    Q for it, gamma' >= 2 / best_ratio: a lower bound no choice of Q can beat. The
    friction's bounds enter through b_max = 1 / m (`design.mass`).
    """
    b = disturbance_bounds(alpha0, alpha1, sigma0, sigma1, vc, z0)
    b_max = 1.0 / design.mass
    m = lyapunov_margins(design, b.d_max, b_max)
    best = best_rate_ratio(design.a, progress=progress)
    vp = v_prime_max(b, v_d_max, b_max)
    fp = f_p_min(v_max, v0, vc)
    return Section46Report(
        bounds=b, margins=m, alpha_a=decay_rate(design.a), best_ratio=best,
        ratio_needed=2.0 * b_max * b.d_max,
        v_prime=vp,
        eps0_required_lipschitz=required_pe_level(m.gamma_prime, vp),
        eps0_required_bounded_only=required_pe_level(2.0 / best, b_max * b.nu_max),
        eps0_max_possible=max_pe_level(v_max),
        fpmin=fp,
        delta0_max=max_subinterval_width(fp, vdot_max),
    )
