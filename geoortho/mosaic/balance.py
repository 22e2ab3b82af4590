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
    pairs = []
    for i, a in enumerate(layers):
        for j in range(i + 1, len(layers)):
            b = layers[j]
            r0, c0 = max(a.row_off, b.row_off), max(a.col_off, b.col_off)
            r1 = min(a.row_off + a.shape[0], b.row_off + b.shape[0])
            c1 = min(a.col_off + a.shape[1], b.col_off + b.shape[1])
            if r1 > r0 and c1 > c0:
                pairs.append((i, j, r0, c0, r1, c1))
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
        pairs = {k: (v[0][band].astype(np.float64), v[1][band].astype(np.float64)) for k, v in samples.items()}
        scale = np.median(np.abs(np.concatenate([np.r_[a[::7], b[::7]] for a, b in pairs.values()]))) or 1.0
        pairs = {k: (a / scale, b / scale) for k, (a, b) in pairs.items()}
        sol = _solve_band(pairs, images, prior)
        for _ in range(1 if reject_sigma else 0):
            kept = {}
            for (i, j), (a, b) in pairs.items():
                r = sol[2 * i] * a + sol[2 * i + 1] - sol[2 * j] * b - sol[2 * j + 1]
                mad = 1.4826 * np.median(np.abs(r - np.median(r))) or np.inf
                ok = np.abs(r - np.median(r)) <= reject_sigma * mad
                if ok.sum() >= 16:
                    kept[(i, j)] = (a[ok], b[ok])
            pairs = kept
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


def _solve_band(pairs, images, prior):
    """Normal equations of every pair (4 x 4 blocks), the prior and the exact gauge, solved sparse beyond
    :data:`MAX_DENSE_UNKNOWNS` unknowns: time and memory grow with the number of pairs, not the square of the
    number of images."""
    n = 2 * images
    rows, cols, vals = [], [], []
    for (i, j), (a, b) in pairs.items():
        w = 1.0 / a.size
        # residual = [a, 1, -b, -1] . [g_i, o_i, g_j, o_j]
        idx = np.array([2 * i, 2 * i + 1, 2 * j, 2 * j + 1])
        sa, sb, sab = a.sum(), b.sum(), (a * b).sum()
        M = np.array([
            [(a * a).sum(), sa, -sab, -sa],
            [sa, a.size, -sb, -a.size],
            [-sab, -sb, (b * b).sum(), sb],
            [-sa, -a.size, sb, b.size],
        ]) * w
        rows.append(np.repeat(idx, 4))
        cols.append(np.tile(idx, 4))
        vals.append(M.ravel())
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
