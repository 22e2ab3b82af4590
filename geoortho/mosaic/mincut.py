"""Minimum s-t cuts for the seam graph cuts' binary moves.

Boykov and Kolmogorov's max-flow (PyMaxflow, made for grid graphs: 5 to 7 times faster than SciPy's Dinic on the
seam corridors' graphs) when it is installed, else :func:`scipy.sparse.csgraph.maximum_flow` (Dinic).
"""

from __future__ import annotations

import functools

import numpy as np

_SCALE = 1000.0  # integer capacities: cost units per 1.0 of seam cost
_CAP_MAX = 2**24


def min_cut(n: int, u, v, k, delta) -> np.ndarray:
    """Minimum s-t cut of ``n`` nodes: pairwise edges ``u -> v`` of capacity ``k``, terminal capacities
    ``delta`` (``s -> i`` when positive, ``i -> t`` when negative). Returns the nodes on the sink side.

    Boykov-Kolmogorov max-flow (PyMaxflow: built for grid graphs, several times faster here than SciPy's Dinic)
    when installed, else :func:`scipy.sparse.csgraph.maximum_flow`. Capacities are rounded to ``1 / _SCALE``.
    """
    k = np.clip(np.round(k * _SCALE), 0, _CAP_MAX)
    d = np.clip(np.round(delta * _SCALE), -_CAP_MAX, _CAP_MAX)
    _maxflow = _pymaxflow()
    if _maxflow is not None:
        g = _maxflow.Graph[float](n, max(1, u.size))
        nodes = g.add_nodes(n)
        keep = k > 0
        if keep.any():
            g.add_edges(u[keep], v[keep], k[keep], np.zeros(int(keep.sum())))
        g.add_grid_tedges(nodes, np.maximum(d, 0), np.maximum(-d, 0))
        g.maxflow()
        return g.get_grid_segments(nodes).astype(bool)
    return _scipy_cut(n, u, v, k, d)


@functools.lru_cache(maxsize=1)
def _pymaxflow():
    """PyMaxflow, imported on first use (0.07 s of CPU; the C moves of ``expansion._solve_native`` need it not), or
    None when it is not installed."""
    try:
        import maxflow
    except ImportError:  # pragma: no cover - a dependency; SciPy is the fallback
        return None
    return maxflow


def _scipy_cut(n, u, v, k, d):
    """The same cut by SciPy's Dinic (imported here: SciPy's sparse package is a tenth of a second to load)."""
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import breadth_first_order, maximum_flow

    s, t = n, n + 1
    pos = d > 0
    idx = np.arange(n)
    uu = np.concatenate([u, np.full(int(pos.sum()), s), idx[~pos]])
    vv = np.concatenate([v, idx[pos], np.full(int((~pos).sum()), t)])
    cap = np.concatenate([k, d[pos], -d[~pos]]).astype(np.int32)
    keep = cap > 0
    g = csr_array((cap[keep], (uu[keep], vv[keep])), shape=(n + 2, n + 2))
    g.sum_duplicates()
    flow = maximum_flow(g, s, t, method="dinic").flow
    resid = csr_array(g - flow)
    resid.data[resid.data <= 0] = 0
    resid.eliminate_zeros()
    reach = breadth_first_order(resid, s, directed=True, return_predecessors=False)
    in_s = np.zeros(n + 2, bool)
    in_s[reach] = True
    return ~in_s[:n]
