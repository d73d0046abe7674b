/*
 * pumactl.controllers.fuzzy._features: the feature matrix of FuzzyEngine in C.
 *
 * FuzzyEngine (engine.py) evaluates the fuzzy system as ~35 NumPy calls on (<= 51, n)
 * arrays and ends with one (2, 51) x (51, n) product.  For the six joints of one arm each
 * call costs far more than its work, so this module does everything *before* that product
 * (fuzzification, rule strengths, clip levels and the 51 features per lane) in one C call,
 * operation for operation as the NumPy path does it, so that the features -- and therefore
 * the engine's output, which still comes from the same NumPy product -- are the same bit
 * for bit (tests/test_fuzzy_features.py compares both on structured and random inputs).
 *
 * Exactness: every step is one IEEE-754 double operation (*, -, floor, fabs, min, max),
 * all exact or correctly rounded, none reassociated (fmod(h, 1) as h - floor(h), the same
 * number for h >= 0): the module is compiled with
 * -ffp-contract=off (no fused multiply-add) and without -ffast-math (setup.py).  NumPy's
 * minimum/maximum return their second operand when the two compare equal (+0 vs -0), and
 * so do mn()/mx() here.  A lane whose input is NaN gets NaN features (its output is NaN in
 * both paths).
 *
 * Usage (private; engine.py):  k = Features(x_e, x_de, f, labels, m);  k()
 *   x_e, x_de: C-contiguous float64 buffers of n elements (normalised inputs, read on every
 *              call); f: writable C-contiguous float64 buffer of 51*n elements, row-major
 *              (51, n); labels: 196 bytes, labels[4*(7*i + j) + r] = output label (0..6) of
 *              rule r = 2*di + dj in input cell (i, j), or 255 when that rule is beyond PB;
 *              m: grid cells between neighbouring set vertices (float).
 * The object keeps the buffers exported for its lifetime. Calls with n >= 64 lanes release
 * the GIL while they compute (the buffers are the object's own, held exported).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#include "../_buffer.h"

#define NF 51

typedef struct {
    PyObject_HEAD
    Py_buffer xe, xde, f;
    int have_xe, have_xde, have_f;
    Py_ssize_t n;
    double m, half_m;
    unsigned char labels[196];
} Features;

static inline double mn(double a, double b) { return a < b ? a : b; }
static inline double mx(double a, double b) { return a > b ? a : b; }
/* np.sign for a non-NaN d: -1, +0 or 1 (branch-free: the sign of d is data, not habit) */
static inline double sgn(double d) { return (double)((d > 0.0) - (d < 0.0)); }

#define TILE 8  /* lanes per tile: features are gathered per tile, then stored row by row */

/* The 51 features of one lane into out[r * TILE] (r = feature row). */
static inline void lane(double a, double b, double m, double half_m,
                        const unsigned char *labels, double *out) {
    if (isnan(a) || isnan(b)) {
        for (int r = 0; r < NF; ++r) out[r * TILE] = NAN;
        return;
    }
    /* fuzzification: 3x clipped to [-3, 3] = (i - 3) + p */
    double ue = a * 3.0, ud = b * 3.0;
    ue = mn(mx(ue, -3.0), 3.0);
    ud = mn(mx(ud, -3.0), 3.0);
    double fle = floor(ue), fld = floor(ud);
    double pe = ue - fle, pd = ud - fld;
    int ci = (int)fle + 3, cj = (int)fld + 3;
    double mu1e = pe * m, mu1d = pd * m;
    double mu0e = m - mu1e, mu0d = m - mu1d;
    /* rule strengths r = 2*di + dj, max-accumulated per output label */
    double w[4] = {mn(mu0e, mu0d), mn(mu0e, mu1d), mn(mu1e, mu0d), mn(mu1e, mu1d)};
    double c[7] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    const unsigned char *lab = labels + 4 * (7 * ci + cj);
    for (int r = 0; r < 4; ++r)
        if (lab[r] < 7) c[lab[r]] = mx(c[lab[r]], w[r]);
    double fc[13], h[6];
    for (int k = 0; k < 7; ++k) fc[k] = c[k];
    for (int k = 0; k < 6; ++k) h[k] = fc[7 + k] = mn(mn(c[k], c[k + 1]), half_m);
    /* C, H, C^2, H^2, C^3 */
    for (int k = 0; k < 13; ++k) out[k * TILE] = fc[k];
    double c2[7];
    for (int k = 0; k < 13; ++k) {
        double sq = fc[k] * fc[k];
        out[(13 + k) * TILE] = sq;
        if (k < 7) c2[k] = sq;
    }
    for (int k = 0; k < 7; ++k) out[(26 + k) * TILE] = c2[k] * c[k];
    /* chord correction Q, S*Q*X, S*Q*(DR - DL) */
    for (int k = 0; k < 6; ++k) {
        /* fmod(h, 1) as NumPy's narrow path has it; for h >= 0 (always: h is a minimum of
           clip levels >= 0) h - floor(h) is the same number exactly (the wide path uses it
           too) and much cheaper than libm's fmod */
        double dl = h[k] - floor(h[k]);
        double d = c[k + 1] - c[k];
        double s = sgn(d);
        d = fabs(d);
        double x = h[k] - half_m;
        double dr = 1.0 - dl;
        dr = mn(dr, d);
        double r3 = x * -2.0;
        dr = mn(dr, r3);
        double q = dl * dr;
        out[(33 + k) * TILE] = q;
        s = s * q;
        out[(39 + k) * TILE] = s * x;
        dr = dr - dl;
        out[(45 + k) * TILE] = s * dr;
    }
}

static void compute(const Features *o) {
    const double *xe = (const double *)o->xe.buf, *xde = (const double *)o->xde.buf;
    double *f = (double *)o->f.buf;
    const Py_ssize_t n = o->n;
    double tile[NF * TILE];
    /* Lanes are computed a tile at a time and each feature row of the tile is stored as
       one contiguous run: storing lane by lane would write 51 rows n*8 bytes apart for
       every lane, which for wide calls maps them onto a few cache sets (measured ~140 ns
       a lane at n = 768). */
    for (Py_ssize_t j0 = 0; j0 < n; j0 += TILE) {
        Py_ssize_t cnt = n - j0 < TILE ? n - j0 : TILE;
        for (Py_ssize_t t = 0; t < cnt; ++t)
            lane(xe[j0 + t], xde[j0 + t], o->m, o->half_m, o->labels, tile + t);
        if (cnt == TILE) {
            for (int r = 0; r < NF; ++r)
                for (int t = 0; t < TILE; ++t) f[r * n + j0 + t] = tile[r * TILE + t];
        } else {
            for (int r = 0; r < NF; ++r)
                for (Py_ssize_t t = 0; t < cnt; ++t) f[r * n + j0 + t] = tile[r * TILE + t];
        }
    }
}

static void Features_dealloc(Features *self) {
    if (self->have_xe) PyBuffer_Release(&self->xe);
    if (self->have_xde) PyBuffer_Release(&self->xde);
    if (self->have_f) PyBuffer_Release(&self->f);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Features_init(Features *self, PyObject *args, PyObject *kwds) {
    PyObject *xe, *xde, *f;
    const char *labels;
    Py_ssize_t nlabels;
    double m;
    if (self->have_xe || self->have_xde || self->have_f) {
        PyErr_SetString(PyExc_RuntimeError, "Features is already initialised");
        return -1;
    }
    if (!PyArg_ParseTuple(args, "OOOy#d", &xe, &xde, &f, &labels, &nlabels, &m)) return -1;
    if (nlabels != 196) {
        PyErr_Format(PyExc_ValueError, "labels must be 196 bytes, got %zd", nlabels);
        return -1;
    }
    for (Py_ssize_t k = 0; k < 196; ++k) {
        unsigned char v = (unsigned char)labels[k];
        if (v > 6 && v != 255) {
            PyErr_Format(PyExc_ValueError, "labels[%zd] must be 0..6 or 255, got %d", k, v);
            return -1;
        }
    }
    if (!(m > 0.0) || !isfinite(m)) {
        PyErr_SetString(PyExc_ValueError, "m must be a positive finite number");
        return -1;
    }
    Py_buffer probe;
    if (PyObject_GetBuffer(xe, &probe, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_SetString(PyExc_ValueError, "x_e must be a C-contiguous float64 array");
        return -1;
    }
    Py_ssize_t n = probe.len / 8;
    PyBuffer_Release(&probe);
    if (n < 1) {
        PyErr_SetString(PyExc_ValueError, "x_e must have at least one element");
        return -1;
    }
    if (get_buffer(xe, &self->xe, 0, n, "x_e") < 0) return -1;
    self->have_xe = 1;
    if (get_buffer(xde, &self->xde, 0, n, "x_de") < 0) return -1;
    self->have_xde = 1;
    if (get_buffer(f, &self->f, 1, (Py_ssize_t)NF * n, "f") < 0) return -1;
    self->have_f = 1;
    self->n = n;
    self->m = m;
    self->half_m = m / 2.0;
    memcpy(self->labels, labels, 196);
    return 0;
}

static PyObject *Features_call(Features *self, PyObject *args, PyObject *kwds) {
    if (PyTuple_GET_SIZE(args) != 0 || (kwds != NULL && PyDict_GET_SIZE(kwds) != 0)) {
        PyErr_SetString(PyExc_TypeError, "Features() takes no arguments");
        return NULL;
    }
    if (!self->have_f) {
        PyErr_SetString(PyExc_RuntimeError, "Features is not initialised");
        return NULL;
    }
    if (self->n >= 64) {  /* wide (batched) calls: let other Python threads run meanwhile */
        Py_BEGIN_ALLOW_THREADS
        compute(self);
        Py_END_ALLOW_THREADS
    } else {
        compute(self);
    }
    Py_RETURN_NONE;
}

static PyObject *Features_n(Features *self, void *closure) {
    return PyLong_FromSsize_t(self->n);
}

static PyGetSetDef Features_getset[] = {
    {"n", (getter)Features_n, NULL, "lanes per call", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject FeaturesType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "pumactl.controllers.fuzzy._features.Features",
    .tp_doc = "Features(x_e, x_de, f, labels, m): the fuzzy engine's 51 features per lane.",
    .tp_basicsize = sizeof(Features),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Features_init,
    .tp_dealloc = (destructor)Features_dealloc,
    .tp_call = (ternaryfunc)Features_call,
    .tp_getset = Features_getset,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_features",
    "The fuzzy engine's feature matrix in C (bit-identical to the NumPy path).", -1, NULL,
};

PyMODINIT_FUNC PyInit__features(void) {
    if (PyType_Ready(&FeaturesType) < 0) return NULL;
    PyObject *mod = PyModule_Create(&module);
    if (mod == NULL) return NULL;
    Py_INCREF(&FeaturesType);
    if (PyModule_AddObject(mod, "Features", (PyObject *)&FeaturesType) < 0) {
        Py_DECREF(&FeaturesType);
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
