/* geoortho.ortho._native: the ortho engine's per-pixel loop, fused and without the GIL.
 *
 * One call handles a whole unit of work: for every output pixel it finds the source position (from the lattice's
 * polynomial-in-height coefficients interpolated bilinearly between nodes and evaluated at the pixel's own
 * normalized height, or from given positions), tests it against the image and the height mask, samples the source
 * window with exact double-precision kernel weights (nearest, bilinear, Keys cubic a = -0.5, Lanczos a = 4),
 * honours the source mask (masked taps get no weight, the rest are renormalized; a pixel is valid when the source
 * pixel containing its position is valid) and rounds half up and saturates to the output type.
 *
 * It is the same arithmetic as the numpy path in resample.py / lattice.py (which stays as the reference and the
 * fallback when this module is not built), in double instead of float32: the two agree to ~1e-5 px in position.
 *
 * Window coordinates: the centre of window pixel (i, j) is at (u, v) = (j, i).
 * Data types (codes): 0 uint8, 1 uint16, 2 int16, 3 float32.
 * Kernels (codes): 0 nearest, 1 bilinear, 2 cubic, 3 lanczos.
 *
 * Only the buffer protocol is used (no numpy headers): the Python side (native.py) checks shapes and types.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAX_BANDS 64
#define MAX_DEGREE 7

typedef struct {
    const void *src;            /* bands x wr x wc */
    const uint8_t *svalid;      /* wr x wc or NULL */
    int dtype, kernel;
    Py_ssize_t bands, wr, wc;
    double umin, umax, vmin, vmax;  /* image edges in window coordinates: inside is [min, max) */
    void *out;                  /* bands x rows x cols */
    uint8_t *valid;             /* rows x cols */
    Py_ssize_t npix;            /* rows * cols (band stride of out) */
    double nodata;
} Sampler;

/* floor without a libm call (x86-64 before SSE4.1 has no rounding instruction); |x| < 2**62 */
static inline double ffloor(double x)
{
    double i = (double)(long long)x;
    return i - (double)(x < i);
}

static inline double sinc(double x)
{
    if (x == 0.0)
        return 1.0;
    x *= M_PI;
    return sin(x) / x;
}

/* weights of the taps i0 + lo .. i0 + lo + n - 1 for fractional offset f (position = i0 + f) */
static inline int kernel_weights(int kernel, double f, double *w)
{
    if (kernel == 1) {
        w[0] = 1.0 - f;
        w[1] = f;
        return 2;
    }
    if (kernel == 2) {
        const double a = -0.5;
        double d[4] = {f + 1.0, f, 1.0 - f, 2.0 - f};
        for (int k = 0; k < 4; k++) {
            double x = d[k];
            w[k] = (k == 1 || k == 2) ? ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
                                      : ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a;
        }
        return 4;
    }
    double total = 0.0;
    for (int k = 0; k < 8; k++) {
        double x = f - (double)(k - 3);
        w[k] = sinc(x) * sinc(x / 4.0);
        total += w[k];
    }
    for (int k = 0; k < 8; k++)
        w[k] /= total;
    return 8;
}

/* rounding half up and saturation to each output type */
static inline uint8_t to_u8(double x) { double y = ffloor(x + 0.5); return (uint8_t)(y < 0 ? 0 : y > 255 ? 255 : y); }
static inline uint16_t to_u16(double x) { double y = ffloor(x + 0.5); return (uint16_t)(y < 0 ? 0 : y > 65535 ? 65535 : y); }
static inline int16_t to_i16(double x) { double y = ffloor(x + 0.5); return (int16_t)(y < -32768 ? -32768 : y > 32767 ? 32767 : y); }
static inline float to_f32(double x) { return (float)x; }

/* Sample a row of n output pixels p0 .. p0 + n - 1 at window positions u[i], v[i]; hv: height validity or NULL.
   Writes out (all bands) and valid; returns the number of valid pixels. One function per source type. */
#define DEFINE_ROW(NAME, T, CONV)                                                                                  \
static Py_ssize_t row_##NAME(const Sampler *s, const double *u, const double *v, const uint8_t *hv, Py_ssize_t p0, \
                             Py_ssize_t n)                                                                         \
{                                                                                                                  \
    const T *src = (const T *)s->src;                                                                              \
    T *out = (T *)s->out;                                                                                          \
    const Py_ssize_t wr = s->wr, wc = s->wc, plane = s->wr * s->wc, bands = s->bands, npix = s->npix;             \
    const uint8_t *sv = s->svalid;                                                                                 \
    const T nod = CONV(s->nodata);                                                                                 \
    const int kernel = s->kernel;                                                                                  \
    Py_ssize_t nvalid = 0;                                                                                         \
    for (Py_ssize_t i = 0; i < n; i++) {                                                                           \
        const Py_ssize_t p = p0 + i;                                                                               \
        const double x = u[i], y = v[i];                                                                           \
        if ((hv && !hv[p]) || !(x >= s->umin && x < s->umax && y >= s->vmin && y < s->vmax))                       \
            goto invalid;                                                                                          \
        {                                                                                                          \
            const double fx0 = ffloor(x), fy0 = ffloor(y);                                                         \
            const Py_ssize_t ix = (Py_ssize_t)fx0, iy = (Py_ssize_t)fy0;                                           \
            const double fx = x - fx0, fy = y - fy0;                                                               \
            if (kernel == 1 && !sv && ix >= 0 && iy >= 0 && ix + 1 < wc && iy + 1 < wr) {                          \
                const Py_ssize_t i00 = iy * wc + ix;                                                               \
                for (Py_ssize_t b = 0; b < bands; b++) {                                                           \
                    const T *sb = src + b * plane + i00;                                                           \
                    const double a = sb[0], c = sb[1], d = sb[wc], e = sb[wc + 1];                                 \
                    const double top = a + fx * (c - a), bot = d + fx * (e - d);                                   \
                    out[b * npix + p] = CONV(top + fy * (bot - top));                                              \
                }                                                                                                  \
                s->valid[p] = 1;                                                                                   \
                nvalid++;                                                                                          \
                continue;                                                                                          \
            }                                                                                                      \
            /* the pixel containing the position decides validity (as GDAL's warper) */                           \
            const Py_ssize_t cx = (Py_ssize_t)ffloor(x + 0.5), cy = (Py_ssize_t)ffloor(y + 0.5);                   \
            if (cx < 0 || cy < 0 || cx >= wc || cy >= wr || (sv && !sv[cy * wc + cx]))                             \
                goto invalid;                                                                                      \
            if (kernel == 0) {                                                                                     \
                for (Py_ssize_t b = 0; b < bands; b++)                                                             \
                    out[b * npix + p] = src[b * plane + cy * wc + cx];                                             \
                s->valid[p] = 1;                                                                                   \
                nvalid++;                                                                                          \
                continue;                                                                                          \
            }                                                                                                      \
            double wx[8], wy[8], acc[MAX_BANDS], wsum = 0.0;                                                       \
            const int nt = kernel_weights(kernel, fx, wx);                                                         \
            kernel_weights(kernel, fy, wy);                                                                        \
            const Py_ssize_t lo = 1 - nt / 2; /* first tap offset: 0, -1, -3 */                                    \
            for (Py_ssize_t b = 0; b < bands; b++)                                                                 \
                acc[b] = 0.0;                                                                                      \
            for (int ti = 0; ti < nt; ti++) {                                                                      \
                const Py_ssize_t r = iy + lo + ti;                                                                 \
                if (r < 0 || r >= wr)                                                                              \
                    continue;                                                                                      \
                for (int tj = 0; tj < nt; tj++) {                                                                  \
                    const Py_ssize_t c = ix + lo + tj;                                                             \
                    if (c < 0 || c >= wc)                                                                          \
                        continue;                                                                                  \
                    const Py_ssize_t idx = r * wc + c;                                                             \
                    if (sv && !sv[idx])                                                                            \
                        continue;                                                                                  \
                    const double w = wy[ti] * wx[tj];                                                              \
                    wsum += w;                                                                                     \
                    for (Py_ssize_t b = 0; b < bands; b++)                                                         \
                        acc[b] += w * (double)src[b * plane + idx];                                                \
                }                                                                                                  \
            }                                                                                                      \
            if (sv) {                                                                                              \
                if (!(wsum > 1e-6))                                                                                \
                    goto invalid;                                                                                  \
                for (Py_ssize_t b = 0; b < bands; b++)                                                             \
                    out[b * npix + p] = CONV(acc[b] / wsum);                                                       \
            } else {                                                                                               \
                for (Py_ssize_t b = 0; b < bands; b++)                                                             \
                    out[b * npix + p] = CONV(acc[b]);                                                              \
            }                                                                                                      \
            s->valid[p] = 1;                                                                                       \
            nvalid++;                                                                                              \
            continue;                                                                                              \
        }                                                                                                          \
    invalid:                                                                                                       \
        for (Py_ssize_t b = 0; b < bands; b++)                                                                     \
            out[b * npix + p] = nod;                                                                               \
        s->valid[p] = 0;                                                                                           \
    }                                                                                                              \
    return nvalid;                                                                                                 \
}

DEFINE_ROW(u8, uint8_t, to_u8)
DEFINE_ROW(u16, uint16_t, to_u16)
DEFINE_ROW(i16, int16_t, to_i16)
DEFINE_ROW(f32, float, to_f32)

/* The common case spelled out: one band, bilinear, no source mask. Pixels whose four taps are inside the window
   and whose position is inside the image are done here (positions >= 0, so truncation is floor; a convex
   combination of unsigned values is >= 0, so adding 0.5 and truncating rounds half up); the others go to the general
   row function one by one. Locals instead of the struct's fields let the compiler keep them in registers. */
#define DEFINE_FAST_ROW(NAME, T, FASTCONV)                                                                         \
static Py_ssize_t fast_row_##NAME(const Sampler *s, const double *u, const double *v, const uint8_t *hv,           \
                                  Py_ssize_t p0, Py_ssize_t n)                                                     \
{                                                                                                                  \
    const T *restrict src = (const T *)s->src;                                                                     \
    T *restrict out = (T *)s->out + p0;                                                                            \
    uint8_t *restrict valid = s->valid + p0;                                                                       \
    const uint8_t *hvp = hv ? hv + p0 : NULL;                                                                      \
    const Py_ssize_t wc = s->wc;                                                                                   \
    const double umin = s->umin > 0.0 ? s->umin : 0.0, vmin = s->vmin > 0.0 ? s->vmin : 0.0;                       \
    const double umax = s->umax < (double)(s->wc - 1) ? s->umax : (double)(s->wc - 1);                             \
    const double vmax = s->vmax < (double)(s->wr - 1) ? s->vmax : (double)(s->wr - 1);                             \
    Py_ssize_t nvalid = 0;                                                                                         \
    for (Py_ssize_t i = 0; i < n; i++) {                                                                           \
        const double x = u[i], y = v[i];                                                                           \
        if ((!hvp || hvp[i]) && x >= umin && x < umax && y >= vmin && y < vmax) {                                  \
            const Py_ssize_t ix = (Py_ssize_t)x, iy = (Py_ssize_t)y;                                               \
            const double fx = x - (double)ix, fy = y - (double)iy;                                                 \
            const T *sb = src + iy * wc + ix;                                                                      \
            const double a = sb[0], c = sb[1], d = sb[wc], e = sb[wc + 1];                                         \
            const double top = a + fx * (c - a), bot = d + fx * (e - d);                                           \
            out[i] = FASTCONV(top + fy * (bot - top));                                                             \
            valid[i] = 1;                                                                                          \
            nvalid++;                                                                                              \
        } else {                                                                                                   \
            nvalid += row_##NAME(s, u + i, v + i, hv, p0 + i, 1);                                                  \
        }                                                                                                          \
    }                                                                                                              \
    return nvalid;                                                                                                 \
}

#define CONV_U8(x) ((uint8_t)((x) + 0.5))
#define CONV_U16(x) ((uint16_t)((x) + 0.5))
DEFINE_FAST_ROW(u8, uint8_t, CONV_U8)
DEFINE_FAST_ROW(u16, uint16_t, CONV_U16)
DEFINE_FAST_ROW(i16, int16_t, to_i16)
DEFINE_FAST_ROW(f32, float, to_f32)

static Py_ssize_t sample_row(const Sampler *s, const double *u, const double *v, const uint8_t *hv, Py_ssize_t p0,
                             Py_ssize_t n)
{
    if (s->kernel == 1 && !s->svalid && s->bands == 1) {
        switch (s->dtype) {
        case 0: return fast_row_u8(s, u, v, hv, p0, n);
        case 1: return fast_row_u16(s, u, v, hv, p0, n);
        case 2: return fast_row_i16(s, u, v, hv, p0, n);
        default: return fast_row_f32(s, u, v, hv, p0, n);
        }
    }
    switch (s->dtype) {
    case 0: return row_u8(s, u, v, hv, p0, n);
    case 1: return row_u16(s, u, v, hv, p0, n);
    case 2: return row_i16(s, u, v, hv, p0, n);
    default: return row_f32(s, u, v, hv, p0, n);
    }
}

static int get_buffer(PyObject *obj, Py_buffer *view, Py_ssize_t min_len, int writable, const char *name)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (view->len < min_len) {
        PyErr_Format(PyExc_ValueError, "%s: buffer of %zd bytes, need %zd", name, view->len, min_len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static const Py_ssize_t ITEMSIZE[4] = {1, 2, 2, 4};

/* Common arguments: src, svalid|None, dtype, kernel, bands, wr, wc, (umin, umax, vmin, vmax), out, valid, nodata,
   rows, cols, hvalid|None */
typedef struct {
    Py_buffer src, svalid, out, valid, hvalid;
    int has_svalid, has_hvalid;
} Buffers;

static void release(Buffers *bf)
{
    PyBuffer_Release(&bf->src);
    PyBuffer_Release(&bf->out);
    PyBuffer_Release(&bf->valid);
    if (bf->has_svalid)
        PyBuffer_Release(&bf->svalid);
    if (bf->has_hvalid)
        PyBuffer_Release(&bf->hvalid);
}

static int setup(Sampler *s, Buffers *bf, PyObject *src, PyObject *svalid, PyObject *out, PyObject *valid,
                 PyObject *hvalid, Py_ssize_t rows, Py_ssize_t cols)
{
    memset(bf, 0, sizeof(*bf));
    if (s->dtype < 0 || s->dtype > 3 || s->kernel < 0 || s->kernel > 3 || s->bands < 1 || s->bands > MAX_BANDS ||
        s->wr < 1 || s->wc < 1 || rows < 1 || cols < 1) {
        PyErr_SetString(PyExc_ValueError, "bad dtype, kernel, band count or shape");
        return -1;
    }
    Py_ssize_t isz = ITEMSIZE[s->dtype];
    s->npix = rows * cols;
    if (get_buffer(src, &bf->src, s->bands * s->wr * s->wc * isz, 0, "src") < 0)
        return -1;
    if (get_buffer(out, &bf->out, s->bands * s->npix * isz, 1, "out") < 0) {
        PyBuffer_Release(&bf->src);
        return -1;
    }
    if (get_buffer(valid, &bf->valid, s->npix, 1, "valid") < 0) {
        PyBuffer_Release(&bf->src);
        PyBuffer_Release(&bf->out);
        return -1;
    }
    if (svalid != Py_None) {
        if (get_buffer(svalid, &bf->svalid, s->wr * s->wc, 0, "svalid") < 0) {
            PyBuffer_Release(&bf->src);
            PyBuffer_Release(&bf->out);
            PyBuffer_Release(&bf->valid);
            return -1;
        }
        bf->has_svalid = 1;
    }
    if (hvalid != Py_None) {
        if (get_buffer(hvalid, &bf->hvalid, s->npix, 0, "hvalid") < 0) {
            release(bf);
            return -1;
        }
        bf->has_hvalid = 1;
    }
    s->src = bf->src.buf;
    s->svalid = bf->has_svalid ? (const uint8_t *)bf->svalid.buf : NULL;
    s->out = bf->out.buf;
    s->valid = (uint8_t *)bf->valid.buf;
    return 0;
}

PyDoc_STRVAR(sample_lattice_doc,
"sample_lattice(src, svalid, dtype, kernel, bands, wr, wc, umin, umax, vmin, vmax, out, valid, nodata,\n"
"               rows, cols, hvalid, h, hc, inv_hr, coef, step, degree, ny, nx) -> number of valid pixels\n\n"
"coef: float64 (2, degree + 1, ny, nx), the coefficients of t**k of the window position (u, v) at the lattice\n"
"nodes (node (i, j) at tile-pixel corner coordinates (j step, i step)), t = (h - hc) * inv_hr; h: float32\n"
"(rows, cols).");

static PyObject *sample_lattice(PyObject *self, PyObject *args)
{
    PyObject *src, *svalid, *out, *valid, *hvalid, *tobj, *cobj;
    Sampler s;
    Py_ssize_t rows, cols, step, ny, nx;
    int degree;
    double hc, inv_hr;
    if (!PyArg_ParseTuple(args, "OOiinnnddddOOdnnOOddOninn", &src, &svalid, &s.dtype, &s.kernel, &s.bands, &s.wr,
                          &s.wc, &s.umin, &s.umax, &s.vmin, &s.vmax, &out, &valid, &s.nodata, &rows, &cols,
                          &hvalid, &tobj, &hc, &inv_hr, &cobj, &step, &degree, &ny, &nx))
        return NULL;
    if (degree < 0 || degree > MAX_DEGREE || step < 1 || nx < 2 || ny < 2) {
        PyErr_SetString(PyExc_ValueError, "bad lattice degree, step or size");
        return NULL;
    }
    Buffers bf;
    if (setup(&s, &bf, src, svalid, out, valid, hvalid, rows, cols) < 0)
        return NULL;
    Py_buffer tb, cb;
    if (get_buffer(tobj, &tb, rows * cols * 4, 0, "h") < 0) {
        release(&bf);
        return NULL;
    }
    Py_ssize_t nk = degree + 1;
    if (get_buffer(cobj, &cb, 2 * nk * ny * nx * 8, 0, "coef") < 0) {
        PyBuffer_Release(&tb);
        release(&bf);
        return NULL;
    }
    const float *t = (const float *)tb.buf;
    const double *coef = (const double *)cb.buf;
    const uint8_t *hv = bf.has_hvalid ? (const uint8_t *)bf.hvalid.buf : NULL;
    Py_ssize_t nvalid = 0;
    int failed = 0;
    /* per column: node index and weight; per row: coefficients interpolated between node rows (and differences) */
    Py_ssize_t *jx = malloc(sizeof(Py_ssize_t) * cols);
    double *fx = malloc(sizeof(double) * cols);
    double *rowc = malloc(sizeof(double) * 2 * nk * nx * 2);
    double *rowuv = malloc(sizeof(double) * 2 * cols);
    if (!jx || !fx || !rowc || !rowuv) {
        failed = 1;
    } else {
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t c = 0; c < cols; c++) {
            double pc = (c + 0.5) / (double)step;
            Py_ssize_t j = (Py_ssize_t)ffloor(pc);
            if (j > nx - 2)
                j = nx - 2;
            jx[c] = j;
            fx[c] = pc - j;
        }
        for (Py_ssize_t r = 0; r < rows; r++) {
            double pr = (r + 0.5) / (double)step;
            Py_ssize_t i = (Py_ssize_t)ffloor(pr);
            if (i > ny - 2)
                i = ny - 2;
            double fy = pr - i;
            /* rowc[(axis * nk + k) * nx * 2 + 2 j] = value at node column j on this row, [.. + 1] = difference to j+1 */
            for (Py_ssize_t a = 0; a < 2 * nk; a++) {
                const double *c0 = coef + (a * ny + i) * nx, *c1 = c0 + nx;
                double *rc = rowc + a * nx * 2;
                for (Py_ssize_t j = 0; j < nx; j++)
                    rc[2 * j] = c0[j] + fy * (c1[j] - c0[j]);
                for (Py_ssize_t j = 0; j + 1 < nx; j++)
                    rc[2 * j + 1] = rc[2 * j + 2] - rc[2 * j];
            }
            double *ur = rowuv, *vr = rowuv + cols;
            if (degree == 1) { /* the common case, spelled out */
                const double *a0 = rowc, *a1 = rowc + nx * 2, *b0 = rowc + 2 * nx * 2, *b1 = rowc + 3 * nx * 2;
                const float *tr = t + r * cols;
                for (Py_ssize_t c = 0; c < cols; c++) {
                    const double tt = ((double)tr[c] - hc) * inv_hr, f = fx[c];
                    const Py_ssize_t j2 = 2 * jx[c];
                    ur[c] = (a0[j2] + f * a0[j2 + 1]) + tt * (a1[j2] + f * a1[j2 + 1]);
                    vr[c] = (b0[j2] + f * b0[j2 + 1]) + tt * (b1[j2] + f * b1[j2 + 1]);
                }
                nvalid += sample_row(&s, ur, vr, hv, r * cols, cols);
                continue;
            }
            for (Py_ssize_t c = 0; c < cols; c++) {
                const double tt = ((double)t[r * cols + c] - hc) * inv_hr, f = fx[c];
                const Py_ssize_t j2 = 2 * jx[c];
                for (int a = 0; a < 2; a++) {
                    const double *rc = rowc + (a * nk) * nx * 2 + j2;
                    double acc = rc[degree * nx * 2] + f * rc[degree * nx * 2 + 1];
                    for (int k = degree - 1; k >= 0; k--)
                        acc = acc * tt + (rc[k * nx * 2] + f * rc[k * nx * 2 + 1]);
                    (a ? vr : ur)[c] = acc;
                }
            }
            nvalid += sample_row(&s, ur, vr, hv, r * cols, cols);
        }
        Py_END_ALLOW_THREADS
    }
    free(jx);
    free(fx);
    free(rowc);
    free(rowuv);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&cb);
    release(&bf);
    if (failed)
        return PyErr_NoMemory();
    return PyLong_FromSsize_t(nvalid);
}

PyDoc_STRVAR(sample_positions_doc,
"sample_positions(src, svalid, dtype, kernel, bands, wr, wc, umin, umax, vmin, vmax, out, valid, nodata,\n"
"                 rows, cols, hvalid, u, v) -> number of valid pixels\n\n"
"u, v: float64 (rows, cols) window coordinates of every output pixel (NaN: invalid).");

static PyObject *sample_positions(PyObject *self, PyObject *args)
{
    PyObject *src, *svalid, *out, *valid, *hvalid, *uobj, *vobj;
    Sampler s;
    Py_ssize_t rows, cols;
    if (!PyArg_ParseTuple(args, "OOiinnnddddOOdnnOOO", &src, &svalid, &s.dtype, &s.kernel, &s.bands, &s.wr, &s.wc,
                          &s.umin, &s.umax, &s.vmin, &s.vmax, &out, &valid, &s.nodata, &rows, &cols, &hvalid, &uobj,
                          &vobj))
        return NULL;
    Buffers bf;
    if (setup(&s, &bf, src, svalid, out, valid, hvalid, rows, cols) < 0)
        return NULL;
    Py_buffer ub, vb;
    if (get_buffer(uobj, &ub, rows * cols * 8, 0, "u") < 0) {
        release(&bf);
        return NULL;
    }
    if (get_buffer(vobj, &vb, rows * cols * 8, 0, "v") < 0) {
        PyBuffer_Release(&ub);
        release(&bf);
        return NULL;
    }
    const double *u = (const double *)ub.buf, *v = (const double *)vb.buf;
    const uint8_t *hv = bf.has_hvalid ? (const uint8_t *)bf.hvalid.buf : NULL;
    Py_ssize_t nvalid = 0;
    Py_BEGIN_ALLOW_THREADS
    nvalid = sample_row(&s, u, v, hv, 0, s.npix); /* NaN positions fail the inside test */
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&ub);
    PyBuffer_Release(&vb);
    release(&bf);
    return PyLong_FromSsize_t(nvalid);
}

PyDoc_STRVAR(lerp_rows_doc,
"lerp_rows(rows, ok, n, cols, a, g, R, h, valid) -> (n_valid, i_lo, i_hi)\n\n"
"The DEM's row pass: h[r, c] = rows[a[r], c] + g[r] (rows[a[r] + 1, c] - rows[a[r], c]) for R output rows (g[r] = 0:\n"
"row a[r] alone). rows: float32 (n, cols); ok: uint8 (n, cols) or None; a: int64 (R,); g: float32 (R,);\n"
"h: float32 (R, cols), 0 where not valid; valid: uint8 (R, cols). A pixel is valid when row a[r] is, and row\n"
"a[r] + 1 too if g[r] != 0. i_lo, i_hi: flat indexes of the lowest and highest valid heights (-1: none).");

static PyObject *lerp_rows(PyObject *self, PyObject *args)
{
    PyObject *robj, *okobj, *aobj, *gobj, *hobj, *vobj;
    Py_ssize_t n, cols, R, nvalid = 0, ilo = -1, ihi = -1;
    if (!PyArg_ParseTuple(args, "OOnnOOnOO", &robj, &okobj, &n, &cols, &aobj, &gobj, &R, &hobj, &vobj))
        return NULL;
    if (n < 1 || cols < 1 || R < 1) {
        PyErr_SetString(PyExc_ValueError, "bad shape");
        return NULL;
    }
    Py_buffer rb, okb, ab, gb, hb, vb;
    int has_ok = okobj != Py_None;
    if (get_buffer(robj, &rb, n * cols * 4, 0, "rows") < 0)
        return NULL;
    if (has_ok && get_buffer(okobj, &okb, n * cols, 0, "ok") < 0) {
        PyBuffer_Release(&rb);
        return NULL;
    }
    if (get_buffer(aobj, &ab, R * 8, 0, "a") < 0)
        goto fail_ok;
    if (get_buffer(gobj, &gb, R * 4, 0, "g") < 0)
        goto fail_a;
    if (get_buffer(hobj, &hb, R * cols * 4, 1, "h") < 0)
        goto fail_g;
    if (get_buffer(vobj, &vb, R * cols, 1, "valid") < 0)
        goto fail_h;
    const float *rows = (const float *)rb.buf, *g = (const float *)gb.buf;
    const uint8_t *ok = has_ok ? (const uint8_t *)okb.buf : NULL;
    const int64_t *a = (const int64_t *)ab.buf;
    float *h = (float *)hb.buf;
    uint8_t *valid = (uint8_t *)vb.buf;
    int bad = 0;
    for (Py_ssize_t r = 0; r < R; r++)
        if (a[r] < 0 || a[r] >= n || (g[r] != 0.0f && a[r] + 1 >= n))
            bad = 1;
    if (bad) {
        PyErr_SetString(PyExc_ValueError, "row index out of range");
    } else {
        Py_BEGIN_ALLOW_THREADS
        float lo = 0.0f, hi = 0.0f;
        for (Py_ssize_t r = 0; r < R; r++) {
            const float *r0 = rows + a[r] * cols, *r1 = r0 + cols;
            const uint8_t *k0 = ok ? ok + a[r] * cols : NULL, *k1 = k0 ? k0 + cols : NULL;
            const float gr = g[r];
            float *hr = h + r * cols;
            uint8_t *vr = valid + r * cols;
            for (Py_ssize_t c = 0; c < cols; c++) {
                float x;
                int v;
                if (gr != 0.0f) {
                    x = r0[c] + gr * (r1[c] - r0[c]);
                    v = !k0 || (k0[c] && k1[c]);
                } else {
                    x = r0[c];
                    v = !k0 || k0[c];
                }
                if (!v)
                    x = 0.0f;
                hr[c] = x;
                vr[c] = (uint8_t)v;
                if (v) {
                    Py_ssize_t p = r * cols + c;
                    if (ilo < 0 || x < lo) {
                        lo = x;
                        ilo = p;
                    }
                    if (ihi < 0 || x > hi) {
                        hi = x;
                        ihi = p;
                    }
                    nvalid++;
                }
            }
        }
        Py_END_ALLOW_THREADS
    }
    PyBuffer_Release(&vb);
fail_h:
    PyBuffer_Release(&hb);
fail_g:
    PyBuffer_Release(&gb);
fail_a:
    PyBuffer_Release(&ab);
fail_ok:
    if (has_ok)
        PyBuffer_Release(&okb);
    PyBuffer_Release(&rb);
    if (PyErr_Occurred())
        return NULL;
    return Py_BuildValue("nnn", nvalid, ilo, ihi);
}

static PyMethodDef methods[] = {
    {"lerp_rows", lerp_rows, METH_VARARGS, lerp_rows_doc},
    {"sample_lattice", sample_lattice, METH_VARARGS, sample_lattice_doc},
    {"sample_positions", sample_positions, METH_VARARGS, sample_positions_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_native", "The ortho engine's fused per-pixel loop (see native.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__native(void)
{
    return PyModule_Create(&module);
}
