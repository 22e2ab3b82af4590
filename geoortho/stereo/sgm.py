"""Dense matching of a rectified pair: census (or NCC) cost, semi-global aggregation (8 paths), sub-pixel refinement,
uniqueness and left-right checks, a per-pixel confidence.

* **Census** (Zabih and Woodfill 1994): each pixel's 7 x 7 neighbourhood as 48 bits (neighbour darker than the
  centre); the cost of a disparity is the Hamming distance of the two pixels' bits (0..48), robust to the gain and
  offset differences between images. Pixels whose window touches an invalid pixel have no cost (the maximum).
* **Semi-global matching** (Hirschmueller 2008): costs aggregated along 8 directions with penalties ``P1`` for a one
  disparity step and ``P2`` for larger jumps (``P2`` lowered across strong intensity edges, where depth jumps are
  likely), summed.
* **Winner takes all**, with a symmetric V (or a parabola) through the aggregated costs at the best disparity and its
  neighbours for the sub-pixel part (optionally refined by :func:`refine_lk` on the intensities); a pixel is kept when its best cost beats the best one more than a disparity away by
  ``uniqueness`` (relative), when the right pixel it points to has a cost (where the right image has no pixels
  the paths would carry the disparities of neighbouring rows in) and when the right image's own winner maps back to
  it within ``lr_max_px`` (left-right consistency: occlusions and mismatches fail it).

Disparity convention: ``x_right = x_left - d`` in rectified pixels (any sign; the range is given). The inner loops
run in C (:mod:`geoortho.stereo.sgm_native`, int16 path costs, AVX2 where the CPU has it) when the extension is built,
else in the numba kernels of this module (compiled on first use, cached), which are the reference the C loops are
tested against. ``cost="ncc"`` swaps the census for zero-mean NCC (:mod:`geoortho.stereo.ncc`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..errors import ConfigError

CENSUS_HALF = 3  # 7 x 7 window, 48 bits
CENSUS_MAX = 48


@dataclass(frozen=True)
class Disparity:
    """A disparity map of the left rectified image.

    Attributes
    ----------
    disparity : ndarray (rows, cols), float32
        ``x_left - x_right`` in rectified pixels; NaN where no match passed the checks.
    confidence : ndarray (rows, cols), float32
        0..1: how much the best aggregated cost beats the best one more than a disparity away (0 where NaN).
    d_range : (int, int)
        The disparities searched (inclusive).
    """

    disparity: np.ndarray
    confidence: np.ndarray
    d_range: tuple


@numba.njit(cache=True)
def _census(img, window_ok, half):
    """48-bit census of every pixel whose whole window is valid (``window_ok``: the valid mask eroded)."""
    rows, cols = img.shape
    out = np.zeros((rows, cols), np.uint64)
    for y in range(half, rows - half):
        for x in range(half, cols - half):
            if not window_ok[y, x]:
                continue
            c = img[y, x]
            bits = np.uint64(0)
            for dy in range(-half, half + 1):
                for dx in range(-half, half + 1):
                    if dy == 0 and dx == 0:
                        continue
                    bits = (bits << np.uint64(1)) | np.uint64(img[y + dy, x + dx] < c)
            out[y, x] = bits
    return out


def _window_ok(valid, half):
    import cv2

    ok = cv2.erode(valid.astype(np.uint8), np.ones((2 * half + 1, 2 * half + 1), np.uint8),
                   borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    ok[:half], ok[-half:], ok[:, :half], ok[:, -half:] = False, False, False, False
    return ok


@numba.njit(cache=True)
def _popcount(v):
    n = 0
    while v:
        v &= v - np.uint64(1)
        n += 1
    return n


@numba.njit(cache=True)
def _cost_volume(cl, okl, cr, okr, dmin, nd, cmax):
    rows, cols = cl.shape
    cost = np.full((rows, cols, nd), cmax, np.uint16)
    for y in range(rows):
        for x in range(cols):
            if not okl[y, x]:
                continue
            for k in range(nd):
                xr = x - (dmin + k)
                if 0 <= xr < cols and okr[y, xr]:
                    cost[y, x, k] = _popcount(cl[y, x] ^ cr[y, xr])
    return cost


@numba.njit(cache=True, fastmath=True, nogil=True)
def _aggregate_path(cost, img, dx, dy, p1, p2, total):
    """One SGM direction ``(dx, dy)`` added to ``total``; two row buffers hold the path costs (the predecessor of
    a pixel is in the previous row, or earlier in the current one for a horizontal path)."""
    rows, cols, nd = cost.shape
    prev = np.zeros((cols, nd), np.float32)
    cur = np.zeros((cols, nd), np.float32)
    for i in range(rows):
        y = i if dy >= 0 else rows - 1 - i
        for j in range(cols):
            x = j if dx >= 0 else cols - 1 - j
            py, px = y - dy, x - dx
            out = cur[x]
            if py < 0 or py >= rows or px < 0 or px >= cols:
                for k in range(nd):
                    out[k] = cost[y, x, k]
            else:
                src = prev[px] if dy != 0 else cur[px]
                m = src[0]
                for k in range(1, nd):
                    m = min(m, src[k])
                g = abs(img[y, x] - img[py, px])
                pp2 = max(p1 + 1.0, p2 / (1.0 + g / 16.0))
                jump = m + pp2
                out[0] = cost[y, x, 0] + min(min(src[0], src[1] + p1), jump) - m
                for k in range(1, nd - 1):
                    out[k] = cost[y, x, k] + min(min(src[k], min(src[k - 1], src[k + 1]) + p1), jump) - m
                out[nd - 1] = cost[y, x, nd - 1] + min(min(src[nd - 1], src[nd - 2] + p1), jump) - m
            t = total[y, x]
            for k in range(nd):
                t[k] += out[k]
        prev, cur = cur, prev


@numba.njit(cache=True)
def _winners(S, okl, dmin, uniqueness, equiangular):
    rows, cols, nd = S.shape
    disp = np.full((rows, cols), np.nan, np.float32)
    conf = np.zeros((rows, cols), np.float32)
    for y in range(rows):
        for x in range(cols):
            if not okl[y, x]:
                continue
            kb = 0
            for k in range(1, nd):
                if S[y, x, k] < S[y, x, kb]:
                    kb = k
            second = np.inf
            for k in range(nd):
                if abs(k - kb) > 1 and S[y, x, k] < second:
                    second = S[y, x, k]
            best = S[y, x, kb]
            if kb == 0 or kb == nd - 1:
                continue
            c = (second - best) / max(best, 1.0)
            if c < uniqueness:
                continue
            a, b, e = S[y, x, kb - 1], best, S[y, x, kb + 1]
            if equiangular:  # a V through the three costs (census costs grow like |shift|)
                den = 2.0 * max(a - b, e - b)
            else:
                den = 2.0 * (a - 2.0 * b + e)
            off = (a - e) / den if den > 0 else 0.0
            disp[y, x] = dmin + kb + off
            conf[y, x] = min(1.0, c)
    return disp, conf


@numba.njit(cache=True)
def _right_winners(S, dmin):
    rows, cols, nd = S.shape
    out = np.full((rows, cols), np.nan, np.float32)
    for y in range(rows):
        for xr in range(cols):
            kb = -1
            bv = np.inf
            for k in range(nd):
                x = xr + dmin + k
                if 0 <= x < cols and S[y, x, k] < bv:
                    bv = S[y, x, k]
                    kb = k
            if kb >= 0:
                out[y, xr] = dmin + kb
    return out


@numba.njit(cache=True)
def _lr_check(disp, dright, okr, lr_max):
    """Drops the winners whose right pixel has no cost (``okr`` false: the aggregation's paths carry a
    disparity into where the right image has no pixels) or whose right winner disagrees by more than ``lr_max``."""
    rows, cols = disp.shape
    for y in range(rows):
        for x in range(cols):
            d = disp[y, x]
            if d != d:
                continue
            xr = int(np.floor(x - d + 0.5))
            if xr < 0 or xr >= cols or not okr[y, xr] or dright[y, xr] != dright[y, xr] \
                    or abs(dright[y, xr] - d) > lr_max:
                disp[y, x] = np.nan
    return disp


_PATHS = {4: ((1, 0), (-1, 0), (0, 1), (0, -1)),
          5: ((1, 0), (-1, 0), (0, 1), (1, 1), (-1, 1)),  # OpenCV SGBM's single pass: no path from below
          8: ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))}


def _threads(threads):
    import os

    if threads is None:
        try:
            threads = len(os.sched_getaffinity(0))
        except AttributeError:  # not on Linux
            threads = os.cpu_count() or 1
    return max(1, int(threads))


def _aggregate(cost, img, paths, p1, p2, threads):
    """The reference: the paths' costs summed (float32), the paths shared among ``threads`` threads (each its own
    sum; the kernel releases the GIL)."""
    from concurrent.futures import ThreadPoolExecutor

    n = min(_threads(threads), len(paths))
    totals = [np.zeros(cost.shape, np.float32) for _ in range(n)]

    def run(k):
        for dx, dy in paths[k::n]:
            _aggregate_path(cost, img, dx, dy, p1, p2, totals[k])

    if n == 1:
        run(0)
    else:
        with ThreadPoolExecutor(n) as pool:
            list(pool.map(run, range(n)))
    for t in totals[1:]:
        totals[0] += t
    return totals[0]


def _use_native(kernel, p2):
    from . import sgm_native

    if kernel not in ("auto", "native", "reference"):
        raise ConfigError(f"kernel must be 'auto', 'native' or 'reference', got {kernel!r}", field="kernel")
    if kernel == "native" and not sgm_native.BUILT:
        raise ConfigError("kernel='native' needs geoortho.stereo._sgm, which is not built (no C compiler at "
                          "install time)", field="kernel")
    if kernel == "native" and p2 > sgm_native.P2_MAX:
        raise ConfigError(f"kernel='native' takes p2 <= {sgm_native.P2_MAX:g}, got {p2}", field="p2")
    return kernel == "native" or (kernel == "auto" and sgm_native.AVAILABLE and p2 <= sgm_native.P2_MAX)


def _check(a, b, d_range, paths, subpixel, cost, p1, p2):
    if subpixel not in ("equiangular", "parabola"):
        raise ConfigError(f"subpixel must be 'equiangular' or 'parabola', got {subpixel!r}", field="subpixel")
    if cost not in ("census", "ncc"):
        raise ConfigError(f"cost must be 'census' or 'ncc', got {cost!r}", field="cost")
    if a.shape != b.shape or a.ndim != 2:
        raise ConfigError(f"the rectified images must be single-band and of one shape, got {a.shape} and {b.shape}",
                          field="image")
    dmin, dmax = int(d_range[0]), int(d_range[1])
    if dmax - dmin < 2:
        raise ConfigError(f"the disparity range must span at least 3 values, got {d_range}", field="d_range")
    if paths not in _PATHS:
        raise ConfigError(f"paths must be 4, 5 or 8, got {paths}", field="paths")
    if not (0 <= p1 < p2):
        raise ConfigError(f"the penalties must satisfy 0 <= p1 < p2, got p1={p1}, p2={p2}", field="p1")
    return dmin, dmax


def sgm(left, right, d_range, *, valid_left=None, valid_right=None, p1: float = 8.0, p2: float = 64.0,
        uniqueness: float = 0.05, lr_max_px: float = 1.0, paths: int = 8, subpixel: str = "equiangular",
        cost: str = "census", threads: int | None = None, kernel: str = "auto",
        timings: dict | None = None) -> Disparity:
    """Census (or NCC) + semi-global matching of a rectified pair (see the module docstring).

    Parameters
    ----------
    left, right : ndarray (rows, cols)
        Rectified single-band images of the same shape (any numeric dtype).
    d_range : (int, int)
        Smallest and largest disparity ``x_left - x_right`` to search (inclusive).
    valid_left, valid_right : ndarray of bool, optional
        Where the images have pixels (default: finite values).
    p1, p2 : float
        SGM penalties for a one-disparity step and for a larger jump (cost units, 0..48).
    uniqueness : float
        Smallest relative margin of the best aggregated cost over the best one more than a disparity away.
    lr_max_px : float
        Largest disagreement of the left and right winners (pixels).
    paths : {8, 5, 4}
        Aggregation directions: all 8; OpenCV SGBM's 5 (none from below; one scan of the volume); or the 4 along
        the rows and columns.
    subpixel : {'equiangular', 'parabola'}
        The curve through the aggregated costs at the best disparity and its neighbours: a symmetric V (the shape of
        census costs around a match; less bias towards whole pixels) or a parabola.
    cost : {'census', 'ncc'}
        Census 7 x 7 Hamming distances, or 7 x 7 zero-mean NCC (:mod:`geoortho.stereo.ncc`) on the same 0..48 scale.
    threads : int, optional
        Threads (default: the CPUs this process may use).
    kernel : {'auto', 'native', 'reference'}
        The C loops (:mod:`geoortho.stereo.sgm_native`; ``auto`` when built, unless ``GEOORTHO_NATIVE=0``) or the
        numba kernels of this module (the reference; float32 path costs).
    timings : dict, optional
        Filled with the seconds of each step ('cost' with the census, 'aggregate', 'select').
    """
    import time

    a = np.asarray(left, dtype=np.float32)
    b = np.asarray(right, dtype=np.float32)
    dmin, dmax = _check(a, b, d_range, paths, subpixel, cost, p1, p2)
    native = _use_native(kernel, p2)
    clock = [time.perf_counter()]
    tm = {} if timings is None else timings

    def lap(name):
        clock.append(time.perf_counter())
        tm[name] = clock[-1] - clock[-2]

    va = np.isfinite(a) if valid_left is None else np.asarray(valid_left, bool) & np.isfinite(a)
    vb = np.isfinite(b) if valid_right is None else np.asarray(valid_right, bool) & np.isfinite(b)
    a = np.where(va, a, 0.0).astype(np.float32)
    b = np.where(vb, b, 0.0).astype(np.float32)
    okl, okr = _window_ok(va, CENSUS_HALF), _window_ok(vb, CENSUS_HALF)
    nd = dmax - dmin + 1
    n = _threads(threads)
    if native:
        return _sgm_native(a, b, okl, okr, dmin, nd, p1, p2, uniqueness, lr_max_px, paths, subpixel, cost, n, lap)
    if cost == "ncc":
        from .ncc import ncc_cost

        cv = ncc_cost(a, b, okl, okr, dmin, nd, half=CENSUS_HALF, cmax=CENSUS_MAX).astype(np.uint16)
    else:
        cv = _cost_volume(_census(a, okl, CENSUS_HALF), okl, _census(b, okr, CENSUS_HALF), okr, dmin, nd,
                          CENSUS_MAX)
    lap("cost")
    S = _aggregate(cv, a, _PATHS[paths], float(p1), float(p2), n)
    lap("aggregate")
    disp, conf = _winners(S, okl, dmin, float(uniqueness), subpixel == "equiangular")
    disp = _lr_check(disp, _right_winners(S, dmin), okr, float(lr_max_px))
    conf[~np.isfinite(disp)] = 0.0
    lap("select")
    return Disparity(disp, conf, (dmin, dmax))


def _sgm_native(a, b, okl, okr, dmin, nd, p1, p2, uniqueness, lr_max_px, paths, subpixel, cost, n, lap):
    from concurrent.futures import ThreadPoolExecutor
    from contextlib import nullcontext

    from . import sgm_native as nat

    with ThreadPoolExecutor(n) if n > 1 else nullcontext() as pool:
        if cost == "ncc":
            from .ncc import ncc_cost_native

            cv = ncc_cost_native(a, b, okl, okr, dmin, nd, half=CENSUS_HALF, cmax=CENSUS_MAX, pool=pool, n=n)
        else:
            cl, cr = nat.census(a, okl, pool, n), nat.census(b, okr, pool, n)
            cv = nat.census_cost(cl, okl, cr, okr, dmin, nd, CENSUS_MAX, pool, n)
        lap("cost")
        S = nat.aggregate(cv, a, nd, paths, p1, p2, pool)
        lap("aggregate")
        disp, conf = nat.select(S, okl, okr, dmin, nd, uniqueness, subpixel == "equiangular", lr_max_px, pool, n)
        lap("select")
    return Disparity(disp, conf, (dmin, dmin + nd - 1))


def refine_lk(left, right, disparity, *, window: int = 7, iterations: int = 3, max_change_px: float = 1.0,
              keep_edges: bool = True):
    """Sub-pixel refinement of a disparity map by Lucas-Kanade along the rows (zero-mean windows).

    Each pixel's disparity is moved by the least-squares step ``-sum(G e) / sum(G^2)`` over a ``window`` square
    (``e``: the left image minus the right one resampled at the current disparity, both made zero-mean in the
    window; ``G``: the resampled right image's row gradient), ``iterations`` times. The parabola of the aggregated
    costs leaves the disparities biased towards whole pixels ("pixel locking"); this removes most of it where the
    surface is smooth across the window. A pixel that moves more than ``max_change_px`` in all, or whose window has
    no gradient, keeps NaN. ``keep_edges``: a pixel whose window holds a depth discontinuity (two 4-neighbours more
    than 1 px apart, or a pixel without a disparity next to one with) and that the refinement keeps gets its given
    disparity back: a window over two surfaces is pulled towards the more textured one and would move the edge (the
    foreground fattens); where the refinement drops it (moved too far: mostly mismatches) it stays dropped.

    Returns the refined disparity (float32, NaN kept).
    """
    import cv2

    L = np.nan_to_num(np.asarray(left, np.float32))
    R = np.nan_to_num(np.asarray(right, np.float32))
    d0 = np.asarray(disparity, np.float32)
    ok = np.isfinite(d0)
    d = np.where(ok, d0, 0.0).astype(np.float32)
    rows, cols = L.shape
    xx, yy = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    k = (int(window), int(window))

    def box(a):
        return cv2.boxFilter(a, cv2.CV_32F, k, normalize=True, borderType=cv2.BORDER_REFLECT)

    Lz = L - box(L)
    Gr = cv2.Sobel(R, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    for _ in range(int(iterations)):
        # the window is warped by one disparity, the median of its pixels' (not each pixel's own: a noisy
        # neighbour would tear the warped window)
        dw = cv2.medianBlur(d, 5)
        Rw = cv2.remap(R, xx - dw, yy, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        G = cv2.remap(Gr, xx - dw, yy, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        e = Lz - (Rw - box(Rw))
        Gz = G - box(G)
        den = box(Gz * Gz)
        step = np.where(den > 1e-3, -box(Gz * e) / np.maximum(den, 1e-3), 0.0)
        d = dw + np.clip(step, -0.5, 0.5).astype(np.float32)
    bad = ~ok | ~(np.abs(d - d0) <= max_change_px)
    out = np.where(bad, np.nan, d).astype(np.float32)
    if keep_edges:
        edge = cv2.dilate(_jumps(d0, 1.0).astype(np.uint8), np.ones(k, np.uint8)).astype(bool) & np.isfinite(out)
        out[edge] = d0[edge]
    return out


def _jumps(d, step_px):
    """Pixels with a 4-neighbour whose disparity differs by more than ``step_px``, or (with one) lacks one."""
    ok = np.isfinite(d)
    out = np.zeros(d.shape, bool)
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(0, -1))),
                 ((slice(1, None), slice(None)), (slice(0, -1), slice(None)))):
        with np.errstate(invalid="ignore"):
            j = (ok[a] != ok[b]) | (np.abs(d[a] - d[b]) > step_px)
        out[a] |= j
        out[b] |= j
    return out
