"""Radiometric balancing: a gain and an offset per image and band, solved jointly from all overlaps.

For every pair of overlapping images ``i, j`` and every sampled pixel of their overlap, the corrected values should
agree: ``g_i x_i + o_i = g_j x_j + o_j``. All pairs are solved together by least squares (each pair weighted
equally, whatever its size), so the corrections of a long strip are consistent along it instead of accumulating
pair by pair. The gauge (the level that overlaps cannot observe) is fixed by exact constraints: the mean gain is 1
and the mean offset 0, then re-expressed on the images' responses (``x_i = a_i t + b_i`` with mean ``a`` 1 and mean
``b`` 0), so the mosaic keeps the block's mean response; a very weak prior towards ``g = 1, o = 0`` keeps blocks
whose images do not all connect solvable. One pass of outlier rejection
(3 robust sigmas of each pair's residuals) keeps moving objects, parallax on buildings and clouds out of the fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from . import filters  # scipy.ndimage's values, without importing SciPy

MAX_SAMPLES_PER_PAIR = 20000
#: Shared by all pairs of a large block, at least MIN_SAMPLES_PER_PAIR each: memory is about 2.4 kB per pair and band
#: beyond 2500 pairs (float32), not a grid per image.
MAX_SAMPLES_TOTAL = 500_000
MIN_SAMPLES_PER_PAIR = 200
#: Up to this many unknowns (two per image and band, plus the gauge's two) the normal equations are solved dense:
#: the same system, and no SciPy sparse package to load (a tenth of a second) for a block of a few dozen images.
MAX_DENSE_UNKNOWNS = 200


@dataclass(frozen=True)
class Correction:
    """Per-image, per-band linear corrections: ``corrected = gain * value + offset``.

    Attributes
    ----------
    gain, offset : ndarray, float64, (images, bands)
    """

    gain: np.ndarray
    offset: np.ndarray

    @classmethod
    def identity(cls, images: int, bands: int) -> "Correction":
        return cls(np.ones((images, bands)), np.zeros((images, bands)))

    def apply(self, index: int, data: np.ndarray) -> np.ndarray:
        """Corrected copy of ``data`` (bands, rows, cols) of image ``index`` (float32)."""
        g = self.gain[index].astype(np.float32)[:, None, None]
        o = self.offset[index].astype(np.float32)[:, None, None]
        return data * g + o

    def apply_in_place(self, index: int, data: np.ndarray) -> np.ndarray:
        """:meth:`apply` into ``data`` itself (float32: the same values), which it returns."""
        np.multiply(data, self.gain[index].astype(np.float32)[:, None, None], out=data)
        data += self.offset[index].astype(np.float32)[:, None, None]
        return data


def overlap_samples(layers, *, max_samples: int = MAX_SAMPLES_PER_PAIR, smooth_px: int = 3, seed: int = 0):
    """Pairs of co-located values in every overlap.

    Parameters
    ----------
    layers : list of seams.Layer
        Unbalanced values on the seam grid.
    smooth_px : int
        Box filter applied first (valid pixels only), so sub-pixel misregistration and noise matter less.

    Returns
    -------
    dict
        ``(i, j) -> (xi, xj)`` with float32 arrays of shape (bands, n), for ``i < j`` by layer position.
    """
    rng = np.random.default_rng(seed)
    smoothed = []
    for ly in layers:
        v = ly.valid.astype(np.float32)
        if smooth_px > 1:
            w = filters.uniform_filter(v, smooth_px)
            d = np.stack([filters.uniform_filter(b * v, smooth_px) for b in ly.data]) / np.maximum(w, 1e-6)
            ok = filters.binary_erosion(ly.valid, smooth_px // 2)
        else:
            d, ok = ly.data, ly.valid
        smoothed.append((d, ok))
    out = {}
    pairs = _overlapping_boxes(layers)
    max_samples = max(MIN_SAMPLES_PER_PAIR, min(max_samples, MAX_SAMPLES_TOTAL // max(1, len(pairs))))
    for i, j, r0, c0, r1, c1 in pairs:
        a, b = layers[i], layers[j]
        sa = (slice(r0 - a.row_off, r1 - a.row_off), slice(c0 - a.col_off, c1 - a.col_off))
        sb = (slice(r0 - b.row_off, r1 - b.row_off), slice(c0 - b.col_off, c1 - b.col_off))
        both = smoothed[i][1][sa] & smoothed[j][1][sb]
        n = int(both.sum())
        if n < 16:
            continue
        rr, cc = np.nonzero(both)
        if n > max_samples:
            k = rng.choice(n, max_samples, replace=False)
            rr, cc = rr[k], cc[k]
        xa = smoothed[i][0][:, sa[0], sa[1]][:, rr, cc].astype(np.float32)
        xb = smoothed[j][0][:, sb[0], sb[1]][:, rr, cc].astype(np.float32)
        out[(i, j)] = (xa, xb)
    return out


def _overlapping_boxes(layers) -> list[tuple[int, int, int, int, int, int]]:
    """``(i, j, r0, c0, r1, c1)``: the pairs ``i < j`` of layers whose boxes overlap, in order, and the overlap."""
    box = np.array([(ly.row_off, ly.col_off, ly.row_off + ly.shape[0], ly.col_off + ly.shape[1]) for ly in layers],
                   np.int64).reshape(-1, 4)
    r0 = np.maximum(box[:, None, 0], box[None, :, 0])
    c0 = np.maximum(box[:, None, 1], box[None, :, 1])
    r1 = np.minimum(box[:, None, 2], box[None, :, 2])
    c1 = np.minimum(box[:, None, 3], box[None, :, 3])
    i, j = np.nonzero(np.triu((r1 > r0) & (c1 > c0), 1))
    return list(zip(i.tolist(), j.tolist(), r0[i, j].tolist(), c0[i, j].tolist(), r1[i, j].tolist(),
                    c1[i, j].tolist()))


def solve(samples: dict, images: int, bands: int, *, prior: float = 1e-6, reject_sigma: float = 3.0) -> Correction:
    """Least-squares gains and offsets from overlap samples (see the module docstring).

    Parameters
    ----------
    samples : dict
        From :func:`overlap_samples`; keys are positions ``(i, j)`` in ``0..images-1``.
    prior : float
        Weight of the pull towards ``g = 1, o = 0``, relative to one pair's total weight.
    """
    if images < 1 or bands < 1:
        raise ConfigError("balance needs at least one image and one band")
    gain = np.ones((images, bands))
    offset = np.zeros((images, bands))
    if not samples or images == 1:
        return Correction(gain, offset)
    for band in range(bands):
        pairs = _Pairs.of(samples, band)
        scale = np.median(np.abs(np.concatenate(pairs.every(7)))) or 1.0  # a median: the order does not matter
        pairs = pairs.scaled(scale)
        sol = _solve_band(pairs, images, prior)
        for _ in range(1 if reject_sigma else 0):
            pairs = pairs.kept(_inliers(pairs, sol, reject_sigma))
            sol = _solve_band(pairs, images, prior)
        g, o = sol[0::2], sol[1::2] * scale
        # Re-express the gauge on the images' responses: with x_i = a_i t + b_i (a_i = 1/g_i, b_i = -o_i/g_i),
        # make mean(a) = 1 and mean(b) = 0, so the mosaic keeps the block's mean response. A common affine change
        # of all corrections leaves every overlap equation as it was.
        s_ = np.mean(1.0 / g)
        t_ = -np.mean(o / g)
        gain[:, band] = s_ * g
        offset[:, band] = s_ * o + t_
    return Correction(gain, offset)


def _solve_band(pairs: "_Pairs", images, prior):
    """Normal equations of every pair (4 x 4 blocks), the prior and the exact gauge, solved sparse beyond
    :data:`MAX_DENSE_UNKNOWNS` unknowns: time and memory grow with the number of pairs, not the square of the
    number of images."""
    n = 2 * images
    # per pair: residual = [a, 1, -b, -1] . [g_i, o_i, g_j, o_j]; each pair's sums are numpy's pairwise sums of
    # its own values (a row of a block of the pairs of that size: the same bits as one sum per pair)
    saa, sa, sab, sbb, sb = np.zeros((5, pairs.sizes.size))
    for rows, at in pairs.blocks():
        a, b = pairs.a[at], pairs.b[at]
        saa[rows], sa[rows], sab[rows] = (a * a).sum(axis=1), a.sum(axis=1), (a * b).sum(axis=1)
        sbb[rows], sb[rows] = (b * b).sum(axis=1), b.sum(axis=1)
    m = pairs.sizes.astype(np.float64)
    M = np.stack([saa, sa, -sab, -sa, sa, m, -sb, -m, -sab, -sb, sbb, sb, -sa, -m, sb, m], axis=1) * (1.0 / m)[:, None]
    idx = np.stack([2 * pairs.i, 2 * pairs.i + 1, 2 * pairs.j, 2 * pairs.j + 1], axis=1)
    rows, cols, vals = [np.repeat(idx, 4, axis=1).ravel()], [np.tile(idx, (1, 4)).ravel()], [M.ravel()]
    # the prior on the diagonal; exact gauge, mean gain 1 and mean offset 0 (Lagrange multipliers, rows n, n + 1)
    k = np.arange(n)
    g = np.full(images, 1.0 / images)
    rows += [k, np.full(images, n), 2 * np.arange(images), np.full(images, n + 1), 2 * np.arange(images) + 1]
    cols += [k, 2 * np.arange(images), np.full(images, n), 2 * np.arange(images) + 1, np.full(images, n + 1)]
    vals += [np.full(n, prior), g, g, g, g]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    f = np.zeros(n + 2)
    f[0:n:2] = prior
    f[n] = 1.0
    if n + 2 <= MAX_DENSE_UNKNOWNS:
        K = np.zeros((n + 2, n + 2))
        np.add.at(K, (rows, cols), vals)
        try:
            sol = np.linalg.solve(K, f)
        except np.linalg.LinAlgError:
            sol = np.full(n + 2, np.nan)
    else:
        from scipy import sparse
        from scipy.sparse.linalg import spsolve

        K = sparse.csc_matrix((vals, (rows, cols)), shape=(n + 2, n + 2))
        sol = spsolve(K, f)
        if not np.all(np.isfinite(sol)):
            K = K.toarray()
    if not np.all(np.isfinite(sol)):  # singular (cannot happen with the prior): the least-squares answer
        sol = np.linalg.lstsq(K, f, rcond=None)[0]
    return sol[:n]


class _Pairs:
    """One band's overlap samples of every pair, stored end to end (float64): ``a[starts[k]:starts[k] + sizes[k]]``
    and ``b[...]`` are pair ``k``'s, between images ``i[k]`` and ``j[k]``."""

    def __init__(self, a, b, sizes, i, j):
        self.a, self.b = a, b
        self.sizes = np.asarray(sizes, np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)
        self.i, self.j = np.asarray(i, np.int64), np.asarray(j, np.int64)

    @classmethod
    def of(cls, samples: dict, band: int) -> "_Pairs":
        keys = list(samples)
        a = [samples[k][0][band] for k in keys]
        b = [samples[k][1][band] for k in keys]
        cat = (lambda xs: np.concatenate(xs).astype(np.float64)) if keys else (lambda xs: np.zeros(0))
        return cls(cat(a), cat(b), [x.size for x in a], [k[0] for k in keys], [k[1] for k in keys])

    def blocks(self):
        """``(pairs, index)`` for each distinct pair size ``n``: the pairs of that size and the ``(len(pairs), n)``
        indices of their samples, so one call per size does what one call per pair would (row by row)."""
        return _blocks(self.sizes, self.starts)

    def every(self, step: int):
        """Every ``step``-th sample of each pair, from its first: ``a[::step]`` and ``b[::step]`` of all pairs."""
        pos = np.arange(self.a.size) - np.repeat(self.starts, self.sizes)
        keep = pos % step == 0
        return self.a[keep], self.b[keep]

    def scaled(self, scale: float) -> "_Pairs":
        return _Pairs(self.a / scale, self.b / scale, self.sizes, self.i, self.j)

    def group(self) -> np.ndarray:
        """The pair of each sample."""
        return np.repeat(np.arange(self.sizes.size), self.sizes)

    def kept(self, ok: np.ndarray, min_count: int = 16) -> "_Pairs":
        """The samples where ``ok``, in pairs keeping at least ``min_count`` of them (the others dropped)."""
        n = np.bincount(self.group()[ok], minlength=self.sizes.size) if ok.size else np.zeros(self.sizes.size, int)
        keep = n >= min_count
        ok = ok & np.repeat(keep, self.sizes)
        return _Pairs(self.a[ok], self.b[ok], n[keep], self.i[keep], self.j[keep])


def _blocks(sizes, starts):
    for n in np.unique(sizes).tolist():
        rows = np.flatnonzero(sizes == n)
        yield rows, starts[rows][:, None] + np.arange(n)


def group_medians(values: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """``np.median`` of each group of ``values`` stored end to end (``sizes[k]`` values each, all > 0), to the bit:
    the middle value, or the mean of the two middle ones, found by one ``np.partition`` per distinct group size
    (instead of one ``np.median`` call per group); NaN for a group holding a NaN, as ``np.median`` gives."""
    sizes = np.asarray(sizes, np.int64)
    out = np.zeros(sizes.size)
    for rows, at in _blocks(sizes, np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)):
        block = values[at]
        n = block.shape[1]
        lo, hi = (n - 1) // 2, n // 2
        part = np.partition(block, [lo, hi], axis=1)
        med = part[:, lo] if lo == hi else (part[:, lo] + part[:, hi]) / 2.0
        out[rows] = np.where(np.isnan(block).any(axis=1), np.nan, med)
    return out


def _inliers(pairs: _Pairs, sol: np.ndarray, reject_sigma: float) -> np.ndarray:
    """Samples within ``reject_sigma`` robust sigmas (1.4826 MAD; infinite when the MAD is 0) of their pair's
    median residual: for each pair, ``|r - median(r)| <= reject_sigma * 1.4826 * median(|r - median(r)|)``."""
    gi, gj = np.repeat(pairs.i, pairs.sizes), np.repeat(pairs.j, pairs.sizes)
    r = sol[2 * gi] * pairs.a + sol[2 * gi + 1] - sol[2 * gj] * pairs.b - sol[2 * gj + 1]
    dev = np.abs(r - np.repeat(group_medians(r, pairs.sizes), pairs.sizes))
    mad = 1.4826 * group_medians(dev, pairs.sizes)
    mad[mad == 0] = np.inf
    return dev <= reject_sigma * np.repeat(mad, pairs.sizes)
