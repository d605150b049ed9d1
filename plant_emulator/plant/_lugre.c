/*
 * The one-scenario entry of the plant's stiff integrator: advance(params, state, force, dt)
 * over one control period. The method (ROS3P with error control) is in ros3p.h, shared
 * with the batched stepper (_lugre_batch.c).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "ros3p.h"

static PyObject *py_advance(PyObject *self, PyObject *args)
{
    (void)self;
    params_t p;
    double y[4], u, t, dt, h;
    if (!PyArg_ParseTuple(args, "(ddddddddiidddddddd)dddddddd",
                          &p.m, &p.alpha0, &p.alpha1, &p.v0, &p.b, &p.sigma0, &p.sigma1,
                          &p.vc, &p.lugre, &p.lorentz, &p.a1amp, &p.a1w, &p.wa,
                          &p.rtol, &p.atol_x, &p.atol_v, &p.atol_z, &p.atol_ua,
                          &y[0], &y[1], &y[2], &y[3], &t, &u, &dt, &h))
        return NULL;
    p.hmin = 1e-12;
    long ns = 0, nr = 0;
    if (advance(&p, y, u, t, dt, &h, &ns, &nr) != 0) {
        PyErr_Format(PyExc_FloatingPointError, "plant integration diverged at t=%g", t);
        return NULL;
    }
    return Py_BuildValue("(ddddddll)", y[0], y[1], y[2], y[3], t + dt, h, ns, nr);
}

static PyMethodDef methods[] = {
    {"advance", py_advance, METH_VARARGS,
     "advance(params, x, v, z, ua, t, u, dt, h) -> (x, v, z, ua, t, h, steps, rejected)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lugre",
                                    "ROS3P stiff stepper for the LuGre-type plant", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__lugre(void) { return PyModule_Create(&module); }
