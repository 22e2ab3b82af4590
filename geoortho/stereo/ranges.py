"""Disparity ranges predicted per block of the rectified pair, from a DEM or from a coarser level of the pair, and
SGM run tile by tile on them.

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
* :func:`pyramid_disparity_blocks` (coarse to fine, without a DEM): the pair reduced ``factor`` times (2 or 4, pixel
  areas averaged) and matched over the whole range; each block's range is the min .. max of its (and its 8
  neighbours') coarse disparities times ``factor`` (isolated ones left out: fewer than 4 of a pixel's 8 neighbours
  within one coarse pixel of it), widened by ``margin_px``, inside the whole range. The C matcher
  takes one range per call, so the fine level runs per tile (:func:`tiled_sgm`), not per pixel.
* :func:`match`: one of the three (``ranges`` ``"full"``: one range for the pair; ``"dem"``; ``"pyramid"``), with the
  cost volume each computed (the work done: pixels times disparities, context and coarse level included).

Pure: arrays, models and a DEM in, arrays out.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .calibrated import CalibratedRectification, from_rectified, to_rectified
from .sgm import sgm

__all__ = ["RANGES", "BlockRanges", "dem_disparity_blocks", "dem_epipolar_tiles", "match", "pyramid_disparity_blocks",
           "tiled_sgm"]

#: How a pair's disparity ranges are found: one for the whole pair, per block from a DEM, per block from a
#: coarser level of the pair.
RANGES = ("full", "dem", "pyramid")


class BlockRanges:
    """Per-block disparity ranges of a rectified left image: ``lo[i, j]``, ``hi[i, j]`` (NaN where unknown) for the
    block of rows ``i * block_px ..`` and columns ``j * block_px ..``; ``heights`` the blocks' (min, max) heights
    (metres above the ellipsoid, NaN where unknown; None when the ranges do not come from heights)."""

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
        out = {"blocks": int(ok.size), "blocks_known": int(ok.sum()), "block_px": self.block_px,
               "disparity_min": float(np.nanmin(self.lo)), "disparity_max": float(np.nanmax(self.hi)),
               "median_width_px": float(np.nanmedian(self.hi - self.lo))}
        if self.heights is not None and np.isfinite(self.heights).any():
            out.update(height_min_m=float(np.nanmin(self.heights[..., 0])),
                       height_max_m=float(np.nanmax(self.heights[..., 1])))
        return out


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
        Each tile's window ``(col0, row0, cols, rows)``, the range searched and its cost volume (the pixels matched,
        context included, times the disparities).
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
            a0, a1 = max(r0 - overlap_px, 0), min(r1 + overlap_px, rows)
            # the context left of the core: enough for its leftmost pixels to see their whole range, but none
            # that no core pixel's match can use (at the image's left edge)
            b0 = max(c0 - overlap_px - (dhi - dlo), min(max(c0 - overlap_px, 0), max(0, c0 - dhi) + dlo))
            b1 = min(c1 + overlap_px, cols)
            lc, lv = _crop(L, vl, a0, a1, b0, b1)
            rc, rv = _crop(R, vr, a0, a1, b0 - dlo, b1 - dlo)  # right x = left x - d: shifted by dlo
            disp = sgm(lc, rc, (0, dhi - dlo), valid_left=lv, valid_right=rv, **sgm_options)
            core = disp.disparity[r0 - a0:r1 - a0, c0 - b0:c1 - b0]
            out[r0:r1, c0:c1] = core + dlo
            tiles.append({"window": [c0, r0, c1 - c0, r1 - r0], "disparity_range": [dlo, dhi],
                          "cost_volume": int(lc.size * (dhi - dlo + 1))})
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


def _reduce(a, valid, factor):
    """``a`` reduced ``factor`` times (pixel areas averaged) and where the reduced pixel is wholly valid."""
    import cv2

    rows, cols = a.shape[0] // factor, a.shape[1] // factor
    area = (lambda x: cv2.resize(x[:rows * factor, :cols * factor], (cols, rows), interpolation=cv2.INTER_AREA))
    return area(np.where(valid, a, 0.0).astype(np.float32)), area(valid.astype(np.float32)) > 0.999


def _supported(d, *, within: float = 1.0, neighbours: int = 4):
    """``d`` without its isolated values: a pixel is kept when at least ``neighbours`` of its 8 neighbours are within
    ``within`` of it (mismatches at the image edges and in occlusions would otherwise widen whole blocks)."""
    p = np.pad(d, 1, constant_values=np.nan)
    rows, cols = d.shape
    n = np.zeros(d.shape, np.int32)
    with np.errstate(invalid="ignore"):
        for di in (0, 1, 2):
            for dj in (0, 1, 2):
                if di != 1 or dj != 1:
                    n += np.abs(p[di:di + rows, dj:dj + cols] - d) <= within
    return np.where(n >= neighbours, d, np.nan)


def _block_extremes(d, block):
    """The NaN-ignoring min and max of ``d`` over ``block`` x ``block`` cells (the last ones partial)."""
    rows, cols = d.shape
    nbr, nbc = -(-rows // block), -(-cols // block)
    p = np.full((nbr * block, nbc * block), np.nan, np.float32)
    p[:rows, :cols] = d
    p = p.reshape(nbr, block, nbc, block).transpose(0, 2, 1, 3).reshape(nbr, nbc, -1)
    known = np.isfinite(p).any(axis=2)
    lo, hi = np.full((nbr, nbc), np.nan), np.full((nbr, nbc), np.nan)
    lo[known], hi[known] = np.nanmin(p[known], axis=1), np.nanmax(p[known], axis=1)
    return lo, hi


def pyramid_disparity_blocks(left, right, d_range, *, valid_left=None, valid_right=None, factor: int = 4,
                             block_px: int = 32, margin_px: float | None = None, **sgm_options):
    """Each ``block_px`` block's disparity range predicted from the pair reduced ``factor`` times (module docstring).

    Parameters
    ----------
    left, right : ndarray (rows, cols)
        The rectified pair (full resolution).
    d_range : (int, int)
        The whole range (full-resolution disparities): searched at the coarse level, and the bound of every block's.
    factor : {2, 4}
        The coarse level's reduction.
    block_px : int
        Block size (full-resolution pixels; a multiple of ``factor``).
    margin_px : float, optional
        Widening of each block's coarse min .. max (full-resolution pixels; default ``2 * factor``: the coarse
        disparities' own error).
    sgm_options :
        Passed to :func:`~geoortho.stereo.sgm.sgm` at the coarse level.

    Returns
    -------
    ranges : BlockRanges
        NaN where the coarse level matched nothing in a block or its neighbours.
    info : dict
        The coarse level: its factor, range, matched fraction and cost volume.
    """
    if factor not in (2, 4):
        raise ConfigError(f"the pyramid factor must be 2 or 4, got {factor}", field="pyramid_factor")
    if block_px < factor or block_px % factor:
        raise ConfigError(f"block_px must be a multiple of the factor {factor}, got {block_px}", field="block_px")
    margin = 2.0 * factor if margin_px is None else float(margin_px)
    if not margin >= 0:
        raise ConfigError(f"the pyramid margin must be >= 0 px, got {margin_px}", field="pyramid_margin_px")
    L, R = np.asarray(left, np.float32), np.asarray(right, np.float32)
    vl = np.isfinite(L) if valid_left is None else np.asarray(valid_left, bool) & np.isfinite(L)
    vr = np.isfinite(R) if valid_right is None else np.asarray(valid_right, bool) & np.isfinite(R)
    (lc, vlc), (rc, vrc) = _reduce(L, vl, factor), _reduce(R, vr, factor)
    dlo, dhi = int(d_range[0]), int(d_range[1])
    c_lo, c_hi = int(np.floor(dlo / factor)) - 1, int(np.ceil(dhi / factor)) + 1
    coarse = _supported(sgm(lc, rc, (c_lo, c_hi), valid_left=vlc, valid_right=vrc, **sgm_options).disparity)
    lo, hi = _block_extremes(coarse * factor, block_px // factor)
    lo = np.clip(_neighbour_extremes(lo, np.fmin) - margin, dlo, dhi)
    hi = np.clip(_neighbour_extremes(hi, np.fmax) + margin, dlo, dhi)
    info = {"factor": factor, "coarse_range": [c_lo, c_hi], "margin_px": margin,
            "coarse_matched_fraction": float(np.isfinite(coarse).sum() / max(1, vlc.sum())),
            "cost_volume": int(lc.size * (c_hi - c_lo + 1))}
    return BlockRanges(lo, hi, None, block_px), info


def match(left, right, d_range, *, ranges: str = "full", valid_left=None, valid_right=None, blocks=None,
          pyramid_factor: int = 4, pyramid_margin_px: float | None = None, block_px: int = 32, tile_px: int = 256,
          **sgm_options):
    """The disparities of a rectified pair over ``d_range`` with the ranges found as ``ranges`` says.

    ``"full"``: one :func:`~geoortho.stereo.sgm.sgm` over ``d_range``; ``"dem"``: :func:`tiled_sgm` on ``blocks``
    (from :func:`dem_disparity_blocks`; tiles the DEM says nothing about take ``d_range``); ``"pyramid"``: the blocks
    from :func:`pyramid_disparity_blocks` (``pyramid_factor``, ``pyramid_margin_px``, ``block_px``), then
    :func:`tiled_sgm` (``tile_px``). Returns the disparity (float32, NaN where unmatched) and what was done: the
    ``disparity_range`` searched overall, ``cost_volume`` (pixels times disparities computed, coarse level and tile
    context included), ``match_s`` and ``match_cpu_s`` (wall and process CPU seconds) and, per block kind,
    ``dem_ranges`` / ``pyramid`` with the tiles."""
    import time

    if ranges not in RANGES:
        raise ConfigError(f"unknown ranges {ranges!r} (choose from {', '.join(RANGES)})", field="ranges")
    t0, c0 = time.perf_counter(), time.process_time()
    if ranges == "full":
        d = sgm(left, right, d_range, valid_left=valid_left, valid_right=valid_right, **sgm_options).disparity
        return d, {"ranges": "full", "disparity_range": [int(d_range[0]), int(d_range[1])],
                   "cost_volume": int(np.size(left) * (int(d_range[1]) - int(d_range[0]) + 1)),
                   "match_s": time.perf_counter() - t0, "match_cpu_s": time.process_time() - c0}
    info = {"ranges": ranges}
    if ranges == "dem":
        if blocks is None:
            raise ConfigError("ranges='dem' needs a DEM", field="dem")
        key, coarse = "dem_ranges", 0
    else:
        blocks, info["pyramid"] = pyramid_disparity_blocks(
            left, right, d_range, valid_left=valid_left, valid_right=valid_right, factor=pyramid_factor,
            block_px=block_px, margin_px=pyramid_margin_px, **sgm_options)
        key, coarse = "pyramid", info["pyramid"]["cost_volume"]
    d, tiles = tiled_sgm(left, right, blocks, valid_left=valid_left, valid_right=valid_right,
                         fallback=(int(d_range[0]), int(d_range[1])), tile_px=tile_px, **sgm_options)
    info[key] = {**info.get(key, {}), **blocks.summary(), "tiles": tiles}
    lows, highs = [t["disparity_range"][0] for t in tiles], [t["disparity_range"][1] for t in tiles]
    info["disparity_range"] = [min(lows), max(highs)] if tiles else [int(d_range[0]), int(d_range[1])]
    info["cost_volume"] = coarse + sum(t["cost_volume"] for t in tiles)
    info.update(match_s=time.perf_counter() - t0, match_cpu_s=time.process_time() - c0)
    return d, info
