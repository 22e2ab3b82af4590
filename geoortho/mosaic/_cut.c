/* The seam cut's binary move (geoortho.mosaic.expansion._solve_move) in one C call: the move's graph (every edge
 * touching a pixel that may switch, its three seam costs, Kolmogorov and Zabih's reparametrization), the minimum
 * s-t cut, and the switched labels.
 *
 * The arithmetic is numpy's in the Python reference, operation by operation and in the same types, so the labels
 * are the reference's to the bit (tests/test_mosaic_cut.py compares them):
 * - the difference of two layers at a pixel: float32 |fa - fb| summed over the features in order, then divided in
 *   float64 by their count and stored as float32 (numpy's mean's order); NaN where either layer is invalid;
 * - an edge's cost from the differences at its ends: their float32 sum (NaN counted as 0) over the number of finite
 *   ones in float64 (1.0 when neither is), times the radiometric weight, plus the length weight, plus the float32
 *   height term (min(h, h_sat) * w_h / h_sat) with h the float32 mean of the two ends' heights above ground; 0
 *   where the two labels agree or either is -1;
 * - the terminal capacities accumulated in the order numpy's ``add.at`` calls make them (per direction: edges with
 *   only p free, only q free, then both), capacities rounded half to even to 1/1000 and clipped as in mincut.py.
 *
 * The cut: Boykov and Kolmogorov's max-flow (search trees from both terminals, reused after each augmentation,
 * orphans adopted by the closest valid parent, "Boykov and Kolmogorov 2004, IEEE PAMI 26(9)"), on integer
 * capacities. The side returned is the sink side of the *minimal* one: the nodes from which the sink can still be
 * reached in the residual graph, found by a search from the sink once the flow is maximal. That set is the same for
 * every maximum flow, and it is what PyMaxflow's get_grid_segments reports (the nodes of its sink tree), so the
 * labels do not depend on the order in which paths were found. Plain C over Python's buffer protocol (no numpy
 * headers), run without the GIL; built with floating-point contraction off (no fused multiply-adds: numpy's
 * rounding).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_maxflow.h"

/* ---------------------------------------------------------------------------------------------------------------
 * The move's costs (expansion.FeatureStack and _solve_move's arithmetic). */

typedef struct {
    const float *feat;     /* (N + 1) x k, pixel-major; row N: the sentinel */
    const uint8_t *valid;  /* N + 1 */
    const float *nadir;    /* N + 1 */
    i64 k, N;
    const i64 *lut;        /* label + 1 -> position */
    i64 nlut;
    const i64 *ro, *co, *hh, *ww, *base; /* per position */
    const float *hag;      /* H x W, or NULL */
    i64 H, W;
    double wr, wl, wh, wsat, wn;
} Stack;

static inline i64 flat(const Stack *s, i64 lab, i64 r, i64 c)
{
    i64 x = lab + 1;
    if (x < 0 || x >= s->nlut)
        return s->N;
    i64 j = s->lut[x];
    r -= s->ro[j];
    c -= s->co[j];
    if (r >= 0 && c >= 0 && r < s->hh[j] && c < s->ww[j])
        return s->base[j] + r * s->ww[j] + c;
    return s->N;
}

/* expansion._diff at one pixel: float32 mean absolute difference of the features, NaN where either is invalid. */
static inline float diff(const Stack *s, i64 la, i64 lb, i64 r, i64 c)
{
    i64 fa = flat(s, la, r, c), fb = flat(s, lb, r, c);
    if (!(s->valid[fa] && s->valid[fb]))
        return NAN;
    const float *x = s->feat + fa * s->k, *y = s->feat + fb * s->k;
    float t = fabsf(x[0] - y[0]);
    for (i64 j = 1; j < s->k; j++)
        t += fabsf(x[j] - y[j]);
    return (float)((double)t / (double)s->k);
}

/* expansion._combine for one edge. */
static inline double combine(const Stack *s, float dp, float dq, i64 lx, i64 ly, const float *h)
{
    if (lx == ly || lx < 0 || ly < 0)
        return 0.0;
    int n = (int)isfinite(dp) + (int)isfinite(dq);
    float sum = (isnan(dp) ? 0.0f : dp) + (isnan(dq) ? 0.0f : dq);
    double d = n > 0 ? (double)sum / (double)n : 1.0;
    double cost = s->wr * d + s->wl;
    if (h) {
        float m = *h < (float)s->wsat ? *h : (float)s->wsat;
        if (isnan(*h))
            m = *h;
        cost = cost + (double)((float)s->wh * m / (float)s->wsat);
    }
    return cost;
}

static inline i64 round_clip(double x, double lo, double hi)
{
    double r = nearbyint(x * 1000.0);
    if (isnan(r))
        return 0;
    return (i64)(r < lo ? lo : (r > hi ? hi : r));
}

#define CAP_MAX 16777216.0

typedef struct {
    i64 pr, pc, qr, qc, np, nq;
    int32_t alpha;
    int ap, aq;
    double A, B, C;
} Edge;

/* One direction's edges: from every active pixel forwards, then backwards from those whose neighbour is fixed. */
static i64 edges_of(const Stack *s, i64 n_act, const i64 *ar, const i64 *ac, const int32_t *amap, i64 dr, i64 dc,
                    Edge *out)
{
    i64 ne = 0;
    for (i64 i = 0; i < n_act; i++)
        if (ar[i] + dr < s->H && ac[i] + dc < s->W) {
            out[ne].pr = ar[i];
            out[ne++].pc = ac[i];
        }
    for (i64 i = 0; i < n_act; i++) {
        i64 r = ar[i] - dr, c = ac[i] - dc;
        if (r >= 0 && c >= 0 && amap[r * s->W + c] < 0) {
            out[ne].pr = r;
            out[ne++].pc = c;
        }
    }
    return ne;
}

static int edge_costs(const Stack *s, const int32_t *labels, const int32_t *amap, const i64 *node,
                      const float *own, i64 n_act, Edge *e)
{
    i64 p = e->pr * s->W + e->pc, q = e->qr * s->W + e->qc;
    int32_t lp = labels[p], lq = labels[q];
    e->ap = amap[p] >= 0;
    e->aq = amap[q] >= 0;
    e->alpha = e->ap ? amap[p] : amap[q];
    e->np = node[p];
    e->nq = node[q];
    if ((e->ap && (e->np < 0 || e->np >= n_act)) || (e->aq && (e->nq < 0 || e->nq >= n_act)))
        return -1;
    float hv, *h = NULL;
    if (s->hag) {
        hv = 0.5f * (s->hag[p] + s->hag[q]);
        h = &hv;
    }
    if (lp != lq) {
        i64 a = e->alpha;
        e->A = combine(s, diff(s, lp, lq, e->pr, e->pc), diff(s, lp, lq, e->qr, e->qc), lp, lq, h);
        e->B = combine(s, diff(s, lp, a, e->pr, e->pc), diff(s, lp, a, e->qr, e->qc), lp, a, h);
        e->C = combine(s, diff(s, a, lq, e->pr, e->pc), diff(s, a, lq, e->qr, e->qc), a, lq, h);
        return 0;
    }
    float dp = e->ap ? own[e->np] : diff(s, lp, e->alpha, e->pr, e->pc);
    float dq = e->aq ? own[e->nq] : diff(s, lp, e->alpha, e->qr, e->qc);
    e->A = 0.0;
    e->B = combine(s, dp, dq, lp, e->alpha, h);
    e->C = e->B;
    return 0;
}

/* _solve_move: returns the number of pixels switched, -1 when out of memory, -2 on an inconsistent alpha map. */
static i64 solve_move(const Stack *s, int32_t *labels, i64 n_act, const i64 *ar, const i64 *ac, const int32_t *la,
                      const int32_t *amap, const i64 *node)
{
    i64 result = -1, nk = 0;
    size_t na = n_act > 0 ? (size_t)n_act : 1;
    double *delta = malloc(na * sizeof(double));
    float *own = malloc(na * sizeof(float));
    Edge *edges = malloc(2 * na * sizeof(Edge));
    i64 *u = malloc(4 * na * sizeof(i64));
    i64 *v = malloc(4 * na * sizeof(i64));
    i64 *cap = malloc(4 * na * sizeof(i64));
    i64 *tcap = calloc(na, sizeof(i64));
    uint8_t *sink = malloc(na);
    double *K = malloc(4 * na * sizeof(double));
    if (!delta || !own || !edges || !u || !v || !cap || !tcap || !sink || !K)
        goto done;
    for (i64 i = 0; i < n_act; i++) {
        i64 lp = labels[ar[i] * s->W + ac[i]];
        double na = (double)s->nadir[flat(s, la[i], ar[i], ac[i])];
        double nl = (double)s->nadir[flat(s, lp, ar[i], ac[i])];
        delta[i] = s->wn * (na - nl);
        own[i] = diff(s, lp, la[i], ar[i], ac[i]);
    }
    for (int dir = 0; dir < 2; dir++) {
        i64 dr = dir, dc = 1 - dir;
        i64 ne = edges_of(s, n_act, ar, ac, amap, dr, dc, edges);
        for (i64 e = 0; e < ne; e++) {
            edges[e].qr = edges[e].pr + dr;
            edges[e].qc = edges[e].pc + dc;
            if (edge_costs(s, labels, amap, node, own, n_act, &edges[e]) < 0) {
                result = -2;
                goto done;
            }
        }
        /* numpy's add.at calls, in their order */
        for (i64 e = 0; e < ne; e++)
            if (edges[e].ap && !edges[e].aq)
                delta[edges[e].np] += edges[e].C - edges[e].A;
        for (i64 e = 0; e < ne; e++)
            if (!edges[e].ap && edges[e].aq)
                delta[edges[e].nq] += edges[e].B - edges[e].A;
        for (i64 e = 0; e < ne; e++)
            if (edges[e].ap && edges[e].aq) {
                double a2 = edges[e].B + edges[e].C;
                a2 = edges[e].A < a2 ? edges[e].A : a2;
                delta[edges[e].np] += edges[e].C - a2;
                K[nk] = edges[e].B + edges[e].C - a2;
                u[nk] = edges[e].np;
                v[nk++] = edges[e].nq;
            }
        for (i64 e = 0; e < ne; e++)
            if (edges[e].ap && edges[e].aq)
                delta[edges[e].nq] += -edges[e].C;
    }
    /* mincut.min_cut: integer capacities; edges of capacity 0 left out */
    i64 m = 0;
    for (i64 e = 0; e < nk; e++) {
        i64 c = round_clip(K[e], 0.0, CAP_MAX);
        if (c > 0) {
            u[m] = u[e];
            v[m] = v[e];
            cap[m++] = c;
        }
    }
    for (i64 i = 0; i < n_act; i++)
        tcap[i] = round_clip(delta[i], -CAP_MAX, CAP_MAX);
    if (cut_graph(n_act, m, u, v, cap, tcap, sink) < 0)
        goto done;
    result = 0;
    for (i64 i = 0; i < n_act; i++)
        if (sink[i]) {
            labels[ar[i] * s->W + ac[i]] = la[i];
            result++;
        }
done:
    free(delta); free(own); free(edges); free(u); free(v); free(cap); free(tcap); free(sink); free(K);
    return result;
}

/* ---------------------------------------------------------------------------------------------------------------
 * Python bindings. */

typedef struct {
    Py_buffer b;
    int held;
} Buf;

static int get(PyObject *o, Buf *out, Py_ssize_t itemsize, Py_ssize_t count, int writable, const char *name)
{
    out->held = 0;
    if (PyObject_GetBuffer(o, &out->b, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    out->held = 1;
    if (out->b.len != itemsize * count) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, out->b.len, itemsize * count);
        return -1;
    }
    return 0;
}

static void release(Buf *bufs, int n)
{
    for (int i = 0; i < n; i++)
        if (bufs[i].held)
            PyBuffer_Release(&bufs[i].b);
}

/* A buffer whose size is a whole number of units: count = its units (the caller checks the count). */
static int get_sized(PyObject *o, Buf *out, Py_ssize_t unit, Py_ssize_t *count)
{
    out->held = 0;
    if (PyObject_GetBuffer(o, &out->b, PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    out->held = 1;
    if (unit < 1 || out->b.len % unit) {
        PyErr_SetString(PyExc_ValueError, "a buffer's size is not a whole number of items");
        return -1;
    }
    *count = out->b.len / unit;
    return 0;
}

/* The stack's arrays from solve_move's buffers (b[6] features ... b[14] base). */
static void fill_stack(Stack *s, Buf *b, i64 k, i64 N, i64 nlut, i64 H, i64 W)
{
    s->feat = b[6].b.buf;
    s->valid = b[7].b.buf;
    s->nadir = b[8].b.buf;
    s->k = k;
    s->N = N;
    s->lut = b[9].b.buf;
    s->nlut = nlut;
    s->ro = b[10].b.buf;
    s->co = b[11].b.buf;
    s->hh = b[12].b.buf;
    s->ww = b[13].b.buf;
    s->base = b[14].b.buf;
    s->H = H;
    s->W = W;
}

/* The lookups stay inside their arrays and the move's maps agree with its pixels: NULL, or what is wrong. */
static const char *check_move(const Stack *s, i64 npos, i64 n_act, const i64 *ar, const i64 *ac, const int32_t *la,
                              const int32_t *amap, const i64 *node)
{
    for (i64 i = 0; i < s->nlut; i++)
        if (s->lut[i] < 0 || s->lut[i] >= npos)
            return "lut out of range";
    for (i64 j = 0; j < npos; j++)
        if (s->base[j] < 0 || s->hh[j] < 0 || s->ww[j] < 0 || s->base[j] + s->hh[j] * s->ww[j] > s->N)
            return "layer boxes out of the stack";
    for (i64 i = 0; i < n_act; i++) {
        if (ar[i] < 0 || ar[i] >= s->H || ac[i] < 0 || ac[i] >= s->W)
            return "active pixel outside the grid";
        i64 p = ar[i] * s->W + ac[i];
        if (node[p] != i || amap[p] != la[i])
            return "node and alpha maps disagree with the active pixels";
    }
    return NULL;
}

/* Python: solve_move(labels, ar, ac, la, amap, node, features, valid, nadir, lut, ro, co, h, w, base, hag,
 * radiometric, length, height, height_saturation, nadir_weight), shapes taken from the buffers' sizes and checked. */
static PyObject *py_solve_move(PyObject *self, PyObject *args)
{
    PyObject *o[16];
    Py_ssize_t H, W, k;
    Stack s;
    Buf b[16];
    i64 r = -2;
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "nnnOOOOOOOOOOOOOOOOddddd", &H, &W, &k, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13], &o[14], &o[15], &s.wr, &s.wl,
                          &s.wh, &s.wsat, &s.wn))
        return NULL;
    if (H < 1 || W < 1 || k < 1) {
        PyErr_SetString(PyExc_ValueError, "bad sizes");
        return NULL;
    }
    if (get(o[0], &b[0], 4, H * W, 1, "labels") || get(o[4], &b[4], 4, H * W, 0, "amap")
        || get(o[5], &b[5], 8, H * W, 0, "node"))
        goto fail;
    Py_ssize_t n_act, nf, nlut, npos;
    if (get_sized(o[1], &b[1], 8, &n_act) || get_sized(o[6], &b[6], 4 * k, &nf) || get_sized(o[9], &b[9], 8, &nlut)
        || get_sized(o[10], &b[10], 8, &npos))
        goto fail;
    Py_ssize_t N = nf - 1;
    if (n_act >= INT32_MAX / 8 || N < 0 || nlut < 1 || npos < 1) {
        PyErr_SetString(PyExc_ValueError, "bad buffer sizes (or a move too large)");
        goto fail;
    }
    if (get(o[2], &b[2], 8, n_act, 0, "ac") || get(o[3], &b[3], 4, n_act, 0, "la")
        || get(o[7], &b[7], 1, N + 1, 0, "valid") || get(o[8], &b[8], 4, N + 1, 0, "nadir")
        || get(o[11], &b[11], 8, npos, 0, "co") || get(o[12], &b[12], 8, npos, 0, "h")
        || get(o[13], &b[13], 8, npos, 0, "w") || get(o[14], &b[14], 8, npos, 0, "base"))
        goto fail;
    s.hag = NULL;
    if (o[15] != Py_None) {
        if (get(o[15], &b[15], 4, H * W, 0, "hag"))
            goto fail;
        s.hag = b[15].b.buf;
    }
    fill_stack(&s, b, k, N, nlut, H, W);
    {
        const char *why = check_move(&s, npos, n_act, b[1].b.buf, b[2].b.buf, b[3].b.buf, b[4].b.buf, b[5].b.buf);
        if (why) {
            PyErr_SetString(PyExc_ValueError, why);
            goto fail;
        }
    }
    Py_BEGIN_ALLOW_THREADS
    r = solve_move(&s, b[0].b.buf, n_act, b[1].b.buf, b[2].b.buf, b[3].b.buf, b[4].b.buf, b[5].b.buf);
    Py_END_ALLOW_THREADS
    release(b, 16);
    if (r == -2) {
        PyErr_SetString(PyExc_ValueError, "the alpha map marks a pixel that is not active");
        return NULL;
    }
    if (r < 0)
        return PyErr_NoMemory();
    return PyLong_FromLongLong(r);
fail:
    release(b, 16);
    return NULL;
}

static PyObject *py_min_cut(PyObject *self, PyObject *args)
{
    PyObject *o[5];
    Py_ssize_t n, m;
    Buf b[5];
    memset(b, 0, sizeof b);
    if (!PyArg_ParseTuple(args, "nnOOOOO", &n, &m, &o[0], &o[1], &o[2], &o[3], &o[4]))
        return NULL;
    if (n < 0 || m < 0) {
        PyErr_SetString(PyExc_ValueError, "negative sizes");
        return NULL;
    }
    if (get(o[0], &b[0], 8, m, 0, "u") || get(o[1], &b[1], 8, m, 0, "v") || get(o[2], &b[2], 8, m, 0, "cap")
        || get(o[3], &b[3], 8, n, 0, "tcap") || get(o[4], &b[4], 1, n, 1, "sink")) {
        release(b, 5);
        return NULL;
    }
    const i64 *u = b[0].b.buf, *v = b[1].b.buf, *cap = b[2].b.buf, *tcap = b[3].b.buf;
    if (n >= INT32_MAX / 2 || m >= INT32_MAX / 2) {
        release(b, 5);
        PyErr_SetString(PyExc_ValueError, "graph too large");
        return NULL;
    }
    for (Py_ssize_t e = 0; e < m; e++)
        if (u[e] < 0 || u[e] >= n || v[e] < 0 || v[e] >= n || u[e] == v[e] || cap[e] < 0 || cap[e] > CAP_LIMIT) {
            release(b, 5);
            PyErr_SetString(PyExc_ValueError, "edges must join two distinct nodes with a capacity in [0, 2^30]");
            return NULL;
        }
    for (Py_ssize_t i = 0; i < n; i++)
        if (tcap[i] < -CAP_LIMIT || tcap[i] > CAP_LIMIT) {
            release(b, 5);
            PyErr_SetString(PyExc_ValueError, "terminal capacities must be within [-2^30, 2^30]");
            return NULL;
        }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = cut_graph(n, m, u, v, cap, tcap, b[4].b.buf);
    Py_END_ALLOW_THREADS
    release(b, 5);
    if (rc < 0)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"solve_move", py_solve_move, METH_VARARGS,
     "solve_move(H, W, k, labels, ar, ac, la, amap, node, features, valid, nadir, lut, ro, co, h, w, base, hag, "
     "radiometric, length, height, height_saturation, nadir_weight): one alpha-expansion move in place (hag None "
     "or float32); returns the pixels switched."},
    {"min_cut", py_min_cut, METH_VARARGS,
     "min_cut(n, m, u, v, cap, tcap, sink): minimum s-t cut of integer capacities; sink[i] = 1 for the nodes that "
     "can reach the sink in the residual graph of a maximum flow."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_cut", NULL, -1, methods};

PyMODINIT_FUNC PyInit__cut(void) { return PyModule_Create(&module); }
