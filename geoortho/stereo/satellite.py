"""A satellite pair (RPC, pushbroom, any plugin's models) in epipolar tiles, and its DSM.

* :func:`epipolar_tiles`: image 1 cut into tiles; each tile's height range from tie points of the tile (SIFT on the
  original crops, triangulated through the models; the pair's range, widened, where a tile has too few), its local
  affine epipolar geometry (:mod:`~.epipolar_tiles`; a tile whose stated vertical disparity exceeds
  ``max_vertical_px`` is split in four, down to ``min_tile_px``), and the pair's relative pointing error from the same
  tie points (least-squares matched), fitted over all tiles (:func:`~geoortho.stereo.pointing.pair_pointing`: a
  shift per tile and a profile along image 2's columns) and checked on held-out tie points.
* :func:`satellite_dsm`: each tile resampled, matched (census + SGM, ``refine_lk``), its matches taken back to the
  original pixels (exact inverse of the affines) and triangulated through the models themselves, all tiles' points
  gridded together (per-cell median).

Pure: arrays and models in, tiles / a :class:`~geoortho.stereo.dsm.GriddedDSM` and a summary out.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import ConfigError
from .dsm import GriddedDSM, grid_points, triangulate
from .epipolar_tiles import (EpipolarError, EpipolarTile, apply_affine, pointing_correction, resample_tile,
                             tile_geometry)
from .lsm import lsm_refine
from .ranges import match
from .sgm import refine_lk
from .ties import pair_tie_points

#: SGM penalties for satellite tiles: twice the frame defaults (smoother surfaces at 0.5 m GSD; on the Pleiades pair
#: 91 % of a tile's cells against 85 % with the defaults, at the same accuracy against s2p's DSM, which it was
#: chosen on).
SATELLITE_SGM = {"p1": 16.0, "p2": 128.0}

__all__ = ["SATELLITE_SGM", "common_footprint", "dsm_difference", "epipolar_tile", "epipolar_tiles",
           "half_pixel_points", "is_central", "lsm_ties", "satellite_dsm", "tiles_summary"]


def _grey(a, valid):
    a = np.asarray(a)
    g = (a if a.ndim == 2 else a.astype(np.float64).mean(axis=0)).astype(np.float64)
    return g if valid is None else np.where(np.asarray(valid, bool), g, np.nan)


def _crop_ties(g1, g2, model1, model2, window, heights, pad: int = 16):
    """Tie points of the tile ``window`` of image 1 and the part of image 2 that sees it over ``heights``."""
    c0, r0, nc, nr = window
    cc, rr = np.meshgrid(np.linspace(c0, c0 + nc, 5), np.linspace(r0, r0 + nr, 5))
    xs, ys = [], []
    for h in heights:
        lon, lat = model1.image_to_ground(cc, rr, h)
        x, y = model2.ground_to_image(lon, lat, h)
        xs.append(x), ys.append(y)
    xs, ys = np.concatenate(xs).ravel(), np.concatenate(ys).ravel()
    if not np.isfinite(xs).any():
        return np.zeros((0, 2)), np.zeros((0, 2))
    H2, W2 = g2.shape
    a0, a1 = max(0, int(np.nanmin(xs)) - pad), min(W2, int(np.nanmax(xs)) + pad + 1)
    b0, b1 = max(0, int(np.nanmin(ys)) - pad), min(H2, int(np.nanmax(ys)) + pad + 1)
    if a1 - a0 < 32 or b1 - b0 < 32:
        return np.zeros((0, 2)), np.zeros((0, 2))
    crop1 = g1[r0:r0 + nr, c0:c0 + nc]
    crop2 = g2[b0:b1, a0:a1]
    ties = pair_tie_points(crop1, crop2, max_features=2000)
    return ties.xy1 + [c0, r0], ties.xy2 + [a0, b0]


def _windows(shape, tile_px):
    rows, cols = shape
    for r0 in range(0, rows, tile_px):
        for c0 in range(0, cols, tile_px):
            yield (c0, r0, min(tile_px, cols - c0), min(tile_px, rows - r0))


def _tile_heights(model1, model2, xy1, xy2, pair_range, margin_m, min_ties):
    if xy1.shape[0] >= min_ties:
        _, _, h, miss = triangulate(model1, model2, xy1, xy2)
        h = h[np.isfinite(h) & (miss < 10.0)]
        if h.size >= min_ties:
            return (float(h.min()) - margin_m, float(h.max()) + margin_m)
    return pair_range


def lsm_ties(g1, g2, tile: EpipolarTile, xy1, xy2, *, half_size: int = 15, along_degree: int = 2):
    """Tie points of a tile refined by least-squares matching (:func:`~geoortho.stereo.lsm.lsm_refine`) on the
    original images, the affine restricted to the tile's epipolar direction (and, ``along_degree=2``, a quadratic
    displacement along it: relief that is not a plane in the template) and started from its local affine
    geometry: ``(xy1, xy2, sigma_v)`` of the points that pass the matching's tests, ``sigma_v`` the standard error of
    each point's rectified row difference (px)."""
    xy1, xy2 = np.asarray(xy1, float).reshape(-1, 2), np.asarray(xy2, float).reshape(-1, 2)
    if xy1.shape[0] == 0:
        return xy1, xy2, np.zeros(0)
    M = np.linalg.inv(tile.A2[:2, :2])
    pad = 2 * half_size + 8  # image 2 cropped around the points (the spline coefficients of a part only)
    H2, W2 = g2.shape
    a0, b0 = max(0, int(xy2[:, 0].min()) - pad), max(0, int(xy2[:, 1].min()) - pad)
    a1, b1 = min(W2, int(xy2[:, 0].max()) + pad), min(H2, int(xy2[:, 1].max()) + pad)
    res = lsm_refine(g1, g2[b0:b1, a0:a1], xy1, xy2 - [a0, b0], jacobian=M @ tile.A1[:2, :2], along=M[:, 0],
                     half_size=half_size, along_degree=along_degree)
    a = tile.A2[1, :2]
    sv = np.sqrt(np.einsum("i,nij,j->n", a, res.cov2, a))
    ok = res.ok & np.isfinite(sv)
    # SIFT finds some points twice (two scales, one place): one template, one measurement
    _, first = np.unique(res.xy1[ok], axis=0, return_index=True)
    idx = np.flatnonzero(ok)[np.sort(first)]
    return res.xy1[idx], res.xy2[idx] + [a0, b0], sv[idx]


def epipolar_tile(g1, g2, model1, model2, window, pair_range, *, margin_m: float = 20.0, min_ties: int = 8,
                  max_vertical_px: float = 0.1, min_tile_px: int = 128, lsm_half_size: int | None = 15
                  ) -> list[EpipolarTile]:
    """The tile ``window = (col0, row0, cols, rows)`` of image 1 (grey float images ``g1``, ``g2``, NaN where
    invalid): its tie points, height range (``pair_range`` if too few), geometry and pointing correction (from the
    tie points refined by least-squares matching, unless ``lsm_half_size`` is None); split in four while its stated
    vertical disparity exceeds ``max_vertical_px``. Options as :func:`epipolar_tiles`."""
    xy1, xy2 = _crop_ties(g1, g2, model1, model2, window, pair_range)
    heights = _tile_heights(model1, model2, xy1, xy2, pair_range, margin_m, min_ties)
    tile = tile_geometry(model1, model2, window, heights)
    c0, r0, nc, nr = window
    if tile.stated_vertical_px > max_vertical_px and min(nc, nr) >= 2 * min_tile_px:
        h2, w2 = nr // 2, nc // 2
        subs = [(c0, r0, w2, h2), (c0 + w2, r0, nc - w2, h2), (c0, r0 + h2, w2, nr - h2),
                (c0 + w2, r0 + h2, nc - w2, nr - h2)]
        return [t for s in subs for t in epipolar_tile(g1, g2, model1, model2, s, pair_range, margin_m=margin_m,
                                                     min_ties=min_ties, max_vertical_px=max_vertical_px,
                                                     min_tile_px=min_tile_px, lsm_half_size=lsm_half_size)]
    if lsm_half_size is None:
        return [pointing_correction(tile, xy1, xy2, min_ties=min_ties)]
    p1, p2, sv = lsm_ties(g1, g2, tile, xy1, xy2, half_size=lsm_half_size)
    return [replace(pointing_correction(tile, p1, p2, sigma_v=sv, min_ties=min_ties), ties=(p1, p2, sv))]


def _pair_range(g1, g2, model1, model2, margin_m):
    ties = pair_tie_points(g1, g2)
    if ties.xy1.shape[0] < 8:
        raise EpipolarError(f"only {ties.xy1.shape[0]} tie points between the images: no height range")
    _, _, h, miss = triangulate(model1, model2, ties.xy1, ties.xy2)
    h = h[np.isfinite(h) & (miss < 10.0)]  # parallel rays (the same view twice) give no height
    if h.size < 8:
        raise EpipolarError(f"the images' {ties.xy1.shape[0]} tie points triangulate to {h.size} heights: no stereo "
                            "base between the two views (the same image twice?)")
    lo, hi = np.percentile(h, [1, 99])
    return (float(lo) - margin_m, float(hi) + margin_m)


def epipolar_tiles(image1, image2, model1, model2, *, tile_px: int = 512, heights=None, valid1=None, valid2=None,
                   margin_m: float = 20.0, min_ties: int = 8, max_vertical_px: float = 0.1,
                   min_tile_px: int = 128, lsm_half_size: int | None = 15, profile_px: float | None = 16.0,
                   holdout: bool = True) -> list[EpipolarTile]:
    """The pair's epipolar tiles (see the module docstring).

    Parameters
    ----------
    image1, image2 : ndarray
        ``(rows, cols)`` or ``(bands, rows, cols)``.
    model1, model2 : geoortho.sensor.SensorModel
        Any plugin's models (RPC, pushbroom, frame).
    tile_px : int
        Tile size in image 1 (before any split).
    heights : (h_min, h_max), optional
        The scene's height range (default: the pair's tie points triangulated, 1-99 %, widened by ``margin_m``).
    margin_m : float
        Widening of the tie points' heights (each side).
    min_ties : int
        Fewest tie points of a tile for its own height range and pointing correction.
    max_vertical_px : float
        A tile whose stated vertical disparity is larger is split in four (while its sides are ``>= 2 min_tile_px``).
    lsm_half_size : int or None
        The tie points of the pointing correction are refined by least-squares matching with templates of
        ``2 lsm_half_size + 1`` px (:func:`lsm_ties`), each with its precision, and an outlier test; None: the
        NCC-refined SIFT points as they are, the shift their median.
    profile_px : float or None
        With least-squares tie points, the pair's pointing error is fitted over all tiles together
        (:func:`~geoortho.stereo.pointing.pair_pointing`): a shift per tile and a profile along image 2's columns
        (knots every ``profile_px`` columns: an error of the sensors' geometry along the detector line, the same
        in every row); None: a shift per tile only (s2p's correction).
    holdout : bool
        Also each tile's held-out tie points' residuals (``pointing["holdout_*"]``: every point checked against a
        correction fitted without it and without the points whose templates overlap it), for the model and for a
        shift per tile only (``holdout_shift_only_*``).
    """
    g1, g2 = _grey(image1, valid1), _grey(image2, valid2)
    pair_range = tuple(float(v) for v in heights) if heights is not None else _pair_range(g1, g2, model1, model2,
                                                                                            margin_m)
    tiles = []
    for w in _windows(g1.shape, tile_px):
        tiles += epipolar_tile(g1, g2, model1, model2, w, pair_range, margin_m=margin_m, min_ties=min_ties,
                               max_vertical_px=max_vertical_px, min_tile_px=min_tile_px, lsm_half_size=lsm_half_size)
    if lsm_half_size is not None and (profile_px or holdout):
        from .pointing import pair_pointing

        tiles = pair_pointing(tiles, knot_px=profile_px, span=(0.0, float(g2.shape[1])), holdout=holdout,
                              min_ties=min_ties, buffer_px=2 * lsm_half_size + 1)
    return tiles


def tiles_summary(tiles) -> dict:
    """The tiles' stated vertical disparities and their tie points' residuals after the pointing correction (and,
    with least-squares tie points, the worst tile's standard error of the shift and the points' precision)."""
    stated = np.array([t.stated_vertical_px for t in tiles])
    corr = [t.pointing for t in tiles if t.pointing.get("corrected")]
    out = {"tiles": len(tiles), "stated_vertical_max_px": float(stated.max()),
           "stated_vertical_median_px": float(np.median(stated)), "tiles_corrected": len(corr)}
    if corr:
        out.update({"ties": int(sum(p["ties"] for p in corr)),
                    "shift_px": [float(min(p["shift_px"] for p in corr)), float(max(p["shift_px"] for p in corr))],
                    "worst_tile_after_median_abs_px": float(max(p["after_median_abs_px"] for p in corr)),
                    "worst_tile_after_p95_abs_px": float(max(p["after_p95_abs_px"] for p in corr))})
        if all("shift_se_px" in p for p in corr):  # least-squares tie points: their precision
            out.update({"worst_tile_shift_se_px": float(max(p["shift_se_px"] for p in corr)),
                        "outliers": int(sum(p["outliers"] for p in corr)),
                        "sigma_v_median_px": float(np.median([p["sigma_v_median_px"] for p in corr]))})
        for key in ("holdout", "holdout_shift_only"):  # independent tie points: the fair check
            if all(f"{key}_p95_abs_px" in p for p in corr):
                out.update({f"worst_tile_{key}_median_abs_px": float(max(p[f"{key}_median_abs_px"] for p in corr)),
                            f"worst_tile_{key}_p95_abs_px": float(max(p[f"{key}_p95_abs_px"] for p in corr))})
        if any(p.get("profile") for p in corr):
            out["profile_range_px"] = [float(min(p["profile_range_px"][0] for p in corr)),
                                       float(max(p["profile_range_px"][1] for p in corr))]
    return out


def half_pixel_points(d, ok, *, max_step_px: float = 1.0):
    """The matched pixels' centres ``(u, v, d)`` (GDAL coordinates) and, between matched neighbours whose
    disparities differ by at most ``max_step_px``, the points half-way (the mean of their disparities): the
    disparity map sampled at half pixels, so that points one GSD apart fill cells of one GSD without a hole."""
    dd = np.where(ok, d, np.nan)
    rows, cols = d.shape
    i, j = np.nonzero(ok)
    us, vs, ds = [j + 0.5], [i + 0.5], [dd[i, j]]
    for blocks, du, dv in (((dd[:, :-1], dd[:, 1:]), 1.0, 0.5), ((dd[:-1, :], dd[1:, :]), 0.5, 1.0),
                           ((dd[:-1, :-1], dd[:-1, 1:], dd[1:, :-1], dd[1:, 1:]), 1.0, 1.0)):
        st = np.stack(blocks)
        with np.errstate(invalid="ignore"):
            good = np.all(np.isfinite(st), axis=0) & (st.max(axis=0) - st.min(axis=0) <= max_step_px)
        i, j = np.nonzero(good)
        us.append(j + du), vs.append(i + dv), ds.append(st[:, i, j].mean(axis=0))
    return np.concatenate(us), np.concatenate(vs), np.concatenate(ds)


def _tile_points(g1, g2, model1, model2, tile: EpipolarTile, refine: bool, valid1, valid2, densify: bool,
                 sgm_options, matching):
    rows, cols = tile.shape1[0], max(tile.shape1[1], tile.shape2[1])
    left, vl = resample_tile(np.nan_to_num(g1), tile.A1, (rows, cols), valid=valid1)
    right, vr = resample_tile(np.nan_to_num(g2), tile.A2, (rows, cols), valid=valid2, profile=tile.profile)
    c0, r0, nc, nr = tile.window  # only the tile's own pixels of image 1 (tiles do not overlap there)
    v, u = np.mgrid[0:rows, 0:cols] + 0.5
    x1, y1 = apply_affine(np.linalg.inv(tile.A1), u, v)
    vl &= (x1 >= c0) & (x1 < c0 + nc) & (y1 >= r0) & (y1 < r0 + nr)
    d, how = match(left, right, tile.disparity_range, valid_left=vl, valid_right=vr, **matching, **sgm_options)
    if refine:  # where the refinement gives up (moved over 1 px), the SGM value that passed the checks stays
        r = refine_lk(left, right, d)
        d = np.where(np.isfinite(r), r, d)
    ok = np.isfinite(d) & vl
    uu, vv, dd = half_pixel_points(d, ok) if densify else (u[ok], v[ok], d[ok])
    xa, ya = apply_affine(np.linalg.inv(tile.A1), uu, vv)
    inside = (xa >= c0) & (xa < c0 + nc) & (ya >= r0) & (ya < r0 + nr)
    A2 = tile.A2.copy()  # image 1 is the reference: image 2's matches moved by the pointing correction (as s2p)
    A2[1, 2] -= tile.pointing.get("shift_px", 0.0)
    x2, y2 = apply_affine(np.linalg.inv(A2), uu[inside] - dd[inside], vv[inside])
    lon, lat, h, miss = triangulate(model1, model2, np.column_stack([xa[inside], ya[inside]]),
                                    np.column_stack([x2, y2]))
    return lon, lat, h, miss, int(ok.sum()), int(vl.sum()), how


def satellite_dsm(image1, image2, model1, model2, *, resolution_m: float | None = None, crs=None, grid=None,
                  tiles=None, refine: bool = True, densify: bool = True, sgm_options=None, valid1=None,
                  valid2=None, ranges: str = "full", pyramid_factor: int = 4,
                  **tile_options) -> tuple[GriddedDSM, dict]:
    """The DSM of a satellite pair through epipolar tiles (see the module docstring).

    ``tiles`` (from :func:`epipolar_tiles`) are made with ``tile_options`` when not given. ``grid`` (a
    :class:`~geoortho.grid.GeoGrid`) fixes the DSM grid; otherwise ``resolution_m`` (default: the first image's
    GSD) and ``crs`` (default: the points' UTM zone). ``densify``: also the points half-way between matched
    neighbours (:func:`half_pixel_points`); ``sgm_options``: passed to :func:`~geoortho.stereo.sgm.sgm` (over
    :data:`SATELLITE_SGM`); ``ranges``: ``"full"`` (each tile's range) or ``"pyramid"`` (within it, per block from
    the tile reduced ``pyramid_factor`` times: :func:`~geoortho.stereo.ranges.match`). Returns the DSM and a summary
    (the tiles' figures, counts, the cost volume computed)."""
    if ranges not in ("full", "pyramid"):
        raise ConfigError(f"satellite pairs take ranges 'full' or 'pyramid' (the DEM gives each tile's heights: "
                          f"dem_epipolar_tiles), got {ranges!r}", field="ranges")
    matching = {"ranges": ranges, "pyramid_factor": pyramid_factor}
    g1, g2 = _grey(image1, valid1), _grey(image2, valid2)
    v1, v2 = np.isfinite(g1), np.isfinite(g2)
    if tiles is None:
        tiles = epipolar_tiles(g1, g2, model1, model2, **tile_options)
    parts, matched, candidates, work = [], 0, 0, {"cost_volume": 0, "match_s": 0.0, "match_cpu_s": 0.0}
    for t in tiles:
        lon, lat, h, miss, m, c, how = _tile_points(g1, g2, model1, model2, t, refine, v1, v2, densify,
                                                    {**SATELLITE_SGM, **(sgm_options or {})}, matching)
        parts.append((lon, lat, h, miss))
        matched, candidates = matched + m, candidates + c
        work = {k: v + how[k] for k, v in work.items()}
    lon, lat, h, miss = (np.concatenate([p[i] for p in parts]) for i in range(4))
    if lon.size == 0:
        raise EpipolarError("no pixel of the epipolar tiles was matched")
    if grid is None and resolution_m is None:
        resolution_m = model1.gsd_m(height_m=float(np.nanmedian(h)))
    dsm = grid_points(lon, lat, h, resolution_m=resolution_m or 1.0, crs=crs, grid=grid, ellipsoid=model1.ellipsoid)
    summary = {**tiles_summary(tiles), "points": int(lon.size), "matched_fraction": matched / max(1, candidates),
               "median_ray_miss_m": float(np.nanmedian(miss)), "cells": int(dsm.height.size),
               "cells_with_height": int(np.isfinite(dsm.height).sum()), "ranges": ranges, **work}
    return dsm, summary


def common_footprint(grid, model1, model2, shape1, shape2, height) -> np.ndarray:
    """Cells of ``grid`` whose ground point (at ``height``, an array on the grid; NaN cells at its median) is seen
    by both images (``shape1``, ``shape2`` = (rows, cols))."""
    from ..crs import transform_xy

    h = np.asarray(height, float)
    h = np.where(np.isfinite(h), h, np.nanmedian(h))
    x, y = grid.xy()
    lon, lat = transform_xy(grid.crs, model1.ellipsoid.crs_2d, x.ravel(), y.ravel())
    inside = np.ones(lon.size, bool)
    for m, (rows, cols) in ((model1, shape1), (model2, shape2)):
        c, r = m.ground_to_image(lon, lat, h.ravel())
        inside &= (c >= 0) & (c <= cols) & (r >= 0) & (r <= rows)
    return inside.reshape(grid.shape)


def dsm_difference(height, reference, footprint=None) -> dict:
    """``height - reference`` on cells valid in both: median |dh|, p90 |dh|, median dh (bias), and both DSMs'
    completeness (valid cells) within ``footprint`` (default: every cell)."""
    a, b = np.asarray(height, float), np.asarray(reference, float)
    fp = np.ones(a.shape, bool) if footprint is None else np.asarray(footprint, bool)
    both = np.isfinite(a) & np.isfinite(b) & fp
    dh = (a - b)[both]
    if dh.size == 0:
        return {"cells_compared": 0}
    n = max(1, int(fp.sum()))
    return {"cells_compared": int(dh.size), "median_abs_dh_m": float(np.median(np.abs(dh))),
            "p90_abs_dh_m": float(np.percentile(np.abs(dh), 90)), "median_dh_m": float(np.median(dh)),
            "completeness": float((np.isfinite(a) & fp).sum() / n),
            "reference_completeness": float((np.isfinite(b) & fp).sum() / n), "footprint_cells": int(fp.sum())}


def is_central(model) -> bool:
    """Whether ``model`` is a central projection (a frame camera: the frame rectification applies) rather than a
    pushbroom or RPC model (epipolar tiles)."""
    from .central import NotCentralError, central_camera

    try:
        central_camera(model)
    except NotCentralError:
        return False
    return True
