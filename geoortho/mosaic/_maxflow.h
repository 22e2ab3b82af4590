/* Boykov and Kolmogorov's max-flow on integer capacities, for geoortho/mosaic/_cut.c (included there; static
 * functions only). See _cut.c's header for what it returns and why that is PyMaxflow's side of the cut. */
#ifndef GEOORTHO_MOSAIC_MAXFLOW_H
#define GEOORTHO_MOSAIC_MAXFLOW_H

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

#endif
