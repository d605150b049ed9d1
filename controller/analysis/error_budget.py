"""A-priori bound on |fixed - float| per step of the adaptive step, from the format table.

`error_budget` propagates worst-case errors through the step's equations along a recorded
trajectory (a shadow record of `controller.analysis.compare`): the rounding of every word
and product (LSBs from `controller.fixed.qformat`), the table errors, the parameter
quantisation; first order plus the cross terms, so the bound is rigorous, not fitted. The
error integral and theta_hat accumulate their errors; F_hat does not feed back into them,
so the propagation is a running sum.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from controller.fixed.qformat import (
    EXP_MAX_SLOPE,
    FACC,
    FDT,
    FDTG,
    FDTGS,
    FF,
    FGAIN,
    FINV,
    FPB,
    FR,
    FS,
    FUNIT,
    FUSE,
    FWIDE,
    FX,
    exp_table_error_bound,
    sin_table_error_bound,
)
from controller.fixed.step import FcParams
from controller.law.lyapunov import pb_row
from controller.law.params import ControllerParams
from controller.law.reference import Tone
from controller.law.regressor import regressor

EPS = 2.0**-52          # relative rounding of the float reference (double)
LSB_F = FF.lsb          # force LSB, 2^-16 N


def _qerr(fmt_value: int, fmt_lsb: float, exact: float) -> float:
    return abs(fmt_value * fmt_lsb - exact)


def reference_error_bound(fp: FcParams, dt: float, pe: tuple[Tone, ...], n: int
                          ) -> np.ndarray:
    """Bound on |fixed - float| of the p.e.-augmented reference (xd, vd, ad) for steps
    0..n-1: nominal rounding (LSB/2) and per tone the amplitude quantisation, the product
    rounding, the sine table error and the phase error, which grows by the increment's
    quantisation (<= 2^-33 turn) every step."""
    k = np.arange(n, dtype=float)
    lx = FX.lsb
    eps_sin = sin_table_error_bound()
    ref = np.full((3, n), lx / 2.0)
    for j, tone in enumerate(pe):
        w = 2.0 * math.pi * tone.hz
        inc_err = abs(fp.pe_inc[j] - tone.hz * dt * 2.0**32)
        ph0 = (tone.phase / (2.0 * math.pi)) * 2.0**32
        ph0_err = abs(((fp.pe_phase0[j] - ph0 + 2.0**31) % 2.0**32) - 2.0**31)
        dphi = 2.0 * math.pi * (ph0_err + k * inc_err) / 2.0**32
        dphi += 4.0 * EPS * (w * k * dt + abs(tone.phase))  # float argument rounding
        for c, (amp_q, amp) in enumerate(((fp.pe_amp_x[j], tone.amplitude),
                                          (fp.pe_amp_v[j], tone.amplitude * w),
                                          (fp.pe_amp_a[j], tone.amplitude * w * w))):
            d_amp = _qerr(amp_q, lx, amp)
            ref[c] += d_amp + (abs(amp) + d_amp) * (eps_sin + dphi) + lx / 2.0
    return ref


def error_budget(rec: dict[str, np.ndarray], fp: FcParams, params: ControllerParams,
                 dt: float, pe: tuple[Tone, ...], *, theta_frac: int = FACC.frac_bits,
                 dx_in: float = 0.0, dv_in: float = 0.0) -> dict[str, np.ndarray]:
    """Worst-case |fixed - float| per step, from the formats alone (see module doc).

    `rec` is a shadow record (float-side magnitudes); `dx_in`, `dv_in` bound differences
    of the measurement words the two sides see (0 in the shadow; 2^-(vel_frac+1) when
    the fixed side carries fewer velocity bits). Returns arrays `u` (force, N), `theta`
    (3 x n, after each update), `ref` (3 x n: xd, vd, ad), `integral`, `s`.
    """
    p = params
    n = len(rec["x"])
    lacc, luse, lunit, ls, lw = FACC.lsb, FUSE.lsb, FUNIT.lsb, FS.lsb, FWIDE.lsb
    ref = reference_error_bound(fp, dt, pe, n)
    d_ex, d_ev, d_ad = ref[0] + dx_in, ref[1] + dv_in, ref[2]
    # float-side signals
    x, v = rec["x"], rec["v"]
    ex, ev, integral = rec["xd"] - x, rec["vd"] - v, rec["integral"]
    w = np.array([regressor(float(vi), p.v0, p.vc) for vi in v]).T
    expo = np.exp(-((v / p.v0) ** 2))
    th_pre = np.vstack([rec["b_pre"], rec["a0_pre"], rec["a1_pre"]])
    s_f = rec["s"]
    # integral (backward rectangle) and its use word
    dt_q = fp.dt * FDT.lsb
    d_int = np.cumsum(dt_q * d_ex + abs(dt_q - dt) * np.abs(ex) + lacc / 2.0
                      + EPS * (np.abs(integral) + dt * np.abs(ex)))
    d_iu = d_int + luse / 2.0
    # linear part
    gq = [fp.kp * FGAIN.lsb, fp.kd * FGAIN.lsb, fp.ki * FGAIN.lsb]
    d_ulin = (d_ad + gq[1] * d_ev + abs(gq[1] - p.kd) * np.abs(ev) + gq[0] * d_ex
              + abs(gq[0] - p.kp) * np.abs(ex) + gq[2] * d_iu
              + abs(gq[2] - p.ki) * np.abs(integral) + 3 * lw / 2.0)
    # regressor
    inv_vc, inv_v0 = fp.inv_vc * FINV.lsb, fp.inv_v0 * FINV.lsb
    d_w0 = np.full(n, dv_in)
    d_w1 = np.minimum((np.abs(v) + dv_in) * abs(inv_vc - 1.0 / p.vc) + dv_in / p.vc
                      + lunit / 2.0, 2.0)
    d_r = ((np.abs(v) + dv_in) * abs(inv_v0 - 1.0 / p.v0) + dv_in / p.v0 + FR.lsb / 2.0)
    d_exp = exp_table_error_bound() + EXP_MAX_SLOPE * d_r
    d_w2 = np.abs(w[1]) * d_exp + expo * d_w1 + d_w1 * d_exp + lunit / 2.0
    d_w = np.vstack([d_w0, d_w1, d_w2])
    # s = pb . e and the dead zone
    pb_f = np.array(pb_row(p.kp, p.kd, p.ki, p.q_diag))
    pb_q = np.array(fp.pb) * FPB.lsb
    d_s = (np.abs(pb_q[0]) * d_iu + abs(pb_q[0] - pb_f[0]) * np.abs(integral)
           + np.abs(pb_q[1]) * d_ex + abs(pb_q[1] - pb_f[1]) * np.abs(ex)
           + np.abs(pb_q[2]) * d_ev + abs(pb_q[2] - pb_f[2]) * np.abs(ev)
           + 3 * lacc / 2.0 + ls / 2.0 + 4 * EPS * np.abs(s_f))
    dz_q = fp.dead_zone * ls
    sa_f = np.where(np.abs(s_f) <= p.dead_zone, 0.0, s_f)
    ambiguous = np.abs(np.abs(s_f) - p.dead_zone) <= d_s + abs(dz_q - p.dead_zone)
    d_sa = np.where(ambiguous & (p.dead_zone > 0), np.abs(s_f) + d_s, d_s)
    # theta update (eq. 3.10), leakage contraction a = 1 - dt gamma sigma
    gam = p.gamma_diag
    grid = FACC.frac_bits - theta_frac
    d_theta = np.empty((3, n))
    for i in range(3):
        ws_f = w[i] * sa_f
        d_ws = np.abs(w[i]) * d_sa + np.abs(sa_f) * d_w[i] + d_w[i] * d_sa + ls / 2.0
        dtg_q, dtgs_q = fp.dtg[i] * FDTG.lsb, fp.dtgs[i] * FDTGS.lsb
        dtg, dtgs = dt * gam[i], dt * gam[i] * p.sigma_mod
        th0_err = _qerr(fp.theta0[i], lacc, p.theta0[i])
        b = (dtg_q * d_ws + abs(dtg_q - dtg) * np.abs(ws_f) + lacc / 2.0
             + dtgs_q * (th0_err + luse / 2.0) + lacc / 2.0
             + abs(dtgs_q - dtgs) * np.abs(th_pre[i] - p.theta0[i])
             + (2.0 ** (-theta_frac - 1) if grid > 0 else 0.0)
             + 4 * EPS * (np.abs(th_pre[i]) + dtg * np.abs(ws_f)))
        init = th0_err + (2.0 ** (-theta_frac - 1) if grid > 0 else 0.0)
        b[0] += (1.0 - dtgs_q) * init
        d_theta[i] = lfilter([1.0], [1.0, -(1.0 - dtgs_q)], b)
    d_th_pre = np.hstack([np.array([[_qerr(fp.theta0[i], lacc, p.theta0[i])
                                     + (2.0 ** (-theta_frac - 1) if grid > 0 else 0.0)]
                                    for i in range(3)]), d_theta[:, :-1]])
    d_tu = d_th_pre + luse / 2.0
    d_fhat = (np.abs(th_pre) * d_w + np.abs(w) * d_tu + d_tu * d_w).sum(axis=0) + 3 * lw / 2.0
    u_f = rec["u_float"]
    d_u = d_ulin + d_fhat + LSB_F / 2.0 + 8 * EPS * (np.abs(u_f) + 1.0)
    lim_err = abs(fp.force_limit * LSB_F - p.force_limit)
    d_u = d_u + np.where(np.abs(u_f) + d_u >= p.force_limit, lim_err, 0.0)
    return {"u": d_u, "theta": d_theta, "ref": ref, "integral": d_int, "s": d_s}


