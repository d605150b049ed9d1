/* fc.c: the compensator step in integers (C99, stdint only, no floating point, no UB).
 *
 * Mirrored line by line by controller/fixed/step.py (same names, same order, same
 * helpers); formats, shifts (FC_SH_*) and limits come from the generated fc_formats.h,
 * their reasons from controller/fixed/qformat.py. Every product is int32 x int32 -> int64
 * followed by one rounding shift (fc_mul_q); every sum of such products is bounded well
 * below 2^63 (bounds in the comments), and words are saturated back to int32 explicitly.
 */
#include "fc.h"
#include "fc_q.h"
#include "fc_tables.h"

fc_unit_t fc_sin_q30(fc_phase_t phase)
{
    uint32_t quad = phase >> 30;
    uint32_t off = phase & (FC_QUARTER_TURN - 1u);
    uint32_t idx;
    int64_t y0, y;
    if ((quad & 1u) != 0u) {
        off = FC_QUARTER_TURN - off; /* 1 .. 2^30: index up to 1024, the guard makes +1 safe */
    }
    idx = off >> FC_SIN_FRAC_BITS;
    y0 = fc_sin_table[idx];
    y = y0 + fc_rnd((fc_sin_table[idx + 1u] - y0) * (int64_t)(off & FC_SIN_MASK),
                    FC_SIN_FRAC_BITS);
    return (fc_unit_t)((quad & 2u) != 0u ? -y : y);
}

fc_unit_t fc_exp_q30(fc_x_t v, fc_inv_t inv_v0)
{
    int64_t av = v < 0 ? -(int64_t)v : (int64_t)v;
    fc_r_t r = fc_rnd(av * (int64_t)inv_v0, FC_SH_R); /* |av inv_v0| <= 2^62 */
    int64_t idx, y0;
    if (r < 0 || r >= FC_EXP_LIMIT) {
        return 0;
    }
    idx = r >> FC_EXP_FRAC_BITS; /* r >= 0 */
    y0 = fc_exp_table[idx];
    return (fc_unit_t)(y0 + fc_rnd((fc_exp_table[idx + 1] - y0) * (r & FC_EXP_MASK),
                                   FC_EXP_FRAC_BITS));
}

void fc_pe_reference(const fc_params_t *p, fc_phase_t *phase, fc_x_t *xd, fc_x_t *vd,
                     fc_x_t *ad)
{
    int32_t n = p->n_tones < 0 ? 0 : p->n_tones > FC_MAX_TONES ? FC_MAX_TONES : p->n_tones;
    int64_t x = *xd, v = *vd, a = *ad;
    int32_t j;
    for (j = 0; j < n; j++) { /* |sum| < 2^31 (1 + FC_MAX_TONES) */
        fc_phase_t ph = phase[j];
        fc_unit_t sn = fc_sin_q30(ph);
        fc_unit_t cs = fc_sin_q30(ph + FC_QUARTER_TURN);
        x += fc_mul_q(p->pe_amp_x[j], sn, FC_SH_PE);
        v += fc_mul_q(p->pe_amp_v[j], cs, FC_SH_PE);
        a -= fc_mul_q(p->pe_amp_a[j], sn, FC_SH_PE);
        phase[j] = ph + p->pe_inc[j]; /* unsigned: wraps modulo one turn */
    }
    *xd = fc_sat_s32(x);
    *vd = fc_sat_s32(v);
    *ad = fc_sat_s32(a);
}

void fc_init(const fc_params_t *p, fc_state_t *s)
{
    int i;
    s->integ = 0;
    for (i = 0; i < 3; i++) {
        s->theta[i] = fc_clamp64(p->theta0[i], FC_ACC_MIN, FC_ACC_MAX);
    }
    for (i = 0; i < FC_MAX_TONES; i++) {
        s->phase[i] = p->pe_phase0[i];
    }
}

void fc_step(const fc_params_t *p, fc_state_t *s, const fc_input_t *in, fc_output_t *out)
{
    fc_acc_t integ, th[3], nxt[3], t0, t;
    int64_t s64, abs_s, d, lim, u;
    fc_wide_t u_lin, f_hat;
    fc_x_t xd, vd, ad, ex, ev;
    fc_use_t i_use, t_use[3], dth0;
    fc_unit_t w1, w2;
    fc_s_t sv, sa, ws[3];
    int i;

    /* state words into range: a corrupted state cannot overflow anything below */
    integ = fc_clamp64(s->integ, FC_ACC_MIN, FC_ACC_MAX);
    for (i = 0; i < 3; i++) {
        th[i] = fc_clamp64(s->theta[i], FC_ACC_MIN, FC_ACC_MAX);
    }

    /* reference + p.e. */
    xd = in->xd;
    vd = in->vd;
    ad = in->ad;
    fc_pe_reference(p, s->phase, &xd, &vd, &ad);
    ex = fc_sat_s32((int64_t)xd - in->x);
    ev = fc_sat_s32((int64_t)vd - in->v);

    /* error integral: |integ| <= 2^47, |dt ex| <= 2^50 */
    integ = fc_clamp64(integ + fc_mul_q(p->dt, ex, FC_SH_INTEG), FC_ACC_MIN, FC_ACC_MAX);
    i_use = fc_sat_s32(fc_rnd(integ, FC_ACC_USE_SHIFT));

    /* uL (eq. 2.17), Q31.32: terms <= 2^42, 2^54, 2^54, 2^51 */
    u_lin = fc_asl(ad, FC_SH_AD) + fc_mul_q(p->kd, ev, FC_SH_GAIN_X)
          + fc_mul_q(p->kp, ex, FC_SH_GAIN_X) + fc_mul_q(p->ki, i_use, FC_SH_GAIN_I);

    /* regression vector (eq. 3.4) */
    w1 = (fc_unit_t)fc_clamp64(fc_mul_q(in->v, p->inv_vc, FC_SH_SAT), -FC_ONE_Q30, FC_ONE_Q30);
    w2 = (fc_unit_t)fc_mul_q(w1, fc_exp_q30(in->v, p->inv_v0), FC_Q_UNIT);

    /* F_hat = theta_k . w (eq. 3.5), Q31.32: terms <= 2^49, 2^39, 2^39 */
    for (i = 0; i < 3; i++) {
        t_use[i] = fc_sat_s32(fc_rnd(th[i], FC_ACC_USE_SHIFT));
    }
    f_hat = fc_mul_q(t_use[0], in->v, FC_SH_FHAT_V) + fc_mul_q(t_use[1], w1, FC_SH_FHAT_W)
          + fc_mul_q(t_use[2], w2, FC_SH_FHAT_W);

    /* s = b_e^T P e (eq. 3.10), Q.40: terms <= 2^55, 2^58, 2^58 */
    s64 = fc_mul_q(p->pb[0], i_use, FC_SH_S_I) + fc_mul_q(p->pb[1], ex, FC_SH_S_X)
        + fc_mul_q(p->pb[2], ev, FC_SH_S_X);
    sv = fc_sat_s32(fc_rnd(s64, FC_SH_S));
    abs_s = sv < 0 ? -(int64_t)sv : (int64_t)sv;
    sa = abs_s <= (int64_t)p->dead_zone ? 0 : sv;

    /* adaptive law (eq. 3.10), forward Euler, leakage, projection: |th| <= 2^47,
     * |dtg ws| <= 2^48, |dtgs dth0| <= 2^47 */
    ws[0] = fc_sat_s32(fc_mul_q(in->v, sa, FC_SH_WS_V));
    ws[1] = fc_sat_s32(fc_mul_q(w1, sa, FC_SH_WS_W));
    ws[2] = fc_sat_s32(fc_mul_q(w2, sa, FC_SH_WS_W));
    for (i = 0; i < 3; i++) {
        t0 = fc_clamp64(p->theta0[i], FC_ACC_MIN, FC_ACC_MAX);
        dth0 = fc_sat_s32(fc_rnd(th[i] - t0, FC_ACC_USE_SHIFT));
        d = fc_mul_q(p->dtg[i], ws[i], FC_SH_DTH) - fc_mul_q(p->dtgs[i], dth0, FC_SH_LEAK);
        t = th[i] + d;
        if (p->projection != 0) {
            t = fc_clamp64(t, p->theta_lo, p->theta_hi);
        }
        nxt[i] = fc_clamp64(t, FC_ACC_MIN, FC_ACC_MAX);
    }

    /* command: one rounding to Q15.16, symmetric limit */
    lim = fc_clamp64(p->force_limit, 0, INT32_MAX);
    u = fc_clamp64(fc_rnd(u_lin + f_hat, FC_SH_OUT), -lim, lim);
    out->force = (fc_f_t)u;
    out->f_hat = fc_sat_s32(fc_rnd(f_hat, FC_SH_OUT));
    out->s = sv;

    s->integ = integ;
    for (i = 0; i < 3; i++) {
        s->theta[i] = nxt[i];
    }
}
