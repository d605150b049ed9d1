/*
 * ROS3P stepper core for the unit mass with the thesis' dynamic friction (eq. 2.4), shared
 * by the one-scenario stepper (_lugre.c) and the batched one (_lugre_batch.c), so both run
 * the same operations in the same order (bit-identical results).
 *
 * ROS3P (Lang & Verwer 2001): 3-stage, order 3, L-stable Rosenbrock method with an
 * embedded order-2 solution for step-size control, using the exact Jacobian. The state is
 * y = (x, v, z, ua); ua is the first-order actuator output (absent when wa == 0, then the
 * commanded force acts directly). The force command is constant over one call (ZOH).
 * The linear solves are closed-form: ua is upstream of (v, z), x is downstream of v.
 *
 * The time dependence (alpha1(t) of chapter 5.3, 0.1 rad/s) enters f only; its dF/dt
 * term is omitted from the stages (negligible at that rate, measured in the tests).
 */
#ifndef ROS3P_H
#define ROS3P_H

#include <math.h>

/* Number of doubles of one packed parameter set (the order of params_t's fields up to
   atol_ua; plant_emulator.plant.stepper packs them in this order). */
#define ROS3P_NPARAMS 18

typedef struct {
    double m, alpha0, alpha1, v0, b, sigma0, sigma1, vc;
    int lugre, lorentz;
    double a1amp, a1w, wa;
    double rtol, atol_x, atol_v, atol_z, atol_ua, hmin;
} params_t;

/* ROS3P coefficients (Hairer-Wanner form: G = 1/(h gamma) - J). */
static const double GAM = 7.886751345948129e-01;
static const double A21 = 1.267949192431123;
static const double C21 = -1.607695154586736;
static const double C31 = -3.464101615137755;
static const double C32 = -1.732050807568877;
static const double M1 = 2.0, M2 = 5.773502691896258e-01, M3 = 4.226497308103742e-01;
static const double ME1 = 2.113248654051871, ME2 = 1.0, ME3 = 4.226497308103742e-01;

/* phi(v) = sigma0 h(v) / g(v, t) and its derivative in v. */
static inline void phi_and_slope(const params_t *p, double v, double t, double *phi, double *dphi)
{
    double a = fabs(v), dh = (v > 0.0) ? 1.0 : (v < 0.0 ? -1.0 : 0.0);
    if (!p->lugre && a <= p->vc) { a = p->vc; dh = 0.0; }
    double r = v / p->v0, shape, dshape;
    if (p->lorentz) {
        double q = 1.0 / (1.0 + r * r);
        shape = q;
        dshape = -2.0 * r / p->v0 * q * q;
    } else {
        shape = exp(-r * r);
        dshape = -2.0 * r / p->v0 * shape;
    }
    double a1 = p->alpha1 + (p->a1amp != 0.0 ? p->a1amp * cos(p->a1w * t) : 0.0);
    double g = p->alpha0 + a1 * shape, dg = a1 * dshape;
    *phi = p->sigma0 * a / g;
    *dphi = p->sigma0 * (dh * g - a * dg) / (g * g);
}

static inline void rhs(const params_t *p, const double *y, double u, double t, double *f,
                double *phi_out, double *dphi_out)
{
    double phi, dphi;
    phi_and_slope(p, y[1], t, &phi, &dphi);
    double force = (p->wa > 0.0) ? y[3] : u;
    double zd = y[1] - phi * y[2];
    double fr = p->sigma0 * y[2] + p->sigma1 * zd + p->b * y[1];
    f[0] = y[1];
    f[1] = (force - fr) / p->m;
    f[2] = zd;
    f[3] = (p->wa > 0.0) ? p->wa * (u - y[3]) : 0.0;
    if (phi_out) { *phi_out = phi; *dphi_out = dphi; }
}

/* Solve (I/(h gam) - J) k = r for the plant's Jacobian structure. */
typedef struct { double d, jvv, jvz, jzv, jzz, det, jvu, wa, m; } lin_t;

static inline void solve(const lin_t *L, const double *r, double *k)
{
    /* ua row: (d + wa) k3 = r3 */
    double k3 = (L->wa > 0.0) ? r[3] / (L->d + L->wa) : 0.0;
    double rv = r[1] + L->jvu * k3;
    /* 2x2 [(d - jvv), -jvz; -jzv, (d - jzz)] */
    double a = L->d - L->jvv, bb = -L->jvz, c = -L->jzv, dd = L->d - L->jzz;
    double kv = (dd * rv - bb * r[2]) / L->det;
    double kz = (a * r[2] - c * rv) / L->det;
    k[0] = (r[0] + kv) / L->d;
    k[1] = kv; k[2] = kz; k[3] = k3;
}

/* One ROS3P step of size h from y at time t; writes y1 and returns the error norm. */
static inline double ros3p_step(const params_t *p, const double *y, double u, double t, double h,
                         double *y1)
{
    double f[4], phi, dphi, r[4], k1[4], k2[4], k3[4], y2[4];
    rhs(p, y, u, t, f, &phi, &dphi);
    lin_t L;
    L.d = 1.0 / (h * GAM);
    L.m = p->m;
    L.jzv = 1.0 - dphi * y[2];
    L.jzz = -phi;
    L.jvv = -(p->sigma1 * L.jzv + p->b) / p->m;
    L.jvz = -(p->sigma0 - p->sigma1 * phi) / p->m;
    L.jvu = (p->wa > 0.0) ? 1.0 / p->m : 0.0;
    L.wa = p->wa;
    L.det = (L.d - L.jvv) * (L.d - L.jzz) - L.jvz * L.jzv;
    solve(&L, f, k1);
    for (int i = 0; i < 4; i++) y2[i] = y[i] + A21 * k1[i];
    rhs(p, y2, u, t + A21 * GAM * h, f, NULL, NULL);  /* f(Y2); Y3 = Y2 for ROS3P */
    for (int i = 0; i < 4; i++) r[i] = f[i] + C21 / h * k1[i];
    solve(&L, r, k2);
    for (int i = 0; i < 4; i++) r[i] = f[i] + (C31 * k1[i] + C32 * k2[i]) / h;
    solve(&L, r, k3);
    double atol[4] = {p->atol_x, p->atol_v, p->atol_z, p->atol_ua};
    double err = 0.0;
    for (int i = 0; i < 4; i++) {
        y1[i] = y[i] + M1 * k1[i] + M2 * k2[i] + M3 * k3[i];
        double e = (M1 - ME1) * k1[i] + (M2 - ME2) * k2[i] + (M3 - ME3) * k3[i];
        double sc = atol[i] + p->rtol * fmax(fabs(y[i]), fabs(y1[i]));
        double q = fabs(e) / sc;
        if (q > err) err = q;
    }
    return err;
}

/* Advance over [t, t + dt] with adaptive steps; *h is the step proposal in and out. */
static inline int advance(const params_t *p, double *y, double u, double t, double dt, double *h,
                   long *nsteps, long *nrejected)
{
    const double tend = t + dt;
    double hprop = (*h > 0.0 && *h < dt) ? *h : dt, y1[4];
    while (t < tend) {
        double hs = hprop;
        int last = 0;
        if (t + hs >= tend - 1e-12 * dt) { hs = tend - t; last = 1; }
        double err = ros3p_step(p, y, u, t, hs, y1);
        double fac = (err > 0.0) ? 0.9 * pow(err, -1.0 / 3.0) : 5.0;
        fac = fmin(5.0, fmax(0.2, fac));
        if (err <= 1.0 || hs <= p->hmin) {
            for (int i = 0; i < 4; i++) y[i] = y1[i];
            t = last ? tend : t + hs;
            (*nsteps)++;
            /* a step clipped to the period end keeps the larger proposal */
            hprop = last ? fmax(hprop, hs * fac) : hs * fac;
        } else {
            (*nrejected)++;
            hprop = hs * fac;
        }
        hprop = fmin(hprop, dt);
        if (!isfinite(y[1]) || !isfinite(y[2])) return -1;
    }
    *h = hprop;
    return 0;
}

/* params_t from ROS3P_NPARAMS packed doubles (lugre, lorentz as 0.0 / 1.0). */
static inline void unpack_params(const double *q, params_t *p)
{
    p->m = q[0]; p->alpha0 = q[1]; p->alpha1 = q[2]; p->v0 = q[3]; p->b = q[4];
    p->sigma0 = q[5]; p->sigma1 = q[6]; p->vc = q[7];
    p->lugre = q[8] != 0.0; p->lorentz = q[9] != 0.0;
    p->a1amp = q[10]; p->a1w = q[11]; p->wa = q[12];
    p->rtol = q[13]; p->atol_x = q[14]; p->atol_v = q[15]; p->atol_z = q[16];
    p->atol_ua = q[17];
    p->hmin = 1e-12;
}

#endif
