/* SciPy ndimage's loops the mosaic needs, with SciPy's results to the bit, so the mosaic imports no SciPy.
 *
 * The exact Euclidean feature transform of a 2-D mask: for every pixel, the row and column of the nearest zero pixel.
 *
 * A port of SciPy's ndimage ``_ComputeFT`` / ``_VoronoiFT`` (scipy/ndimage/src/ni_morphology.c, BSD-3-Clause, after
 * Maurer, Qi and Raghavan, IEEE PAMI 25, 2003) restricted to two dimensions and unit sampling, with the same
 * arithmetic in the same order, so that it picks the same pixel among equidistant ones: the result is
 * ``scipy.ndimage.distance_transform_edt(mask, return_distances=False, return_indices=True)`` to the bit
 * (tests/test_mosaic_ndi.py compares them). The line filters below (uniform, Sobel's two passes) likewise follow
 * scipy/ndimage/src/ni_filters.c. Plain C over Python's buffer protocol (no numpy headers), run without
 * the GIL. Build flags keep floating-point contraction off (the arithmetic is on small integers, exact either way).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef Py_ssize_t idx_t;

/* One line of the transform along dimension d (0: a column, 1: a row). pf0/pf1: the line's first element in the two
 * coordinate planes, stride: between its elements; coor: the line's fixed coordinate (coor[1 - d]). f: len x 2
 * scratch, g: len scratch. */
static void voronoi_ft(int32_t *pf0, int32_t *pf1, idx_t len, idx_t stride, const idx_t *coor, int d,
                       idx_t (*f)[2], idx_t *g)
{
    idx_t l = -1, ii, maxl, idx1, idx2;
    const int o = 1 - d;  /* the other dimension */

    for (ii = 0; ii < len; ii++) {
        f[ii][0] = pf0[ii * stride];
        f[ii][1] = pf1[ii * stride];
    }
    for (ii = 0; ii < len; ii++) {
        if (pf0[ii * stride] >= 0) {
            double fd = (double)f[ii][d];
            double wR = 0.0;
            {
                double tw = (double)(f[ii][o] - coor[o]);
                wR += tw * tw;
            }
            while (l >= 1) {
                double a, b, c, uR = 0.0, vR = 0.0, f1;
                idx1 = g[l];
                f1 = (double)f[idx1][d];
                idx2 = g[l - 1];
                a = f1 - (double)f[idx2][d];
                b = fd - f1;
                c = a + b;
                {
                    double cc = (double)coor[o];
                    double tu = (double)f[idx2][o] - cc;
                    double tv = (double)f[idx1][o] - cc;
                    uR += tu * tu;
                    vR += tv * tv;
                }
                if (c * vR - b * uR - a * wR - a * b * c <= 0.0)
                    break;
                --l;
            }
            ++l;
            g[l] = ii;
        }
    }
    maxl = l;
    if (maxl >= 0) {
        l = 0;
        for (ii = 0; ii < len; ii++) {
            double delta1 = 0.0, t;
            int jj;
            for (jj = 0; jj < 2; jj++) {
                t = (double)(jj == d ? f[g[l]][jj] - ii : f[g[l]][jj] - coor[jj]);
                delta1 += t * t;
            }
            while (l < maxl) {
                double delta2 = 0.0;
                for (jj = 0; jj < 2; jj++) {
                    t = (double)(jj == d ? f[g[l + 1]][jj] - ii : f[g[l + 1]][jj] - coor[jj]);
                    delta2 += t * t;
                }
                if (delta1 <= delta2)
                    break;
                delta1 = delta2;
                ++l;
            }
            idx1 = g[l];
            pf0[ii * stride] = (int32_t)f[idx1][0];
            pf1[ii * stride] = (int32_t)f[idx1][1];
        }
    }
}

/* mask (rows x cols uint8, nonzero: a pixel to find the nearest zero pixel for) -> out (2 x rows x cols int32,
 * zero-initialised: the rows plane then the columns plane). */
static int feature_transform(const uint8_t *mask, idx_t rows, idx_t cols, int32_t *out)
{
    idx_t n = rows > cols ? rows : cols, r, c;
    idx_t (*f)[2] = malloc(sizeof(*f) * (size_t)(n > 0 ? n : 1));
    idx_t *g = malloc(sizeof(*g) * (size_t)(n > 0 ? n : 1));
    int32_t *p0 = out, *p1 = out + rows * cols;
    idx_t coor[2] = {0, 0};

    if (f == NULL || g == NULL) {
        free(f);
        free(g);
        return -1;
    }
    for (c = 0; c < cols; c++) {  /* dimension 0: every column */
        coor[1] = c;
        for (r = 0; r < rows; r++) {
            if (mask[r * cols + c]) {
                p0[r * cols + c] = -1;
            } else {
                p0[r * cols + c] = (int32_t)r;
                p1[r * cols + c] = (int32_t)c;
            }
        }
        voronoi_ft(p0 + c, p1 + c, rows, cols, coor, 0, f, g);
    }
    coor[1] = 0;
    for (r = 0; r < rows; r++) {  /* dimension 1: every row */
        coor[0] = r;
        voronoi_ft(p0 + r * cols, p1 + r * cols, cols, 1, coor, 1, f, g);
    }
    free(f);
    free(g);
    return 0;
}

/* --- line filters: SciPy's correlate1d (3 taps) and uniform_filter1d, mode "reflect" ------------------------------
 * Each line is copied into a double buffer extended by reflection (d c b a | a b c d | d c b a, repeated for lines
 * shorter than the extension, as SciPy's NI_ExtendLine), filtered with SciPy's formulas in SciPy's order, and stored
 * in the array's type (float or double). */

enum { KIND_UNIFORM = 0, KIND_DIFF = 1, KIND_SMOOTH = 2 };

static idx_t reflect_index(idx_t p, idx_t n)
{
    idx_t period = 2 * n, q = p % period;
    if (q < 0)
        q += period;
    return q < n ? q : period - 1 - q;
}

static void filter_line(const double *iline, double *oline, idx_t length, int kind, idx_t size)
{
    idx_t ll, k;
    if (kind == KIND_UNIFORM) {  /* iline[0] is the line's element -size/2 */
        double tmp = 0.0;
        const double *l1 = iline, *l2 = iline + size;
        for (k = 0; k < size; ++k)
            tmp += iline[k];
        oline[0] = tmp / size;
        for (ll = 1; ll < length; ++ll) {
            tmp += *l2++ - *l1++;
            oline[ll] = tmp / size;
        }
    } else if (kind == KIND_DIFF) {  /* weights [-1, 0, 1], antisymmetric: iline[0] is element -1 */
        for (ll = 0; ll < length; ll++) {
            const double *x = iline + ll + 1;
            double v = x[0] * 0.0;
            v += (x[-1] - x[1]) * -1.0;
            oline[ll] = v;
        }
    } else {  /* weights [1, 2, 1], symmetric */
        for (ll = 0; ll < length; ll++) {
            const double *x = iline + ll + 1;
            double v = x[0] * 2.0;
            v += (x[-1] + x[1]) * 1.0;
            oline[ll] = v;
        }
    }
}

static inline double load(const char *a, int is_double, idx_t at)
{
    return is_double ? ((const double *)a)[at] : (double)((const float *)a)[at];
}

static inline void store(char *a, int is_double, idx_t at, double v)
{
    if (is_double)
        ((double *)a)[at] = v;
    else
        ((float *)a)[at] = (float)v;
}

/* Lines along axis 0 (columns), computed a row at a time across every column (the same operations per element as
 * filter_line, in the same order; rows are contiguous, columns are not). */
static int column_filter(const char *in, char *out, idx_t rows, idx_t cols, int is_double, int kind, idx_t size)
{
    idx_t r, c, k;
    if (kind == KIND_UNIFORM) {
        idx_t before = size / 2;
        double *tmp = calloc((size_t)cols, sizeof(double));
        if (tmp == NULL)
            return -1;
        for (k = 0; k < size; ++k) {
            idx_t rr = reflect_index(k - before, rows) * cols;
            for (c = 0; c < cols; c++)
                tmp[c] += load(in, is_double, rr + c);
        }
        for (c = 0; c < cols; c++)
            store(out, is_double, c, tmp[c] / size);
        for (r = 1; r < rows; r++) {
            idx_t add = reflect_index(r - before - 1 + size, rows) * cols, sub = reflect_index(r - before - 1, rows) * cols;
            for (c = 0; c < cols; c++) {
                tmp[c] += load(in, is_double, add + c) - load(in, is_double, sub + c);
                store(out, is_double, r * cols + c, tmp[c] / size);
            }
        }
        free(tmp);
        return 0;
    }
    for (r = 0; r < rows; r++) {
        idx_t up = reflect_index(r - 1, rows) * cols, down = reflect_index(r + 1, rows) * cols;
        for (c = 0; c < cols; c++) {
            double x = load(in, is_double, r * cols + c), xl = load(in, is_double, up + c);
            double xr = load(in, is_double, down + c), v;
            if (kind == KIND_DIFF) {
                v = x * 0.0;
                v += (xl - xr) * -1.0;
            } else {
                v = x * 2.0;
                v += (xl + xr) * 1.0;
            }
            store(out, is_double, r * cols + c, v);
        }
    }
    return 0;
}

/* in/out: rows x cols arrays of one type (is_double), lines along axis (0: columns, 1: rows). */
static int line_filter(const char *in, char *out, idx_t rows, idx_t cols, int axis, int is_double, int kind,
                       idx_t size)
{
    idx_t before = kind == KIND_UNIFORM ? size / 2 : 1, after = kind == KIND_UNIFORM ? size - size / 2 - 1 : 1;
    double *ibuf, *obuf;
    idx_t line, k;

    if (axis == 0)
        return column_filter(in, out, rows, cols, is_double, kind, size);
    ibuf = malloc(sizeof(double) * (size_t)(cols + before + after));
    obuf = malloc(sizeof(double) * (size_t)cols);
    if (ibuf == NULL || obuf == NULL) {
        free(ibuf);
        free(obuf);
        return -1;
    }
    for (line = 0; line < rows; line++) {
        idx_t base = line * cols;
        /* the extension by reflection at both ends, the line itself copied straight */
        for (k = -before; k < 0; k++)
            ibuf[k + before] = load(in, is_double, base + reflect_index(k, cols));
        if (is_double)
            memcpy(ibuf + before, (const double *)in + base, sizeof(double) * (size_t)cols);
        else
            for (k = 0; k < cols; k++)
                ibuf[k + before] = (double)((const float *)in)[base + k];
        for (k = cols; k < cols + after; k++)
            ibuf[k + before] = load(in, is_double, base + reflect_index(k, cols));
        filter_line(ibuf, obuf, cols, kind, size);
        if (is_double)
            memcpy((double *)out + base, obuf, sizeof(double) * (size_t)cols);
        else
            for (k = 0; k < cols; k++)
                ((float *)out)[base + k] = (float)obuf[k];
    }
    free(ibuf);
    free(obuf);
    return 0;
}

static PyObject *py_line_filter(PyObject *self, PyObject *args)
{
    PyObject *iobj, *oobj;
    Py_ssize_t rows, cols, size;
    int axis, is_double, kind, rc;
    Py_buffer ib, ob;

    if (!PyArg_ParseTuple(args, "OOnniiin", &iobj, &oobj, &rows, &cols, &axis, &is_double, &kind, &size))
        return NULL;
    if (rows < 1 || cols < 1 || size < 1 || axis < 0 || axis > 1 || kind < 0 || kind > 2) {
        PyErr_SetString(PyExc_ValueError, "bad shape, axis, kind or size");
        return NULL;
    }
    if (PyObject_GetBuffer(iobj, &ib, PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (PyObject_GetBuffer(oobj, &ob, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0) {
        PyBuffer_Release(&ib);
        return NULL;
    }
    {
        Py_ssize_t need = rows * cols * (Py_ssize_t)(is_double ? sizeof(double) : sizeof(float));
        if (ib.len != need || ob.len != need || ib.buf == ob.buf) {
            PyBuffer_Release(&ib);
            PyBuffer_Release(&ob);
            PyErr_SetString(PyExc_ValueError, "buffers must be distinct and match the shape and type");
            return NULL;
        }
    }
    Py_BEGIN_ALLOW_THREADS
    rc = line_filter((const char *)ib.buf, (char *)ob.buf, rows, cols, axis, is_double, kind, size);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&ib);
    PyBuffer_Release(&ob);
    if (rc < 0)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyObject *py_feature_transform(PyObject *self, PyObject *args)
{
    PyObject *mobj, *oobj;
    Py_ssize_t rows, cols;
    Py_buffer mb, ob;
    int rc;

    if (!PyArg_ParseTuple(args, "OnnO", &mobj, &rows, &cols, &oobj))
        return NULL;
    if (rows < 0 || cols < 0) {
        PyErr_SetString(PyExc_ValueError, "negative shape");
        return NULL;
    }
    if (PyObject_GetBuffer(mobj, &mb, PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (PyObject_GetBuffer(oobj, &ob, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0) {
        PyBuffer_Release(&mb);
        return NULL;
    }
    if (mb.len != rows * cols || ob.len != (Py_ssize_t)sizeof(int32_t) * 2 * rows * cols) {
        PyBuffer_Release(&mb);
        PyBuffer_Release(&ob);
        PyErr_SetString(PyExc_ValueError, "buffer sizes do not match the shape");
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    rc = feature_transform((const uint8_t *)mb.buf, rows, cols, (int32_t *)ob.buf);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&mb);
    PyBuffer_Release(&ob);
    if (rc < 0)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* zero_invalid(a, mask, bands, pixels, itemsize): a[b, p] = 0 wherever mask[p] is 0, for every band b of a C-ordered
 * (bands, pixels) array of 4- or 8-byte floats: numpy's a[:, ~mask] = 0 (+0.0, the same bits), without its index. */
static PyObject *py_zero_invalid(PyObject *self, PyObject *args)
{
    PyObject *aobj, *mobj;
    Py_ssize_t bands, pixels, itemsize;
    Py_buffer ab, mb;

    if (!PyArg_ParseTuple(args, "OOnnn", &aobj, &mobj, &bands, &pixels, &itemsize))
        return NULL;
    if (bands < 0 || pixels < 0 || (itemsize != 4 && itemsize != 8)) {
        PyErr_SetString(PyExc_ValueError, "bad shape or item size");
        return NULL;
    }
    if (PyObject_GetBuffer(aobj, &ab, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (PyObject_GetBuffer(mobj, &mb, PyBUF_C_CONTIGUOUS) < 0) {
        PyBuffer_Release(&ab);
        return NULL;
    }
    if (ab.len != bands * pixels * itemsize || mb.len != pixels) {
        PyBuffer_Release(&ab);
        PyBuffer_Release(&mb);
        PyErr_SetString(PyExc_ValueError, "buffer sizes do not match the shape");
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS
    {
        const uint8_t *m = mb.buf;
        for (Py_ssize_t b = 0; b < bands; b++) {
            if (itemsize == 4) {
                float *a = (float *)ab.buf + b * pixels;
                for (Py_ssize_t p = 0; p < pixels; p++)
                    a[p] = m[p] ? a[p] : 0.0f; /* branch-free: the compiler blends */
            } else {
                double *a = (double *)ab.buf + b * pixels;
                for (Py_ssize_t p = 0; p < pixels; p++)
                    a[p] = m[p] ? a[p] : 0.0;
            }
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&ab);
    PyBuffer_Release(&mb);
    Py_RETURN_NONE;
}

/* labels_present(labels): the labels >= 0 present in a C-ordered int32 buffer, ascending, as a list (np.unique's
 * answer for a label raster: -1 for none, small non-negative labels); None when a label is below -1 (the caller
 * sorts instead). One pass marking a byte per label, without numpy's conversion of every pixel to intp. */
static PyObject *py_labels_present(PyObject *self, PyObject *args)
{
    PyObject *obj, *out = NULL;
    Py_buffer b;
    int status = 0; /* 1: a label below -1, 2: no memory */
    int32_t hi = -1;
    size_t cap = 1024;
    uint8_t *seen;

    if (!PyArg_ParseTuple(args, "O", &obj))
        return NULL;
    if (PyObject_GetBuffer(obj, &b, PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (b.len % 4) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "labels: a buffer of 4-byte integers expected");
        return NULL;
    }
    seen = calloc(cap, 1);
    if (seen == NULL) {
        PyBuffer_Release(&b);
        return PyErr_NoMemory();
    }
    Py_BEGIN_ALLOW_THREADS
    {
        const int32_t *l = b.buf;
        Py_ssize_t n = b.len / 4;
        for (Py_ssize_t p = 0; p < n; p++) {
            int32_t v = l[p];
            if (v < 0) {
                if (v < -1) {
                    status = 1;
                    break;
                }
                continue;
            }
            if ((size_t)v >= cap) {
                size_t ncap = cap * 2 > (size_t)v + 1 ? cap * 2 : (size_t)v + 1;
                uint8_t *g = realloc(seen, ncap);
                if (g == NULL) {
                    status = 2;
                    break;
                }
                memset(g + cap, 0, ncap - cap);
                seen = g;
                cap = ncap;
            }
            seen[v] = 1;
            if (v > hi)
                hi = v;
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&b);
    if (status == 2) {
        free(seen);
        return PyErr_NoMemory();
    }
    if (status == 1) {
        free(seen);
        Py_RETURN_NONE;
    }
    out = PyList_New(0);
    for (int32_t v = 0; out != NULL && v <= hi; v++) {
        if (seen[v]) {
            PyObject *x = PyLong_FromLong(v);
            if (x == NULL || PyList_Append(out, x) < 0)
                Py_CLEAR(out);
            Py_XDECREF(x);
        }
    }
    free(seen);
    return out;
}

static PyMethodDef methods[] = {
    {"feature_transform", py_feature_transform, METH_VARARGS,
     "feature_transform(mask_u8, rows, cols, out_int32): nearest zero pixel of every pixel (SciPy's tie-breaking)."},
    {"zero_invalid", py_zero_invalid, METH_VARARGS,
     "zero_invalid(a, mask_u8, bands, pixels, itemsize): a[:, ~mask] = 0 for a C-ordered float array."},
    {"labels_present", py_labels_present, METH_VARARGS,
     "labels_present(int32_labels): the labels >= 0 present, ascending (a list); None if one is below -1."},
    {"line_filter", py_line_filter, METH_VARARGS,
     "line_filter(in, out, rows, cols, axis, is_double, kind, size): SciPy's uniform (0), [-1,0,1] (1) or [1,2,1] "
     "(2) filter of every line along axis, mode reflect."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_ndi", NULL, -1, methods};

PyMODINIT_FUNC PyInit__ndi(void) { return PyModule_Create(&module); }
