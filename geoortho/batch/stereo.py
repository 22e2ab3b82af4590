"""The batch job's DSM stage: a DSM from the job's own images, between the adjustment and the orthos.

With ``dsm.enabled`` the graph gains one task per stereo pair and one fusion task (stage ``dsm``):

* **pairs**: listed in the job (``dsm.pairs``: pairs of image paths or names) or chosen as ``geoortho stereo``
  chooses them (:func:`auto_pairs`: :func:`geoortho.stereo.fusion.select_pairs` on the images' models, greedily by
  the ground each pair adds times its base-to-height ratio, at most ``dsm.max_pairs_per_image`` per image, overlaps
  of at least ``dsm.min_overlap``, base-to-height ratios of at least ``dsm.min_base_to_height``);
* **a pair task** (:func:`pair_dsm`) makes the pair's DSM with the adjusted models when the job adjusts
  (:func:`geoortho.stereo.pipeline.stereo_dsm` for frame pairs, :func:`geoortho.stereo.satellite.satellite_dsm` for
  pushbroom and RPC pairs), gridded on the job's CRS at ``dsm.res`` (default twice the output pixel) on the lattice
  of multiples of the cell size, so every pair's cells coincide; ``OUTDIR/dsm/pairs/A__B.tif``; its disparity
  ranges as ``dsm.ranges`` says (``auto``: from the job's DEM, per block, when ``terrain.dem`` names one, else the
  tie points' range; ``pyramid``: from a coarser level of the pair), its cost ``dsm.cost``;
* **the fusion task** (:func:`fuse_dsm`) takes the per-cell median of the pairs' heights with the agreement test of
  :func:`geoortho.stereo.fusion.fuse_dsms` (pairs within ``dsm.agree_m`` of the median kept; two must agree where two
  or more have a height), onto one grid covering the pairs and the plan's footprints: ``OUTDIR/dsm/dsm.tif``
  (bands ``height_ellipsoid_m``, NaN where no pair matched; ``count``, the points; ``spread_m``; ``pairs``, the
  pairs with a height; ``terrain_fill``, where the terrain below comes from), and, for the orthos and the seams,
  ``OUTDIR/dsm/terrain.tif``: the same heights with every hole filled, from its lower side inside the data, by the
  ground's trend outside (:func:`fill_holes`).

The orthos then use ``terrain.tif`` as their terrain (with ``dsm.ortho_terrain``, the default), so
``ortho.occlusion: mask`` and ``ortho.quality: true`` make true orthos on the images' own DSM, and the mosaic
uses their quality layers. Task keys follow the other stages: a pair task's key is its images' and models'
identity, the grid and the DSM options, and the adjustment's key; the fusion's the pairs' keys; every ortho waits
for the fusion, so a new ``dsm.res`` reruns the DSM and everything after it, nothing before.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import GeoorthoError



class StereoStageError(GeoorthoError):
    """The DSM stage cannot make a DSM (no pair matched)."""


@dataclass(frozen=True)
class DSMStage:
    """What the rest of the graph needs of the DSM stage: the fusion task's key and the terrain it writes."""

    key: str
    dsm: str
    terrain_file: str
    for_ortho: bool

    @property
    def terrain(self) -> dict:
        """The orthos' terrain (the job's ``terrain`` section's keys) when they use the stereo DSM."""
        return {"dem": self.terrain_file, "dem_vertical": "ellipsoid", "geoid_grid": None, "height_m": None,
                "dsm": None}


# --- the job file ----------------------------------------------------------------------------------------------------

def _match_image(entry: str, folder: str, images) -> list:
    full = os.path.normpath(os.path.join(folder, os.path.expanduser(os.path.expandvars(entry))))
    hits = [i for i in images if i == full]
    if not hits:
        hits = [i for i in images if os.path.basename(i) == entry
                or os.path.splitext(os.path.basename(i))[0] == entry]
    return hits


def resolve_pairs(pairs, folder: str, images) -> tuple[list, list]:
    """``dsm.pairs`` as index pairs into ``images``; and the errors (one line each, naming the key)."""
    out, errors = [], []
    for k, pair in enumerate(pairs):
        idx = []
        for n, entry in enumerate(pair):
            hits = _match_image(entry, folder, images)
            if len(hits) != 1:
                what = "names no image of the job" if not hits else f"names {len(hits)} images of the job"
                errors.append(f"dsm.pairs.{k}.{n}: {entry!r} {what}")
            else:
                idx.append(images.index(hits[0]))
        if len(idx) == 2:
            if idx[0] == idx[1]:
                errors.append(f"dsm.pairs.{k}: a pair of the same image ({os.path.basename(images[idx[0]])})")
            else:
                out.append(tuple(idx))
    return out, errors


def job_errors(settings: dict, folder: str, images) -> list[str]:
    """The DSM section's errors beyond the schema's (see :func:`resolve_pairs`)."""
    d = settings["dsm"]
    if not d["enabled"]:
        return []
    if len(images) < 2:
        return ["dsm: a DSM needs at least two images"]
    if d["pairs"] == "auto":
        return []
    return resolve_pairs(d["pairs"], folder, list(images))[1]


# --- the pairs ---------------------------------------------------------------------------------------------------

def auto_pairs(models, ground=None, *, images=None, max_pairs_per_image: int = 2, min_overlap: float = 0.3,
               min_base_to_height: float = 0.05):
    """The pairs ``geoortho stereo`` would choose for these models (:func:`geoortho.stereo.fusion.select_pairs` at
    the scene height where the models' centre rays meet ``ground``, the job's terrain, or without it from the tie
    points of ``images``: :func:`~geoortho.stereo.fusion.scene_height`): index pairs ``(i, j)`` in the order chosen,
    and every pair's choice as JSON (overlap, base/height, why chosen or not)."""
    from ..stereo.fusion import scene_height, select_pairs

    h0 = scene_height(models, dem=ground, images=images)
    choices = select_pairs(models, h0, min_overlap=min_overlap, max_pairs_per_image=max_pairs_per_image,
                           base_to_height=(min_base_to_height, 1.0))
    return [(c.i, c.j) for c in choices if c.selected], {"scene_height_m": h0,
                                                        "pairs": [c.as_dict() for c in choices]}


def stage_options(section: dict, res: float, terrain: dict | None = None) -> dict:
    """What the pair and fusion tasks take of the job's ``dsm`` section (``res``: the cell size decided; ``terrain``:
    the job's, which decides ``ranges: auto``)."""
    ranges = section["ranges"]
    if ranges == "auto":
        ranges = "dem" if (terrain or {}).get("dem") else "full"
    return {"res": float(res), "refine": section["refine"], "margin_px": section["disparity_margin_px"],
            "agree_m": section["agree_m"], "fill_base_to_height": section["fill_base_to_height"], "ranges": ranges,
            "dem_margin_m": float(section["dem_margin_m"]), "pyramid_factor": int(section["pyramid_factor"]),
            "cost": section["cost"]}


def pair_name(image1: str, image2: str) -> str:
    stem = (lambda p: os.path.splitext(os.path.basename(p))[0])
    return f"{stem(image1)}__{stem(image2)}"


def dsm_tasks(tasks: list, job, plan, out: dict, adjust_key, *, version: str, cores: int) -> DSMStage | None:
    """The pair tasks and the fusion task, appended to ``tasks``; the stage for the orthos (None without pairs).

    A job whose auto-chosen pairs are none (no two footprints overlap enough) has no DSM stage: its orthos use the
    job's terrain, as the dry run shows.
    """
    from .graph import Task
    from .journal import task_key

    from .tasks import _model_for, _registry, _terrain

    s = job.settings
    d = s["dsm"]
    images = [im.image for im in plan.images]
    choice = None
    if d["pairs"] == "auto":
        registry = _registry()
        models = [_model_for(im.image, im.model, s["sensor"], registry) for im in plan.images]
        pairs, choice = auto_pairs(models, _terrain(s["terrain"]), max_pairs_per_image=d["max_pairs_per_image"],
                                   min_overlap=d["min_overlap"], min_base_to_height=d["min_base_to_height"])
        for c in choice["pairs"]:
            c["images"] = [os.path.basename(images[k]) for k in c["images"]]
    else:
        pairs = resolve_pairs(d["pairs"], job.folder, images)[0]
    if not pairs:
        return None
    folder = os.path.join(out["root"], "dsm")
    res = float(d["res"] or 2.0 * plan.res)
    deps = (adjust_key,) if adjust_key else ()
    options = stage_options(d, res, s["terrain"])
    terrain = s["terrain"] if options["ranges"] == "dem" else None  # the DEM's ranges: the pairs open it
    dem_files = [] if terrain is None else [*_terrain_files(terrain)]
    pair_keys = []
    for i, j in pairs:
        a, b = plan.images[i], plan.images[j]
        name = pair_name(a.image, b.image)
        kw = dict(images=[a.image, b.image], models=[a.model, b.model], sensor=s["sensor"], crs=plan.crs,
                  out=os.path.join(folder, "pairs", f"{name}.tif"), options=options, terrain=terrain)
        key = task_key("dsm", name, options=kw, inputs=[a.image, b.image, a.model, b.model, *dem_files], deps=deps,
                       version=version)
        tasks.append(Task(key, "dsm", name, "dsm_pair", kw, deps, threads=cores, summary=False))
        pair_keys.append(key)
    dsm_path, terrain_path = os.path.join(folder, "dsm.tif"), os.path.join(folder, "terrain.tif")
    kw = dict(out=dsm_path, terrain_out=terrain_path, crs=plan.crs, res=res, bounds=list(plan.bounds),
              options=options, choice=choice)
    key = task_key("dsm", "fusion", options=kw, deps=pair_keys, version=version)
    tasks.append(Task(key, "dsm", "fusion", "dsm_fuse", kw, tuple(pair_keys), threads=1))
    return DSMStage(key=key, dsm=dsm_path, terrain_file=terrain_path, for_ortho=bool(d["ortho_terrain"]))


def _terrain_files(terrain: dict) -> list:
    dem = terrain.get("dem")
    return ([dem] if isinstance(dem, str) else list(dem or [])) + [terrain.get("geoid_grid")]


# --- the pure core: fusion and hole filling ------------------------------------------------------------------------

#: Codes of the DSM's ``terrain_fill`` band: where the orthos' terrain (``terrain.tif``) comes from.
MEASURED, HOLE_FILLED, EXTRAPOLATED = 0, 1, 2


def _ground_trend(h, valid, *, iterations: int = 4, above_m: float = 0.5):
    """A quadratic surface through the DSM's ground (cells more than ``above_m`` above the fit dropped at each
    iteration: roofs and trees), evaluated on the whole grid."""
    rows, cols = h.shape
    yy, xx = np.mgrid[0:rows, 0:cols]
    u, v = xx / max(cols - 1, 1) - 0.5, yy / max(rows - 1, 1) - 0.5
    design = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)
    idx = np.flatnonzero(valid)
    if idx.size > 20000:
        idx = idx[np.linspace(0, idx.size - 1, 20000).astype(int)]
    a, z = design.reshape(-1, 6)[idx], h.ravel()[idx]
    keep = np.ones(idx.size, bool)
    for _ in range(iterations):
        coef, *_ = np.linalg.lstsq(a[keep], z[keep], rcond=None)
        keep = z - a @ coef <= above_m
        if keep.sum() < 6:
            break
    return design @ coef


def fill_holes(height, *, ground_band_m: float = 0.5, ground_percentile: float = 10.0, decay_cells: float = 10.0):
    """``height`` with every NaN cell filled, for a terrain the orthos can use (the DSM itself keeps its holes);
    returns the filled heights and a code per cell (:data:`MEASURED`, :data:`HOLE_FILLED`, :data:`EXTRAPOLATED`).

    A hole inside the data (most are the ground one view of a pair does not see, beside a building) is filled from
    its lower side: each cell takes the nearest of the hole's bordering cells that are within ``ground_band_m`` of
    their ``ground_percentile``, so a hole between a roof and the street is street, not roof. Outside the data (holes
    touching the grid's edge: ground no pair sees) the heights are extrapolated: a quadratic trend of the DSM's
    ground plus the nearest measured cell's difference from it, fading over ``decay_cells``.
    """
    from scipy import ndimage

    h = np.array(height, np.float64)
    hole = ~np.isfinite(h)
    code = np.where(hole, EXTRAPOLATED, MEASURED).astype(np.uint8)
    if not hole.any():
        return h, code
    if hole.sum() > hole.size - 6:
        raise StereoStageError("the DSM has too few heights to fill from")
    labels, _ = ndimage.label(hole)
    edge = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])).tolist())
    for k, sl in enumerate(ndimage.find_objects(labels), 1):
        if k in edge:
            continue
        sl = tuple(slice(max(s.start - 1, 0), s.stop + 1) for s in sl)
        comp = labels[sl] == k
        ring = ndimage.binary_dilation(comp, structure=np.ones((3, 3), bool)) & ~hole[sl]
        ground = ring & (h[sl] <= np.percentile(h[sl][ring], ground_percentile) + ground_band_m)
        _, (r, c) = ndimage.distance_transform_edt(~ground, return_indices=True)
        h[sl][comp] = h[sl][r, c][comp]
        code[sl][comp] = HOLE_FILLED
    rest = ~np.isfinite(h)
    if rest.any():
        trend = _ground_trend(h, ~hole)
        dist, (r, c) = ndimage.distance_transform_edt(rest, return_indices=True)
        h[rest] = (trend + (h[r, c] - trend[r, c]) * np.exp(-dist / decay_cells))[rest]
    return h, code


# --- the tasks (in Dask workers) -----------------------------------------------------------------------------------

def read_image(path):
    """An image's pixels and where it has them (its dataset mask), without a georeference warning."""
    from ..raster import open_ungeoreferenced

    with open_ungeoreferenced(path) as src:
        return src.read(), src.dataset_mask() > 0


def _summary(summary: dict) -> dict:
    """The pair's figures worth journalling (JSON numbers only)."""
    keep = ("points", "cells", "cells_with_height", "matched_fraction", "median_ray_miss_m", "resolution_m",
            "disparity_range", "tie_disparity_range", "tiles", "stated_vertical_max_px", "ranges", "cost",
            "cost_volume", "match_s")
    out = {k: summary[k] for k in keep if k in summary}
    vd = (summary.get("rectification") or {}).get("vertical_disparity") or {}
    if vd:
        out["vertical_disparity"] = {k: vd[k] for k in ("median_abs_px", "p95_abs_px") if k in vd}
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


def pair_dsm(*, images, models, sensor, crs, out, options, terrain=None, threads=None, deps=()):
    """One pair's DSM (with the adjusted models when the job adjusts) on the job's CRS and the cell lattice, its
    disparity ranges as ``options["ranges"]`` says (``dem``: from ``terrain``, the job's, opened here).

    A pair the stereo chain cannot match (too few tie points, no stereo base) is a result without a DSM and its
    reason (the fusion uses the other pairs), not a stopped job."""
    from ..crs import as_crs
    from ..errors import ConfigError
    from ..stereo.calibrated import RectificationError
    from ..stereo.epipolar_tiles import EpipolarError
    from ..stereo.fusion import satellite_pair_dsm
    from ..stereo.pipeline import stereo_dsm
    from ..stereo.satellite import is_central
    from .tasks import _model_for, _terrain

    adjusted = next((d["models"] for d in deps if isinstance(d, dict) and d.get("models")), {})
    ms = [_model_for(im, adjusted.get(im, m), sensor) for im, m in zip(images, models)]
    (d1, v1), (d2, v2) = read_image(images[0]), read_image(images[1])
    run = stereo_dsm if all(is_central(m) for m in ms) else satellite_pair_dsm
    ranges = options.get("ranges", "full")
    try:
        extra = {"margin_px": options["margin_px"]} if run is stereo_dsm else {}
        dsm, summary = run(d1, d2, *ms, resolution_m=options["res"], crs=as_crs(crs), valid1=v1, valid2=v2,
                           refine=options["refine"], ranges=ranges, pyramid_factor=options.get("pyramid_factor", 4),
                           dem=_terrain(terrain) if ranges == "dem" else None,
                           dem_margin_m=options.get("dem_margin_m", 5.0),
                           sgm_options={"cost": options.get("cost", "census")}, **extra)
    except (RectificationError, EpipolarError, ConfigError) as exc:  # a pair that does not match: not bad input
        if isinstance(exc, ConfigError) and exc.field != "points":
            raise
        return {"outputs": [], "path": None, "images": list(images), "failed": exc.one_line()}
    from ..stereo.dsmfile import write_dsm
    from ..stereo.fusion import pair_geometry

    write_dsm(out, dsm.grid, {"height_ellipsoid_m": dsm.height, "count": dsm.count, "spread_m": dsm.spread})
    _, bh = pair_geometry(*ms, float(np.nanmedian(dsm.height)))  # at the pair's own heights (for the fusion)
    return {"outputs": [out], "path": out, "images": list(images), "summary": _summary(summary),
            "base_to_height": None if not np.isfinite(bh) else float(bh)}


def _fusion_grid(pair_paths, crs, res, bounds):
    """One grid on the cell lattice covering every pair's DSM and the plan's footprints (plus two cells)."""
    import rasterio

    from ..crs import as_crs
    from ..grid import GeoGrid

    b = [bounds[0] - 2 * res, bounds[1] - 2 * res, bounds[2] + 2 * res, bounds[3] + 2 * res]
    for p in pair_paths:
        with rasterio.open(p) as ds:
            pb = ds.bounds
        b = [min(b[0], pb.left), min(b[1], pb.bottom), max(b[2], pb.right), max(b[3], pb.top)]
    return GeoGrid.from_bounds(b, res, as_crs(crs))


def _on_grid(path, grid):
    """A pair DSM's bands pasted onto ``grid`` (same lattice: whole-cell offsets)."""
    import rasterio

    with rasterio.open(path) as ds:
        data = ds.read().astype(np.float64)
        t = ds.transform
    c0 = int(round((t.c - grid.transform.c) / grid.transform.a))
    r0 = int(round((t.f - grid.transform.f) / grid.transform.e))
    full = np.full((3, *grid.shape), np.nan)
    full[1] = 0
    rows, cols = data.shape[1:]
    full[:, r0:r0 + rows, c0:c0 + cols] = data
    return full


def fuse_dsm(*, out, terrain_out, crs, res, bounds, options, choice=None, threads=None, deps=()):
    """The pairs' DSMs fused (:func:`geoortho.stereo.fusion.fuse_dsms`: the per-cell median with the agreement
    test) into ``out`` and, holes filled (:func:`fill_holes`), ``terrain_out``; ``choice``: how the pairs were
    chosen (for the report)."""
    from ..atomic import output_set

    done = [d for d in deps if d.get("path")]
    failed = {os.path.basename(d["images"][0]) + " + " + os.path.basename(d["images"][1]): d["failed"]
              for d in deps if d.get("failed")}
    if not done:
        raise StereoStageError("no stereo pair gave a DSM: " + "; ".join(f"{k}: {v}" for k, v in failed.items()),
                               field="dsm.pairs")
    from ..stereo.dsm import GriddedDSM
    from ..stereo.fusion import fuse_dsms

    grid = _fusion_grid([d["path"] for d in done], crs, res, bounds)
    layers = [_on_grid(d["path"], grid) for d in done]
    short = options.get("fill_base_to_height")  # pairs with a shorter base only fill what the others leave empty
    fill_only = [bool(short) and d.get("base_to_height") is not None and d["base_to_height"] < short for d in done]
    dsm, stats = fuse_dsms([GriddedDSM(grid, a[0], a[1], a[2]) for a in layers], agree_m=options["agree_m"] or 2 * res,
                           fill_only=fill_only)
    n_pairs = np.sum([np.isfinite(a[0]) for a in layers], axis=0)
    terrain, code = fill_holes(dsm.height)
    with output_set():
        from ..stereo.dsmfile import write_dsm

        write_dsm(out, grid, {"height_ellipsoid_m": dsm.height, "count": dsm.count, "spread_m": dsm.spread,
                              "pairs": n_pairs, "terrain_fill": code})
        write_dsm(terrain_out, grid, {"height_ellipsoid_m": terrain})
    valid = np.isfinite(dsm.height)
    from .report import stac_item

    pairs_used = {os.path.basename(d["images"][0]) + " + " + os.path.basename(d["images"][1]): d.get("summary", {})
                  for d in done}
    return {"outputs": [out, terrain_out], "dsm": out, "terrain": terrain_out, "pairs": len(done),
            "failed": failed, "choice": choice, **stats, "shape": list(grid.shape), "res": float(res),
            "cells_with_height": int(valid.sum()), "cells": int(valid.size),
            "cells_extrapolated": int((code == EXTRAPOLATED).sum()),
            "median_spread_m": float(np.nanmedian(dsm.spread)) if valid.any() else None,
            "layers": layer_summary(dsm.height, dsm.count, dsm.spread, n_pairs, code), "pairs_used": pairs_used,
            "stac": stac_item(out, "dsm", media_type="image/tiff; application=geotiff", properties={
                "title": "DSM from the job's stereo pairs",
                "description": f"{len(done)} pairs fused; band 1 heights in metres above the ellipsoid (NaN: no "
                               "pair matched), then count, spread_m, pairs, terrain_fill"})}


def layer_summary(height, count, spread, n_pairs, code) -> dict:
    """The fused DSM's layers in figures (for the report): completeness (cells with a height, of the grid and of
    the cells inside the data, i.e. not extrapolated), the count and spread layers' median and p90 over the cells
    with a height, the cells per number of pairs, the heights' 5-95 % range."""
    valid = np.isfinite(height)
    inside = code != EXTRAPOLATED
    out = {"cells": int(valid.size), "cells_with_height": int(valid.sum()),
           "completeness": float(valid.mean()) if valid.size else 0.0,
           "completeness_inside_data": float(valid.sum() / max(1, inside.sum())),
           "cells_hole_filled": int((code == HOLE_FILLED).sum())}
    if not valid.any():
        return out
    pq = (lambda a: [float(np.median(a[valid])), float(np.percentile(a[valid], 90))])
    k = np.asarray(n_pairs)[valid].astype(int)
    out.update({"count_median_p90": pq(np.asarray(count, float)), "spread_m_median_p90": pq(np.asarray(spread, float)),
                "cells_by_pairs": {str(n): int((k == n).sum()) for n in np.unique(k)},
                "height_m_p5_p95": [float(np.percentile(height[valid], 5)), float(np.percentile(height[valid], 95))]})
    return out


TASKS = {"dsm_pair": pair_dsm, "dsm_fuse": fuse_dsm}
