"""From a rectified pair's disparities to a DSM: points triangulated through the sensor models themselves, gridded.

* :func:`triangulate`: each pixel's ray from its own model (``image_to_ground`` at two heights: any plugin's model,
  with its lens distortion or its pushbroom geometry), and the midpoint of the two rays' closest approach; the miss
  distance says how well they meet.
* :func:`points_from_disparity`: a calibrated rectification's left pixels and their disparities taken back to both
  original images (``from_rectified``: exact), then triangulated; not the epipolar approximation.
* :func:`grid_points`: the per-cell median height of the points on a grid (a UTM one by default), with the count and
  spread (median absolute deviation, metres) layers; cells without points are NaN (no hole is filled).

Heights are metres above the models' ellipsoid; grids are x-first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..body import WGS84, Ellipsoid
from ..crs import transform_xy, utm_crs
from ..errors import ConfigError
from ..grid import GeoGrid
from .calibrated import CalibratedRectification, from_rectified


def _rays(model, col, row):
    lo, hi = model.height_range_m()
    h1, h2 = lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)
    a = model.image_to_ground(col, row, h1)
    b = model.image_to_ground(col, row, h2)
    pa = np.stack(model.ellipsoid.geodetic_to_ecef(a[0], a[1], np.full(np.shape(col), h1)), -1)
    pb = np.stack(model.ellipsoid.geodetic_to_ecef(b[0], b[1], np.full(np.shape(col), h2)), -1)
    d = pb - pa
    return pa, d / np.linalg.norm(d, axis=-1)[..., None]


def triangulate(model1, model2, xy1, xy2):
    """Ground points of matched pixels ``xy1`` (n, 2), ``xy2`` (n, 2) (GDAL pixels) through the two models.

    Returns
    -------
    lon, lat, h : ndarray
        Degrees, degrees, metres above the ellipsoid (NaN where a ray is missing or the rays are parallel).
    miss_m : ndarray
        Distance between the two rays at their closest approach (metres).
    """
    xy1, xy2 = np.asarray(xy1, float).reshape(-1, 2), np.asarray(xy2, float).reshape(-1, 2)
    p1, d1 = _rays(model1, xy1[:, 0], xy1[:, 1])
    p2, d2 = _rays(model2, xy2[:, 0], xy2[:, 1])
    w = p1 - p2
    b = (d1 * d2).sum(-1)
    d = (d1 * w).sum(-1)
    e = (d2 * w).sum(-1)
    den = 1.0 - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(den > 1e-12, (b * e - d) / den, np.nan)
        t = np.where(den > 1e-12, (e - b * d) / den, np.nan)
    q1, q2 = p1 + s[:, None] * d1, p2 + t[:, None] * d2
    mid = 0.5 * (q1 + q2)
    lon, lat, h = model1.ellipsoid.ecef_to_geodetic(mid[:, 0], mid[:, 1], mid[:, 2])
    return lon, lat, h, np.linalg.norm(q1 - q2, axis=-1)


def points_from_disparity(rect: CalibratedRectification, model1, model2, disparity, *, step: int = 1):
    """Triangulated points of every ``step``-th left rectified pixel with a disparity (NaN elsewhere dropped).

    Returns ``lon, lat, h, miss_m`` (1-D) as :func:`triangulate`."""
    rows, cols = disparity.shape
    v, u = np.mgrid[0:rows:step, 0:cols:step]
    d = disparity[v, u]
    ok = np.isfinite(d)
    uu, vv, dd = u[ok] + 0.5, v[ok] + 0.5, d[ok].astype(np.float64)
    c1, r1 = from_rectified(rect, model1, 0, uu, vv)
    c2, r2 = from_rectified(rect, model2, 1, uu - dd, vv)
    good = np.isfinite(c1) & np.isfinite(c2)
    return triangulate(model1, model2, np.column_stack([c1, r1])[good], np.column_stack([c2, r2])[good])


@dataclass(frozen=True)
class GriddedDSM:
    """``height`` (per-cell median, NaN without points), ``count`` and ``spread`` (median absolute deviation, m)
    on ``grid``."""

    grid: GeoGrid
    height: np.ndarray
    count: np.ndarray
    spread: np.ndarray


def _weighted_median(hv, wv, start, count):
    """Weighted medians of the runs ``hv[start:start + count]`` (each sorted by height; weights ``wv`` > 0): the
    first height whose cumulative weight in its run reaches half the run's (the mean with the next one where it
    is exactly half, as the unweighted median of an even count)."""
    cw = np.cumsum(wv)
    before = np.where(start > 0, cw[np.maximum(start - 1, 0)], 0.0)
    half = 0.5 * (cw[start + count - 1] - before)
    target = before + half
    k = np.searchsorted(cw, target - 1e-9 * np.maximum(1.0, np.abs(target)), side="left")
    k = np.minimum(k, start + count - 1)
    exact = np.isclose(cw[k], target) & (k + 1 < start + count)
    return np.where(exact, 0.5 * (hv[k] + hv[np.minimum(k + 1, hv.size - 1)]), hv[k])


def grid_points(lon, lat, h, *, resolution_m: float, crs=None, grid: GeoGrid | None = None,
                ellipsoid: Ellipsoid = WGS84, weights=None) -> GriddedDSM:
    """Per-cell median of point heights (see the module docstring).

    Parameters
    ----------
    lon, lat, h : array_like
        Points (degrees on the models' ellipsoid; ellipsoidal heights in metres).
    resolution_m : float
        Cell size (used when ``grid`` is not given).
    crs : optional
        Grid CRS (default: the UTM zone of the points' centre).
    grid : GeoGrid, optional
        The grid to use (then ``crs`` and ``resolution_m`` come from it).
    ellipsoid : Ellipsoid
        The points' ellipsoid (the models').
    weights : array_like, optional
        Per-point weights (positive): the cells' heights are then weighted medians (the spread stays unweighted).
    """
    ellipsoid_crs = ellipsoid.crs_2d
    lon, lat, h = (np.asarray(a, float).ravel() for a in (lon, lat, h))
    w = None if weights is None else np.broadcast_to(np.asarray(weights, float), h.shape).ravel()
    ok = np.isfinite(lon) & np.isfinite(lat) & np.isfinite(h)
    if w is not None:
        ok &= np.isfinite(w) & (w > 0)
        w = w[ok]
    lon, lat, h = lon[ok], lat[ok], h[ok]
    if lon.size == 0:
        raise ConfigError("no points to grid", field="points")
    if grid is None:
        if not resolution_m > 0:
            raise ConfigError(f"resolution_m must be positive, got {resolution_m}", field="resolution_m")
        crs = crs or utm_crs(float(np.median(lon)), float(np.median(lat)))
        x, y = transform_xy(ellipsoid_crs, crs, lon, lat)
        grid = GeoGrid.from_bounds((x.min(), y.min(), x.max(), y.max()), resolution_m, crs)
    else:
        x, y = transform_xy(ellipsoid_crs, grid.crs, lon, lat)
    row, col = grid.rowcol(x, y)
    col, row = np.floor(col).astype(np.int64), np.floor(row).astype(np.int64)
    rows, cols = grid.shape
    inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    cell = row[inside] * cols + col[inside]
    hv = h[inside]
    order = np.lexsort((hv, cell))
    cell, hv = cell[order], hv[order]
    count = np.bincount(cell, minlength=rows * cols)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    has = count > 0
    med = np.full(rows * cols, np.nan)
    lo_i = start[has] + (count[has] - 1) // 2
    hi_i = start[has] + count[has] // 2
    if w is None:
        med[has] = 0.5 * (hv[lo_i] + hv[hi_i])
    else:
        med[has] = _weighted_median(hv, w[inside][order], start[has], count[has])
    dev = np.abs(hv - med[cell])
    order = np.lexsort((dev, cell))
    dev = dev[order]
    spread = np.full(rows * cols, np.nan)
    spread[has] = 0.5 * (dev[lo_i] + dev[hi_i])
    return GriddedDSM(grid, med.reshape(rows, cols), count.reshape(rows, cols).astype(np.int32),
                      spread.reshape(rows, cols))


def edge_distance(height, ground, footprint, *, cell_m: float, above_m: float = 1.5) -> float:
    """Mean distance (metres) of a DSM's building edges from the true footprints' edges, on one grid.

    The DSM's building cells are those more than ``above_m`` above the bare earth ``ground``; its edge cells are the
    building cells with a 4-neighbour that is not one, whose 4-neighbours all have a height (an edge next to a hole
    is not placed by the DSM); the true edge cells are the footprint cells (``footprint``: cell centres inside a
    building) with a 4-neighbour outside. Each DSM edge cell's distance to the nearest true edge cell (centre to
    centre), averaged: 0 for a DSM whose building cells are exactly the footprint's, ``cell_m`` where every edge is
    one cell out. NaN when either has no edge.
    """
    from scipy.ndimage import binary_erosion, distance_transform_edt

    height = np.asarray(height, float)
    footprint = np.asarray(footprint, bool)
    known = np.isfinite(height)
    with np.errstate(invalid="ignore"):
        est = known & (height - np.asarray(ground, float) > above_m)
    est_edge = est & ~binary_erosion(est) & binary_erosion(known)
    true_edge = footprint & ~binary_erosion(footprint)
    if not est_edge.any() or not true_edge.any():
        return float("nan")
    return float(np.mean(distance_transform_edt(~true_edge)[est_edge]) * cell_m)
