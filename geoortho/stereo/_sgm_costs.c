/* geoortho.stereo._sgm_costs: the dense matcher's matching costs in C, without the GIL (see sgm_native.py).
 *
 * census (7 x 7, 48 bits, the same bit order as the numba kernel of sgm.py), the census cost volume (popcount of
 * the XOR), and the NCC cost volume (running window sums per disparity; ncc.py's numpy version is the reference),
 * uint8, in the (rows, cols, ndv) layout of _sgm.c's aggregation (ndv: the disparities rounded up to 16).
 */
#include "_sgm_common.h"

/* ---------------------------------------------------------------------------------------------- census */

HOT static void census_rows(const float *img, const uint8_t *ok, Py_ssize_t rows, Py_ssize_t cols, Py_ssize_t y0,
                            Py_ssize_t y1, uint64_t *out)
{
    for (Py_ssize_t y = y0; y < y1; y++) {
        uint64_t *restrict o = out + y * cols;
        if (y < 3 || y >= rows - 3 || cols < 7) {
            memset(o, 0, sizeof(uint64_t) * (size_t)cols);
            continue;
        }
        const float *restrict c = img + y * cols;
        Py_ssize_t n = cols - 6; /* x = 3 .. cols - 4: one neighbour offset at a time, along the row */
        for (Py_ssize_t x = 0; x < n; x++)
            o[x + 3] = 0;
        for (int dy = -3; dy <= 3; dy++)
            for (int dx = -3; dx <= 3; dx++) {
                if (dy == 0 && dx == 0)
                    continue;
                const float *restrict r = img + (y + dy) * cols + dx;
                for (Py_ssize_t x = 3; x < cols - 3; x++)
                    o[x] = (o[x] << 1) | (uint64_t)(r[x] < c[x]);
            }
        o[0] = o[1] = o[2] = o[cols - 1] = o[cols - 2] = o[cols - 3] = 0;
        const uint8_t *k = ok + y * cols;
        for (Py_ssize_t x = 0; x < cols; x++)
            o[x] = k[x] ? o[x] : 0;
    }
}

PyDoc_STRVAR(census_doc, "census(img, ok, rows, cols, y0, y1, out): 48-bit 7 x 7 census of rows y0..y1 (0 where "
             "the window is not valid).");

static PyObject *census(PyObject *self, PyObject *args)
{
    PyObject *o[3];
    Py_ssize_t rows, cols, y0, y1;
    if (!PyArg_ParseTuple(args, "OOnnnnO", &o[0], &o[1], &rows, &cols, &y0, &y1, &o[2]))
        return NULL;
    if (rows < 1 || cols < 1 || y0 < 0 || y1 > rows || y0 > y1) {
        PyErr_SetString(PyExc_ValueError, "bad shape");
        return NULL;
    }
    Py_buffer b[3];
    Py_ssize_t n = rows * cols;
    const Py_ssize_t sz[3] = {n * 4, n, n * 8};
    const int wr[3] = {0, 0, 1};
    const char *nm[3] = {"img", "ok", "out"};
    if (get_buffers(o, b, sz, wr, nm, 3) < 0)
        return NULL;
    Py_BEGIN_ALLOW_THREADS
    census_rows(b[0].buf, b[1].buf, rows, cols, y0, y1, b[2].buf);
    Py_END_ALLOW_THREADS
    release(b, 3);
    Py_RETURN_NONE;
}

/* ----------------------------------------------------------------------------------------- cost volume */

HOT static void cost_rows(const uint64_t *cl, const uint8_t *okl, const uint64_t *cr, const uint8_t *okr,
                          Py_ssize_t cols, Py_ssize_t dmin, Py_ssize_t nd, Py_ssize_t ndv, int cmax, Py_ssize_t y0,
                          Py_ssize_t y1, uint8_t *out)
{
    for (Py_ssize_t y = y0; y < y1; y++)
        for (Py_ssize_t x = 0; x < cols; x++) {
            Py_ssize_t p = y * cols + x;
            uint8_t *o = out + p * ndv;
            for (Py_ssize_t k = nd; k < ndv; k++)
                o[k] = 0;
            /* the disparities whose right pixel is inside: x - dmin - k in [0, cols) */
            Py_ssize_t k0 = x - dmin - (cols - 1) > 0 ? x - dmin - (cols - 1) : 0;
            Py_ssize_t k1 = x - dmin + 1 < nd ? x - dmin + 1 : nd;
            if (!okl[p] || k1 <= k0) {
                for (Py_ssize_t k = 0; k < nd; k++)
                    o[k] = (uint8_t)cmax;
                continue;
            }
            for (Py_ssize_t k = 0; k < k0; k++)
                o[k] = (uint8_t)cmax;
            for (Py_ssize_t k = k1; k < nd; k++)
                o[k] = (uint8_t)cmax;
            uint64_t v = cl[p];
            const uint64_t *r = cr + y * cols + x - dmin;
            const uint8_t *rk = okr + y * cols + x - dmin;
            for (Py_ssize_t k = k0; k < k1; k++) {
                uint8_t h = (uint8_t)__builtin_popcountll(v ^ r[-k]);
                o[k] = rk[-k] ? h : (uint8_t)cmax;
            }
        }
}

PyDoc_STRVAR(cost_doc, "cost(cl, okl, cr, okr, rows, cols, dmin, nd, ndv, cmax, y0, y1, out): Hamming distances of "
             "the census codes, (rows, cols, ndv) uint8 (lanes past nd 0); cmax where either pixel has no code.");

static PyObject *cost(PyObject *self, PyObject *args)
{
    PyObject *o[5];
    Py_ssize_t rows, cols, dmin, nd, ndv, y0, y1;
    int cmax;
    if (!PyArg_ParseTuple(args, "OOOOnnnnninnO", &o[0], &o[1], &o[2], &o[3], &rows, &cols, &dmin, &nd, &ndv, &cmax,
                          &y0, &y1, &o[4]))
        return NULL;
    if (rows < 1 || cols < 1 || nd < 1 || ndv < nd || cmax < 0 || cmax > 255 || y0 < 0 || y1 > rows || y0 > y1) {
        PyErr_SetString(PyExc_ValueError, "bad shape");
        return NULL;
    }
    Py_buffer b[5];
    Py_ssize_t n = rows * cols;
    const Py_ssize_t sz[5] = {n * 8, n, n * 8, n, n * ndv};
    const int wr[5] = {0, 0, 0, 0, 1};
    const char *nm[5] = {"cl", "okl", "cr", "okr", "out"};
    if (get_buffers(o, b, sz, wr, nm, 5) < 0)
        return NULL;
    Py_BEGIN_ALLOW_THREADS
    cost_rows(b[0].buf, b[1].buf, b[2].buf, b[3].buf, cols, dmin, nd, ndv, cmax, y0, y1, b[4].buf);
    Py_END_ALLOW_THREADS
    release(b, 5);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------------------------------------- NCC cost */

typedef struct {
    const double *L, *R, *mL, *mR, *sL, *sR; /* images (zero-mean), window means and standard deviations */
    const uint8_t *okl, *okr;
    Py_ssize_t rows, cols, dmin, nd, ndv, half;
    int cmax;
} Ncc;

/* Disparity k's costs: the window sums of L(x) R(x - d) kept per column as the window moves down the rows. */
HOT static void ncc_disparity(const Ncc *m, Py_ssize_t k, double *colsum, uint8_t *out)
{
    Py_ssize_t rows = m->rows, cols = m->cols, h = m->half, d = m->dmin + k, w = 2 * h + 1;
    Py_ssize_t x0 = d > 0 ? d : 0, x1 = cols + d < cols ? cols + d : cols; /* x - d inside */
    double inv = 1.0 / (double)(w * w), half_cmax = 0.5 * m->cmax;
    for (Py_ssize_t x = 0; x < cols; x++)
        colsum[x] = 0.0;
    if (x1 <= x0) {
        for (Py_ssize_t p = 0; p < rows * cols; p++)
            out[p * m->ndv + k] = (uint8_t)m->cmax;
        return;
    }
    for (Py_ssize_t y = 0; y < h && y < rows; y++)
        for (Py_ssize_t x = x0; x < x1; x++)
            colsum[x] += m->L[y * cols + x] * m->R[y * cols + x - d];
    for (Py_ssize_t y = 0; y < rows; y++) {
        if (y + h < rows) {
            const double *l = m->L + (y + h) * cols, *r = m->R + (y + h) * cols - d;
            for (Py_ssize_t x = x0; x < x1; x++)
                colsum[x] += l[x] * r[x];
        }
        if (y - h - 1 >= 0) {
            const double *l = m->L + (y - h - 1) * cols, *r = m->R + (y - h - 1) * cols - d;
            for (Py_ssize_t x = x0; x < x1; x++)
                colsum[x] -= l[x] * r[x];
        }
        double run = 0.0;
        for (Py_ssize_t x = 0; x < h && x < cols; x++)
            run += colsum[x];
        for (Py_ssize_t x = 0; x < cols; x++) {
            Py_ssize_t p = y * cols + x, xr = x - d;
            if (x + h < cols) /* run: columns x - h .. x + h */
                run += colsum[x + h];
            int c = m->cmax;
            if (m->okl[p] && xr >= 0 && xr < cols && m->okr[p - d]) {
                double sl = m->sL[p], sr = m->sR[p - d], ncc = 0.0;
                if (sl > 0.0 && sr > 0.0) {
                    ncc = (run * inv - m->mL[p] * m->mR[p - d]) / (sl * sr);
                    ncc = ncc > 1.0 ? 1.0 : (ncc < -1.0 ? -1.0 : ncc);
                }
                c = (int)nearbyint(half_cmax * (1.0 - ncc));
            }
            out[p * m->ndv + k] = (uint8_t)c;
            if (x - h >= 0)
                run -= colsum[x - h];
        }
    }
}

PyDoc_STRVAR(ncc_doc, "ncc(L, R, mL, mR, sL, sR, okl, okr, rows, cols, dmin, nd, ndv, half, cmax, k0, k1, out): "
             "NCC costs of disparities k0..k1 (float64 images made zero-mean, their window means and standard "
             "deviations, 0 where flat), into the (rows, cols, ndv) uint8 volume.");

static PyObject *ncc(PyObject *self, PyObject *args)
{
    PyObject *o[9];
    Ncc m;
    Py_ssize_t k0, k1;
    if (!PyArg_ParseTuple(args, "OOOOOOOOnnnnnninnO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7],
                          &m.rows, &m.cols, &m.dmin, &m.nd, &m.ndv, &m.half, &m.cmax, &k0, &k1, &o[8]))
        return NULL;
    if (m.rows < 1 || m.cols < 1 || m.nd < 1 || m.ndv < m.nd || m.half < 0 || m.cmax < 0 || m.cmax > 255 || k0 < 0
        || k1 > m.nd || k0 > k1) {
        PyErr_SetString(PyExc_ValueError, "bad shape");
        return NULL;
    }
    Py_buffer b[9];
    Py_ssize_t n = m.rows * m.cols;
    const Py_ssize_t sz[9] = {n * 8, n * 8, n * 8, n * 8, n * 8, n * 8, n, n, n * m.ndv};
    const int wr[9] = {0, 0, 0, 0, 0, 0, 0, 0, 1};
    const char *nm[9] = {"L", "R", "mL", "mR", "sL", "sR", "okl", "okr", "out"};
    if (get_buffers(o, b, sz, wr, nm, 9) < 0)
        return NULL;
    m.L = b[0].buf, m.R = b[1].buf, m.mL = b[2].buf, m.mR = b[3].buf, m.sL = b[4].buf, m.sR = b[5].buf;
    m.okl = b[6].buf, m.okr = b[7].buf;
    double *colsum = malloc(sizeof(double) * (size_t)m.cols);
    if (!colsum) {
        release(b, 9);
        return PyErr_NoMemory();
    }
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = k0; k < k1; k++)
        ncc_disparity(&m, k, colsum, b[8].buf);
    Py_END_ALLOW_THREADS
    free(colsum);
    release(b, 9);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"census", census, METH_VARARGS, census_doc},
    {"cost", cost, METH_VARARGS, cost_doc},
    {"ncc", ncc, METH_VARARGS, ncc_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_sgm_costs", "The dense matcher's matching costs in C (see sgm_native.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__sgm_costs(void)
{
    return PyModule_Create(&module);
}
