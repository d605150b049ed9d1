/*
 * The plant's stiff integrator over N scenarios at once: the ROS3P code of ros3p.h at a
 * width of 8 lanes. Every scenario has its own parameters, state and step-size proposal h
 * and its own error control: it accepts and rejects its own steps, so a stiff member takes
 * more internal steps without changing or slowing the others. Arrays come through the
 * buffer protocol (float64 and int64, C order, layouts of ros3p.h;
 * plant_emulator.plant.batch_stepper checks them); the GIL is released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define ROS3P_LANES 8
#include "ros3p.h"
#include "pyext.h"

static PyObject *py_advance_batch(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bp, bs, bu, bsteps, brej, bst;
    double t, dt;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "ny*w*y*ddw*w*w*", &n, &bp, &bs, &bu, &t, &dt, &bsteps,
                          &brej, &bst))
        return NULL;
    const Py_ssize_t d = (Py_ssize_t)sizeof(double), i64 = (Py_ssize_t)sizeof(int64_t);
    long diverged = 0;
    int ok = n >= 0
        && check_len(&bp, n * ROS3P_NPARAMS * d, "params") == 0
        && check_len(&bs, ROS3P_NSTATE * n * d, "state") == 0
        && check_len(&bu, n * d, "force") == 0
        && check_len(&bsteps, n * i64, "steps") == 0
        && check_len(&brej, n * i64, "rejected") == 0
        && check_len(&bst, n, "status") == 0;
    if (ok) {
        Py_BEGIN_ALLOW_THREADS
        diverged = ros3p_advance(n, bp.buf, bs.buf, bu.buf, t, dt, bsteps.buf, brej.buf,
                                 bst.buf);
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&bp); PyBuffer_Release(&bs); PyBuffer_Release(&bu);
    PyBuffer_Release(&bsteps); PyBuffer_Release(&brej); PyBuffer_Release(&bst);
    if (!ok) return NULL;
    return PyLong_FromLong(diverged);
}

static PyObject *py_friction_batch(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer bp, bs, bo;
    double t;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "ny*y*dw*", &n, &bp, &bs, &t, &bo)) return NULL;
    const Py_ssize_t d = (Py_ssize_t)sizeof(double);
    int ok = n >= 0
        && check_len(&bp, n * ROS3P_NPARAMS * d, "params") == 0
        && check_len(&bs, ROS3P_NSTATE * n * d, "state") == 0
        && check_len(&bo, n * d, "out") == 0;
    if (ok) ros3p_friction(n, bp.buf, bs.buf, t, bo.buf);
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
