/*
 * pumactl.controllers._ctc_step: the serial loop's PD-CTC control step, less its
 * mj_inverse, in one call (ctc.py, ComputedTorque.step_kernel).
 *
 * The Python step is five NumPy calls of ~0.3 us each around the ~2.4 us mj_inverse
 * (err = ref_k - meas; g = gains * err; u = g_e + g_de; qacc = qdd_k + u; the state into the
 * nominal data); here they are one call of ~0.2 us.  Every operation is the same IEEE
 * operation on the same operands as NumPy's elementwise ufuncs (compiled without fused
 * multiply-add or fast-math, setup.py), so every output is the same bit for bit: err, g,
 * u (the law's), qacc, qpos and qvel.
 *
 * PDStep(ref_rows, qdd_rows, gains, err, g, u, qacc, qpos, qvel): the buffers bound once
 *   (held until the object is freed): ref_rows, qdd_rows lists of the reference's rows
 *   ((2, 6) and (6,) C-contiguous float64 arrays), gains, err, g (2, 6), u, qacc, qpos,
 *   qvel (6,) (the last three the nominal MjData's), each C-contiguous float64.
 * step(k, meas): one step at sample k from meas (2, 6) (q; qd).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#include "_buffer.h"

#define N_FIXED 7

typedef struct {
    PyObject_HEAD
    PyObject *ref_rows, *qdd_rows;
    Py_buffer fixed[N_FIXED];  /* gains, err, g, u, qacc, qpos, qvel */
    int have;                  /* fixed buffers held */
} PDStep;

static void PDStep_dealloc(PDStep *self) {
    for (int i = 0; i < self->have; ++i) PyBuffer_Release(&self->fixed[i]);
    Py_XDECREF(self->ref_rows);
    Py_XDECREF(self->qdd_rows);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int PDStep_init(PDStep *self, PyObject *args, PyObject *kwds) {
    PyObject *ref, *qdd, *o[N_FIXED];
    static const char *names[N_FIXED] = {"gains", "err", "g", "u", "qacc", "qpos", "qvel"};
    static const Py_ssize_t items[N_FIXED] = {12, 12, 12, 6, 6, 6, 6};
    if (self->have || self->ref_rows != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "PDStep is initialised once");
        return -1;
    }
    if (!PyArg_ParseTuple(args, "O!O!OOOOOOO", &PyList_Type, &ref, &PyList_Type, &qdd, &o[0],
                          &o[1], &o[2], &o[3], &o[4], &o[5], &o[6]))
        return -1;
    if (PyList_GET_SIZE(ref) != PyList_GET_SIZE(qdd)) {
        PyErr_SetString(PyExc_ValueError, "ref_rows and qdd_rows must have one row per sample");
        return -1;
    }
    for (int i = 0; i < N_FIXED; ++i) {
        if (get_buffer(o[i], &self->fixed[i], i > 0, items[i], names[i]) < 0) return -1;
        self->have = i + 1;
    }
    Py_INCREF(ref);
    Py_INCREF(qdd);
    self->ref_rows = ref;
    self->qdd_rows = qdd;
    return 0;
}

static PyObject *PDStep_step(PDStep *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(k, meas) takes two arguments");
        return NULL;
    }
    if (self->have != N_FIXED) {
        PyErr_SetString(PyExc_RuntimeError, "PDStep is not initialised");
        return NULL;
    }
    Py_ssize_t k = PyLong_AsSsize_t(args[0]);
    if (k == -1 && PyErr_Occurred()) return NULL;
    if (k < 0 || k >= PyList_GET_SIZE(self->ref_rows)) {
        PyErr_Format(PyExc_IndexError, "sample %zd is outside the reference", k);
        return NULL;
    }
    Py_buffer rb, qb, mb;
    if (get_buffer(PyList_GET_ITEM(self->ref_rows, k), &rb, 0, 12, "ref row") < 0) return NULL;
    if (get_buffer(PyList_GET_ITEM(self->qdd_rows, k), &qb, 0, 6, "qdd row") < 0) {
        PyBuffer_Release(&rb);
        return NULL;
    }
    if (get_buffer(args[1], &mb, 0, 12, "meas") < 0) {
        PyBuffer_Release(&rb);
        PyBuffer_Release(&qb);
        return NULL;
    }
    const double *ref = (const double *)rb.buf, *qdd = (const double *)qb.buf,
                 *meas = (const double *)mb.buf, *gains = (const double *)self->fixed[0].buf;
    double *err = (double *)self->fixed[1].buf, *g = (double *)self->fixed[2].buf,
           *u = (double *)self->fixed[3].buf, *qacc = (double *)self->fixed[4].buf,
           *qpos = (double *)self->fixed[5].buf, *qvel = (double *)self->fixed[6].buf;
    for (int i = 0; i < 12; ++i) err[i] = ref[i] - meas[i];
    for (int i = 0; i < 12; ++i) g[i] = gains[i] * err[i];
    for (int j = 0; j < 6; ++j) u[j] = g[j] + g[6 + j];
    for (int j = 0; j < 6; ++j) qacc[j] = qdd[j] + u[j];
    for (int j = 0; j < 6; ++j) {
        qpos[j] = meas[j];
        qvel[j] = meas[6 + j];
    }
    PyBuffer_Release(&rb);
    PyBuffer_Release(&qb);
    PyBuffer_Release(&mb);
    Py_RETURN_NONE;
}

static PyMethodDef PDStep_methods[] = {
    {"step", (PyCFunction)(void (*)(void))PDStep_step, METH_FASTCALL,
     "step(k, meas): err, g, u, qacc and the nominal state of sample k from meas (2, 6)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject PDStepType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "pumactl.controllers._ctc_step.PDStep",
    .tp_basicsize = sizeof(PDStep),
    .tp_dealloc = (destructor)PDStep_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "PD-CTC's control step less mj_inverse, its buffers bound once (see the module).",
    .tp_methods = PDStep_methods,
    .tp_init = (initproc)PDStep_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_ctc_step",
    "The serial loop's PD-CTC control step less mj_inverse in one call (ctc.py).", -1, NULL,
};

PyMODINIT_FUNC PyInit__ctc_step(void) {
    if (PyType_Ready(&PDStepType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    Py_INCREF(&PDStepType);
    if (PyModule_AddObject(m, "PDStep", (PyObject *)&PDStepType) < 0) {
        Py_DECREF(&PDStepType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
