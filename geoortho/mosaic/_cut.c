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

/* Capacities fit 32 bits: an edge's two residuals add up to its capacity (at most CAP_LIMIT), and a terminal's
 * residual only shrinks. */
#define CAP_LIMIT (1 << 30)

typedef int32_t idx;

typedef struct {
    idx first;    /* first arc out of the node */
    idx parent;   /* arc from the node to its parent, TERMINAL, ORPHAN or NONE (free) */
    int32_t tr;   /* terminal residual: > 0 from the source, < 0 to the sink */
    int32_t dist; /* distance to the terminal, valid at time ts */
    i64 ts;
    uint8_t is_sink, in_queue;
} Node;

typedef struct {
    idx head, next; /* the arc's head; the next arc out of the same tail. Arc a ^ 1 is its reverse. */
    int32_t rcap;   /* residual capacity */
} Arc;

typedef struct {
    idx n;
    Node *nodes;
    Arc *arcs;
    idx *queue;   /* active nodes, a FIFO ring of capacity n + 1 */
    idx qhead, qtail;
    idx *orphans; /* orphan stack, capacity n */
    idx norphans;
    i64 time;
} Graph;

static inline void q_push(Graph *g, idx i)
{
    if (g->nodes[i].in_queue)
        return;
    g->nodes[i].in_queue = 1;
    g->queue[g->qtail] = i;
    g->qtail = g->qtail == g->n ? 0 : g->qtail + 1;
}

static idx q_pop(Graph *g)
{
    while (g->qhead != g->qtail) {
        idx i = g->queue[g->qhead];
        g->qhead = g->qhead == g->n ? 0 : g->qhead + 1;
        g->nodes[i].in_queue = 0;
        if (g->nodes[i].parent != NONE)
            return i;
    }
    return NONE;
}

static inline void orphan(Graph *g, idx i)
{
    g->nodes[i].parent = ORPHAN;
    g->orphans[g->norphans++] = i;
}

/* Residual capacity of arc a (child -> parent) in the direction of the tree's flow: from the parent to the child
 * for the source tree (the reverse arc), from the child to the parent for the sink tree. */
static inline int32_t tree_cap(const Graph *g, idx a, int sink)
{
    return sink ? g->arcs[a].rcap : g->arcs[a ^ 1].rcap;
}

/* The distance of node j to its tree's terminal through valid parents, or -1 when its chain ends at an orphan
 * (or a free node); marks the chain with the current time (the paper's TS/DIST heuristic). */
static int32_t origin_distance(Graph *g, idx j)
{
    Node *nd = g->nodes;
    int32_t d = 0;
    idx k = j;
    for (;;) {
        if (nd[k].ts == g->time) {
            d += nd[k].dist;
            break;
        }
        idx a = nd[k].parent;
        d++;
        if (a == TERMINAL) {
            nd[k].ts = g->time;
            nd[k].dist = 1;
            break;
        }
        if (a < 0)
            return -1;
        k = g->arcs[a].head;
    }
    int32_t out = d;
    for (k = j; nd[k].ts != g->time; k = g->arcs[nd[k].parent].head) {
        nd[k].ts = g->time;
        nd[k].dist = d--;
    }
    return out;
}

static void adopt(Graph *g, idx i)
{
    Node *nd = g->nodes;
    int sink = nd[i].is_sink;
    idx best = NONE;
    int32_t best_d = INT32_MAX;
    for (idx a = nd[i].first; a != NONE; a = g->arcs[a].next) {
        idx j = g->arcs[a].head;
        /* j may become i's parent when j is in i's tree and the arc between them carries the tree's flow */
        if (nd[j].parent == NONE || nd[j].is_sink != sink || !tree_cap(g, a, sink))
            continue;
        int32_t d = origin_distance(g, j);
        if (d >= 0 && d < best_d) {
            best_d = d;
            best = a;
        }
    }
    if (best != NONE) {
        nd[i].parent = best;
        nd[i].ts = g->time;
        nd[i].dist = best_d + 1;
        return;
    }
    /* no parent: i becomes free; its children are orphans, and neighbours that could take it back are active */
    nd[i].parent = NONE;
    for (idx a = nd[i].first; a != NONE; a = g->arcs[a].next) {
        idx j = g->arcs[a].head;
        if (nd[j].parent == NONE || nd[j].is_sink != sink)
            continue;
        if (tree_cap(g, a, sink))
            q_push(g, j);
        if (nd[j].parent == (a ^ 1))
            orphan(g, j);
    }
}

/* Push the bottleneck along source ... s_end -> arc mid -> t_end ... sink, then adopt the orphans. */
static void augment(Graph *g, idx mid)
{
    Node *nd = g->nodes;
    Arc *ar = g->arcs;
    idx s_end = ar[mid ^ 1].head, t_end = ar[mid].head, k, a;
    int32_t b = ar[mid].rcap;
    for (k = s_end; (a = nd[k].parent) != TERMINAL; k = ar[a].head)
        if (ar[a ^ 1].rcap < b)
            b = ar[a ^ 1].rcap;
    if (nd[k].tr < b)
        b = nd[k].tr;
    for (k = t_end; (a = nd[k].parent) != TERMINAL; k = ar[a].head)
        if (ar[a].rcap < b)
            b = ar[a].rcap;
    if (-nd[k].tr < b)
        b = -nd[k].tr;
    ar[mid].rcap -= b;
    ar[mid ^ 1].rcap += b;
    for (k = s_end; (a = nd[k].parent) != TERMINAL; k = ar[a].head) {
        ar[a].rcap += b;
        ar[a ^ 1].rcap -= b;
        if (!ar[a ^ 1].rcap)
            orphan(g, k);
    }
    nd[k].tr -= b;
    if (!nd[k].tr)
        orphan(g, k);
    for (k = t_end; (a = nd[k].parent) != TERMINAL; k = ar[a].head) {
        ar[a ^ 1].rcap += b;
        ar[a].rcap -= b;
        if (!ar[a].rcap)
            orphan(g, k);
    }
    nd[k].tr += b;
    if (!nd[k].tr)
        orphan(g, k);
    g->time++;
    while (g->norphans)
        adopt(g, g->orphans[--g->norphans]);
}

static void grow_and_augment(Graph *g)
{
    Node *nd = g->nodes;
    Arc *ar = g->arcs;
    for (idx i = 0; i < g->n; i++) {
        nd[i].parent = NONE;
        if (nd[i].tr) {
            nd[i].parent = TERMINAL;
            nd[i].is_sink = nd[i].tr < 0;
            nd[i].ts = 0;
            nd[i].dist = 1;
            q_push(g, i);
        }
    }
    idx cur = NONE;
    for (;;) {
        if (cur == NONE || nd[cur].parent == NONE)
            cur = q_pop(g);
        if (cur == NONE)
            break;
        int sink = nd[cur].is_sink;
        idx mid = NONE;
        for (idx a = nd[cur].first; a != NONE; a = ar[a].next) {
            /* room outwards: cur -> j for the source tree, j -> cur for the sink tree */
            if (!(sink ? ar[a ^ 1].rcap : ar[a].rcap))
                continue;
            idx j = ar[a].head;
            if (nd[j].parent == NONE) {
                nd[j].is_sink = (uint8_t)sink;
                nd[j].parent = a ^ 1;
                nd[j].ts = nd[cur].ts;
                nd[j].dist = nd[cur].dist + 1;
                q_push(g, j);
            } else if (nd[j].is_sink != sink) {
                mid = sink ? (a ^ 1) : a; /* the arc from the source tree's end to the sink tree's */
                break;
            } else if (nd[j].ts <= nd[cur].ts && nd[j].dist > nd[cur].dist) {
                nd[j].parent = a ^ 1; /* a shorter way to the terminal */
                nd[j].ts = nd[cur].ts;
                nd[j].dist = nd[cur].dist + 1;
            }
        }
        if (mid == NONE) {
            cur = NONE; /* nothing more from this node */
            continue;
        }
        augment(g, mid);
        /* cur stays: it may still have paths (unless it lost its parent) */
    }
}

/* The nodes from which the sink is reachable in the residual graph. */
static void sink_side(Graph *g, uint8_t *sink)
{
    idx *stack = g->orphans, top = 0;
    memset(sink, 0, (size_t)g->n);
    for (idx i = 0; i < g->n; i++)
        if (g->nodes[i].tr < 0) {
            sink[i] = 1;
            stack[top++] = i;
        }
    while (top) {
        idx v = stack[--top];
        for (idx a = g->nodes[v].first; a != NONE; a = g->arcs[a].next) {
            idx w = g->arcs[a].head;
            if (!sink[w] && g->arcs[a ^ 1].rcap > 0) { /* w -> v has room */
                sink[w] = 1;
                stack[top++] = w;
            }
        }
    }
}

/* Builds the graph (arcs 2e and 2e + 1 for edge e; each node's arcs in the order of its edges) and cuts it.
 * Capacities in [0, CAP_LIMIT], |tcap| <= CAP_LIMIT, n and 2 m under 2^31 (the caller checks). Returns -1 when out
 * of memory. */
static int cut_graph(i64 n, i64 m, const i64 *u, const i64 *v, const i64 *cap, const i64 *tcap, uint8_t *sink)
{
    Graph g;
    size_t nn = (size_t)(n > 0 ? n : 1), aa = (size_t)(2 * m > 0 ? 2 * m : 1);
    memset(&g, 0, sizeof g);
    g.n = (idx)n;
    g.nodes = calloc(nn, sizeof(Node));
    g.arcs = malloc(aa * sizeof(Arc));
    g.queue = malloc((nn + 1) * sizeof(idx));
    g.orphans = malloc(nn * sizeof(idx));
    if (!g.nodes || !g.arcs || !g.queue || !g.orphans) {
        free(g.nodes); free(g.arcs); free(g.queue); free(g.orphans);
        return -1;
    }
    for (i64 i = 0; i < n; i++) {
        g.nodes[i].first = NONE;
        g.nodes[i].tr = (int32_t)tcap[i];
    }
    for (i64 e = m - 1; e >= 0; e--) { /* pushed in reverse: each node's list in edge order */
        idx a = (idx)(2 * e);
        g.arcs[a].head = (idx)v[e];
        g.arcs[a].rcap = (int32_t)cap[e];
        g.arcs[a].next = g.nodes[u[e]].first;
        g.nodes[u[e]].first = a;
        g.arcs[a + 1].head = (idx)u[e];
        g.arcs[a + 1].rcap = 0;
        g.arcs[a + 1].next = g.nodes[v[e]].first;
        g.nodes[v[e]].first = a + 1;
    }
    g.time = 1;
    grow_and_augment(&g);
    sink_side(&g, sink);
    free(g.nodes); free(g.arcs); free(g.queue); free(g.orphans);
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
    if (n_act >= INT32_MAX / 8) {
        PyErr_SetString(PyExc_ValueError, "move too large");
        goto fail;
    }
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
