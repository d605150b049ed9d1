/*
 * The one-scenario entry of the plant's stiff integrator: advance(params, state, force, dt)
 * over one control period, the ROS3P code of ros3p.h at a width of one lane.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define ROS3P_LANES 1
#include "ros3p.h"

static PyObject *py_advance(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *params;
    double q[ROS3P_NPARAMS], s[ROS3P_NSTATE], u, t, dt;
    if (!PyArg_ParseTuple(args, "Odddddddd", &params, &s[ROS3P_S_X], &s[ROS3P_S_V],
                          &s[ROS3P_S_Z], &s[ROS3P_S_UA], &t, &u, &dt, &s[ROS3P_S_H]))
        return NULL;
    PyObject *seq = PySequence_Fast(params, "params: a sequence of floats");
    if (!seq) return NULL;
    if (PySequence_Fast_GET_SIZE(seq) != ROS3P_NPARAMS) {
        PyErr_Format(PyExc_ValueError, "params: %zd values, expected %d",
                     PySequence_Fast_GET_SIZE(seq), ROS3P_NPARAMS);
        Py_DECREF(seq);
        return NULL;
    }
    for (int k = 0; k < ROS3P_NPARAMS; k++) {
        q[k] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, k));
        if (q[k] == -1.0 && PyErr_Occurred()) { Py_DECREF(seq); return NULL; }
    }
    Py_DECREF(seq);
    int64_t steps = 0, rejected = 0;
    int8_t status = 0;
    ros3p_advance(1, q, s, &u, t, dt, &steps, &rejected, &status);
    if (status) {
        char *when = PyOS_double_to_string(t, 'g', 6, 0, NULL);
        if (when) {
            PyErr_Format(PyExc_FloatingPointError, "plant integration diverged at t=%s", when);
            PyMem_Free(when);
        }
        return NULL;
    }
    return Py_BuildValue("(ddddddLL)", s[ROS3P_S_X], s[ROS3P_S_V], s[ROS3P_S_Z],
                         s[ROS3P_S_UA], t + dt, s[ROS3P_S_H], (long long)steps,
                         (long long)rejected);
}

static PyMethodDef methods[] = {
    {"advance", py_advance, METH_VARARGS,
     "advance(params, x, v, z, ua, t, u, dt, h) -> (x, v, z, ua, t, h, steps, rejected)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lugre",
                                    "ROS3P stiff stepper for the LuGre-type plant", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__lugre(void) { return PyModule_Create(&module); }
