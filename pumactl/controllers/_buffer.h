/* The buffer check the optional C kernels share (fuzzy/_features.c, _task_kernel.c,
 * _ctc_step.c):
 * obj as a C-contiguous float64 buffer of `items` elements (`items` < 0: any number),
 * writable if asked; otherwise a ValueError naming the argument and -1. */
#ifndef PUMACTL_BUFFER_H
#define PUMACTL_BUFFER_H

#include <Python.h>
#include <string.h>

static int get_buffer(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t items,
                      const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_ValueError, "%s must be a %sC-contiguous float64 array", name,
                     writable ? "writable " : "");
        return -1;
    }
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0
        || (items >= 0 && view->len != items * 8)) {
        PyErr_Format(PyExc_ValueError, "%s must be float64 with %zd elements", name, items);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

#endif
