/*
 * The plant's stiff integrator, written once: ROS3P for the unit mass with the thesis'
 * dynamic friction (eq. 2.1-2.4) over ROS3P_LANES scenarios in flight. The one-scenario
 * stepper (_lugre.c) includes it at width 1, the batched one (_lugre_batch.c) at width 8.
 * Per lane every operation is the same, in the same order, with the same libm calls, so a
 * scenario's results depend neither on the width nor on its neighbours (bit-identical).
 *
 * ROS3P (Lang & Verwer 2001): 3-stage, order 3, L-stable Rosenbrock method with an
 * embedded order-2 solution for step-size control, using the exact Jacobian. The state is
 * y = (x, v, z, ua); ua is the first-order actuator output (absent when wa == 0, then the
 * commanded force acts directly). The force command is constant over one call (ZOH).
 * The linear solves are closed-form: ua is upstream of (v, z), x is downstream of v.
 *
 * The time dependence (alpha1(t) of chapter 5.3, 0.1 rad/s) enters f only; its dF/dt
 * term is omitted from the stages (negligible at that rate, measured in the tests).
 *
 * Lanes: every round computes one trial step for every lane (written over lanes so that
 * the independent chains overlap and the compiler can use vector units), then each lane
 * accepts or rejects its own step and proposes its own next h. A lane that has finished
 * its period (or diverged) writes its scenario back and takes the next one, so a stiff
 * scenario occupies its lane for more rounds without holding the others back.
 *
 * The arrays of ros3p_advance (layouts in ros3p_layout.h, generated from layout.py):
 *   q        N x ROS3P_NPARAMS doubles, one packed parameter set per scenario
 *   s        ROS3P_NSTATE x N doubles: rows x, v, z, ua, h
 *   status   N int8: 0 running; 1 diverged (left as it is from then on)
 *
 * The including file defines ROS3P_LANES first.
 */
#ifndef ROS3P_H
#define ROS3P_H

#ifndef ROS3P_LANES
#error "define ROS3P_LANES (scenarios in flight) before including ros3p.h"
#endif

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include "ros3p_layout.h"

#define NL ROS3P_LANES
#define ROS3P_HMIN 1e-12 /* a step this small is accepted whatever its error */

/* lane_rhs, lane_solve and lane_load are called, not inlined: inlined into the round loop
   of ros3p_advance (as `static inline` lets GCC -O3 do) the batch ran 15 % slower
   (N = 1024 scenarios, 8 lanes). */

/* ROS3P coefficients (Hairer-Wanner form: G = 1/(h gamma) - J). */
static const double GAM = 7.886751345948129e-01;
static const double A21 = 1.267949192431123;
static const double C21 = -1.607695154586736;
static const double C31 = -3.464101615137755;
static const double C32 = -1.732050807568877;
static const double M1 = 2.0, M2 = 5.773502691896258e-01, M3 = 4.226497308103742e-01;
static const double ME1 = 2.113248654051871, ME2 = 1.0, ME3 = 4.226497308103742e-01;

/* fmax and fmin as C99 defines them (a NaN argument loses), inline: the library calls
   are not inlined without -ffinite-math-only. The arguments here are never zeros of
   opposite signs, where C leaves the choice open. */
static inline double max_(double a, double b)
{
    return isnan(a) ? b : (isnan(b) ? a : (a > b ? a : b));
}

static inline double min_(double a, double b)
{
    return isnan(a) ? b : (isnan(b) ? a : (a < b ? a : b));
}

/* One parameter set per lane: a row of NL per field of ros3p_layout.h, and the two flags
   as ints (tested in every right-hand side). */
typedef struct {
#define X(name, index) double name[NL];
    ROS3P_PARAMS(X)
#undef X
    int is_lugre[NL], is_lorentz[NL];
} lane_params_t;

/* Lane l takes the packed parameter set q (ROS3P_NPARAMS doubles). */
static inline void lane_set_params(lane_params_t *P, int l, const double *q)
{
#define X(name, index) P->name[l] = q[index];
    ROS3P_PARAMS(X)
#undef X
    P->is_lugre[l] = P->lugre[l] != 0.0;
    P->is_lorentz[l] = P->lorentz[l] != 0.0;
}

/* phi(v) = sigma0 h(v) / g(v, t) of every lane (eq. 2.4), and its slope in v if dphi. */
static inline void lane_phi(const lane_params_t *P, const double *v, const double *tt,
                            double *phi, double *dphi)
{
    double a[NL], dh[NL], r[NL], shape[NL], c1[NL];
    for (int l = 0; l < NL; l++) {
        a[l] = fabs(v[l]);
        dh[l] = (v[l] > 0.0) ? 1.0 : (v[l] < 0.0 ? -1.0 : 0.0);
        if (!P->is_lugre[l] && a[l] <= P->vc[l]) { a[l] = P->vc[l]; dh[l] = 0.0; }
        r[l] = v[l] / P->v0[l];
    }
    for (int l = 0; l < NL; l++) {  /* the libm calls, lane by lane */
        shape[l] = P->is_lorentz[l] ? 0.0 : exp(-r[l] * r[l]);
        c1[l] = (P->a1amp[l] != 0.0) ? cos(P->a1w[l] * tt[l]) : 0.0;
    }
    for (int l = 0; l < NL; l++) {
        double dshape;
        if (P->is_lorentz[l]) {
            double q = 1.0 / (1.0 + r[l] * r[l]);
            shape[l] = q;
            dshape = -2.0 * r[l] / P->v0[l] * q * q;
        } else {
            dshape = -2.0 * r[l] / P->v0[l] * shape[l];
        }
        double a1 = P->alpha1[l] + (P->a1amp[l] != 0.0 ? P->a1amp[l] * c1[l] : 0.0);
        double g = P->alpha0[l] + a1 * shape[l], dg = a1 * dshape;
        phi[l] = P->sigma0[l] * a[l] / g;
        if (dphi) dphi[l] = P->sigma0[l] * (dh[l] * g - a[l] * dg) / (g * g);
    }
}

/* Lane l's friction force F = sigma0 z + sigma1 dz/dt + b v, and dz/dt = v - phi z in
   *zd (eq. 2.4; the operations of plant_emulator.plant.friction.friction_force). */
static inline double lane_friction(const lane_params_t *P, int l, double v, double z,
                                   double phi, double *zd)
{
    *zd = v - phi * z;
    return P->sigma0[l] * z + P->sigma1[l] * *zd + P->b[l] * v;
}

/* f = dy/dt of every lane at its time tt (eq. 2.1-2.4), with phi (and dphi if given). */
static void lane_rhs(const lane_params_t *P, double y[4][NL], const double *u,
                     const double *tt, double f[4][NL], double *phi, double *dphi)
{
    lane_phi(P, y[1], tt, phi, dphi);
    for (int l = 0; l < NL; l++) {
        double force = (P->wa[l] > 0.0) ? y[3][l] : u[l];
        double zd, fr = lane_friction(P, l, y[1][l], y[2][l], phi[l], &zd);
        f[0][l] = y[1][l];
        f[1][l] = (force - fr) / P->m[l];
        f[2][l] = zd;
        f[3][l] = (P->wa[l] > 0.0) ? P->wa[l] * (u[l] - y[3][l]) : 0.0;
    }
}

/* G = I/(h gam) - J of every lane, for the plant's Jacobian structure. */
typedef struct { double d[NL], jvv[NL], jvz[NL], jzv[NL], jzz[NL], det[NL], jvu[NL],
                 wa[NL]; } lane_lin_t;

/* Solve G k = r in every lane. */
static void lane_solve(const lane_lin_t *L, double r[4][NL], double k[4][NL])
{
    for (int l = 0; l < NL; l++) {
        /* ua row: (d + wa) k3 = r3 */
        double k3 = (L->wa[l] > 0.0) ? r[3][l] / (L->d[l] + L->wa[l]) : 0.0;
        double rv = r[1][l] + L->jvu[l] * k3;
        /* 2x2 [(d - jvv), -jvz; -jzv, (d - jzz)] */
        double a = L->d[l] - L->jvv[l], bb = -L->jvz[l], c = -L->jzv[l];
        double dd = L->d[l] - L->jzz[l];
        double kv = (dd * rv - bb * r[2][l]) / L->det[l];
        double kz = (a * r[2][l] - c * rv) / L->det[l];
        k[0][l] = (r[0][l] + kv) / L->d[l];
        k[1][l] = kv; k[2][l] = kz; k[3][l] = k3;
    }
}

/* One ROS3P step of size h[l] from y at time t[l] in every lane: y1 and the error norm. */
static inline void lane_step(const lane_params_t *P, double y[4][NL], const double *u,
                             const double *t, const double *h, double y1[4][NL], double *err)
{
    double f[4][NL], phi[NL], dphi[NL], r[4][NL], k1[4][NL], k2[4][NL], k3[4][NL];
    double y2[4][NL], t2[NL];
    const double *atol[4] = {P->atol_x, P->atol_v, P->atol_z, P->atol_ua};
    lane_lin_t L;
    lane_rhs(P, y, u, t, f, phi, dphi);
    for (int l = 0; l < NL; l++) {
        L.d[l] = 1.0 / (h[l] * GAM);
        L.jzv[l] = 1.0 - dphi[l] * y[2][l];
        L.jzz[l] = -phi[l];
        L.jvv[l] = -(P->sigma1[l] * L.jzv[l] + P->b[l]) / P->m[l];
        L.jvz[l] = -(P->sigma0[l] - P->sigma1[l] * phi[l]) / P->m[l];
        L.jvu[l] = (P->wa[l] > 0.0) ? 1.0 / P->m[l] : 0.0;
        L.wa[l] = P->wa[l];
        L.det[l] = (L.d[l] - L.jvv[l]) * (L.d[l] - L.jzz[l]) - L.jvz[l] * L.jzv[l];
    }
    lane_solve(&L, f, k1);
    for (int i = 0; i < 4; i++)
        for (int l = 0; l < NL; l++) y2[i][l] = y[i][l] + A21 * k1[i][l];
    for (int l = 0; l < NL; l++) t2[l] = t[l] + A21 * GAM * h[l];
    lane_rhs(P, y2, u, t2, f, phi, NULL);  /* f(Y2); Y3 = Y2 for ROS3P */
    for (int i = 0; i < 4; i++)
        for (int l = 0; l < NL; l++) r[i][l] = f[i][l] + C21 / h[l] * k1[i][l];
    lane_solve(&L, r, k2);
    for (int i = 0; i < 4; i++)
        for (int l = 0; l < NL; l++)
            r[i][l] = f[i][l] + (C31 * k1[i][l] + C32 * k2[i][l]) / h[l];
    lane_solve(&L, r, k3);
    for (int l = 0; l < NL; l++) err[l] = 0.0;
    for (int i = 0; i < 4; i++) {
        for (int l = 0; l < NL; l++) {
            y1[i][l] = y[i][l] + M1 * k1[i][l] + M2 * k2[i][l] + M3 * k3[i][l];
            double e = (M1 - ME1) * k1[i][l] + (M2 - ME2) * k2[i][l] + (M3 - ME3) * k3[i][l];
            double sc = atol[i][l] + P->rtol[l] * max_(fabs(y[i][l]), fabs(y1[i][l]));
            double q = fabs(e) / sc;
            if (q > err[l]) err[l] = q;
        }
    }
}

/* N scenarios over one period [t0, t0 + dt], and the scenario each lane holds. */
typedef struct {
    ptrdiff_t n, next;
    const double *q, *u;
    double *s;
    int64_t *steps, *rej;
    int8_t *status;
    double t0, dt, tend;
    long diverged;
    lane_params_t P;
    ptrdiff_t j[NL];  /* the lane's scenario; -1: idle */
    double y[4][NL], t[NL], hprop[NL], u_l[NL];
    long ns[NL], nr[NL];
} ros3p_batch_t;

#define ROS3P_ROW(B, row, j) ((B)->s[(row) * (B)->n + (j)])

static inline void lane_store(ros3p_batch_t *B, int l, int diverged)
{
    ptrdiff_t j = B->j[l];
    ROS3P_ROW(B, ROS3P_S_X, j) = B->y[0][l];
    ROS3P_ROW(B, ROS3P_S_V, j) = B->y[1][l];
    ROS3P_ROW(B, ROS3P_S_Z, j) = B->y[2][l];
    /* no lag: ua is the command */
    ROS3P_ROW(B, ROS3P_S_UA, j) = (B->P.wa[l] > 0.0) ? B->y[3][l] : B->u[j];
    if (!diverged) ROS3P_ROW(B, ROS3P_S_H, j) = B->hprop[l];
    B->steps[j] += B->ns[l];
    B->rej[j] += B->nr[l];
    if (diverged) { B->status[j] = 1; B->diverged++; }
}

/* Put the next running scenario into lane l; 0 if none is left. */
static int lane_load(ros3p_batch_t *B, int l)
{
    for (;;) {
        while (B->next < B->n && B->status[B->next]) B->next++;
        if (B->next >= B->n) { B->j[l] = -1; return 0; }
        ptrdiff_t j = B->next++;
        lane_set_params(&B->P, l, B->q + j * ROS3P_NPARAMS);
        B->j[l] = j;
        B->y[0][l] = ROS3P_ROW(B, ROS3P_S_X, j);
        B->y[1][l] = ROS3P_ROW(B, ROS3P_S_V, j);
        B->y[2][l] = ROS3P_ROW(B, ROS3P_S_Z, j);
        B->y[3][l] = ROS3P_ROW(B, ROS3P_S_UA, j);
        B->u_l[l] = B->u[j];
        B->t[l] = B->t0;
        double h = ROS3P_ROW(B, ROS3P_S_H, j);
        B->hprop[l] = (h > 0.0 && h < B->dt) ? h : B->dt;
        B->ns[l] = 0; B->nr[l] = 0;
        if (B->t0 < B->tend) return 1;
        lane_store(B, l, 0);  /* dt below the resolution of t: an empty period */
    }
}

/* The step-size control of lane l after its trial step (y1, err) of size hs: accept or
   reject it and propose the next h. Returns 1 at the period's end, -1 if the scenario
   diverged (either way it is stored), else 0. */
static inline int lane_control(ros3p_batch_t *B, int l, double y1[4][NL], double err,
                               double hs, int last)
{
    double fac = (err > 0.0) ? 0.9 * pow(err, -1.0 / 3.0) : 5.0;
    fac = min_(5.0, max_(0.2, fac));
    int done = 0;
    if (err <= 1.0 || hs <= ROS3P_HMIN) {
        for (int i = 0; i < 4; i++) B->y[i][l] = y1[i][l];
        B->t[l] = last ? B->tend : B->t[l] + hs;
        B->ns[l]++;
        /* a step clipped to the period end keeps the larger proposal */
        B->hprop[l] = last ? max_(B->hprop[l], hs * fac) : hs * fac;
        done = last;
    } else {
        B->nr[l]++;
        B->hprop[l] = hs * fac;
    }
    B->hprop[l] = min_(B->hprop[l], B->dt);
    int bad = !isfinite(B->y[1][l]) || !isfinite(B->y[2][l]);
    if (bad || done) lane_store(B, l, bad);
    return bad ? -1 : done;
}

/* Advance the n scenarios (arrays above) over [t0, t0 + dt] with their force u held, each
   with its own adaptive steps; returns how many diverged. */
static inline long ros3p_advance(ptrdiff_t n, const double *q, double *s, const double *u,
                                 double t0, double dt, int64_t *steps, int64_t *rej,
                                 int8_t *status)
{
    ros3p_batch_t B;
    memset(&B, 0, sizeof B);
    B.n = n; B.q = q; B.s = s; B.u = u;
    B.steps = steps; B.rej = rej; B.status = status;
    B.t0 = t0; B.dt = dt; B.tend = t0 + dt;
    int active = 0, first = -1;
    for (int l = 0; l < NL; l++)
        if (lane_load(&B, l)) { active++; if (first < 0) first = l; }
    if (!active) return B.diverged;
    for (int l = 0; l < NL; l++) {  /* idle lanes compute on a copy of a live one */
        if (B.j[l] >= 0) continue;
        for (int i = 0; i < 4; i++) B.y[i][l] = B.y[i][first];
        lane_set_params(&B.P, l, q + B.j[first] * ROS3P_NPARAMS);
        B.t[l] = B.t[first]; B.hprop[l] = B.hprop[first]; B.u_l[l] = B.u_l[first];
    }
    const double tend = B.tend;
    double hs[NL], y1[4][NL], err[NL];
    int last[NL];
    while (active) {
        for (int l = 0; l < NL; l++) {
            hs[l] = B.hprop[l];
            last[l] = 0;
            if (B.t[l] + hs[l] >= tend - 1e-12 * dt) { hs[l] = tend - B.t[l]; last[l] = 1; }
        }
        lane_step(&B.P, B.y, B.u_l, B.t, hs, y1, err);
        for (int l = 0; l < NL; l++) {
            if (B.j[l] < 0) continue;
            int done = lane_control(&B, l, y1, err[l], hs[l], last[l]);
            if (done && !lane_load(&B, l)) {
                active--;  /* idle from now on: keeps computing on its last values */
                B.t[l] = t0;
                if (done < 0) for (int i = 0; i < 4; i++) B.y[i][l] = 0.0;
            }
        }
    }
    return B.diverged;
}

/* The friction force of every one of the n scenarios at time t (eq. 2.4), into out. */
static inline void ros3p_friction(ptrdiff_t n, const double *q, const double *s, double t,
                                  double *out)
{
    lane_params_t P;
    double v[NL], z[NL], tt[NL], phi[NL];
    for (ptrdiff_t j0 = 0; j0 < n; j0 += NL) {
        for (int l = 0; l < NL; l++) {
            ptrdiff_t j = (j0 + l < n) ? j0 + l : j0;  /* past the end: a copy of j0 */
            lane_set_params(&P, l, q + j * ROS3P_NPARAMS);
            v[l] = s[ROS3P_S_V * n + j];
            z[l] = s[ROS3P_S_Z * n + j];
            tt[l] = t;
        }
        lane_phi(&P, v, tt, phi, NULL);
        for (int l = 0; l < NL && j0 + l < n; l++) {
            double zd;
            out[j0 + l] = lane_friction(&P, l, v[l], z[l], phi[l], &zd);
        }
    }
}

#endif
