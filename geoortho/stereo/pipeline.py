"""``stereo_dsm``: a frame pair to a DSM, in one call: tie points, calibrated rectification, census + SGM,
sub-pixel refinement, triangulation through the models, gridding.

The disparity range comes from the tie points (their rectified disparities, widened by ``margin_px``): no DEM is
needed; with one (``dem=``) the ranges are predicted per block from its heights (:mod:`~geoortho.stereo.ranges`),
so that steep features outside the tie points' heights are matched too; ``ranges="pyramid"`` predicts them per
block from a coarser level of the pair matched over the tie points' range (coarse to fine, fewer disparities
searched at full resolution). :func:`pair_points` stops before the
gridding (the multi-pair fusion of :mod:`~geoortho.stereo.fusion` pools the pairs' points). Pure: arrays and models in, a :class:`~geoortho.stereo.dsm.GriddedDSM` and a summary out.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .calibrated import RectificationError, calibrated_rectification, to_rectified
from .dsm import GriddedDSM, grid_points, points_from_disparity
from .pair import rectify_pair
from .ranges import RANGES, dem_disparity_blocks, match
from .sgm import refine_lk
from .ties import pair_tie_points


def _grey(a):
    a = np.asarray(a)
    return (a if a.ndim == 2 else a.astype(np.float64).mean(axis=0)).astype(np.float64)


def _tie_range(ties, rect, model1, model2, margin_px):
    u1, _ = to_rectified(rect, model1, 0, *ties.xy1.T)
    u2, _ = to_rectified(rect, model2, 1, *ties.xy2.T)
    dd = (u1 - u2)[np.isfinite(u1 - u2)]
    if dd.size < 8:
        raise RectificationError(f"only {dd.size} tie points in the rectified pair: no disparity range")
    lo, hi = np.percentile(dd, [0.5, 99.5])
    return (int(np.floor(lo)) - margin_px, int(np.ceil(hi)) + margin_px)


def pair_points(image1, image2, model1, model2, *, margin_px: int = 4, refine: bool = True, valid1=None,
                valid2=None, dem=None, dem_margin_m: float = 5.0, block_px: int = 32, tile_px: int = 256,
                ranges: str | None = None, pyramid_factor: int = 4, pyramid_margin_px: float | None = None,
                ties=None, sgm_options=None):
    """A frame pair's triangulated points: what :func:`stereo_dsm` grids (see there for the parameters).

    Returns
    -------
    points : (lon, lat, h, miss_m)
        1-D arrays (degrees, degrees, metres above the models' ellipsoid, ray miss distance in metres).
    summary : dict
        The rectification's report, the disparity range(s), the cost volume computed, counts, the median ray miss
        distance.
    """
    ranges = _ranges(ranges, dem)
    v1 = None if valid1 is None else np.asarray(valid1, bool)
    v2 = None if valid2 is None else np.asarray(valid2, bool)
    g1, g2 = _grey(image1), _grey(image2)
    if v1 is not None:
        g1 = np.where(v1, g1, np.nan)
    if v2 is not None:
        g2 = np.where(v2, g2, np.nan)
    if ties is None:
        ties = pair_tie_points(g1, g2)
    pair = rectify_pair(g1, g2, model1, model2, ties=ties)
    rect = calibrated_rectification(model1, model2)
    d_range = _tie_range(ties, rect, model1, model2, margin_px)
    left, right = (im[0].astype(np.float32) for im in pair.images)
    blocks = None
    if ranges == "dem":  # the ranges where each block is, from the DEM (geoortho/stereo/ranges.py)
        blocks = dem_disparity_blocks(rect, model1, model2, dem, block_px=block_px, margin_m=dem_margin_m,
                                      margin_px=margin_px)
    d, how = match(left, right, d_range, ranges=ranges, valid_left=pair.valid[0], valid_right=pair.valid[1],
                   blocks=blocks, pyramid_factor=pyramid_factor, pyramid_margin_px=pyramid_margin_px,
                   block_px=block_px, tile_px=tile_px, **dict(sgm_options or {}))
    summary = {"rectification": pair.report, **how, "cost": dict(sgm_options or {}).get("cost", "census")}
    if refine:
        d = refine_lk(left, right, d)
    lon, lat, h, miss = points_from_disparity(rect, model1, model2, d)
    if lon.size == 0:
        raise RectificationError("no pixel of the rectified pair was matched")
    summary.update({"tie_disparity_range": list(d_range),
                    "matched_fraction": float(np.isfinite(d).sum() / max(1, pair.valid[0].sum())),
                    "points": int(lon.size), "median_ray_miss_m": float(np.nanmedian(miss))})
    return (lon, lat, h, miss), summary


def _ranges(ranges, dem):
    """``ranges`` checked, or its default: ``"dem"`` with a DEM, else ``"full"``."""
    if ranges is None:
        return "full" if dem is None else "dem"
    if ranges not in RANGES:
        raise ConfigError(f"unknown ranges {ranges!r} (choose from {', '.join(RANGES)})", field="ranges")
    if ranges == "dem" and dem is None:
        raise ConfigError("ranges='dem' needs a DEM (dem=)", field="ranges")
    return ranges


def stereo_dsm(image1, image2, model1, model2, *, resolution_m: float | None = None, crs=None,
               margin_px: int = 4, refine: bool = True, valid1=None, valid2=None, dem=None,
               dem_margin_m: float = 5.0, grid=None, ranges: str | None = None, pyramid_factor: int = 4,
               pyramid_margin_px: float | None = None, sgm_options=None) -> tuple[GriddedDSM, dict]:
    """The DSM of a frame pair (see the module docstring).

    Parameters
    ----------
    image1, image2 : ndarray
        ``(rows, cols)`` or ``(bands, rows, cols)``.
    model1, model2 : geoortho.sensor.SensorModel
        Frame models of the images (adjusted ones give the best DSM).
    resolution_m : float, optional
        DSM cell size (default: twice the first image's GSD at the points' median height).
    crs : optional
        DSM CRS (default: the UTM zone of the points).
    margin_px : int
        Widening of the disparity ranges (tie points' or DEM-predicted) on each side.
    refine : bool
        Apply :func:`~geoortho.stereo.sgm.refine_lk` to the disparities.
    dem : geoortho.dem.DEM, optional
        Predict the disparity ranges per block from it (:mod:`~geoortho.stereo.ranges`) instead of one range
        from the tie points: steep features outside the tie points' heights are then matched.
    dem_margin_m : float
        Widening of the DEM's heights (each side).
    grid : GeoGrid, optional
        The DSM's grid (overrides ``resolution_m`` and ``crs``).
    ranges : {'full', 'dem', 'pyramid'}, optional
        The disparity ranges: the tie points' one for the whole pair (``full``, the default without ``dem``),
        per block from ``dem`` (the default with it), or per block from the pair reduced ``pyramid_factor`` (2 or
        4) times and matched over the tie points' range, each block's coarse disparities widened by
        ``pyramid_margin_px`` (default twice the factor) (:func:`~geoortho.stereo.ranges.match`).
    sgm_options : dict, optional
        Passed to :func:`~geoortho.stereo.sgm.sgm` (e.g. ``{"cost": "ncc"}``).

    Returns
    -------
    dsm : GriddedDSM
        Heights in metres above the models' ellipsoid.
    summary : dict
        The rectification's report, the disparity range, point and cell counts, the median ray miss distance.
    """
    (lon, lat, h, _), summary = pair_points(image1, image2, model1, model2, margin_px=margin_px, refine=refine,
                                            valid1=valid1, valid2=valid2, dem=dem, dem_margin_m=dem_margin_m,
                                            ranges=ranges, pyramid_factor=pyramid_factor,
                                            pyramid_margin_px=pyramid_margin_px, sgm_options=sgm_options)
    if resolution_m is None and grid is None:
        resolution_m = 2.0 * model1.gsd_m(height_m=float(np.nanmedian(h)))
    dsm = grid_points(lon, lat, h, resolution_m=resolution_m or 1.0, crs=crs, grid=grid,
                      ellipsoid=model1.ellipsoid)
    summary.update({"cells": int(dsm.height.size), "cells_with_height": int(np.isfinite(dsm.height).sum()),
                    "resolution_m": float(abs(dsm.grid.transform.a))})
    return dsm, summary
