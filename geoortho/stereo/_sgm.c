/* geoortho.stereo._sgm: the dense matcher's inner loops in C, without the GIL (see sgm_native.py).
 *
 * Semi-global aggregation with int16 path costs (row buffers per direction; up to five directions in one scan,
 * the volume read once per scan) and the winner-takes-all with the uniqueness, sub-pixel and left-right steps; the
 * costs come from _sgm_costs.c. The numba kernels of sgm.py are the reference (float32 path costs): this module
 * rounds the edge-adaptive P2 to whole cost units, so its disparities match the reference's within the tolerance
 * that tests/test_stereo_native.py states, not bit for bit (exactly where P2 is whole everywhere).
 *
 * Arrays come through the buffer protocol only (no numpy headers), C-contiguous; sgm_native.py checks shapes and
 * types. Hot loops are compiled twice where GCC can (AVX2, which implies popcnt, and the baseline), chosen at load
 * time; the path steps are AVX2 intrinsics on x86-64 CPUs that have it, plain C elsewhere.
 */
#include "_sgm_common.h"

/* ------------------------------------------------------------------------------------------ aggregation */

/* Path costs are int16, ``ndv`` lanes per pixel (nd rounded up to LANES). The lanes past nd carry a BIG bias
 * (``bias``), so they never win a minimum nor reach a real lane through the P1 neighbour term; their sums are
 * ignored. A path without a predecessor (its start) steps from a zero predecessor with minimum 0, which leaves the
 * cost itself. */
#define LANES 16
#define MAXDIR 4

/* The directions stepped at one pixel: predecessors, destinations, the predecessors' minima and the P2s. */
typedef struct {
    int n;
    const int16_t *src[MAXDIR];
    int16_t *dst[MAXDIR];
    int16_t msrc[MAXDIR], pp2[MAXDIR], mins[MAXDIR];
} Steps;

typedef void (*pixel_fn)(Steps *st, const uint8_t *c, const int16_t *bias, uint16_t *acc, Py_ssize_t ndv,
                         int16_t p1, int init);

/* Every direction of ``st`` at one pixel: L = C + min(L', L'(k +- 1) + P1, min L' + P2) - min L'; the new costs'
 * sum added to acc (written, when ``init``). */
static inline void pixel_plain(Steps *st, const uint8_t *c, const int16_t *bias, uint16_t *acc, Py_ssize_t ndv, int16_t p1,
                        int init)
{
    if (init)
        memset(acc, 0, sizeof(uint16_t) * (size_t)ndv);
    for (int d = 0; d < st->n; d++) {
        const int16_t *src = st->src[d];
        int16_t *dst = st->dst[d], ms = st->msrc[d], jump = (int16_t)(st->msrc[d] + st->pp2[d]), mn = BIG;
        for (Py_ssize_t k = 0; k < ndv; k++) {
            int16_t l = k > 0 ? src[k - 1] : BIG, r = k < ndv - 1 ? src[k + 1] : BIG;
            int16_t nb = (int16_t)((l < r ? l : r) + p1), a = src[k];
            a = a < nb ? a : nb;
            a = a < jump ? a : jump;
            int16_t v = (int16_t)(c[k] + bias[k] + a - ms);
            dst[k] = v;
            mn = mn < v ? mn : v;
            acc[k] = (uint16_t)(acc[k] + (uint16_t)v);
        }
        st->mins[d] = mn;
    }
}

#if SGM_X86
/* The same on AVX2 registers, LANES at a time: the neighbours k - 1 and k + 1 are shifted in registers from the
 * predecessor's blocks (loads at the addresses they were stored at: no store-forwarding stall along a row), the
 * directions summed in registers before one update of acc. */
#define AVX __attribute__((target("avx2")))

AVX static inline __m256i lane_up(__m256i prev, __m256i cur) /* out[i] = cur[i - 1], out[0] = prev[15] */
{
    return _mm256_alignr_epi8(cur, _mm256_permute2x128_si256(prev, cur, 0x21), 14);
}

AVX static inline __m256i lane_down(__m256i cur, __m256i next) /* out[i] = cur[i + 1], out[15] = next[0] */
{
    return _mm256_alignr_epi8(_mm256_permute2x128_si256(cur, next, 0x21), cur, 2);
}

AVX static inline void pixel_avx2(Steps *st, const uint8_t *c, const int16_t *bias, uint16_t *acc, Py_ssize_t ndv,
                           int16_t p1, int init)
{
    const __m256i big = _mm256_set1_epi16(BIG), vp1 = _mm256_set1_epi16(p1);
    for (int d = 0; d < st->n; d++) {
        const int16_t *src = st->src[d];
        int16_t *dst = st->dst[d];
        const __m256i vm = _mm256_set1_epi16(st->msrc[d]), vj = _mm256_set1_epi16((int16_t)(st->msrc[d] + st->pp2[d]));
        __m256i mn = big, prev = big, cur = _mm256_loadu_si256((const __m256i *)src);
        int fresh = init && d == 0;
        for (Py_ssize_t k = 0; k < ndv; k += LANES) {
            __m256i next = k + LANES < ndv ? _mm256_loadu_si256((const __m256i *)(src + k + LANES)) : big;
            __m256i nb = _mm256_add_epi16(_mm256_min_epi16(lane_up(prev, cur), lane_down(cur, next)), vp1);
            __m256i a = _mm256_min_epi16(_mm256_min_epi16(cur, nb), vj);
            __m256i base = _mm256_add_epi16(_mm256_cvtepu8_epi16(_mm_loadu_si128((const __m128i *)(c + k))),
                                            _mm256_loadu_si256((const __m256i *)(bias + k)));
            __m256i v = _mm256_sub_epi16(_mm256_add_epi16(base, a), vm);
            _mm256_storeu_si256((__m256i *)(dst + k), v);
            mn = _mm256_min_epi16(mn, v);
            __m256i sum = fresh ? v : _mm256_add_epi16(_mm256_loadu_si256((const __m256i *)(acc + k)), v);
            _mm256_storeu_si256((__m256i *)(acc + k), sum);
            prev = cur;
            cur = next;
        }
        __m128i m = _mm_min_epu16(_mm256_castsi256_si128(mn), _mm256_extracti128_si256(mn, 1));
        st->mins[d] = (int16_t)_mm_cvtsi128_si32(_mm_minpos_epu16(m));
    }
    if (init && st->n == 0)
        memset(acc, 0, sizeof(uint16_t) * (size_t)ndv);
}
#endif

/* The edge-adaptive P2 between each pixel and its predecessor (dx, dy), rounded to a whole cost unit: the
 * reference's max(p1 + 1, p2 / (1 + |I(p) - I(q)| / 16)). 0 where the predecessor is outside. */
HOT static void penalties(const float *img, Py_ssize_t rows, Py_ssize_t cols, int dx, int dy, float p1, float p2,
                          int16_t *out)
{
    for (Py_ssize_t y = 0; y < rows; y++) {
        Py_ssize_t py = y - dy;
        int16_t *restrict o = out + y * cols;
        if (py < 0 || py >= rows) {
            memset(o, 0, sizeof(int16_t) * (size_t)cols);
            continue;
        }
        const float *restrict a = img + y * cols, *restrict b = img + py * cols - dx;
        Py_ssize_t x0 = dx > 0 ? dx : 0, x1 = dx < 0 ? cols + dx : cols;
        for (Py_ssize_t x = 0; x < x0; x++)
            o[x] = 0;
        for (Py_ssize_t x = x0; x < x1; x++) {
            float g = fabsf(a[x] - b[x]);
            float pp2 = p2 / (1.0f + g / 16.0f);
            pp2 = pp2 < p1 + 1.0f ? p1 + 1.0f : pp2;
            o[x] = (int16_t)(int)(pp2 + 0.5f);
        }
        for (Py_ssize_t x = x1; x < cols; x++)
            o[x] = 0;
    }
}

enum { DIR_A = 1, DIR_B = 2, DIR_C = 4, DIR_D = 8, DIR_E = 16 };

typedef struct {
    const uint8_t *cost;
    Py_ssize_t rows, cols, nd, ndv;
    int16_t p1;
    const int16_t *bias, *zero;
    const int16_t *pen[5]; /* per direction A..E of this scan */
} Agg;

#define INLINE static inline __attribute__((always_inline))

/* The reverse horizontal path (E, predecessor x + s) of row y, written to (or added to) its sums. */
INLINE void row_reverse(const Agg *g, pixel_fn pixel, Py_ssize_t y, int sx, int16_t *buf, int init, uint16_t *acc)
{
    Py_ssize_t cols = g->cols, ndv = g->ndv;
    int16_t *prev = buf, *cur = buf + ndv;
    Steps st;
    st.n = 1;
    st.mins[0] = 0;
    for (Py_ssize_t j = 0; j < cols; j++) {
        Py_ssize_t x = sx > 0 ? cols - 1 - j : j, p = y * cols + x;
        st.src[0] = j == 0 ? g->zero : prev;
        st.msrc[0] = j == 0 ? 0 : st.mins[0];
        st.pp2[0] = j == 0 ? 0 : g->pen[4][p];
        st.dst[0] = cur;
        pixel(&st, g->cost + p * ndv, g->bias, acc + x * ndv, ndv, g->p1, init);
        int16_t *t = prev;
        prev = cur;
        cur = t;
    }
}

/* One scan over the rows (sy = +1: top to bottom, left to right; -1: the mirror), the directions of ``mask``:
 * A (s, 0), B (s, s), C (0, s), D (-s, s), E (-s, 0) with s = sy; the sum written (or added, ``accumulate``) to
 * out. ``mem``: 6 rows of path costs, 6 rows of minima, 2 pixels (aligned). */
INLINE void scan(const Agg *g, pixel_fn pixel, int sy, int mask, int accumulate, int16_t *mem, uint16_t *out)
{
    Py_ssize_t rows = g->rows, cols = g->cols, ndv = g->ndv;
    size_t rowlen = (size_t)(cols * ndv);
    int16_t *rb[3][2], *mb[3][2], *abuf = mem + 6 * rowlen, *mins = abuf + 2 * ndv;
    for (int d = 0; d < 3; d++)
        for (int s = 0; s < 2; s++) {
            rb[d][s] = mem + (2 * d + s) * rowlen;
            mb[d][s] = mins + (2 * d + s) * cols;
        }
    int sx = sy;
    static const int which[3] = {DIR_B, DIR_C, DIR_D};
    int16_t ma = 0;
    for (Py_ssize_t i = 0; i < rows; i++) {
        Py_ssize_t y = sy > 0 ? i : rows - 1 - i;
        uint16_t *acc = out + y * cols * ndv;
        int init = !accumulate;
        if (mask & DIR_E) {
            row_reverse(g, pixel, y, sx, abuf, init, acc);
            init = 0;
        }
        int16_t *ap = abuf, *ac = abuf + ndv;
        for (Py_ssize_t j = 0; j < cols; j++) {
            Py_ssize_t x = sx > 0 ? j : cols - 1 - j, p = y * cols + x;
            Steps st;
            st.n = 0;
            int slot[4] = {-1, -1, -1, -1};
            if (mask & DIR_A) {
                st.src[st.n] = j == 0 ? g->zero : ap;
                st.msrc[st.n] = j == 0 ? 0 : ma;
                st.pp2[st.n] = j == 0 ? 0 : g->pen[0][p];
                st.dst[st.n] = ac;
                slot[0] = st.n++;
            }
            for (int d = 0; d < 3; d++) { /* B: predecessor x - s; C: x; D: x + s, all in the previous row */
                if (!(mask & which[d]))
                    continue;
                Py_ssize_t px = x - (d == 0 ? sx : (d == 1 ? 0 : -sx));
                int first = i == 0 || px < 0 || px >= cols;
                st.src[st.n] = first ? g->zero : rb[d][0] + px * ndv;
                st.msrc[st.n] = first ? 0 : mb[d][0][px];
                st.pp2[st.n] = first ? 0 : g->pen[d + 1][p];
                st.dst[st.n] = rb[d][1] + x * ndv;
                slot[d + 1] = st.n++;
            }
            pixel(&st, g->cost + p * ndv, g->bias, acc + x * ndv, ndv, g->p1, init);
            if (slot[0] >= 0) {
                ma = st.mins[slot[0]];
                int16_t *t = ap;
                ap = ac;
                ac = t;
            }
            for (int d = 0; d < 3; d++)
                if (slot[d + 1] >= 0)
                    mb[d][1][x] = st.mins[slot[d + 1]];
        }
        for (int d = 0; d < 3; d++) {
            int16_t *t = rb[d][0];
            rb[d][0] = rb[d][1];
            rb[d][1] = t;
            t = mb[d][0];
            mb[d][0] = mb[d][1];
            mb[d][1] = t;
        }
    }
}

static void scan_plain(const Agg *g, int sy, int mask, int accumulate, int16_t *mem, uint16_t *out)
{
    scan(g, pixel_plain, sy, mask, accumulate, mem, out);
}

#if SGM_X86
AVX static void scan_avx2(const Agg *g, int sy, int mask, int accumulate, int16_t *mem, uint16_t *out)
{
    scan(g, pixel_avx2, sy, mask, accumulate, mem, out);
}
#endif

/* The scan with its buffers: the penalties of its directions and the path rows. */
static int run_scan(Agg *g, const float *img, float p1f, float p2f, int sy, int mask, int accumulate, int plain,
                    uint16_t *out)
{
    Py_ssize_t rows = g->rows, cols = g->cols, n = rows * cols, ndv = g->ndv;
    size_t rowlen = (size_t)(cols * ndv), len = 6 * rowlen + 2 * (size_t)ndv + 6 * (size_t)cols + 5 * (size_t)n
                                                  + 2 * (size_t)ndv;
    int16_t *mem = malloc(sizeof(int16_t) * len);
    if (!mem)
        return -1;
    int16_t *pen = mem + 6 * rowlen + 2 * (size_t)ndv + 6 * (size_t)cols, *bias = pen + 5 * n, *zero = bias + ndv;
    const int ddx[5] = {sy, sy, 0, -sy, -sy}, ddy[5] = {0, sy, sy, sy, 0};
    for (int d = 0; d < 5; d++) {
        g->pen[d] = pen + d * n;
        if (mask & (1 << d))
            penalties(img, rows, cols, ddx[d], ddy[d], p1f, p2f, pen + d * n);
    }
    for (Py_ssize_t k = 0; k < ndv; k++) {
        bias[k] = k < g->nd ? 0 : BIG;
        zero[k] = 0;
    }
    g->bias = bias;
    g->zero = zero;
#if SGM_X86
    if (!plain && __builtin_cpu_supports("avx2"))
        scan_avx2(g, sy, mask, accumulate, mem, out);
    else
#endif
        scan_plain(g, sy, mask, accumulate, mem, out);
    free(mem);
    return 0;
}

PyDoc_STRVAR(aggregate_doc, "aggregate(cost, img, rows, cols, nd, ndv, p1, p2, mask, backward, accumulate, out[, "
             "plain]): one SGM scan of the directions in mask (1 A, 2 B, 4 C, 8 D, 16 E), the path costs summed into "
             "out (uint16); plain: the portable C step even where AVX2 is there.");

static PyObject *aggregate(PyObject *self, PyObject *args)
{
    PyObject *o[3];
    Agg g;
    int mask, backward, accumulate, p1, plain = 0;
    double p1f, p2f;
    if (!PyArg_ParseTuple(args, "OOnnnnddippO|p", &o[0], &o[1], &g.rows, &g.cols, &g.nd, &g.ndv, &p1f, &p2f, &mask,
                          &backward, &accumulate, &o[2], &plain))
        return NULL;
    p1 = (int)lrint(p1f);
    if (g.rows < 1 || g.cols < 1 || g.nd < 1 || g.ndv < g.nd || g.ndv % LANES || p1 < 0 || p1f > 1000.0
        || p2f < 0.0 || p2f > 4000.0) {
        PyErr_SetString(PyExc_ValueError, "bad shape or penalties");
        return NULL;
    }
    Py_buffer b[3];
    Py_ssize_t n = g.rows * g.cols;
    const Py_ssize_t sz[3] = {n * g.ndv, n * 4, n * g.ndv * 2};
    const int wr[3] = {0, 0, 1};
    const char *nm[3] = {"cost", "img", "out"};
    if (get_buffers(o, b, sz, wr, nm, 3) < 0)
        return NULL;
    g.cost = b[0].buf;
    g.p1 = (int16_t)p1;
    int err;
    Py_BEGIN_ALLOW_THREADS
    err = run_scan(&g, b[1].buf, (float)p1f, (float)p2f, backward ? -1 : 1, mask, accumulate, plain, b[2].buf);
    Py_END_ALLOW_THREADS
    release(b, 3);
    if (err)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------------------- winners and the checks */

typedef struct {
    const uint16_t *S;
    const uint8_t *okl, *okr;
    Py_ssize_t cols, nd, ndv, dmin;
    float uniqueness, lr_max;
    int equiangular;
} Sel;

/* The left winner of pixel p with the uniqueness and sub-pixel steps (NaN when it fails), its confidence. */
static inline void left_winner(const Sel *s, Py_ssize_t p, float *disp, float *conf)
{
    const uint16_t *c = s->S + p * s->ndv;
    Py_ssize_t nd = s->nd, kb = 0;
    disp[p] = NAN;
    conf[p] = 0.0f;
    if (!s->okl[p])
        return;
    uint16_t best = c[0];
    for (Py_ssize_t k = 1; k < nd; k++)
        best = c[k] < best ? c[k] : best;
    while (c[kb] != best)
        kb++;
    if (kb == 0 || kb == nd - 1)
        return;
    uint16_t sec = 0xFFFF;
    for (Py_ssize_t k = 0; k < kb - 1; k++)
        sec = c[k] < sec ? c[k] : sec;
    for (Py_ssize_t k = kb + 2; k < nd; k++)
        sec = c[k] < sec ? c[k] : sec;
    float second = (kb - 1 > 0 || kb + 2 < nd) ? (float)sec : INFINITY;
    float b = (float)best, a = (float)c[kb - 1], e = (float)c[kb + 1];
    float u = (second - b) / (b > 1.0f ? b : 1.0f);
    if (u < s->uniqueness)
        return;
    float den = s->equiangular ? 2.0f * (a - b > e - b ? a - b : e - b) : 2.0f * (a - 2.0f * b + e);
    float off = den > 0.0f ? (a - e) / den : 0.0f;
    disp[p] = (float)(s->dmin + kb) + off;
    conf[p] = u < 1.0f ? u : 1.0f;
}

HOT static void select_rows(const Sel *s, Py_ssize_t y0, Py_ssize_t y1, float *right, uint16_t *rb, int16_t *rk,
                            float *disp, float *conf)
{
    Py_ssize_t cols = s->cols, nd = s->nd, ndv = s->ndv, dmin = s->dmin;
    for (Py_ssize_t y = y0; y < y1; y++) {
        const uint16_t *row = s->S + y * cols * ndv;
        /* the right image's winners, first of equal costs: each left pixel's costs offered to the right pixels
         * x - dmin - k, kept mirrored (q = cols - 1 - xr) so that k runs forwards */
        for (Py_ssize_t q = 0; q < cols; q++) {
            rb[q] = 0xFFFF;
            rk[q] = -1;
        }
        for (Py_ssize_t x = 0; x < cols; x++) {
            Py_ssize_t k0 = x - dmin - (cols - 1) > 0 ? x - dmin - (cols - 1) : 0;
            Py_ssize_t k1 = x - dmin + 1 < nd ? x - dmin + 1 : nd;
            const uint16_t *restrict c = row + x * ndv;
            uint16_t *restrict b = rb + (cols - 1 - x + dmin);
            int16_t *restrict r = rk + (cols - 1 - x + dmin);
            for (Py_ssize_t k = k0; k < k1; k++) {
                int better = c[k] < b[k];
                b[k] = better ? c[k] : b[k];
                r[k] = better ? (int16_t)k : r[k];
            }
        }
        for (Py_ssize_t xr = 0; xr < cols; xr++) {
            int16_t k = rk[cols - 1 - xr];
            right[xr] = k >= 0 ? (float)(dmin + k) : NAN;
        }
        for (Py_ssize_t x = 0; x < cols; x++) {
            Py_ssize_t p = y * cols + x;
            left_winner(s, p, disp, conf);
            float d = disp[p];
            if (d != d)
                continue;
            Py_ssize_t xr = (Py_ssize_t)floorf((float)x - d + 0.5f);
            if (xr < 0 || xr >= cols || !s->okr[y * cols + xr] || right[xr] != right[xr]
                || fabsf(right[xr] - d) > s->lr_max) {
                disp[p] = NAN;
                conf[p] = 0.0f;
            }
        }
    }
}

PyDoc_STRVAR(select_doc, "select(S, okl, okr, rows, cols, nd, ndv, dmin, uniqueness, equiangular, lr_max, y0, y1, disp, "
             "conf): winner takes all on rows y0..y1 with the uniqueness, sub-pixel and left-right steps (a winner "
             "whose right pixel has no cost, okr false, is dropped).");

static PyObject *select_(PyObject *self, PyObject *args)
{
    PyObject *o[5];
    Sel s;
    Py_ssize_t rows, y0, y1;
    double u, lr;
    if (!PyArg_ParseTuple(args, "OOOnnnnndpdnnOO", &o[0], &o[1], &o[4], &rows, &s.cols, &s.nd, &s.ndv, &s.dmin,
                          &u, &s.equiangular, &lr, &y0, &y1, &o[2], &o[3]))
        return NULL;
    if (rows < 1 || s.cols < 1 || s.nd < 3 || s.nd > 32767 || s.ndv < s.nd || y0 < 0 || y1 > rows || y0 > y1) {
        PyErr_SetString(PyExc_ValueError, "bad shape");
        return NULL;
    }
    Py_buffer b[5];
    Py_ssize_t n = rows * s.cols;
    const Py_ssize_t sz[5] = {n * s.ndv * 2, n, n * 4, n * 4, n};
    const int wr[5] = {0, 0, 1, 1, 0};
    const char *nm[5] = {"S", "okl", "disp", "conf", "okr"};
    if (get_buffers(o, b, sz, wr, nm, 5) < 0)
        return NULL;
    s.S = b[0].buf;
    s.okl = b[1].buf;
    s.okr = b[4].buf;
    s.uniqueness = (float)u;
    s.lr_max = (float)lr;
    float *right = malloc((sizeof(float) + sizeof(uint16_t) + sizeof(int16_t)) * (size_t)s.cols);
    if (!right) {
        release(b, 5);
        return PyErr_NoMemory();
    }
    uint16_t *rb = (uint16_t *)(right + s.cols);
    int16_t *rk = (int16_t *)(rb + s.cols);
    Py_BEGIN_ALLOW_THREADS
    select_rows(&s, y0, y1, right, rb, rk, b[2].buf, b[3].buf);
    Py_END_ALLOW_THREADS
    free(right);
    release(b, 5);
    Py_RETURN_NONE;
}

PyDoc_STRVAR(add_doc, "add(a, b, n): a += b (uint16, n values).");

static PyObject *add(PyObject *self, PyObject *args)
{
    PyObject *o[2];
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "OOn", &o[0], &o[1], &n))
        return NULL;
    Py_buffer b[2];
    const Py_ssize_t sz[2] = {n * 2, n * 2};
    const int wr[2] = {1, 0};
    const char *nm[2] = {"a", "b"};
    if (get_buffers(o, b, sz, wr, nm, 2) < 0)
        return NULL;
    uint16_t *a = b[0].buf;
    const uint16_t *c = b[1].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++)
        a[i] = (uint16_t)(a[i] + c[i]);
    Py_END_ALLOW_THREADS
    release(b, 2);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"add", add, METH_VARARGS, add_doc},
    {"aggregate", aggregate, METH_VARARGS, aggregate_doc},
    {"select", select_, METH_VARARGS, select_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_sgm", "The dense matcher's inner loops in C (see sgm_native.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__sgm(void)
{
    return PyModule_Create(&module);
}
