"""A satellite pair's relative pointing error from tie points: a shift per tile and a column profile of the pair,
and the held-out residuals that measure what is left.

The tie points' rectified row differences ``dv = v1 - v2`` (image 1's rectified row minus image 2's, per tile) are
modelled as

    dv = shift[tile] + g(x2) + noise

``shift`` is s2p's per-tile pointing correction; ``g`` (optional) is a function of image 2's **column** over the
whole pair: a pushbroom image's columns are its detector's positions, and an error of the sensors' geometry along the
detector line (across track) is the same for every row. On the Pleiades pair a step of about 0.3 px near image 1's
column 845, the same in every quarter of the rows, is such an error (docs/stereo.md). ``g`` is piecewise linear on
knots every ``knot_px`` columns of image 2, fitted by weighted least squares with a second-difference penalty, its
weighted mean zero (the shifts carry the mean); image 2's column (not image 1's) so that the correction is a warp of
image 2 alone (image 1 is the reference, as in s2p).

:func:`holdout_residuals` measures the model fairly: each point's residual from shifts and profile fitted **without**
it and without every point whose template overlaps its own (spatial folds, a buffer of one template), so that the
figures are those of independent tie points, not of the points the correction was fitted to.

Pure: arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PointingFit", "PointingTies", "fit_pointing", "holdout_residuals", "pair_pointing", "profile_at",
           "tile_ties"]


@dataclass(frozen=True)
class PointingTies:
    """The pair's tie points, all tiles together: ``tile`` (n,) index, ``xy1`` (n, 2) image 1, ``x2`` (n,) image 2's
    column, ``dv`` (n,) rectified row difference before any pointing correction, ``sigma`` (n,) its standard error."""

    tile: np.ndarray
    xy1: np.ndarray
    x2: np.ndarray
    dv: np.ndarray
    sigma: np.ndarray


def profile_at(profile, x2):
    """The column profile ``(knots, values)`` at image 2's columns ``x2`` (0 for an empty profile)."""
    x2 = np.asarray(x2, float)
    if not profile:
        return np.zeros_like(x2)
    knots, values = profile
    return np.interp(x2, knots, values)


def _basis(x2, knots):
    n, step = knots.size, knots[1] - knots[0]
    t = np.clip((np.asarray(x2, float) - knots[0]) / step, 0, n - 1 - 1e-9)
    i = t.astype(int)
    B = np.zeros((t.size, n))
    B[np.arange(t.size), i] = 1 - (t - i)
    B[np.arange(t.size), i + 1] = t - i
    return B


def _solve(ties: PointingTies, keep, w, n_tiles, knots, smooth):
    """Shifts and profile values minimizing ``sum w (dv - shift - B g)^2 + smooth * |D2 g|^2`` over ``keep``, the
    profile's weighted mean zero."""
    E = np.zeros((ties.dv.size, n_tiles))
    E[np.arange(ties.dv.size), ties.tile] = 1.0
    if knots is None:
        X = E
    else:
        B = _basis(ties.x2, knots)
        X = np.hstack([E, B])
    Xk, wk = X[keep], w[keep]
    N = (Xk * wk[:, None]).T @ Xk
    rhs = (Xk * wk[:, None]).T @ ties.dv[keep]
    wm = float(np.median(wk))
    N[np.arange(n_tiles), np.arange(n_tiles)] += 1e-9 * wm  # a tile without points: shift 0 (marked NaN below)
    if knots is not None:
        m = knots.size
        D = np.diff(np.eye(m), 2, axis=0)
        N[n_tiles:, n_tiles:] += smooth * wm * max(1.0, keep.sum() / m) * D.T @ D + 1e-9 * wm * np.eye(m)
        c = (wk[:, None] * B[keep]).sum(axis=0) / wk.sum()  # the gauge: the points' weighted mean of g is 0
        N[n_tiles:, n_tiles:] += 1e3 * wm * keep.sum() * np.outer(c, c)
    cov = np.linalg.inv(N)  # the weights are 1 / (scale sigma)^2: px^2
    sol = cov @ rhs
    shifts, g = sol[:n_tiles], (sol[n_tiles:] if knots is not None else None)
    counts = np.bincount(ties.tile[keep], minlength=n_tiles)
    shifts[counts == 0] = np.nan
    return shifts, g, cov


@dataclass(frozen=True)
class PointingFit:
    """:func:`fit_pointing`'s result: ``shifts`` (n_tiles,) NaN for a tile without points, ``profile``
    ``(knots, values)`` or ``()``, ``inliers`` (n,), ``scale`` (n_tiles,) the factor each tile's spread asked of the
    formal precisions, ``cov`` the covariance of ``(shifts, values)`` (px^2)."""

    shifts: np.ndarray
    profile: tuple
    inliers: np.ndarray
    scale: np.ndarray
    cov: np.ndarray

    def se(self, tile: int, x2):
        """Standard error (px) of the correction ``shift[tile] + g(x2)`` at image 2's columns ``x2``."""
        x2 = np.atleast_1d(np.asarray(x2, float))
        e = np.zeros((x2.size, self.cov.shape[0]))
        e[:, tile] = 1.0
        if self.profile:
            e[:, self.shifts.size:] = _basis(x2, self.profile[0])
        return np.sqrt(np.einsum("ni,ij,nj->n", e, self.cov, e))


def fit_pointing(ties: PointingTies, n_tiles: int, *, knot_px: float | None = 16.0, smooth: float = 1.0,
                 span=None, k: float = 3.0, max_rounds: int = 10):
    """Shifts per tile and, unless ``knot_px`` is None, the pair's column profile ``g`` (piecewise linear on knots
    every ``knot_px`` columns of image 2 over ``span``, default the points'; a second-difference penalty
    ``smooth``, in units of the weights per point per knot), fitted together by weighted least squares (weights
    ``1 / (scale sigma)^2``) with an outlier test: each tile's formal precisions scaled by the factor its residuals'
    spread asks for (as :func:`~geoortho.stereo.lsm.robust_mean`), a point more than ``k`` scaled sigmas off is
    left out, until no change. Returns a :class:`PointingFit`."""
    dv, s = ties.dv, ties.sigma
    keep = np.isfinite(dv) & np.isfinite(s) & (s > 0)
    knots = None
    if knot_px and keep.sum() >= 8:
        x = ties.x2[keep]
        lo, hi = (float(x.min()), float(x.max())) if span is None else (float(span[0]), float(span[1]))
        knots = lo + np.arange(max(2, int(np.ceil((hi - lo) / knot_px)) + 1)) * float(knot_px)
    scale = np.ones(n_tiles)
    shifts, g, cov = np.full(n_tiles, np.nan), None, np.full((n_tiles, n_tiles), np.nan)
    for _ in range(max_rounds):
        if keep.sum() < 3:
            break
        shifts, g, cov = _solve(ties, keep, 1.0 / (scale[ties.tile] * s) ** 2, n_tiles, knots, smooth)
        r = dv - np.nan_to_num(shifts)[ties.tile] - (0.0 if g is None else _basis(ties.x2, knots) @ g)
        for t in range(n_tiles):
            q = keep & (ties.tile == t)
            if q.sum() >= 3:
                scale[t] = max(1.0, float(np.median(np.abs(r[q]) / s[q])) / 0.6745)
        new = np.isfinite(dv) & np.isfinite(s) & (s > 0) & (np.abs(r) <= k * scale[ties.tile] * s)
        if np.array_equal(new, keep):
            break
        keep = new
    else:
        shifts, g, cov = _solve(ties, keep, 1.0 / (scale[ties.tile] * s) ** 2, n_tiles, knots, smooth)
    return PointingFit(shifts, () if g is None else (knots, g), keep, scale, cov)


def _folds(xy1, n_folds, block_px, seed):
    b = np.floor(np.asarray(xy1) / block_px).astype(np.int64)
    ids, inv = np.unique(b[:, 0] * 1_000_003 + b[:, 1], return_inverse=True)
    return np.random.default_rng(seed).integers(0, n_folds, ids.size)[inv]


def holdout_residuals(ties: PointingTies, n_tiles: int, *, buffer_px: float = 31.0, n_folds: int = 5,
                      block_px: float = 64.0, seed: int = 0, **fit_options):
    """Each point's residual ``dv - shift - g(x2)`` from a fit (:func:`fit_pointing` with ``fit_options``) that
    left out its fold (blocks of ``block_px`` of image 1, assigned to ``n_folds`` folds at random) and every point
    within ``buffer_px`` (Chebyshev, image 1) of the fold's points: one template's width, so that no fitted point
    shares pixels with a checked one. Returns ``(residuals (n,), inliers (n,))``, the inliers those of the fit
    without the point (NaN residual where its tile had no points left)."""
    from scipy.spatial import cKDTree

    fold = _folds(ties.xy1, n_folds, block_px, seed)
    out = np.full(ties.dv.size, np.nan)
    inliers = np.zeros(ties.dv.size, bool)
    tree = cKDTree(ties.xy1)
    for f in range(n_folds):
        test = fold == f
        if not test.any():
            continue
        near = np.zeros(ties.dv.size, bool)
        for hits in tree.query_ball_point(ties.xy1[test], r=buffer_px, p=np.inf):
            near[hits] = True
        train = ~test & ~near
        sub = PointingTies(*(a[train] for a in (ties.tile, ties.xy1, ties.x2, ties.dv, ties.sigma)))
        fit = fit_pointing(sub, n_tiles, **fit_options)
        r = ties.dv[test] - fit.shifts[ties.tile[test]] - profile_at(fit.profile, ties.x2[test])
        out[test] = r  # an outlier of the fit without it: more than 3 of its tile's scaled sigmas off
        inliers[test] = np.abs(r) <= 3.0 * fit.scale[ties.tile[test]] * ties.sigma[test]
    return out, inliers


def tile_ties(tiles):
    """The tiles' kept tie points as :class:`PointingTies`, ``dv`` before any pointing correction."""
    from .epipolar_tiles import apply_affine

    parts = []
    for k, t in enumerate(tiles):
        if not t.ties or len(t.ties[0]) == 0:
            continue
        xy1, xy2, sv = t.ties
        A2 = t.A2.copy()
        A2[1, 2] -= t.pointing.get("shift_px", 0.0)
        _, v1 = apply_affine(t.A1, *xy1.T)
        _, v2 = apply_affine(A2, *xy2.T)
        parts.append((np.full(len(sv), k), xy1, xy2[:, 0], v1 - v2, sv))
    if not parts:
        return None
    return PointingTies(*(np.concatenate([p[i] for p in parts]) for i in range(5)))


def _stats(r, sigma, xy1, cell_px: float = 64.0, min_cell: int = 5):
    """Held-out residuals' median and p95 of |r|, the RMS of the most precise fifth (smallest ``sigma``: what a
    geometric error left by the correction could be at most, the points' own errors adding to it), and the field:
    the mean residual per ``cell_px`` cell of image 1 (cells with ``min_cell`` points or more), the p95 of its
    absolute value over the cells and the median standard error of a cell's mean (its points' spread over root n)."""
    ok = np.isfinite(r)
    r, sg, xy1 = r[ok], sigma[ok], xy1[ok]
    a = np.abs(r)
    if a.size == 0:
        return {}
    best = sg <= np.percentile(sg, 20)
    out = {"median_abs_px": float(np.median(a)), "p95_abs_px": float(np.percentile(a, 95)), "n": int(a.size),
           "precise_rms_px": float(np.sqrt(np.mean(a[best] ** 2))), "precise_sigma_px": float(np.median(sg[best]))}
    _, cell = np.unique(np.floor(xy1 / cell_px).astype(np.int64), axis=0, return_inverse=True)
    cell = cell.ravel()
    n = np.bincount(cell)
    use = n >= min_cell
    if use.any():
        mean = np.bincount(cell, r) / n
        var = np.bincount(cell, r * r) / n - mean ** 2
        se = np.sqrt(np.maximum(var, 0) / np.maximum(n - 1, 1))
        out.update({"cells": int(use.sum()), "cells_p95_abs_px": float(np.percentile(np.abs(mean[use]), 95)),
                    "cells_se_px": float(np.median(se[use]))})
    return out


def _tile_info(t, k, ties, fit, r_fit):
    """Tile ``k``'s ``pointing`` entries from the pair's fit: shift, residuals of the fitted points, the
    correction's standard error over the tile and the bound it gives with the stated vertical disparity."""
    s, inl = ties.tile == k, fit.inliers
    r, sv = r_fit[s & inl], ties.sigma[s & inl]
    rms = float(np.sqrt(np.mean(r * r)))
    x2 = ties.x2[s]
    se = float(fit.se(k, np.linspace(x2.min(), x2.max(), 33)).max())
    info = {"shift_px": float(fit.shifts[k]), "shift_se_px": float(np.sqrt(fit.cov[k, k])),
            "ties": int((s & inl).sum()), "outliers": int((s & ~inl).sum()),
            "sigma_scale": float(fit.scale[k]), "corrected": True, "profile": bool(fit.profile),
            "after_median_abs_px": float(np.median(np.abs(r))), "after_p95_abs_px": float(np.percentile(np.abs(r), 95)),
            "after_max_abs_px": float(np.abs(r).max()), "after_rms_px": rms,
            "after_rms_se_px": rms / float(np.sqrt(2.0 * max(1, r.size - 1))),
            "noise_rms_px": float(np.sqrt(np.mean((fit.scale[k] * sv) ** 2))),
            "formal_noise_rms_px": float(np.sqrt(np.mean(sv ** 2))),
            "excess_rms_px": float(np.sqrt(max(0.0, rms * rms - float(np.mean(sv ** 2))))),
            "correction_se_px": se, "vertical_bound_px": float(t.stated_vertical_px + 1.96 * se)}
    if fit.profile:
        g = profile_at(fit.profile, x2)
        info["profile_range_px"] = [float(g.min()), float(g.max())]
    return info


def pair_pointing(tiles, *, knot_px: float | None = 16.0, smooth: float = 1.0, span=None, holdout: bool = True,
                  min_ties: int = 8, **holdout_options):
    """The tiles (with their tie points kept, :attr:`~geoortho.stereo.epipolar_tiles.EpipolarTile.ties`) with the
    pair's pointing error fitted over all of them (:func:`fit_pointing`: a shift per tile and, unless ``knot_px``
    is None, the column profile over ``span`` of image 2's columns). Each tile's ``pointing`` gets the fit's
    figures, ``correction_se_px`` (the correction's worst standard error over the tile) and ``vertical_bound_px``
    (the stated vertical disparity plus 1.96 of it: the corrected pair's bound) and, with ``holdout``, its held-out
    residuals (:func:`holdout_residuals`) of that model (``holdout_*``) and of a shift per tile only
    (``holdout_shift_only_*``). Tiles without ``min_ties`` tie points are returned unchanged."""
    from dataclasses import replace

    ties = tile_ties(tiles)
    if ties is None:
        return list(tiles)
    n = len(tiles)
    fit = fit_pointing(ties, n, knot_px=knot_px, smooth=smooth, span=span)
    if holdout:
        checks = {"holdout": holdout_residuals(ties, n, knot_px=knot_px, smooth=smooth, span=span,
                                               **holdout_options),
                  "holdout_shift_only": holdout_residuals(ties, n, knot_px=None, **holdout_options)}
    r_fit = ties.dv - np.nan_to_num(fit.shifts)[ties.tile] - profile_at(fit.profile, ties.x2)
    out = []
    for k, t in enumerate(tiles):
        s = ties.tile == k
        if (fit.inliers & s).sum() < min_ties or not np.isfinite(fit.shifts[k]):
            out.append(t)
            continue
        A2 = t.A2.copy()
        A2[1, 2] += fit.shifts[k] - t.pointing.get("shift_px", 0.0)
        info = {**t.pointing, **_tile_info(t, k, ties, fit, r_fit)}
        for name, (rr, ok) in (checks.items() if holdout else ()):
            info.update({f"{name}_{key}": v for key, v in _stats(rr[s & ok], ties.sigma[s & ok], ties.xy1[s & ok]).items()})
        out.append(replace(t, A2=A2, pointing=info, profile=fit.profile))
    return out
