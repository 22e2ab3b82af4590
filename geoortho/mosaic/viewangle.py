"""View angles off nadir from sensor models, for the most-nadir seam partition.

For a ground point, the model's line of sight is found by projecting the point into the image and casting that
pixel back to the ground ``dh`` metres higher: the horizontal distance between the two ground points over ``dh``
is the tangent of the view angle off nadir. This needs nothing but :meth:`SensorModel.ground_to_image` and
:meth:`SensorModel.image_to_ground`, so it works for every plugin (RPC, frame, pushbroom). It is evaluated on a
sparse lattice and interpolated bilinearly (view angles vary smoothly).

Heights are metres above the model's ellipsoid; the grid's ``(x, y)`` are in its CRS.
"""

from __future__ import annotations

import numpy as np

from ..crs import transform_xy
from ..grid import GeoGrid

_DH_M = 100.0


def view_angle_deg(model, grid: GeoGrid, *, height_m=None, step_px: int = 16) -> np.ndarray:
    """View angle off nadir (degrees) of ``model`` at every pixel of ``grid``.

    Parameters
    ----------
    model : geoortho.SensorModel
    grid : GeoGrid
        Where to evaluate (any CRS).
    height_m : float or ndarray (rows, cols), optional
        Ground height above the model's ellipsoid; default the middle of the model's height range.
    step_px : int
        Lattice spacing, pixels.

    Returns
    -------
    ndarray, float32, (rows, cols)
        90 where the model cannot see the point (outside its domain).
    """
    rows, cols = grid.shape
    r = np.unique(np.r_[np.arange(0, rows, step_px), rows - 1])
    c = np.unique(np.r_[np.arange(0, cols, step_px), cols - 1])
    rr, cc = np.meshgrid(r, c, indexing="ij")
    x, y = grid.xy(rr, cc)
    import pyproj  # with sensor models only: the default mosaic imports no pyproj

    geo = pyproj.CRS.from_epsg(4326)
    lon, lat = transform_xy(grid.crs, geo, x, y)
    if height_m is None:
        lo, hi = model.height_range_m()
        h = np.full(lon.shape, 0.5 * (lo + hi))
    elif np.ndim(height_m) == 0:
        h = np.full(lon.shape, float(height_m))
    else:
        h = np.asarray(height_m, np.float64)[rr, cc]
        h = np.where(np.isfinite(h), h, np.nanmedian(h) if np.isfinite(h).any() else 0.0)
    col, row = model.ground_to_image(lon, lat, h)
    lon2, lat2 = model.image_to_ground(col, row, h + _DH_M)
    ok = np.isfinite(lon2) & np.isfinite(lat2)
    dist = np.full(lon.shape, np.inf)
    if ok.any():
        _, _, d = pyproj.Geod(ellps="WGS84").inv(lon[ok], lat[ok], lon2[ok], lat2[ok])
        dist[ok] = d
    coarse = np.degrees(np.arctan2(dist, _DH_M))
    coarse[~ok] = 90.0
    # bilinear from the lattice to every pixel
    fr = np.interp(np.arange(rows), r, np.arange(r.size))
    fc = np.interp(np.arange(cols), c, np.arange(c.size))
    gr, gc = np.meshgrid(fr, fc, indexing="ij")
    from scipy import ndimage  # only with sensor models: the mosaic's default path imports no SciPy

    return ndimage.map_coordinates(coarse, [gr, gc], order=1, mode="nearest").astype(np.float32)
