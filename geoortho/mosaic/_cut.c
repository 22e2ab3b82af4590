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

typedef int64_t i64;

/* ---------------------------------------------------------------------------------------------------------------
 * Max-flow (Boykov-Kolmogorov) on n nodes and m edges u -> v of capacity cap (reverse capacity 0), terminal
 * capacities tcap (> 0 from the source, < 0 to the sink). sink[i] = 1 for nodes that can reach the sink in the
 * final residual graph. */

#define NONE (-1)
#define TERMINAL (-2) /* parent "arc" of a node joined to its terminal directly */
#define ORPHAN (-3)

typedef struct {
    i64 n, m;
    i64 *first;   /* first arc out of each node */
    i64 *next;    /* next arc out of the same tail */
    i64 *head;
    i64 *rcap;    /* residual capacity of arc a; a ^ 1 is its reverse */
    i64 *tr;      /* terminal residual: > 0 from the source, < 0 to the sink */
    i64 *parent;  /* arc from the node to its parent, TERMINAL, ORPHAN or NONE (free) */
    uint8_t *is_sink;
    i64 *ts, *dist;
    i64 *queue;   /* active nodes, a FIFO ring of capacity n + 1 */
    uint8_t *in_queue;
    i64 qhead, qtail;
    i64 *orphans; /* orphan stack, capacity n */
    i64 norphans;
    i64 time;
} Graph;

static void q_push(Graph *g, i64 i)
{
    if (g->in_queue[i])
        return;
    g->in_queue[i] = 1;
    g->queue[g->qtail] = i;
    g->qtail = (g->qtail + 1) % (g->n + 1);
}

static i64 q_pop(Graph *g)
{
    while (g->qhead != g->qtail) {
        i64 i = g->queue[g->qhead];
        g->qhead = (g->qhead + 1) % (g->n + 1);
        g->in_queue[i] = 0;
        if (g->parent[i] != NONE)
            return i;
    }
    return NONE;
}

static void orphan(Graph *g, i64 i)
{
    g->parent[i] = ORPHAN;
    g->orphans[g->norphans++] = i;
}

/* Residual capacity of arc a in the direction of the tree's flow: from the parent towards the child for the source
 * tree (the reverse arc's residual, a being child -> parent), from the child towards the parent for the sink tree. */
static inline i64 tree_cap(const Graph *g, i64 a, int sink)
{
    return sink ? g->rcap[a] : g->rcap[a ^ 1];
}

/* The distance of node j to its tree's terminal through valid parents, or -1 when its chain ends at an orphan
 * (or a free node); marks the chain with the current time (the paper's TS/DIST heuristic). */
static i64 origin_distance(Graph *g, i64 j)
{
    i64 d = 0, k = j;
    for (;;) {
        if (g->ts[k] == g->time) {
            d += g->dist[k];
            break;
        }
        i64 a = g->parent[k];
        d++;
        if (a == TERMINAL) {
            g->ts[k] = g->time;
            g->dist[k] = 1;
            break;
        }
        if (a < 0)
            return -1;
        k = g->head[a];
    }
    for (k = j; g->ts[k] != g->time; k = g->head[g->parent[k]]) {
        g->ts[k] = g->time;
        g->dist[k] = d--;
    }
    return 0;
}

static void adopt(Graph *g, i64 i)
{
    int sink = g->is_sink[i];
    i64 best = NONE, best_d = INT64_MAX;
    for (i64 a = g->first[i]; a != NONE; a = g->next[a]) {
        i64 j = g->head[a];
        /* j may become i's parent when j is in i's tree and the arc between them carries the tree's flow */
        if (g->parent[j] == NONE || g->is_sink[j] != sink || !tree_cap(g, a, sink))
            continue;
        if (origin_distance(g, j) < 0)
            continue;
        if (g->dist[j] < best_d) {
            best_d = g->dist[j];
            best = a;
        }
    }
    if (best != NONE) {
        g->parent[i] = best;
        g->ts[i] = g->time;
        g->dist[i] = best_d + 1;
        return;
    }
    /* no parent: i becomes free; its children are orphans, and neighbours that could take it back are active */
    g->parent[i] = NONE;
    for (i64 a = g->first[i]; a != NONE; a = g->next[a]) {
        i64 j = g->head[a];
        if (g->parent[j] == NONE || g->is_sink[j] != sink)
            continue;
        if (tree_cap(g, a, sink))
            q_push(g, j);
        if (g->parent[j] == (a ^ 1))
            orphan(g, j);
    }
}

/* Push the bottleneck along source ... s_end -> arc mid -> t_end ... sink, then adopt the orphans. */
static void augment(Graph *g, i64 mid)
{
    i64 s_end = g->head[mid ^ 1], t_end = g->head[mid];
    i64 b = g->rcap[mid], k, a;
    for (k = s_end; (a = g->parent[k]) != TERMINAL; k = g->head[a])
        if (g->rcap[a ^ 1] < b)
            b = g->rcap[a ^ 1];
    if (g->tr[k] < b)
        b = g->tr[k];
    for (k = t_end; (a = g->parent[k]) != TERMINAL; k = g->head[a])
        if (g->rcap[a] < b)
            b = g->rcap[a];
    if (-g->tr[k] < b)
        b = -g->tr[k];
    g->rcap[mid] -= b;
    g->rcap[mid ^ 1] += b;
    for (k = s_end; (a = g->parent[k]) != TERMINAL; k = g->head[a]) {
        g->rcap[a] += b;
        g->rcap[a ^ 1] -= b;
        if (!g->rcap[a ^ 1])
            orphan(g, k);
    }
    g->tr[k] -= b;
    if (!g->tr[k])
        orphan(g, k);
    for (k = t_end; (a = g->parent[k]) != TERMINAL; k = g->head[a]) {
        g->rcap[a ^ 1] += b;
        g->rcap[a] -= b;
        if (!g->rcap[a])
            orphan(g, k);
    }
    g->tr[k] += b;
    if (!g->tr[k])
        orphan(g, k);
    g->time++;
    while (g->norphans)
        adopt(g, g->orphans[--g->norphans]);
}

static void grow_and_augment(Graph *g)
{
    i64 i;
    for (i = 0; i < g->n; i++) {
        g->parent[i] = NONE;
        if (g->tr[i]) {
            g->parent[i] = TERMINAL;
            g->is_sink[i] = g->tr[i] < 0;
            g->ts[i] = 0;
            g->dist[i] = 1;
            q_push(g, i);
        }
    }
    i64 cur = NONE;
    for (;;) {
        if (cur == NONE || g->parent[cur] == NONE)
            cur = q_pop(g);
        if (cur == NONE)
            break;
        int sink = g->is_sink[cur];
        i64 mid = NONE;
        for (i64 a = g->first[cur]; a != NONE; a = g->next[a]) {
            /* room outwards: cur -> j for the source tree, j -> cur for the sink tree */
            if (!(sink ? g->rcap[a ^ 1] : g->rcap[a]))
                continue;
            i64 j = g->head[a];
            if (g->parent[j] == NONE) {
                g->is_sink[j] = (uint8_t)sink;
                g->parent[j] = a ^ 1;
                g->ts[j] = g->ts[cur];
                g->dist[j] = g->dist[cur] + 1;
                q_push(g, j);
            } else if (g->is_sink[j] != sink) {
                mid = sink ? (a ^ 1) : a; /* the arc from the source tree's end to the sink tree's */
                break;
            } else if (g->ts[j] <= g->ts[cur] && g->dist[j] > g->dist[cur]) {
                g->parent[j] = a ^ 1; /* a shorter way to the terminal */
                g->ts[j] = g->ts[cur];
                g->dist[j] = g->dist[cur] + 1;
            }
        }
        if (mid == NONE) {
            cur = NONE; /* nothing more from this node */
            continue;
        }
        augment(g, mid);
        /* cur stays at the front: it may still have paths (unless it lost its parent) */
    }
}

/* The nodes from which the sink is reachable in the residual graph. */
static void sink_side(Graph *g, uint8_t *sink)
{
    i64 *stack = g->orphans, top = 0;
    memset(sink, 0, (size_t)g->n);
    for (i64 i = 0; i < g->n; i++)
        if (g->tr[i] < 0) {
            sink[i] = 1;
            stack[top++] = i;
        }
    while (top) {
        i64 v = stack[--top];
        for (i64 a = g->first[v]; a != NONE; a = g->next[a]) {
            i64 w = g->head[a];
            if (!sink[w] && g->rcap[a ^ 1] > 0) { /* w -> v has room */
                sink[w] = 1;
                stack[top++] = w;
            }
        }
    }
}

static void graph_free(Graph *g)
{
    free(g->first); free(g->next); free(g->head); free(g->rcap); free(g->tr); free(g->parent);
    free(g->is_sink); free(g->ts); free(g->dist); free(g->queue); free(g->in_queue); free(g->orphans);
}

/* Builds the graph (arcs 2e and 2e + 1 for edge e; each node's arcs in the order of its edges) and cuts it; the
 * terminal capacities tcap are taken over (owned by the graph). Returns -1 when out of memory. */
static int cut_graph(i64 n, i64 m, const i64 *u, const i64 *v, const i64 *cap, i64 *tcap, uint8_t *sink)
{
    Graph g;
    memset(&g, 0, sizeof g);
    g.n = n;
    g.m = m;
    size_t nn = (size_t)(n > 0 ? n : 1), aa = (size_t)(2 * m > 0 ? 2 * m : 1);
    g.first = malloc(nn * sizeof(i64));
    g.next = malloc(aa * sizeof(i64));
    g.head = malloc(aa * sizeof(i64));
    g.rcap = malloc(aa * sizeof(i64));
    g.tr = tcap;
    g.parent = malloc(nn * sizeof(i64));
    g.is_sink = calloc(nn, 1);
    g.ts = calloc(nn, sizeof(i64));
    g.dist = calloc(nn, sizeof(i64));
    g.queue = malloc((nn + 1) * sizeof(i64));
    g.in_queue = calloc(nn, 1);
    g.orphans = malloc(nn * sizeof(i64));
    if (!g.first || !g.next || !g.head || !g.rcap || !g.parent || !g.is_sink || !g.ts || !g.dist || !g.queue
        || !g.in_queue || !g.orphans) {
        g.tr = NULL;
        graph_free(&g);
        return -1;
    }
    for (i64 i = 0; i < n; i++)
        g.first[i] = NONE;
    for (i64 e = m - 1; e >= 0; e--) { /* pushed in reverse: each node's list in edge order */
        i64 a = 2 * e;
        g.head[a] = v[e];
        g.rcap[a] = cap[e];
        g.next[a] = g.first[u[e]];
        g.first[u[e]] = a;
        g.head[a + 1] = u[e];
        g.rcap[a + 1] = 0;
        g.next[a + 1] = g.first[v[e]];
        g.first[v[e]] = a + 1;
    }
    g.time = 1;
    grow_and_augment(&g);
    sink_side(&g, sink);
    g.tr = NULL;
    graph_free(&g);
    return 0;
}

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
    i64 *tcap = malloc(na * sizeof(i64));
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
    if (PyObject_GetBuffer(o[1], &b[1].b, PyBUF_C_CONTIGUOUS) < 0)
        goto fail;
    b[1].held = 1;
    Py_ssize_t n_act = b[1].b.len / 8;
    if (PyObject_GetBuffer(o[6], &b[6].b, PyBUF_C_CONTIGUOUS) < 0)
        goto fail;
    b[6].held = 1;
    Py_ssize_t N = b[6].b.len / (4 * k) - 1;
    if (PyObject_GetBuffer(o[9], &b[9].b, PyBUF_C_CONTIGUOUS) < 0)
        goto fail;
    b[9].held = 1;
    Py_ssize_t nlut = b[9].b.len / 8;
    if (PyObject_GetBuffer(o[10], &b[10].b, PyBUF_C_CONTIGUOUS) < 0)
        goto fail;
    b[10].held = 1;
    Py_ssize_t npos = b[10].b.len / 8;
    if (N < 0 || nlut < 1 || npos < 1 || b[1].b.len != 8 * n_act || b[6].b.len != 4 * k * (N + 1)
        || b[9].b.len != 8 * nlut || b[10].b.len != 8 * npos) {
        PyErr_SetString(PyExc_ValueError, "bad buffer sizes");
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
    s.feat = b[6].b.buf;
    s.valid = b[7].b.buf;
    s.nadir = b[8].b.buf;
    s.k = k;
    s.N = N;
    s.lut = b[9].b.buf;
    s.nlut = nlut;
    s.ro = b[10].b.buf;
    s.co = b[11].b.buf;
    s.hh = b[12].b.buf;
    s.ww = b[13].b.buf;
    s.base = b[14].b.buf;
    s.H = H;
    s.W = W;
    /* the lookups stay inside their arrays; the move's maps agree with its pixels */
    for (Py_ssize_t i = 0; i < nlut; i++)
        if (s.lut[i] < 0 || s.lut[i] >= npos) {
            PyErr_SetString(PyExc_ValueError, "lut out of range");
            goto fail;
        }
    for (Py_ssize_t j = 0; j < npos; j++)
        if (s.base[j] < 0 || s.hh[j] < 0 || s.ww[j] < 0 || s.base[j] + s.hh[j] * s.ww[j] > N) {
            PyErr_SetString(PyExc_ValueError, "layer boxes out of the stack");
            goto fail;
        }
    {
        const i64 *ar = b[1].b.buf, *ac = b[2].b.buf, *node = b[5].b.buf;
        const int32_t *amap = b[4].b.buf, *la = b[3].b.buf;
        for (Py_ssize_t i = 0; i < n_act; i++) {
            if (ar[i] < 0 || ar[i] >= H || ac[i] < 0 || ac[i] >= W) {
                PyErr_SetString(PyExc_ValueError, "active pixel outside the grid");
                goto fail;
            }
            i64 p = ar[i] * W + ac[i];
            if (node[p] != i || amap[p] != la[i]) {
                PyErr_SetString(PyExc_ValueError, "node and alpha maps disagree with the active pixels");
                goto fail;
            }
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
    const i64 *u = b[0].b.buf, *v = b[1].b.buf, *cap = b[2].b.buf;
    for (Py_ssize_t e = 0; e < m; e++)
        if (u[e] < 0 || u[e] >= n || v[e] < 0 || v[e] >= n || u[e] == v[e] || cap[e] < 0) {
            release(b, 5);
            PyErr_SetString(PyExc_ValueError, "edges must join two distinct nodes with a capacity >= 0");
            return NULL;
        }
    i64 *tcap = malloc((size_t)(n ? n : 1) * sizeof(i64));
    if (!tcap) {
        release(b, 5);
        return PyErr_NoMemory();
    }
    memcpy(tcap, b[3].b.buf, (size_t)n * sizeof(i64));
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = cut_graph(n, m, u, v, cap, tcap, b[4].b.buf);
    Py_END_ALLOW_THREADS
    free(tcap);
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
