/*
 * The float control laws over N scenarios at once: one call per control tick
 * computes, for every scenario, its reference (task 1 ramp, 2 sine, 3 step, plus its p.e.
 * tones, chapter 3.3 / 5) and its controller's step: PID with feed-forward (eq. 2.17),
 * the fixed static compensator (eq. 2.18), the adaptive compensator (eq. 3.10, forward
 * Euler, optional dead zone, sigma-modification, projection) or the z-observer compensator
 * (eq. 2.20, exact step for frozen inputs). Each scenario has its own law, parameters and
 * state.
 *
 * Every expression mirrors the Python law it stands for (controller/law/pid.py, static.py,
 * adaptive.py, observer.py, regressor.py, reference.py) operation for operation, with the
 * same libm functions as Python's math module, so a batched run is bit-identical to the
 * one-by-one run. The layouts of the parameter and state rows are PARAM_NAMES and
 * STATE_NAMES (controller.law.batched packs by name).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include "pyext.h"

enum { LAW_PID = 0, LAW_STATIC = 1, LAW_ADAPTIVE = 2, LAW_OBSERVER = 3 };
enum { TASK_RAMP = 0, TASK_SINE = 1, TASK_STEP = 2 };
#define MAX_TONES 8

enum {
    P_LAW, P_DT, P_KP, P_KD, P_KI, P_FORCE_LIMIT, P_V0, P_VC,
    P_TH0, P_TH1, P_TH2,              /* static: theta_nominal */
    P_PB0, P_PB1, P_PB2,              /* adaptive: b_e^T P */
    P_G0, P_G1, P_G2,                 /* adaptive: diag Gamma */
    P_T00, P_T01, P_T02,              /* adaptive: theta0 */
    P_SIGMA_MOD, P_DEAD_ZONE, P_PROJECTION, P_THETA_MIN, P_THETA_MAX,
    P_OB, P_OALPHA0, P_OALPHA1, P_OSIGMA0, P_OSIGMA1, P_OK,  /* observer */
    P_TASK, P_RAMP_RATE, P_SINE_AMP, P_SINE_OMEGA, P_STEP_HEIGHT,
    P_NTONES, P_TONES,                /* then MAX_TONES x (amplitude, 2 pi hz, phase) */
    NPARAMS = P_TONES + 3 * MAX_TONES
};
static const char *const PARAM_NAMES[] = {
    "law", "dt", "kp", "kd", "ki", "force_limit", "v0", "vc",
    "theta_0", "theta_1", "theta_2", "pb_0", "pb_1", "pb_2", "gamma_0", "gamma_1", "gamma_2",
    "theta0_0", "theta0_1", "theta0_2", "sigma_mod", "dead_zone", "projection", "theta_min",
    "theta_max", "obs_b", "obs_alpha0", "obs_alpha1", "obs_sigma0", "obs_sigma1",
    "observer_k", "task", "ramp_rate", "sine_amplitude", "sine_omega", "step_height",
    "n_tones", "tones"};

enum { S_INTEGRAL, S_U_LINEAR, S_B_HAT, S_ALPHA0_HAT, S_ALPHA1_HAT, S_F_HAT, S_S, S_Z_HAT,
       S_Z_HAT_DOT, NSTATE };
static const char *const STATE_NAMES[] = {
    "integral", "u_linear", "b_hat", "alpha0_hat", "alpha1_hat", "f_hat", "s", "z_hat",
    "z_hat_dot"};

/* out rows */
enum { O_U, O_XD, O_VD, O_XD_NOM, NOUT };

static double clamp_symmetric(double u, double limit)
{
    return u > limit ? limit : (u < -limit ? -limit : u);
}

static double sat(double v, double vc)
{
    if (v > vc) return 1.0;
    if (v < -vc) return -1.0;
    return v / vc;
}

/* Python's max(a, b) and min(a, b) for floats: the first argument unless the second is
   strictly larger (smaller). */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

typedef struct { double xd, vd, ad; } ref_t;

/* sin and cos of one argument, remembered: the scenarios of a batch mostly share their
   task and p.e., so the next scenario asks for the same argument (same bits out). */
typedef struct { double arg, s, c; int valid; } sincos_memo_t;

static void sin_cos(sincos_memo_t *m, double arg, double *s, double *c)
{
    if (!m->valid || m->arg != arg || arg == 0.0) {  /* 0.0: keep -0.0 and +0.0 apart */
        m->arg = arg; m->s = sin(arg); m->c = cos(arg); m->valid = 1;
    }
    *s = m->s; *c = m->c;
}

static ref_t task_sample(const double *q, double t, sincos_memo_t *memo)
{
    ref_t r;
    int task = (int)q[P_TASK];
    if (task == TASK_RAMP) {
        r.xd = q[P_RAMP_RATE] * t; r.vd = q[P_RAMP_RATE]; r.ad = 0.0;
    } else if (task == TASK_SINE) {
        double a = q[P_SINE_AMP], w = q[P_SINE_OMEGA];
        double s, c;
        sin_cos(memo, w * t, &s, &c);
        r.xd = a * s; r.vd = a * w * c; r.ad = -a * w * w * s;
    } else {
        r.xd = t >= 0.0 ? q[P_STEP_HEIGHT] : 0.0; r.vd = 0.0; r.ad = 0.0;
    }
    return r;
}

static ref_t reference_sample(const double *q, double t, double *xd_nom,
                              sincos_memo_t *memo)
{
    ref_t base = task_sample(q, t, memo);
    *xd_nom = base.xd;
    int nt = (int)q[P_NTONES];
    if (nt == 0) return base;
    double x = 0.0, v = 0.0, a = 0.0;
    for (int i = 0; i < nt; i++) {
        const double *tone = q + P_TONES + 3 * i;
        double amp = tone[0], w = tone[1];
        double arg = w * t + tone[2];
        double s, c;
        sin_cos(memo + 1 + i, arg, &s, &c);
        x += amp * s;
        v += amp * w * c;
        a -= amp * w * w * s;
    }
    ref_t r = {base.xd + x, base.vd + v, base.ad + a};
    return r;
}

/* PID.linear (eq. 2.17): advances the integral, returns uL. */
static double pid_linear(const double *q, double *st, double x, double v, ref_t r)
{
    double ex = r.xd - x;
    st[S_INTEGRAL] += q[P_DT] * ex;
    double u = r.ad + q[P_KD] * (r.vd - v) + q[P_KP] * ex + q[P_KI] * st[S_INTEGRAL];
    st[S_U_LINEAR] = u;
    return u;
}

static double law_step(const double *q, double *st, double x, double v, ref_t r)
{
    int law = (int)q[P_LAW];
    double u_lin = pid_linear(q, st, x, v, r);
    if (law == LAW_PID) return clamp_symmetric(u_lin, q[P_FORCE_LIMIT]);
    if (law == LAW_OBSERVER) {
        double rr = v / q[P_V0];
        double g = q[P_OALPHA0] + q[P_OALPHA1] * exp(-rr * rr);
        double phi = q[P_OSIGMA0] * py_max(fabs(v), q[P_VC]) / g;
        double c = v + q[P_OK] * (r.xd - x);
        double z = st[S_Z_HAT];
        double z_dot = c - phi * z;
        double f_hat = q[P_OSIGMA0] * z + q[P_OSIGMA1] * z_dot + q[P_OB] * v;
        double z_ss = c / phi;
        st[S_Z_HAT] = z - (z_ss - z) * expm1(-phi * q[P_DT]);
        st[S_Z_HAT_DOT] = z_dot;
        st[S_F_HAT] = f_hat;
        return clamp_symmetric(u_lin + f_hat, q[P_FORCE_LIMIT]);
    }
    /* regressor w(v) = [v, sat(v), sat(v) exp(-(v/v0)^2)] (eq. 2.18, 3.4) */
    double sv = sat(v, q[P_VC]);
    double rr = v / q[P_V0];
    double w0 = v, w1 = sv, w2 = sv * exp(-rr * rr);
    if (law == LAW_STATIC) {
        double f_hat = q[P_TH0] * w0 + q[P_TH1] * w1 + q[P_TH2] * w2;
        st[S_F_HAT] = f_hat;
        return clamp_symmetric(u_lin + f_hat, q[P_FORCE_LIMIT]);
    }
    /* adaptive (eq. 3.10) */
    double th0 = st[S_B_HAT], th1 = st[S_ALPHA0_HAT], th2 = st[S_ALPHA1_HAT];
    double f_hat = th0 * w0 + th1 * w1 + th2 * w2;
    double s = q[P_PB0] * st[S_INTEGRAL] + q[P_PB1] * (r.xd - x) + q[P_PB2] * (r.vd - v);
    double sa = fabs(s) <= q[P_DEAD_ZONE] ? 0.0 : s;
    double sm = q[P_SIGMA_MOD];
    double r0 = q[P_G0] * (w0 * sa - sm * (th0 - q[P_T00]));
    double r1 = q[P_G1] * (w1 * sa - sm * (th1 - q[P_T01]));
    double r2 = q[P_G2] * (w2 * sa - sm * (th2 - q[P_T02]));
    double dt = q[P_DT];
    double n0 = th0 + dt * r0, n1 = th1 + dt * r1, n2 = th2 + dt * r2;
    if (q[P_PROJECTION] != 0.0) {
        double lo = q[P_THETA_MIN], hi = q[P_THETA_MAX];
        n0 = py_min(py_max(n0, lo), hi);
        n1 = py_min(py_max(n1, lo), hi);
        n2 = py_min(py_max(n2, lo), hi);
    }
    st[S_B_HAT] = n0; st[S_ALPHA0_HAT] = n1; st[S_ALPHA1_HAT] = n2;
    st[S_F_HAT] = f_hat;
    st[S_S] = s;
    return clamp_symmetric(u_lin + f_hat, q[P_FORCE_LIMIT]);
}

/* tick(n, params, state, t, x, v, status, out): references and force commands at t. */
static PyObject *py_tick(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bp, bs, bx, bv, bst, bo;
    double t;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "ny*w*dy*y*y*w*", &n, &bp, &bs, &t, &bx, &bv, &bst, &bo))
        return NULL;
    const Py_ssize_t d = (Py_ssize_t)sizeof(double);
    int ok = n >= 0 && check_len(&bp, n * NPARAMS * d, "params") == 0
        && check_len(&bs, n * NSTATE * d, "state") == 0
        && check_len(&bx, n * d, "x") == 0 && check_len(&bv, n * d, "v") == 0
        && check_len(&bst, n, "status") == 0
        && check_len(&bo, NOUT * n * d, "out") == 0;
    if (ok) {
        const double *q = bp.buf, *X = bx.buf, *V = bv.buf;
        const int8_t *status = bst.buf;
        double *st = bs.buf, *out = bo.buf;
        sincos_memo_t memo[1 + MAX_TONES] = {{0}};  /* the task's, then tone i's */
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t j = 0; j < n; j++) {
            const double *qj = q + j * NPARAMS;
            double xd_nom;
            ref_t r = reference_sample(qj, t, &xd_nom, memo);
            out[O_XD * n + j] = r.xd;
            out[O_VD * n + j] = r.vd;
            out[O_XD_NOM * n + j] = xd_nom;
            out[O_U * n + j] = status[j] ? 0.0 : law_step(qj, st + j * NSTATE, X[j], V[j], r);
        }
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&bp); PyBuffer_Release(&bs); PyBuffer_Release(&bx);
    PyBuffer_Release(&bv); PyBuffer_Release(&bst); PyBuffer_Release(&bo);
    if (!ok) return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"tick", py_tick, METH_VARARGS,
     "tick(n, params, state, t, x, v, status, out): out rows u, xd, vd, xd_nom"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_batched",
                                    "The float control laws over N scenarios", -1, methods,
                                    NULL, NULL, NULL, NULL};

static PyObject *names_tuple(const char *const *names, int n)
{
    PyObject *tup = PyTuple_New(n);
    if (!tup) return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *s = PyUnicode_FromString(names[i]);
        if (!s) { Py_DECREF(tup); return NULL; }
        PyTuple_SET_ITEM(tup, i, s);
    }
    return tup;
}

PyMODINIT_FUNC PyInit__batched(void)
{
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    if (PyModule_AddObject(m, "PARAM_NAMES", names_tuple(PARAM_NAMES, P_TONES + 1)) < 0
        || PyModule_AddObject(m, "STATE_NAMES", names_tuple(STATE_NAMES, NSTATE)) < 0
        || PyModule_AddObject(m, "OUT_NAMES",
                              Py_BuildValue("(ssss)", "u", "xd", "vd", "xd_nom")) < 0
        || PyModule_AddIntConstant(m, "NPARAMS", NPARAMS) < 0
        || PyModule_AddIntConstant(m, "MAX_TONES", MAX_TONES) < 0
        || PyModule_AddIntConstant(m, "P_TONES", P_TONES) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
