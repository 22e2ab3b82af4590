"""Disparity ranges predicted from a DEM, per block of the rectified pair, and SGM run tile by tile on them.

The tie points' disparities give one range for the whole pair: a steep feature whose height is outside the tie
points' (a tower a few tie points see, or none) is not searched, so it is not matched. With a DEM (any
:class:`geoortho.dem.DEM`, its vertical datum converted by the DEM itself; a coarse one is enough) the range is
predicted where each part of the pair is:

* :func:`dem_disparity_blocks`: a lattice of the left rectified image (every ``step_px``), each node's original pixel
  of image 1 (``from_rectified``: exact) intersected with the DEM through model 1 (``image_to_ground_dem``: the
  surface image 1 sees); each ``block_px`` block's heights (min .. max of its nodes, and of its 8 neighbours' so that
  a feature a block's lattice just misses is still in range), widened by ``margin_m``, projected back through both
  models at the block's nodes: the block's disparity range, widened by ``margin_px``. Only the sensor-model contract
  is used (any plugin).
* :func:`tiled_sgm`: census + SGM in overlapping tiles of the rectified pair, each with the union of its blocks'
  ranges (blocks the DEM says nothing about take ``fallback``); the tiles' cores are put together. A tile's right
  crop is shifted by its smallest disparity, so only its own range's costs are computed.

Pure: arrays, models and a DEM in, arrays out.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .calibrated import CalibratedRectification, from_rectified, to_rectified
from .sgm import sgm

__all__ = ["BlockRanges", "dem_disparity_blocks", "dem_epipolar_tiles", "tiled_sgm"]


class BlockRanges:
    """Per-block disparity ranges of a rectified left image: ``lo[i, j]``, ``hi[i, j]`` (NaN where unknown) for the
    block of rows ``i * block_px ..`` and columns ``j * block_px ..``; ``heights`` the blocks' (min, max) heights
    (metres above the ellipsoid, NaN where unknown)."""

    def __init__(self, lo, hi, heights, block_px: int):
        self.lo, self.hi, self.heights, self.block_px = lo, hi, heights, int(block_px)

    def union(self, r0: int, r1: int, c0: int, c1: int):
        """The union ``(lo, hi)`` of the ranges of the blocks meeting rows ``r0:r1``, columns ``c0:c1`` (None when
        none is known)."""
        b = self.block_px
        lo = self.lo[r0 // b:(r1 - 1) // b + 1, c0 // b:(c1 - 1) // b + 1]
        hi = self.hi[r0 // b:(r1 - 1) // b + 1, c0 // b:(c1 - 1) // b + 1]
        if not np.isfinite(lo).any():
            return None
        return int(np.floor(np.nanmin(lo))), int(np.ceil(np.nanmax(hi)))

    def summary(self) -> dict:
        ok = np.isfinite(self.lo)
        if not ok.any():
            return {"blocks": int(ok.size), "blocks_known": 0}
        return {"blocks": int(ok.size), "blocks_known": int(ok.sum()), "block_px": self.block_px,
                "disparity_min": float(np.nanmin(self.lo)), "disparity_max": float(np.nanmax(self.hi)),
                "median_width_px": float(np.nanmedian(self.hi - self.lo)),
                "height_min_m": float(np.nanmin(self.heights[..., 0])),
                "height_max_m": float(np.nanmax(self.heights[..., 1]))}


def _neighbour_extremes(a, fn):
    """``fn`` (np.fmin / np.fmax) of each cell and its 8 neighbours (NaN ignored)."""
    p = np.pad(a, 1, constant_values=np.nan)
    out = a.copy()
    rows, cols = a.shape
    for di in (0, 1, 2):
        for dj in (0, 1, 2):
            out = fn(out, p[di:di + rows, dj:dj + cols])
    return out


def dem_disparity_blocks(rect: CalibratedRectification, model1, model2, dem, *, block_px: int = 32,
                         step_px: int = 8, margin_m: float = 5.0, margin_px: int = 4) -> BlockRanges:
    """The DEM-predicted disparity range of every ``block_px`` block of the left rectified image (module docstring).

    Parameters
    ----------
    rect : CalibratedRectification
        The pair's rectification (image 1 is the left image).
    model1, model2 : geoortho.sensor.SensorModel
    dem : geoortho.dem.DEM or geoortho.dem.ConstantHeight
        Heights are its ellipsoidal heights (it converts geoid-based ones itself).
    block_px, step_px : int
        Block size and lattice spacing (rectified pixels).
    margin_m, margin_px : float, int
        Widening of the blocks' heights (each side; the DEM's error) and of their disparity ranges.
    """
    if block_px < 4 or step_px < 1 or step_px > block_px:
        raise ConfigError(f"need block_px >= 4 and 1 <= step_px <= block_px, got {block_px}, {step_px}",
                          field="block_px")
    if not margin_m >= 0:
        raise ConfigError(f"the DEM margin must be >= 0 m, got {margin_m}", field="margin_m")
    width, height = rect.size
    nbr, nbc = -(-height // block_px), -(-width // block_px)
    vv, uu = np.mgrid[0:nbr * block_px:step_px, 0:nbc * block_px:step_px] + 0.5 * step_px
    c1, r1 = from_rectified(rect, model1, 0, uu.ravel(), vv.ravel())
    inside = np.isfinite(c1) & (c1 >= 0) & (c1 <= model1.width) & (r1 >= 0) & (r1 <= model1.height)
    h = np.full(c1.shape, np.nan)
    if inside.any():
        _, _, h[inside] = model1.image_to_ground_dem(c1[inside], r1[inside], dem)
    bi, bj = (vv.ravel() // block_px).astype(int), (uu.ravel() // block_px).astype(int)
    hmin, hmax = np.full((nbr, nbc), np.nan), np.full((nbr, nbc), np.nan)
    ok = np.isfinite(h)
    np.fmin.at(hmin, (bi[ok], bj[ok]), h[ok])
    np.fmax.at(hmax, (bi[ok], bj[ok]), h[ok])
    hmin = _neighbour_extremes(hmin, np.fmin) - margin_m
    hmax = _neighbour_extremes(hmax, np.fmax) + margin_m
    lo, hi = np.full((nbr, nbc), np.nan), np.full((nbr, nbc), np.nan)
    cc, rr, u, b_i, b_j = c1[inside], r1[inside], uu.ravel()[inside], bi[inside], bj[inside]
    for hh in (hmin[b_i, b_j], hmax[b_i, b_j]):
        good = np.isfinite(hh)
        lon, lat = model1.image_to_ground(cc[good], rr[good], hh[good])
        x2, y2 = model2.ground_to_image(lon, lat, hh[good])
        u2, _ = to_rectified(rect, model2, 1, x2, y2)
        d = u[good] - u2
        f = np.isfinite(d)
        np.fmin.at(lo, (b_i[good][f], b_j[good][f]), d[f])
        np.fmax.at(hi, (b_i[good][f], b_j[good][f]), d[f])
    lo, hi = _neighbour_extremes(lo, np.fmin) - margin_px, _neighbour_extremes(hi, np.fmax) + margin_px
    return BlockRanges(lo, hi, np.stack([hmin, hmax], axis=-1), block_px)


def _crop(a, valid, r0, r1, c0, c1):
    """``a[r0:r1, c0:c1]`` and its valid mask, padded (invalid) where the window leaves the array."""
    rows, cols = a.shape
    out = np.zeros((r1 - r0, c1 - c0), np.float32)
    ok = np.zeros((r1 - r0, c1 - c0), bool)
    ra, rb, ca, cb = max(r0, 0), min(r1, rows), max(c0, 0), min(c1, cols)
    if ra < rb and ca < cb:
        out[ra - r0:rb - r0, ca - c0:cb - c0] = a[ra:rb, ca:cb]
        ok[ra - r0:rb - r0, ca - c0:cb - c0] = valid[ra:rb, ca:cb]
    return out, ok


def tiled_sgm(left, right, ranges: BlockRanges, *, valid_left=None, valid_right=None, fallback=None,
              tile_px: int = 256, overlap_px: int = 32, max_disparities: int = 512, **sgm_options):
    """Census + SGM of a rectified pair in tiles, each over its blocks' disparity range (module docstring).

    Parameters
    ----------
    left, right : ndarray (rows, cols)
    ranges : BlockRanges
        From :func:`dem_disparity_blocks`.
    fallback : (int, int), optional
        The range of a tile none of whose blocks is known (default: the union of all known ranges).
    tile_px, overlap_px : int
        Tile core size and the context matched around it (rows and columns; discarded afterwards).
    max_disparities : int
        A tile whose range is wider is an error (a DEM far off the images, or a wrong margin).
    sgm_options :
        Passed to :func:`~geoortho.stereo.sgm.sgm`.

    Returns
    -------
    disparity : ndarray (rows, cols), float32
        NaN where unmatched.
    tiles : list of dict
        Each tile's window ``(col0, row0, cols, rows)`` and the range searched.
    """
    L, R = np.asarray(left, np.float32), np.asarray(right, np.float32)
    vl = np.isfinite(L) if valid_left is None else np.asarray(valid_left, bool)
    vr = np.isfinite(R) if valid_right is None else np.asarray(valid_right, bool)
    rows, cols = L.shape
    if fallback is None:
        fallback = ranges.union(0, rows, 0, cols)
    if fallback is None:
        raise ConfigError("the DEM predicts no disparity anywhere in the pair (does it cover the images?)",
                          field="dem")
    out = np.full((rows, cols), np.nan, np.float32)
    tiles = []
    for r0 in range(0, rows, tile_px):
        for c0 in range(0, cols, tile_px):
            r1, c1 = min(rows, r0 + tile_px), min(cols, c0 + tile_px)
            if not vl[r0:r1, c0:c1].any():
                continue
            dlo, dhi = ranges.union(r0, r1, c0, c1) or fallback
            if dhi - dlo + 1 > max_disparities:
                raise ConfigError(f"a tile's predicted disparity range {dlo}..{dhi} is wider than {max_disparities} "
                                  "px: the DEM does not fit the images, or its margin is too wide", field="dem")
            a0, a1 = r0 - overlap_px, r1 + overlap_px
            left_px = overlap_px + dhi - dlo  # so that the core's leftmost pixels see their whole range
            b0, b1 = c0 - left_px, c1 + overlap_px
            lc, lv = _crop(L, vl, a0, a1, b0, b1)
            rc, rv = _crop(R, vr, a0, a1, b0 - dlo, b1 - dlo)  # right x = left x - d: shifted by dlo
            disp = sgm(lc, rc, (0, dhi - dlo), valid_left=lv, valid_right=rv, **sgm_options)
            core = disp.disparity[overlap_px:overlap_px + r1 - r0, left_px:left_px + c1 - c0]
            out[r0:r1, c0:c1] = core + dlo
            tiles.append({"window": [c0, r0, c1 - c0, r1 - r0], "disparity_range": [dlo, dhi]})
    return out, tiles


def dem_epipolar_tiles(image1, image2, model1, model2, dem, *, tile_px: int = 512, margin_m: float = 5.0,
                       valid1=None, valid2=None, min_ties: int = 8, step_px: int = 16):
    """A satellite pair's epipolar tiles (:func:`~geoortho.stereo.satellite.epipolar_tiles`) with each tile's
    height range from the DEM instead of its tie points: the heights where a lattice of the tile (every
    ``step_px``) meets the DEM through model 1, widened by ``margin_m``. The tie points still give each tile's
    pointing correction. Tiles are not split (their stated vertical disparity is in each tile)."""
    from .epipolar_tiles import pointing_correction, tile_geometry
    from .satellite import _crop_ties, _grey, _windows

    if not margin_m >= 0:
        raise ConfigError(f"the DEM margin must be >= 0 m, got {margin_m}", field="margin_m")
    g1, g2 = _grey(image1, valid1), _grey(image2, valid2)
    lo_dem, hi_dem = dem.height_bounds_m(ellipsoid=model1.ellipsoid)
    tiles = []
    for w in _windows(g1.shape, tile_px):
        c0, r0, nc, nr = w
        k = max(2, -(-max(nc, nr) // step_px) + 1)
        cc, rr = np.meshgrid(np.linspace(c0, c0 + nc, k), np.linspace(r0, r0 + nr, k))
        _, _, h = model1.image_to_ground_dem(cc.ravel(), rr.ravel(), dem)
        h = h[np.isfinite(h)]
        lo, hi = (float(h.min()), float(h.max())) if h.size else (float(lo_dem), float(hi_dem))
        heights = (lo - margin_m, hi + margin_m)
        tile = tile_geometry(model1, model2, w, heights)
        xy1, xy2 = _crop_ties(g1, g2, model1, model2, w, heights)
        tiles.append(pointing_correction(tile, xy1, xy2, min_ties=min_ties))
    return tiles
