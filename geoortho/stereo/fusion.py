"""Multi-pair stereo: the pairs of a set of images chosen from their models, each matched, all fused into one DSM.

* :func:`pair_geometry`: a pair's overlap (the fraction of each image's pixels, on the ground at the scene height,
  that the other image sees; the smaller of the two) and its base-to-height ratio ``2 tan(a / 2)`` (``a``: the
  angle between the two rays through the overlap's centre), from the sensor models alone (any plugin).
* :func:`select_pairs`: every pair's geometry, the pairs outside ``min_overlap`` or ``base_to_height`` rejected,
  the others chosen greedily by the ground they add (new ground, and a quarter as much for ground chosen pairs
  see already) times their base-to-height up to ``bh_target``, while both images are in fewer than
  ``max_pairs_per_image`` chosen pairs; each pair's reason is kept for the report.
* :func:`fused_dsm`: the chosen pairs matched (frame pairs: :func:`~geoortho.stereo.pipeline.pair_points`; satellite
  pairs: :func:`~geoortho.stereo.satellite.satellite_dsm` on the common grid) and fused, by one of two methods:

  ``"points"``: every pair's triangulated points on one grid, the per-cell median over all of them, with the count
  and spread (MAD) layers (frame pairs only: the satellite path grids its tiles itself);
  ``"dsms"``: each pair's DSM on the common grid, then per cell the median of the pairs' heights, keeping the pairs
  within ``agree_m`` of it (the agreement test); a cell needs ``min_agree`` agreeing pairs where two or more pairs
  have a height (one pair's height is kept alone), its count is the agreeing pairs' points and its spread their
  heights' MAD (one pair: that pair's own spread).

Pure: arrays and models in, a :class:`~geoortho.stereo.dsm.GriddedDSM` and a summary out.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass

import numpy as np

from ..crs import transform_xy, utm_crs
from ..errors import ConfigError, GeoorthoError
from ..grid import GeoGrid
from .dsm import GriddedDSM, _rays, grid_points, triangulate

FUSION = ("points", "dsms")
WEIGHTING = ("base_to_height", "none")

__all__ = ["FUSION", "WEIGHTING", "PairChoice", "fuse_dsms", "fused_dsm", "pair_geometry", "scene_height", "select_pairs"]


@dataclass(frozen=True)
class PairChoice:
    """One pair of images ``i < j``: its ``overlap`` (0..1), ``base_to_height``, whether it was ``selected`` and
    why (``reason``)."""

    i: int
    j: int
    overlap: float
    base_to_height: float
    selected: bool
    reason: str

    def as_dict(self) -> dict:
        return {"images": [self.i, self.j], "overlap": self.overlap, "base_to_height": self.base_to_height,
                "selected": self.selected, "reason": self.reason}


def _seen_fraction(ma, mb, height_m, n):
    """Fraction of an ``n x n`` lattice of image ``ma`` that ``mb`` sees at ``height_m``, and those points."""
    cc, rr = np.meshgrid((np.arange(n) + 0.5) * ma.width / n, (np.arange(n) + 0.5) * ma.height / n)
    lon, lat = ma.image_to_ground(cc.ravel(), rr.ravel(), height_m)
    with np.errstate(invalid="ignore"):
        c, r = mb.ground_to_image(lon, lat, np.full(lon.shape, height_m))
        inside = np.isfinite(c) & (c >= 0) & (c <= mb.width) & (r >= 0) & (r <= mb.height)
    return float(inside.mean()), np.column_stack([cc.ravel(), rr.ravel()])[inside], np.column_stack([c, r])[inside]


def pair_geometry(model_a, model_b, height_m: float, *, n: int = 21) -> tuple[float, float]:
    """``(overlap, base_to_height)`` of two images at the scene height ``height_m`` (see the module docstring);
    ``base_to_height`` is NaN where they do not overlap."""
    fa, xa, xb = _seen_fraction(model_a, model_b, height_m, n)
    fb, _, _ = _seen_fraction(model_b, model_a, height_m, n)
    if xa.shape[0] == 0:
        return 0.0, float("nan")
    ca = np.median(xa, axis=0)
    lon, lat = model_a.image_to_ground(ca[0], ca[1], height_m)
    cb = model_b.ground_to_image(lon, lat, height_m)
    _, da = _rays(model_a, np.array([ca[0]]), np.array([ca[1]]))
    _, db = _rays(model_b, np.array([float(cb[0])]), np.array([float(cb[1])]))
    angle = float(np.arccos(np.clip(abs(float((da * db).sum())), -1.0, 1.0)))
    return min(fa, fb), 2.0 * np.tan(0.5 * angle)


def _tie_height(images, valids, models, order):
    """The median triangulated height of the tie points of the first pair in ``order`` that has 8 good ones."""
    from .ties import pair_tie_points

    for i, j in order:
        ties = pair_tie_points(_grey(images[i], None if valids is None else valids[i]),
                               _grey(images[j], None if valids is None else valids[j]))
        if ties.xy1.shape[0] < 8:
            continue
        _, _, h, miss = triangulate(models[i], models[j], ties.xy1, ties.xy2)
        h = h[np.isfinite(h) & (miss < 10.0)]  # parallel rays (one acquisition twice) give no height
        if h.size >= 8:
            return float(np.median(h))
    return None


def scene_height(models, *, dem=None, height_m: float | None = None, images=None, valids=None,
                 tries: int = 3) -> float:
    """The scene's height for choosing pairs: ``height_m``; or the median where the images' centre rays meet
    ``dem``; or the median triangulated height of the tie points of a likely pair (``images`` needed; frame models:
    the nearest projection centres first; others: the largest overlap at the middle of their height range first;
    up to ``tries`` pairs); or the middle of the first model's height range (an RPC's height offset)."""
    if height_m is not None:
        return float(height_m)
    if dem is not None:
        hs = []
        for m in models:
            try:
                hs.append(m.gsd_height_m(dem=dem))
            except GeoorthoError:
                continue
        if hs:
            return float(np.median(hs))
    lo, hi = models[0].height_range_m()
    mid = 0.5 * (lo + hi)
    if images is not None:
        from .satellite import is_central

        pairs = list(itertools.combinations(range(len(models)), 2))
        if all(is_central(m) for m in models):
            from .central import central_camera

            c = [central_camera(m).centre_ecef for m in models]
            pairs.sort(key=lambda p: float(np.linalg.norm(c[p[0]] - c[p[1]])))
        else:
            pairs.sort(key=lambda p: -pair_geometry(models[p[0]], models[p[1]], mid, n=9)[0])
        h = _tie_height(images, valids, models, pairs[:tries])
        if h is not None:
            return h
    return mid


def _ground_lattice(models, height_m, n):
    """An ``n x n`` lattice of ground points over the images' footprints at ``height_m``, and which image sees
    which point (``(len(models), n * n)`` bool)."""
    lons, lats = zip(*(m.footprint(height_m=height_m) for m in models))
    lon, lat = np.concatenate(lons), np.concatenate(lats)
    gl, ga = np.meshgrid(np.linspace(lon.min(), lon.max(), n), np.linspace(lat.min(), lat.max(), n))
    seen = []
    for m in models:
        with np.errstate(invalid="ignore"):
            c, r = m.ground_to_image(gl.ravel(), ga.ravel(), np.full(gl.size, height_m))
            seen.append(np.isfinite(c) & (c >= 0) & (c <= m.width) & (r >= 0) & (r <= m.height))
    return np.array(seen)


def select_pairs(models, height_m: float, *, min_overlap: float = 0.3, base_to_height=(0.05, 1.0),
                 bh_target: float = 0.3, max_pairs_per_image: int = 2, redundancy: float = 0.25,
                 lattice: int = 48) -> list[PairChoice]:
    """Every pair's :class:`PairChoice`, selected ones first in the order chosen.

    Pairs with less than ``min_overlap`` or a base-to-height ratio outside ``base_to_height`` are refused. The
    others are chosen greedily, while both images are in fewer than ``max_pairs_per_image`` chosen pairs, by their
    gain: the ground they both see (an ``lattice x lattice`` lattice over the footprints at ``height_m``) that no
    chosen pair sees yet, plus ``redundancy`` times what chosen pairs see already (a second pair there still
    improves the median), as a fraction of the ground any image sees, times ``min(B/H, bh_target) / bh_target``
    (heights are less precise at a short base).
    """
    if max_pairs_per_image < 1:
        raise ConfigError(f"the pairs per image must be at least 1, got {max_pairs_per_image}",
                          field="max_pairs_per_image")
    if not 0 <= min_overlap < 1:
        raise ConfigError(f"the minimum overlap must be in [0, 1), got {min_overlap}", field="min_overlap")
    bh_lo, bh_hi = base_to_height
    seen = _ground_lattice(models, height_m, lattice)
    total = max(1, int(seen.any(axis=0).sum()))
    cands, out = [], []
    for i, j in itertools.combinations(range(len(models)), 2):
        ov, bh = pair_geometry(models[i], models[j], height_m)
        if ov < max(min_overlap, 1e-9):
            out.append(PairChoice(i, j, ov, bh, False, f"overlap {ov:.2f} < {min_overlap:.2f}"))
        elif not bh_lo <= bh <= bh_hi:
            out.append(PairChoice(i, j, ov, bh, False, f"base/height {bh:.3f} outside {bh_lo:g}..{bh_hi:g}"))
        else:
            cands.append((i, j, ov, bh, seen[i] & seen[j], min(bh, bh_target) / bh_target))
    used = np.zeros(len(models), int)
    covered = np.zeros(seen.shape[1], bool)
    chosen = []
    while True:
        free = [c for c in cands if used[c[0]] < max_pairs_per_image and used[c[1]] < max_pairs_per_image]
        if not free:
            break
        gains = [float((both & ~covered).sum() + redundancy * (both & covered).sum()) / total * q
                 for i, j, ov, bh, both, q in free]
        k = int(np.argmax(gains))
        i, j, ov, bh, both, q = free[k]
        cands.remove(free[k])
        new, again = 100.0 * (both & ~covered).sum() / total, 100.0 * (both & covered).sum() / total
        used[i] += 1
        used[j] += 1
        covered |= both
        chosen.append(PairChoice(i, j, ov, bh, True, f"overlap {ov:.2f}, base/height {bh:.3f}: {new:.0f} % new "
                                                     f"ground, {again:.0f} % seen again, gain {gains[k]:.3f} "
                                                     f"(rank {len(chosen) + 1})"))
    for i, j, ov, bh, both, q in cands:
        full = i if used[i] >= max_pairs_per_image else j
        new = 100.0 * (both & ~covered).sum() / total
        out.append(PairChoice(i, j, ov, bh, False, f"image {full} is already in {max_pairs_per_image} chosen "
                                                   f"pairs (would add {new:.0f} % new ground)"))
    return chosen + out


def _grey(a, valid):
    a = np.asarray(a)
    g = (a if a.ndim == 2 else a.astype(np.float64).mean(axis=0)).astype(np.float64)
    return g if valid is None else np.where(np.asarray(valid, bool), g, np.nan)


def _grid_of(lon, lat, resolution_m, crs, ellipsoid) -> GeoGrid:
    ok = np.isfinite(lon) & np.isfinite(lat)
    crs = crs or utm_crs(float(np.median(lon[ok])), float(np.median(lat[ok])))
    x, y = transform_xy(ellipsoid.crs_2d, crs, lon[ok], lat[ok])
    return GeoGrid.from_bounds((x.min(), y.min(), x.max(), y.max()), resolution_m, crs)


def _stack_weighted_median(H, w):
    """Per-cell weighted median over axis 0 of ``H`` (NaN ignored) with per-layer weights ``w``."""
    order = np.argsort(np.where(np.isfinite(H), H, np.inf), axis=0)
    Hs = np.take_along_axis(H, order, axis=0)
    Ws = np.where(np.isfinite(Hs), np.asarray(w, float)[order], 0.0)
    cw = np.cumsum(Ws, axis=0)
    half = 0.5 * cw[-1]
    k = np.argmax(cw >= half - 1e-12, axis=0)
    med = np.take_along_axis(Hs, k[None], axis=0)[0]
    return np.where(cw[-1] > 0, med, np.nan)


def fuse_dsms(dsms, *, agree_m: float, min_agree: int = 2, weights=None, fill_only=None) -> tuple[GriddedDSM, dict]:
    """Per-cell median of pair DSMs on one grid with the agreement test (module docstring, ``"dsms"``);
    ``weights`` (one per DSM): a weighted median of the agreeing pairs. ``fill_only`` (one bool per DSM): those
    DSMs (short-base pairs, say) are fused apart and give only the cells none of the others has a height on
    (``cells_filled`` in the stats)."""
    if fill_only is not None and any(fill_only) and not all(fill_only):
        main = [k for k, f in enumerate(fill_only) if not f]
        rest = [k for k, f in enumerate(fill_only) if f]
        pick = (lambda ks, w: None if w is None else [w[k] for k in ks])
        a, stats = fuse_dsms([dsms[k] for k in main], agree_m=agree_m, min_agree=min_agree, weights=pick(main, weights))
        b, more = fuse_dsms([dsms[k] for k in rest], agree_m=agree_m, min_agree=min_agree, weights=pick(rest, weights))
        fill = ~np.any([np.isfinite(dsms[k].height) for k in main], axis=0) & np.isfinite(b.height)
        stats = {k: v + more[k] for k, v in stats.items()}
        stats["cells_filled"] = int(fill.sum())
        return GriddedDSM(a.grid, np.where(fill, b.height, a.height), np.where(fill, b.count, a.count),
                          np.where(fill, b.spread, a.spread)), stats
    H = np.stack([d.height for d in dsms])
    C = np.stack([d.count for d in dsms]).astype(np.float64)
    S = np.stack([d.spread for d in dsms])
    n = np.isfinite(H).sum(axis=0)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells: NaN is the answer
        m = np.nanmedian(H, axis=0)
        agree = np.abs(H - m) <= agree_m
        Ha = np.where(agree, H, np.nan)
        med = np.nanmedian(Ha, axis=0) if weights is None else _stack_weighted_median(Ha, weights)
        mad = np.nanmedian(np.abs(Ha - med), axis=0)
        own = np.nanmax(np.where(np.isfinite(H), S, np.nan), axis=0)
    k = agree.sum(axis=0)
    keep = (n == 1) | ((n >= 2) & (k >= max(1, min_agree)))
    height = np.where(keep, med, np.nan)
    count = np.where(keep, np.where(agree, C, 0).sum(axis=0), 0).astype(np.int32)
    spread = np.where(keep, np.where(n == 1, own, mad), np.nan)
    stats = {"cells_two_or_more_pairs": int((n >= 2).sum()), "cells_one_pair": int((n == 1).sum()),
             "cells_rejected_by_agreement": int(((n >= 2) & ~keep).sum())}
    return GriddedDSM(dsms[0].grid, height, count, spread), stats


def _check(images, models, fusion, valids):
    if len(images) != len(models) or len(images) < 2:
        raise ConfigError(f"need two or more images with one model each, got {len(images)} images and "
                          f"{len(models)} models", field="images")
    if fusion is not None and fusion not in FUSION:
        raise ConfigError(f"unknown fusion {fusion!r} (choose from {', '.join(FUSION)})", field="fusion")
    if valids is not None and len(valids) != len(images):
        raise ConfigError("give one valid mask per image (or none)", field="valids")


def _footprint_grid(models, height_m, resolution_m, crs) -> GeoGrid:
    lons, lats = [], []
    for m in models:
        lon, lat = m.footprint(height_m=height_m)
        lons.append(lon), lats.append(lat)
    return _grid_of(np.concatenate(lons), np.concatenate(lats), resolution_m, crs, models[0].ellipsoid)


def _run_pairs(images, models, valids, chosen, satellite, grid, options, progress):
    """Each chosen pair run: (choice, points or DSM, stats) for those that ran; failures as (choice, None, reason)."""
    from .calibrated import RectificationError
    from .epipolar_tiles import EpipolarError
    from .pipeline import pair_points

    runs = []
    for k, c in enumerate(chosen):
        args = (images[c.i], images[c.j], models[c.i], models[c.j])
        va, vb = (None, None) if valids is None else (valids[c.i], valids[c.j])
        try:
            if satellite:
                out, s = satellite_pair_dsm(*args, grid=grid, valid1=va, valid2=vb, **options)
            else:
                out, s = pair_points(*args, valid1=va, valid2=vb, **options)
        except (RectificationError, EpipolarError) as e:
            runs.append((c, None, f"failed: {e}"))
        else:
            runs.append((c, out, {"points": s["points"], "matched_fraction": s["matched_fraction"],
                                  "median_ray_miss_m": s["median_ray_miss_m"],
                                  "disparity_range": s.get("disparity_range"), "cost_volume": s.get("cost_volume")}))
        if progress:
            progress("pairs", k + 1, len(chosen))
    return runs


def _fuse(done, models, satellite, grid, resolution_m, crs, fusion, weighting, agree_m, min_agree):
    """The fused DSM of the pairs that ran (``done``: (choice, points or DSM)), each pair's DSM, the stats."""
    ell = models[0].ellipsoid
    if not satellite:
        lon, lat, h = (np.concatenate([p[q] for _, p in done]) for q in range(3))
        if grid is None:
            res = resolution_m or 2.0 * models[0].gsd_m(height_m=float(np.nanmedian(h)))
            grid = _grid_of(lon, lat, res, crs, ell)
        per_pair = [(c, grid_points(*p[:3], resolution_m=1.0, grid=grid, ellipsoid=ell)) for c, p in done]
    else:
        per_pair = done
    stats = {"weighting": weighting}
    pw = [c.base_to_height ** 2 if weighting == "base_to_height" else 1.0 for c, _ in done]
    if fusion == "points":
        w = np.concatenate([np.full(p[0].shape, wk) for wk, (_, p) in zip(pw, done)])
        dsm = grid_points(lon, lat, h, resolution_m=1.0, grid=grid, ellipsoid=ell,
                          weights=None if weighting == "none" else w)
    else:
        agree = agree_m if agree_m is not None else 2.0 * abs(grid.transform.a)
        dsm, more = fuse_dsms([d for _, d in per_pair], agree_m=agree, min_agree=min_agree,
                              weights=None if weighting == "none" else pw)
        stats.update(more, agree_m=agree)
    return dsm, per_pair, stats


def _pair_rows(choices, runs, per_pair):
    """Every pair's row of the summary: its choice, and for those run their figures (or why they failed)."""
    cells = {id(c): int(np.isfinite(d.height).sum()) for c, d in per_pair}
    ran = {id(c): s for c, _, s in runs}
    rows = []
    for c in choices:
        row = c.as_dict()
        if id(c) in ran:
            s = ran[id(c)]
            row.update(s if isinstance(s, dict) else {"failed": s})
        if id(c) in cells:
            row["cells_with_height"] = cells[id(c)]
        rows.append(row)
    return rows


def _fusion_mode(models, fusion, weighting) -> tuple[bool, str]:
    """Whether the images are satellite ones (not all central projections), and the fusion for them: ``fusion``
    checked, or its default (``"dsms"`` for satellite images, ``"points"`` for frame ones)."""
    from .satellite import is_central

    if weighting not in WEIGHTING:
        raise ConfigError(f"unknown weighting {weighting!r} (choose from {', '.join(WEIGHTING)})", field="weighting")
    satellite = not all(is_central(m) for m in models)
    if fusion is None:
        fusion = "dsms" if satellite else "points"
    if satellite and fusion == "points":
        raise ConfigError("satellite pairs fuse by their DSMs (fusion='dsms'): their tiles are gridded per pair",
                          field="fusion")
    return satellite, fusion


def fused_dsm(images, models, *, valids=None, resolution_m: float | None = None, crs=None, grid=None, dem=None,
              dem_margin_m: float = 5.0, height_m: float | None = None, fusion: str | None = None,
              max_pairs_per_image: int = 2, min_overlap: float = 0.3, base_to_height=(0.05, 1.0),
              agree_m: float | None = None, min_agree: int = 2, weighting: str = "none",
              pair_dsms: list | None = None, ranges: str | None = None, pyramid_factor: int = 4,
              sgm_options=None, progress=None) -> tuple[GriddedDSM, dict]:
    """The DSM of two or more images: pairs chosen, matched and fused (see the module docstring).

    Parameters
    ----------
    images : list of ndarray
        ``(rows, cols)`` or ``(bands, rows, cols)``.
    models : list of geoortho.sensor.SensorModel
        One per image (frame models, or satellite ones: not mixed).
    valids : list of ndarray of bool, optional
    resolution_m, crs, grid :
        The DSM grid: ``grid``, else ``resolution_m`` (default: twice the first image's GSD for frame images, its
        GSD for satellite ones) in ``crs`` (default: the points' UTM zone).
    dem, dem_margin_m :
        Disparity ranges predicted from a DEM (:mod:`~geoortho.stereo.ranges`; satellite pairs: each epipolar
        tile's height range); also the scene height for choosing the pairs.
    height_m : float, optional
        The scene height for choosing the pairs (default: :func:`scene_height`).
    fusion : {'points', 'dsms'}, optional
        Default ``"points"`` for frame images, ``"dsms"`` for satellite ones (the only one they have).
    max_pairs_per_image, min_overlap, base_to_height :
        :func:`select_pairs`.
    agree_m, min_agree :
        The ``"dsms"`` agreement test (default ``agree_m``: twice the cell size).
    weighting : {'base_to_height', 'none'}
        Each pair's points (or DSM) weighted by its base-to-height ratio squared (a height's precision grows with
        it), the cells' heights then weighted medians; or all alike.
    pair_dsms : list, optional
        Each pair's own DSM on the common grid is appended to it (``(PairChoice, GriddedDSM)``).
    ranges, pyramid_factor, sgm_options :
        Each pair's matching (:func:`~geoortho.stereo.pipeline.stereo_dsm`, :func:`satellite_pair_dsm`).
    progress : callable, optional
        ``progress("pairs", done, total)``.

    Returns
    -------
    dsm : GriddedDSM
        Metres above the models' ellipsoid.
    summary : dict
        ``scene_height_m``, ``pairs`` (every pair: overlap, base/height, selected, reason; the run pairs' points,
        matched fraction, cells), the fusion used and its counts.
    """
    from .calibrated import RectificationError

    _check(images, models, fusion, valids)
    satellite, fusion = _fusion_mode(models, fusion, weighting)
    h0 = scene_height(models, dem=dem, height_m=height_m, images=images, valids=valids)
    choices = select_pairs(models, h0, min_overlap=min_overlap, base_to_height=base_to_height,
                           max_pairs_per_image=max_pairs_per_image)
    chosen = [c for c in choices if c.selected]
    if not chosen:
        raise RectificationError("no pair of the images can be matched: " +
                                 "; ".join(f"{c.i}-{c.j}: {c.reason}" for c in choices))
    if satellite and grid is None:
        res = resolution_m or models[0].gsd_m(height_m=h0)
        grid = _footprint_grid([models[k] for c in chosen for k in (c.i, c.j)], h0, res, crs)
    options = {"dem": dem, "dem_margin_m": dem_margin_m, "ranges": ranges, "pyramid_factor": pyramid_factor,
               "sgm_options": sgm_options}
    runs = _run_pairs(images, models, valids, chosen, satellite, grid, options, progress)
    done = [(c, out) for c, out, _ in runs if out is not None]
    if not done:
        raise RectificationError("no chosen pair could be matched: " +
                                 "; ".join(f"{c.i}-{c.j}: {s}" for c, _, s in runs))
    dsm, per_pair, stats = _fuse(done, models, satellite, grid, resolution_m, crs, fusion, weighting, agree_m,
                                 min_agree)
    if pair_dsms is not None:
        pair_dsms.extend(per_pair)
    pairs = _pair_rows(choices, runs, per_pair)
    summary = {"images": len(images), "scene_height_m": h0, "satellite": satellite, "fusion": fusion, **stats,
               "pairs": pairs, "pairs_used": len(done), "cells": int(dsm.height.size),
               "cells_with_height": int(np.isfinite(dsm.height).sum()),
               "resolution_m": float(abs(dsm.grid.transform.a)),
               "points": int(dsm.count.sum())}
    return dsm, summary


def satellite_pair_dsm(image1, image2, model1, model2, *, dem=None, dem_margin_m: float = 5.0,
                       ranges: str | None = None, pyramid_factor: int = 4, sgm_options=None, **options):
    """A satellite pair's DSM (:func:`~geoortho.stereo.satellite.satellite_dsm`) with its disparity ranges as
    ``ranges`` says: each epipolar tile's from its tie points' heights (``"full"``, the default without ``dem``), from
    the DEM's heights (``"dem"``, the default with it: :func:`~geoortho.stereo.ranges.dem_epipolar_tiles`), or per
    block inside the tile from the tile reduced ``pyramid_factor`` times (``"pyramid"``; the tiles' heights from the
    DEM when one is given). ``options``: :func:`~geoortho.stereo.satellite.satellite_dsm`'s (``tiles`` given are
    used unless the DEM gives them)."""
    from .pipeline import _ranges
    from .satellite import satellite_dsm

    ranges = _ranges(ranges, dem)
    v1, v2 = options.pop("valid1", None), options.pop("valid2", None)
    tiles, extra = options.pop("tiles", None), {}
    if dem is not None and ranges != "full":  # each tile's heights from the DEM (ranges.py)
        from .ranges import dem_epipolar_tiles

        tiles = dem_epipolar_tiles(image1, image2, model1, model2, dem, valid1=v1, valid2=v2, margin_m=dem_margin_m)
        extra["tile_heights_from_dem_m"] = [list(t.heights) for t in tiles]
    dsm, summary = satellite_dsm(image1, image2, model1, model2, valid1=v1, valid2=v2, tiles=tiles,
                                 ranges="pyramid" if ranges == "pyramid" else "full", pyramid_factor=pyramid_factor,
                                 sgm_options=sgm_options, **options)
    return dsm, {**summary, **extra, "cost": (sgm_options or {}).get("cost", "census")}
