/*
 * The plant's stiff integrator over N scenarios at once (issue 11): every scenario has its
 * own parameters, state and step-size proposal h, and is advanced over the control period
 * by the same ROS3P code as the one-scenario stepper (ros3p.h), with its own error control:
 * it accepts and rejects its own steps, so a stiff member takes more internal steps without
 * changing or slowing the others. Arrays come through the buffer protocol (float64 and
 * int64, C order; plant_emulator.plant.batch_stepper checks them); the GIL is released.
 *
 *   params   N x ROS3P_NPARAMS doubles (the packing of plant_emulator.plant.stepper.Plant)
 *   state    5 x N doubles: rows x, v, z, ua, h
 *   status   N int8: 0 running; 1 diverged (left as it is from then on)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include "ros3p.h"

static int check_len(const Py_buffer *b, Py_ssize_t n, const char *name)
{
    if (b->len != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, n);
        return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------------- lanes
 * NL scenarios are in flight at once, one per lane, each at its own place in its period:
 * every round computes one trial ROS3P step for every lane (the arithmetic of ros3p_step,
 * written over lanes so that the independent chains overlap and the compiler can use
 * vector units), then each lane accepts or rejects its own step and proposes its own next
 * h exactly as advance() does. A lane that has finished its period (or diverged) writes
 * its scenario back and takes the next one, so a stiff scenario occupies one lane for
 * more rounds without holding the others back. Per lane, every operation is the scalar
 * code's, in its order, with the same libm calls: results are bit-identical to advance().
 */
#define NL 8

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

typedef struct {
    double m[NL], alpha0[NL], alpha1[NL], v0[NL], b[NL], sigma0[NL], sigma1[NL], vc[NL];
    int lugre[NL], lorentz[NL];
    double a1amp[NL], a1w[NL], wa[NL], rtol[NL], atol[4][NL], hmin[NL];
} lane_params_t;

static void lane_set_params(lane_params_t *P, int l, const params_t *p)
{
    P->m[l] = p->m; P->alpha0[l] = p->alpha0; P->alpha1[l] = p->alpha1; P->v0[l] = p->v0;
    P->b[l] = p->b; P->sigma0[l] = p->sigma0; P->sigma1[l] = p->sigma1; P->vc[l] = p->vc;
    P->lugre[l] = p->lugre; P->lorentz[l] = p->lorentz; P->a1amp[l] = p->a1amp;
    P->a1w[l] = p->a1w; P->wa[l] = p->wa; P->rtol[l] = p->rtol;
    P->atol[0][l] = p->atol_x; P->atol[1][l] = p->atol_v; P->atol[2][l] = p->atol_z;
    P->atol[3][l] = p->atol_ua; P->hmin[l] = p->hmin;
}

/* rhs() and phi_and_slope() of ros3p.h over lanes; tt is each lane's time. */
static void lane_rhs(const lane_params_t *P, double y[4][NL], const double *u,
                     const double *tt, double f[4][NL], double *phi, double *dphi)
{
    double a[NL], dh[NL], r[NL], shape[NL], dshape[NL], c1[NL];
    for (int l = 0; l < NL; l++) {
        double v = y[1][l];
        a[l] = fabs(v);
        dh[l] = (v > 0.0) ? 1.0 : (v < 0.0 ? -1.0 : 0.0);
        if (!P->lugre[l] && a[l] <= P->vc[l]) { a[l] = P->vc[l]; dh[l] = 0.0; }
        r[l] = v / P->v0[l];
    }
    for (int l = 0; l < NL; l++) {  /* the libm calls, lane by lane */
        shape[l] = P->lorentz[l] ? 0.0 : exp(-r[l] * r[l]);
        c1[l] = (P->a1amp[l] != 0.0) ? cos(P->a1w[l] * tt[l]) : 0.0;
    }
    for (int l = 0; l < NL; l++) {
        if (P->lorentz[l]) {
            double q = 1.0 / (1.0 + r[l] * r[l]);
            shape[l] = q;
            dshape[l] = -2.0 * r[l] / P->v0[l] * q * q;
        } else {
            dshape[l] = -2.0 * r[l] / P->v0[l] * shape[l];
        }
        double a1 = P->alpha1[l] + (P->a1amp[l] != 0.0 ? P->a1amp[l] * c1[l] : 0.0);
        double g = P->alpha0[l] + a1 * shape[l], dg = a1 * dshape[l];
        double ph = P->sigma0[l] * a[l] / g;
        if (dphi) dphi[l] = P->sigma0[l] * (dh[l] * g - a[l] * dg) / (g * g);
        if (phi) phi[l] = ph;
        double force = (P->wa[l] > 0.0) ? y[3][l] : u[l];
        double zd = y[1][l] - ph * y[2][l];
        double fr = P->sigma0[l] * y[2][l] + P->sigma1[l] * zd + P->b[l] * y[1][l];
        f[0][l] = y[1][l];
        f[1][l] = (force - fr) / P->m[l];
        f[2][l] = zd;
        f[3][l] = (P->wa[l] > 0.0) ? P->wa[l] * (u[l] - y[3][l]) : 0.0;
    }
}

typedef struct { double d[NL], jvv[NL], jvz[NL], jzv[NL], jzz[NL], det[NL], jvu[NL],
                 wa[NL]; } lane_lin_t;

/* solve() of ros3p.h over lanes. */
static void lane_solve(const lane_lin_t *L, double r[4][NL], double k[4][NL])
{
    for (int l = 0; l < NL; l++) {
        double k3 = (L->wa[l] > 0.0) ? r[3][l] / (L->d[l] + L->wa[l]) : 0.0;
        double rv = r[1][l] + L->jvu[l] * k3;
        double a = L->d[l] - L->jvv[l], bb = -L->jvz[l], c = -L->jzv[l];
        double dd = L->d[l] - L->jzz[l];
        double kv = (dd * rv - bb * r[2][l]) / L->det[l];
        double kz = (a * r[2][l] - c * rv) / L->det[l];
        k[0][l] = (r[0][l] + kv) / L->d[l];
        k[1][l] = kv; k[2][l] = kz; k[3][l] = k3;
    }
}

/* ros3p_step() of ros3p.h over lanes: y1 and the error norm of each lane. */
static void lane_step(const lane_params_t *P, double y[4][NL], const double *u,
                      const double *t, const double *h, double y1[4][NL], double *err)
{
    double f[4][NL], phi[NL], dphi[NL], r[4][NL], k1[4][NL], k2[4][NL], k3[4][NL];
    double y2[4][NL], t2[NL];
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
    lane_rhs(P, y2, u, t2, f, NULL, NULL);  /* f(Y2); Y3 = Y2 for ROS3P */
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
            double sc = P->atol[i][l] + P->rtol[l] * max_(fabs(y[i][l]), fabs(y1[i][l]));
            double q = fabs(e) / sc;
            if (q > err[l]) err[l] = q;
        }
    }
}

typedef struct {
    Py_ssize_t n, next;
    const double *q, *u;
    double *X, *V, *Z, *UA, *H;
    int64_t *steps, *rej;
    int8_t *status;
    double t0, dt, tend;
    long diverged;
    /* lanes */
    lane_params_t P;
    Py_ssize_t j[NL];
    double y[4][NL], t[NL], hprop[NL], u_l[NL];
    long ns[NL], nr[NL];
} batch_t;

/* Put the next running scenario into lane l (advance()'s set-up); 0 if none is left. */
static int lane_load(batch_t *B, int l)
{
    while (B->next < B->n && B->status[B->next]) B->next++;
    if (B->next >= B->n) { B->j[l] = -1; return 0; }
    Py_ssize_t j = B->next++;
    params_t p;
    unpack_params(B->q + j * ROS3P_NPARAMS, &p);
    lane_set_params(&B->P, l, &p);
    B->j[l] = j;
    B->y[0][l] = B->X[j]; B->y[1][l] = B->V[j]; B->y[2][l] = B->Z[j]; B->y[3][l] = B->UA[j];
    B->u_l[l] = B->u[j];
    B->t[l] = B->t0;
    double h = B->H[j];
    B->hprop[l] = (h > 0.0 && h < B->dt) ? h : B->dt;
    B->ns[l] = 0; B->nr[l] = 0;
    return 1;
}

static void lane_store(batch_t *B, int l, int diverged)
{
    Py_ssize_t j = B->j[l];
    B->X[j] = B->y[0][l]; B->V[j] = B->y[1][l]; B->Z[j] = B->y[2][l];
    B->UA[j] = (B->P.wa[l] > 0.0) ? B->y[3][l] : B->u[j];  /* no lag: ua is the command */
    if (!diverged) B->H[j] = B->hprop[l];
    B->steps[j] += B->ns[l];
    B->rej[j] += B->nr[l];
    if (diverged) { B->status[j] = 1; B->diverged++; }
}

static void run_lanes(batch_t *B)
{
    int active = 0, first = -1;
    for (int l = 0; l < NL; l++)
        if (lane_load(B, l)) { active++; if (first < 0) first = l; }
    if (!active) return;
    for (int l = 0; l < NL; l++) {  /* idle lanes compute on a copy of a live one */
        if (B->j[l] >= 0) continue;
        for (int i = 0; i < 4; i++) B->y[i][l] = B->y[i][first];
        params_t p;
        unpack_params(B->q + B->j[first] * ROS3P_NPARAMS, &p);
        lane_set_params(&B->P, l, &p);
        B->t[l] = B->t[first]; B->hprop[l] = B->hprop[first]; B->u_l[l] = B->u_l[first];
    }
    const double dt = B->dt, tend = B->tend;
    double hs[NL], y1[4][NL], err[NL];
    int last[NL];
    while (active) {
        for (int l = 0; l < NL; l++) {
            hs[l] = B->hprop[l];
            last[l] = 0;
            if (B->t[l] + hs[l] >= tend - 1e-12 * dt) { hs[l] = tend - B->t[l]; last[l] = 1; }
        }
        lane_step(&B->P, B->y, B->u_l, B->t, hs, y1, err);
        for (int l = 0; l < NL; l++) {
            if (B->j[l] < 0) continue;
            double fac = (err[l] > 0.0) ? 0.9 * pow(err[l], -1.0 / 3.0) : 5.0;
            fac = min_(5.0, max_(0.2, fac));
            int done = 0;
            if (err[l] <= 1.0 || hs[l] <= B->P.hmin[l]) {
                for (int i = 0; i < 4; i++) B->y[i][l] = y1[i][l];
                B->t[l] = last[l] ? tend : B->t[l] + hs[l];
                B->ns[l]++;
                B->hprop[l] = last[l] ? max_(B->hprop[l], hs[l] * fac) : hs[l] * fac;
                done = last[l];
            } else {
                B->nr[l]++;
                B->hprop[l] = hs[l] * fac;
            }
            B->hprop[l] = min_(B->hprop[l], dt);
            int bad = !isfinite(B->y[1][l]) || !isfinite(B->y[2][l]);
            if (bad || done) {
                lane_store(B, l, bad);
                if (!lane_load(B, l)) {
                    active--;  /* idle from now on: keeps computing on its last values */
                    B->t[l] = B->t0;
                    if (bad) for (int i = 0; i < 4; i++) B->y[i][l] = 0.0;
                }
            }
        }
    }
}

static PyObject *py_advance_batch(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bp, bs, bu, bsteps, brej, bst;
    double t, dt;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "ny*w*y*ddw*w*w*", &n, &bp, &bs, &bu, &t, &dt, &bsteps,
                          &brej, &bst))
        return NULL;
    long diverged = 0;
    int ok = n >= 0
        && check_len(&bp, n * ROS3P_NPARAMS * (Py_ssize_t)sizeof(double), "params") == 0
        && check_len(&bs, 5 * n * (Py_ssize_t)sizeof(double), "state") == 0
        && check_len(&bu, n * (Py_ssize_t)sizeof(double), "force") == 0
        && check_len(&bsteps, n * (Py_ssize_t)sizeof(int64_t), "steps") == 0
        && check_len(&brej, n * (Py_ssize_t)sizeof(int64_t), "rejected") == 0
        && check_len(&bst, n, "status") == 0;
    if (ok) {
        batch_t *B = PyMem_RawCalloc(1, sizeof(batch_t));
        if (!B) {
            ok = 0;
            PyErr_NoMemory();
        } else {
            double *s = bs.buf;
            B->n = n; B->q = bp.buf; B->u = bu.buf;
            B->X = s; B->V = s + n; B->Z = s + 2 * n; B->UA = s + 3 * n; B->H = s + 4 * n;
            B->steps = bsteps.buf; B->rej = brej.buf; B->status = bst.buf;
            B->t0 = t; B->dt = dt; B->tend = t + dt;
            Py_BEGIN_ALLOW_THREADS
            run_lanes(B);
            Py_END_ALLOW_THREADS
            diverged = B->diverged;
            PyMem_RawFree(B);
        }
    }
    PyBuffer_Release(&bp); PyBuffer_Release(&bs); PyBuffer_Release(&bu);
    PyBuffer_Release(&bsteps); PyBuffer_Release(&brej); PyBuffer_Release(&bst);
    if (!ok) return NULL;
    return PyLong_FromLong(diverged);
}

/* F = sigma0 z + sigma1 dz/dt + b v per scenario at time t, in the operation order of
   plant_emulator.plant.friction.friction_force (eq. 2.4). */
static PyObject *py_friction_batch(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bp, bs, bo;
    double t;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "ny*y*dw*", &n, &bp, &bs, &t, &bo)) return NULL;
    int ok = n >= 0
        && check_len(&bp, n * ROS3P_NPARAMS * (Py_ssize_t)sizeof(double), "params") == 0
        && check_len(&bs, 5 * n * (Py_ssize_t)sizeof(double), "state") == 0
        && check_len(&bo, n * (Py_ssize_t)sizeof(double), "out") == 0;
    if (ok) {
        const double *q = bp.buf, *s = bs.buf;
        double *out = bo.buf;
        for (Py_ssize_t j = 0; j < n; j++) {
            params_t p;
            unpack_params(q + j * ROS3P_NPARAMS, &p);
            double v = s[n + j], z = s[2 * n + j];
            double a = fabs(v);
            double hv = (p.lugre || a > p.vc) ? a : p.vc;
            double r = v / p.v0;
            double shape = p.lorentz ? 1.0 / (1.0 + r * r) : exp(-r * r);
            double a1 = (p.a1amp == 0.0) ? p.alpha1 : p.alpha1 + p.a1amp * cos(p.a1w * t);
            double g = p.alpha0 + a1 * shape;
            double phi = p.sigma0 * hv / g;
            double zd = v - phi * z;
            out[j] = p.sigma0 * z + p.sigma1 * zd + p.b * v;
        }
    }
    PyBuffer_Release(&bp); PyBuffer_Release(&bs); PyBuffer_Release(&bo);
    if (!ok) return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"advance_batch", py_advance_batch, METH_VARARGS,
     "advance_batch(n, params, state, force, t, dt, steps, rejected, status) -> diverged"},
    {"friction_batch", py_friction_batch, METH_VARARGS,
     "friction_batch(n, params, state, t, out): friction force per scenario"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lugre_batch",
                                    "ROS3P stiff stepper over N scenarios (per-scenario "
                                    "error control)", -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__lugre_batch(void) { return PyModule_Create(&module); }
