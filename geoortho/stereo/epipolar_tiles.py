"""Epipolar resampling of a satellite pair in tiles: each tile's local affine epipolar geometry from the sensor models.

Pushbroom and RPC cameras have no global epipolar geometry; over a small tile and a bounded height range the
correspondence between the two images is very nearly that of two affine cameras (s2p's rectification, de Franchis
et al. 2014). For a tile of image 1 and its height range ``[h_min, h_max]``:

1. a lattice of tile points is localized at several heights through model 1 (``image_to_ground``) and projected into
   image 2 (``ground_to_image``): any plugin's model, only through the sensor-model contract;
2. the affine fundamental matrix ``a x2 + b y2 + c x1 + d y1 + e = 0`` is fitted to those correspondences (total
   least squares); its two line directions give each image a rotation that makes the epipolar lines rows, image 2
   scaled so that the rows agree, and a shear and shift of image 2's columns that keep the disparities small;
3. the tile's **stated vertical disparity** is the worst ``|row1 - row2|`` of the rectified model correspondences on a
   dense lattice of heights over the range (by default 11 x 11 points x 21 heights): what the affine model misses;
4. the pair's relative pointing error (what the models miss) is measured from SIFT tie points of the tile (found on the
   original image crops, independent of the models) as the median of their rectified row differences, and removed
   as a vertical shift of image 2 (s2p's pointing correction); the tie points' residual rows after the shift confirm
   (or not) the stated figure. :mod:`~geoortho.stereo.pointing` fits the pair's error over all tiles (a shift per
   tile and a profile along image 2's columns, :attr:`EpipolarTile.profile`) and checks it on held-out tie points.

Positions are GDAL pixel coordinates ``(col, row)`` in the original images and in the rectified tiles. The rectifying
maps are 3 x 3 affine matrices, original -> rectified.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..errors import GeoorthoError

__all__ = ["EpipolarError", "EpipolarTile", "affine_fundamental", "apply_affine", "image2_from_rectified",
           "image2_rows", "pointing_correction", "resample_tile", "tile_geometry", "tile_vertical_disparity"]


class EpipolarError(GeoorthoError):
    """A tile's local epipolar geometry cannot be built (no overlap, degenerate correspondences)."""


@dataclass(frozen=True)
class EpipolarTile:
    """One tile's rectification.

    Attributes
    ----------
    window : (col0, row0, cols, rows)
        The tile in image 1 (pixels).
    heights : (h_min, h_max)
        The height range the geometry was built for (metres above the models' ellipsoid).
    A1, A2 : ndarray (3, 3)
        Original -> rectified affine maps of images 1 and 2 (image 2's includes the pointing correction).
    shape1, shape2 : (rows, cols)
        Sizes of the rectified tiles (same rows).
    disparity_range : (d_min, d_max)
        Whole-pixel range of ``d = x1 - x2`` (rectified) over the height range.
    stated_vertical_px : float
        Worst ``|row1 - row2|`` of the models' correspondences over the tile and its height range, after rectification.
    pointing : dict
        The relative pointing correction (``shift_px``) and its tie points' residual rows before and after.
    profile : tuple
        ``(knots, values)``: the pair's column profile of the pointing error (:mod:`~geoortho.stereo.pointing`),
        added to image 2's rectified rows as a function of image 2's column; ``()``: none (a shift only).
    ties : tuple
        ``(xy1, xy2, sigma_v)`` of the tie points the correction was measured with (``()`` if not kept).
    """

    window: tuple
    heights: tuple
    A1: np.ndarray
    A2: np.ndarray
    shape1: tuple
    shape2: tuple
    disparity_range: tuple
    stated_vertical_px: float
    pointing: dict
    profile: tuple = ()
    ties: tuple = ()


def apply_affine(A, x, y):
    """``A`` (3 x 3 affine) applied to points ``x, y``."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    return A[0, 0] * x + A[0, 1] * y + A[0, 2], A[1, 0] * x + A[1, 1] * y + A[1, 2]


def image2_rows(tile: EpipolarTile, x2, y2):
    """Image 2's rectified ``(u, v)`` of original points ``x2, y2``, the pointing correction included (the shift in
    ``A2``, the column profile added to ``v``)."""
    u, v = apply_affine(tile.A2, x2, y2)
    if tile.profile:
        v = v + np.interp(np.asarray(x2, float), *tile.profile)
    return u, v


def image2_from_rectified(tile: EpipolarTile, u, v):
    """The original points of image 2 at rectified ``(u, v)``: the inverse of :func:`image2_rows` (the profile's
    dependence on the column solved by fixed-point steps; the profile's slope is below 0.01 px per column)."""
    inv = np.linalg.inv(tile.A2)
    x, y = apply_affine(inv, u, v)
    if tile.profile:
        for _ in range(5):
            x, y = apply_affine(inv, u, v - np.interp(x, *tile.profile))
    return x, y


def _correspondences(model1, model2, window, heights, n: int):
    c0, r0, nc, nr = window
    cc, rr = np.meshgrid(np.linspace(c0, c0 + nc, n), np.linspace(r0, r0 + nr, n))
    cc, rr = np.broadcast_to(cc.ravel(), (len(heights), n * n)), np.broadcast_to(rr.ravel(), (len(heights), n * n))
    hh = np.broadcast_to(np.asarray(heights, float)[:, None], cc.shape)
    lon, lat = model1.image_to_ground(cc, rr, hh)
    x2, y2 = model2.ground_to_image(lon, lat, hh)
    ok = np.isfinite(x2) & np.isfinite(y2)
    return cc[ok], rr[ok], x2[ok], y2[ok], hh[ok]


def affine_fundamental(x1, y1, x2, y2):
    """``(a, b, c, d, e)`` of the affine epipolar constraint ``a x2 + b y2 + c x1 + d y1 + e = 0`` (total least
    squares), normalized so that ``|(c, d)| = 1`` and ``d > 0`` (image 1's rows run down)."""
    X = np.column_stack([x2, y2, x1, y1]).astype(np.float64)
    if X.shape[0] < 4:
        raise EpipolarError(f"only {X.shape[0]} model correspondences in the tile")
    mu = X.mean(axis=0)
    _, s, vt = np.linalg.svd(X - mu, full_matrices=False)
    a, b, c, d = vt[-1]
    e = -vt[-1] @ mu
    k = np.hypot(c, d)
    if not k > 0 or not np.hypot(a, b) > 0:
        raise EpipolarError("degenerate epipolar geometry (the two images' lines do not correspond)")
    f = np.array([a, b, c, d, e]) / k
    return f if f[3] > 0 else -f


def _rotation(n):
    """Rows of a rotation whose y axis is the unit vector ``n`` (image frame, no reflection)."""
    return np.array([[n[1], -n[0]], [n[0], n[1]]])


def _rectifying_pair(f, x1, y1, x2, y2):
    """Original -> rectified affines (no pointing correction, no offsets) from ``f`` and mid-height points."""
    a, b, c, d, e = f
    A1 = np.eye(3)
    A1[:2, :2] = _rotation(np.array([c, d]))
    k = np.hypot(a, b)  # image 2's row = -(a x2 + b y2 + e) = y1' on the constraint
    A2 = np.eye(3)
    A2[:2, :2] = k * _rotation(-np.array([a, b]) / k)
    A2[1, 2] = -e
    u1, _ = apply_affine(A1, x1, y1)
    u2, v2 = apply_affine(A2, x2, y2)
    G = np.column_stack([v2, np.ones_like(v2)])  # image 2's columns: shear and shift towards image 1's
    (alpha, beta), *_ = np.linalg.lstsq(G, u1 - u2, rcond=None)
    S = np.array([[1.0, alpha, beta], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return A1, S @ A2


def tile_vertical_disparity(model1, model2, window, heights, A1, A2, *, n: int = 11, n_heights: int = 21):
    """Worst ``|row1 - row2|`` (rectified) of the models' correspondences on an ``n x n`` lattice of the tile at
    ``n_heights`` heights over ``heights = (h_min, h_max)``; also the ``d = x1 - x2`` range (pixels)."""
    hs = np.linspace(heights[0], heights[1], n_heights)
    x1, y1, x2, y2, _ = _correspondences(model1, model2, window, hs, n)
    u1, v1 = apply_affine(A1, x1, y1)
    u2, v2 = apply_affine(A2, x2, y2)
    return float(np.max(np.abs(v1 - v2))), (float(np.min(u1 - u2)), float(np.max(u1 - u2)))


def tile_geometry(model1, model2, window, heights, *, margin_px: int = 8, n: int = 7) -> EpipolarTile:
    """The tile's local affine epipolar rectification (without pointing correction; see the module docstring).

    Parameters
    ----------
    model1, model2 : geoortho.sensor.SensorModel
        Any plugin's models of the two images.
    window : (col0, row0, cols, rows)
        The tile in image 1.
    heights : (h_min, h_max)
        The tile's height range (metres above the ellipsoid).
    margin_px : int
        Extra columns of image 2's rectified tile (and of the disparity range) on each side.
    n : int
        Lattice size of the fit (n x n points at 5 heights).
    """
    lo, hi = float(heights[0]), float(heights[1])
    if not (np.isfinite(lo) and np.isfinite(hi) and hi >= lo):
        raise EpipolarError(f"bad height range {heights!r}")
    if hi - lo < 1.0:  # a flat range still needs two distinct heights for the fit
        lo, hi = lo - 0.5, hi + 0.5
    x1, y1, x2, y2, hh = _correspondences(model1, model2, window, np.linspace(lo, hi, 5), n)
    f = affine_fundamental(x1, y1, x2, y2)
    mid = np.isclose(hh, np.median(hh))
    A1, A2 = _rectifying_pair(f, x1[mid], y1[mid], x2[mid], y2[mid])
    c0, r0, nc, nr = window
    cu, cv = apply_affine(A1, np.array([c0, c0 + nc, c0, c0 + nc]), np.array([r0, r0, r0 + nr, r0 + nr]))
    u2, _ = apply_affine(A2, x2, y2)
    T1 = np.array([[1.0, 0, -np.floor(cu.min())], [0, 1.0, -np.floor(cv.min())], [0, 0, 1.0]])
    u2min = np.floor(u2.min()) - margin_px
    T2 = np.array([[1.0, 0, -u2min], [0, 1.0, -np.floor(cv.min())], [0, 0, 1.0]])
    A1, A2 = T1 @ A1, T2 @ A2
    rows = int(np.ceil(cv.max()) - np.floor(cv.min()))
    shape1 = (rows, int(np.ceil(cu.max()) - np.floor(cu.min())))
    shape2 = (rows, int(np.ceil(u2.max()) - u2min) + margin_px)
    stated, (dlo, dhi) = tile_vertical_disparity(model1, model2, window, (lo, hi), A1, A2)
    d_range = (int(np.floor(dlo)) - margin_px, int(np.ceil(dhi)) + margin_px)
    return EpipolarTile(tuple(int(v) for v in window), (lo, hi), A1, A2, shape1, shape2, d_range, stated,
                        {"shift_px": 0.0, "ties": 0})


def pointing_correction(tile: EpipolarTile, xy1, xy2, *, sigma_v=None, min_ties: int = 5) -> EpipolarTile:
    """``tile`` with image 2 shifted vertically by the tie points' rectified row difference (the pair's relative
    pointing error in this tile), and their residual rows before / after in ``pointing``.

    ``xy1``, ``xy2`` (n, 2): tie points in the original images (independent of the models). Without ``sigma_v`` the
    shift is the median row difference. With ``sigma_v`` (n,: each point's standard error of its row difference,
    e.g. from least-squares matching) it is their weighted mean after an outlier test
    (:func:`~geoortho.stereo.lsm.robust_mean`), with its standard error (``shift_se_px``), and the residual
    statistics are the inliers': ``after_rms_px`` with its standard error and the points' own noise
    (``noise_rms_px``: their standard errors scaled by the observed spread, ``sigma_scale``), what of the residual
    is more than noise (``excess_rms_px``). With fewer than ``min_ties`` the tile is returned uncorrected and
    ``pointing["corrected"]`` is False."""
    xy1, xy2 = np.asarray(xy1, float).reshape(-1, 2), np.asarray(xy2, float).reshape(-1, 2)
    _, v1 = apply_affine(tile.A1, *xy1.T)
    _, v2 = image2_rows(tile, *xy2.T)
    dv = v1 - v2
    keep = np.isfinite(dv)
    if keep.sum() < min_ties:
        return replace(tile, pointing={"shift_px": 0.0, "ties": int(keep.sum()), "corrected": False})
    info = {"before_median_abs_px": float(np.median(np.abs(dv[keep]))),
            "before_p95_abs_px": float(np.percentile(np.abs(dv[keep]), 95))}
    if sigma_v is None:
        shift = float(np.median(dv[keep]))
        res = np.abs(dv[keep] - shift)
        info.update({"ties": int(keep.sum())})
    else:
        from .lsm import robust_mean

        sv = np.asarray(sigma_v, float)
        shift, se, inl, scale = robust_mean(dv, sv)
        if inl.sum() < min_ties:
            return replace(tile, pointing={"shift_px": 0.0, "ties": int(inl.sum()), "corrected": False})
        r = dv[inl] - shift
        res = np.abs(r)
        rms = float(np.sqrt(np.mean(r * r)))
        noise = float(np.sqrt(np.mean((scale * sv[inl]) ** 2)))
        info.update({"ties": int(inl.sum()), "outliers": int(keep.sum() - inl.sum()), "shift_se_px": se,
                     "sigma_v_median_px": float(np.median(sv[inl])), "sigma_scale": scale,
                     "after_rms_px": rms, "after_rms_se_px": rms / float(np.sqrt(2.0 * max(1, inl.sum() - 1))),
                     "noise_rms_px": noise, "formal_noise_rms_px": float(np.sqrt(np.mean(sv[inl] ** 2))),
                     "excess_rms_px": float(np.sqrt(max(0.0, rms * rms - float(np.mean(sv[inl] ** 2)))))})
    A2 = tile.A2.copy()
    A2[1, 2] += shift
    info.update({"shift_px": shift, "corrected": True, "after_median_abs_px": float(np.median(res)),
                 "after_p95_abs_px": float(np.percentile(res, 95)), "after_max_abs_px": float(res.max())})
    return replace(tile, A2=A2, pointing=info)


def resample_tile(image, A, shape, *, valid=None, profile=()):
    """The rectified tile of ``image`` (rows, cols) through ``A`` (original -> rectified), float32, and its valid
    mask (False within 4 pixels of the image's edges or of where ``valid`` is False: the spline's reach).
    ``profile``: image 2's column profile of the pointing correction (:attr:`EpipolarTile.profile`), added to the
    rectified rows.

    Cubic spline interpolation (``scipy.ndimage.map_coordinates``, order 3) at the exact positions: OpenCV's
    ``warpAffine`` rounds them to 1/32 px, which is a bias of up to 0.016 px in the disparities."""
    from scipy import ndimage

    src = np.asarray(image, np.float32)
    H, W = src.shape
    rows, cols = shape
    v, u = np.mgrid[0:rows, 0:cols] + 0.5
    x, y = apply_affine(np.linalg.inv(A), u, v)
    for _ in range(5 if profile else 0):
        x, y = apply_affine(np.linalg.inv(A), u, v - np.interp(x, *profile))
    xi, yi = x - 0.5, y - 0.5  # array indices
    ok = (xi >= 0) & (xi <= W - 1) & (yi >= 0) & (yi <= H - 1)
    out = np.zeros(shape, np.float32)
    if not ok.any():
        return out, ok
    c0, c1 = max(0, int(xi[ok].min()) - 12), min(W, int(np.ceil(xi[ok].max())) + 13)
    r0, r1 = max(0, int(yi[ok].min()) - 12), min(H, int(np.ceil(yi[ok].max())) + 13)
    crop = src[r0:r1, c0:c1].astype(np.float64)
    out[ok] = ndimage.map_coordinates(crop, [yi[ok] - r0, xi[ok] - c0], order=3, mode="nearest")
    m = np.ones(src.shape, np.uint8) if valid is None else np.asarray(valid, np.uint8)
    m = cv2.erode(m, np.ones((9, 9), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)  # and the edges
    m = m[r0:r1, c0:c1].astype(bool)
    ri = np.rint(yi[ok] - r0).astype(int).clip(0, r1 - r0 - 1)
    ok[ok] = m[ri, np.rint(xi[ok] - c0).astype(int).clip(0, c1 - c0 - 1)]
    return np.where(ok, out, 0).astype(np.float32), ok
