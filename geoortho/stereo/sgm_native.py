"""The dense matcher's loops in C: census, census and NCC cost volumes (``_sgm_costs.c``), semi-global aggregation
and winners (``_sgm.c``).

:func:`geoortho.stereo.sgm.sgm` runs these when the extension is built (``pip install`` compiles it where a C
compiler exists) and ``GEOORTHO_NATIVE=0`` is not set, else the numba kernels of :mod:`geoortho.stereo.sgm` (the
reference; ``tests/test_stereo_native.py`` checks one against the other). The differences from the reference:

* path costs are int16 and the edge-adaptive ``P2`` is rounded to a whole cost unit (the reference keeps float32
  path costs), so the aggregated costs differ by fractions of a unit and a few near-ties flip;
* the directions run in scans over the volume (up to five directions per scan, the cost volume read once per scan;
  two scans, forward and backward, for 4 or 8 paths, one for the 5 paths of OpenCV's single-pass SGBM), on two
  threads when there are two scans;
* the costs are uint8 (a cost is at most 255) and the sums uint16, so ``p2`` is limited to 4000.

Every function releases the GIL; rows are split among ``threads`` for the census, cost and winner steps.
"""

from __future__ import annotations

import os

import numpy as np

try:
    from . import _sgm, _sgm_costs
except ImportError:  # pragma: no cover - built without a C compiler
    _sgm = _sgm_costs = None

BUILT = _sgm is not None
AVAILABLE = BUILT and os.environ.get("GEOORTHO_NATIVE", "1") != "0"
P2_MAX = 4000.0
LANES = 16  # _sgm.c's LANES

_A, _B, _C, _D, _E = 1, 2, 4, 8, 16
# paths -> the scans: (direction mask, backward)
SCANS = {4: ((_A | _C, False), (_A | _C, True)),
         5: ((_A | _B | _C | _D | _E, False),),
         8: ((_A | _B | _C | _D, False), (_A | _B | _C | _D, True))}


def _bands(rows, n):
    edges = [rows * i // n for i in range(n + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def _run(pool, fn, bands):
    if pool is None or len(bands) == 1:
        for a, b in bands:
            fn(a, b)
    else:
        list(pool.map(lambda ab: fn(*ab), bands))


def census(img, ok, pool=None, n=1):
    """48-bit census (uint64) of every pixel whose 7 x 7 window is valid (``ok``), 0 elsewhere."""
    img = np.ascontiguousarray(img, np.float32)
    okv = np.ascontiguousarray(ok, bool).view(np.uint8)
    rows, cols = img.shape
    out = np.empty((rows, cols), np.uint64)
    _run(pool, lambda a, b: _sgm_costs.census(img, okv, rows, cols, a, b, out), _bands(rows, n))
    return out


def lanes(nd):
    """The disparities rounded up to whole SIMD blocks: the last axis of the native cost volume and sums."""
    return -(-int(nd) // LANES) * LANES


def census_cost(cl, okl, cr, okr, dmin, nd, cmax, pool=None, n=1):
    """The (rows, cols, lanes(nd)) uint8 Hamming costs, ``cmax`` where either pixel has no census code (the lanes
    past ``nd``: 0, unused)."""
    rows, cols = cl.shape
    okl8 = np.ascontiguousarray(okl, bool).view(np.uint8)
    okr8 = np.ascontiguousarray(okr, bool).view(np.uint8)
    out = np.empty((rows, cols, lanes(nd)), np.uint8)
    _run(pool, lambda a, b: _sgm_costs.cost(cl, okl8, cr, okr8, rows, cols, int(dmin), int(nd), out.shape[2], int(cmax),
                                      a, b, out), _bands(rows, n))
    return out


def padded(cost):
    """A (rows, cols, nd) cost volume as the native (rows, cols, lanes(nd)) uint8 one."""
    rows, cols, nd = cost.shape
    out = np.zeros((rows, cols, lanes(nd)), np.uint8)
    out[:, :, :nd] = cost
    return out


def aggregate(cost, img, nd, paths, p1, p2, pool=None, plain=False):
    """The paths' costs summed: uint16, (rows, cols, lanes(nd)) like ``cost`` (uint8, from :func:`census_cost` or
    :func:`padded`); the lanes past ``nd`` are not sums of anything. ``plain``: the portable C path step even on a
    CPU with AVX2 (for the tests)."""
    if cost.dtype != np.uint8 or not cost.flags.c_contiguous or cost.shape[2] != lanes(nd):
        raise ValueError("cost must be a C-contiguous uint8 (rows, cols, lanes(nd)) volume")
    img = np.ascontiguousarray(img, np.float32)
    rows, cols, ndv = cost.shape
    scans = SCANS[paths]
    total = np.empty(cost.shape, np.uint16)
    if pool is None or len(scans) == 1:
        for i, (mask, back) in enumerate(scans):
            _sgm.aggregate(cost, img, rows, cols, nd, ndv, float(p1), float(p2), mask, back, i > 0, total, plain)
        return total
    other = np.empty(cost.shape, np.uint16)
    outs = (total, other)
    list(pool.map(lambda i: _sgm.aggregate(cost, img, rows, cols, nd, ndv, float(p1), float(p2), scans[i][0],
                                           scans[i][1], False, outs[i], plain), range(2)))
    ft, fo = total.reshape(-1), other.reshape(-1)
    _run(pool, lambda a, b: _sgm.add(ft[a:b], fo[a:b], b - a), _bands(ft.size, 2))
    return total


def select(S, okl, okr, dmin, nd, uniqueness, equiangular, lr_max, pool=None, n=1):
    """Winner takes all with the uniqueness, sub-pixel and left-right steps: (disparity, confidence), float32; a
    winner whose right pixel has no cost (``okr`` false there) is dropped."""
    rows, cols, ndv = S.shape
    okl8 = np.ascontiguousarray(okl, bool).view(np.uint8)
    okr8 = np.ascontiguousarray(okr, bool).view(np.uint8)
    disp = np.empty((rows, cols), np.float32)
    conf = np.empty((rows, cols), np.float32)
    _run(pool, lambda a, b: _sgm.select(S, okl8, okr8, rows, cols, int(nd), ndv, int(dmin), float(uniqueness),
                                        bool(equiangular), float(lr_max), a, b, disp, conf), _bands(rows, n))
    return disp, conf
