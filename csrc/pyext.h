/*
 * Helpers shared by the extension modules (the plant's steppers, the batched laws);
 * included after Python.h (with PY_SSIZE_T_CLEAN defined).
 */
#ifndef PYEXT_H
#define PYEXT_H

#include <Python.h>

/* 0 if buffer b holds n bytes, else -1 with a ValueError naming the argument. */
static inline int check_len(const Py_buffer *b, Py_ssize_t n, const char *name)
{
    if (b->len != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, n);
        return -1;
    }
    return 0;
}

#endif
