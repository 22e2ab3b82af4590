"""The demo's DSM step: a DSM made from the demo's own images, and true orthos on it, measured against the truth.

:func:`stereo_step` runs the batch job's DSM stage in this process (:mod:`geoortho.batch.stereo`: the same pairs,
the same pair and fusion functions, on the scene's files), then:

* the DSM against the renderer's true DSM (:func:`dsm_against_truth`): median and 90th percentile of ``|dh|`` on
  open ground (cells more than 2 m from a building), the completeness there (cells with a height among those both
  images of a pair see, :func:`pair_coverage`), and the mean distance of its building edges from the true ones;
* each image orthorectified with ``occlusion="mask"`` on that DSM (holes filled: ``stereo/terrain.tif``), against
  the true orthophoto (the demo's windows, hidden ground excluded) and the renderer's visibility (ghost pixels),
  beside the same true ortho on the true DSM (the demo's ``true_orthos/``); both where the stereo terrain is not
  extrapolated (ground no pair sees has no stereo heights: :func:`extrapolated_on`).

The marks (:data:`MAX_OPEN_GROUND_DH_GSD`, ...) fail the demo, as its other figures do.
"""

from __future__ import annotations

import time

import numpy as np

#: Marks of the DSM step: the DSM's median |dh| on open ground (GSDs), its completeness there, the true orthos on
#: it (worst ortho's RMS misregistration, px) and the ghost pixels they keep (share of the plain orthos').
MAX_OPEN_GROUND_DH_GSD = 0.5
MIN_COMPLETENESS = 0.8
MAX_STEREO_ORTHO_RMS_PX = 0.2
MAX_STEREO_GHOST_SHARE = 0.6


def pair_coverage(grid, terrain, pairs) -> np.ndarray:
    """Cells of ``grid`` whose true ground point both models of some pair see inside their images.

    ``pairs``: ``[(model1, model2), ...]``; ``terrain``: the scene's :class:`~geoortho.synthetic.terrain.Terrain`.
    """
    from scipy.ndimage import map_coordinates

    from ..crs import transform_xy

    x, y = grid.xy()
    r, c = terrain.grid.rowcol(x, y)
    h = map_coordinates(terrain.dsm, [r - 0.5, c - 0.5], order=1, mode="nearest")
    out = np.zeros(grid.shape, bool)
    for pair in pairs:
        lon, lat = transform_xy(grid.crs, pair[0].ellipsoid.crs_2d, x.ravel(), y.ravel())
        seen = np.ones(x.size, bool)
        for m in pair:
            col, row = m.ground_to_image(lon, lat, h.ravel())
            seen &= (col >= 0) & (col < m.width) & (row >= 0) & (row < m.height)
        out |= seen.reshape(grid.shape)
    return out


def _edge_distance_m(height, grid, terrain) -> float:
    """Mean distance (m) of the DSM's building edges (cells over 1.5 m above the true bare earth beside cells that
    are not) from the true footprints' edges."""
    from scipy.ndimage import binary_erosion, distance_transform_edt, map_coordinates

    x, y = grid.xy()
    r, c = terrain.grid.rowcol(x, y)
    dtm = map_coordinates(terrain.dtm, [r - 0.5, c - 0.5], order=1, mode="nearest")
    known = np.isfinite(height)
    est = known & (np.where(known, height, -np.inf) - dtm > 1.5)
    true = terrain.building_mask_on(grid)
    est_edge = est & ~binary_erosion(est) & binary_erosion(known)
    true_edge = true & ~binary_erosion(true)
    if not est_edge.any() or not true_edge.any():
        return float("nan")
    return float((distance_transform_edt(~true_edge) * grid.transform.a)[est_edge].mean())


def dsm_against_truth(height, grid, terrain, *, covered=None, margin_m: float = 2.0) -> dict:
    """A DSM (``height`` on ``grid``, NaN holes) against the scene's true DSM (bilinear at the cells' centres).

    Returns ``median_abs_dh_m``, ``p90_abs_dh_m``, ``median_dh_m`` over the open ground (cells more than
    ``margin_m`` from a building) with a height, ``completeness`` (their share of the open ground in ``covered``,
    default the whole grid), ``cells`` compared and ``edge_distance_m``.
    """
    from scipy.ndimage import binary_dilation, map_coordinates

    x, y = grid.xy()
    r, c = terrain.grid.rowcol(x, y)
    truth = map_coordinates(terrain.dsm, [r - 0.5, c - 0.5], order=1, mode="nearest")
    near = binary_dilation(terrain.building_mask_on(grid), iterations=max(1, int(round(margin_m / grid.transform.a))))
    inside = np.ones(grid.shape, bool) if covered is None else covered
    open_ground = ~near & inside
    ok = np.isfinite(height) & open_ground
    dh = (np.asarray(height) - truth)[ok]
    if dh.size == 0:
        return {"cells": 0, "completeness": 0.0, "median_abs_dh_m": float("nan"), "p90_abs_dh_m": float("nan"),
                "median_dh_m": float("nan"), "edge_distance_m": float("nan")}
    return {"cells": int(ok.sum()), "completeness": float(ok.sum() / max(open_ground.sum(), 1)),
            "median_abs_dh_m": float(np.median(np.abs(dh))), "p90_abs_dh_m": float(np.percentile(np.abs(dh), 90)),
            "median_dh_m": float(np.median(dh)), "edge_distance_m": _edge_distance_m(height, grid, terrain)}


def _scene_pairs(paths, registry, cfg):
    """The scene's images, models, a batch plan of them and the DSM stage's auto pairs (``dsm.pairs: auto``: the
    scene height from the tie points, as ``geoortho stereo`` without a DEM)."""
    from ..batch.plan import plan_models
    from ..batch.stereo import read_image, auto_pairs
    from ..dem import ConstantHeight

    images = [str(p) for p in paths["images"].values()]
    models = [registry.open_sensor(p) for p in images]
    pixels = [read_image(p) for p in images]
    pairs, choice = auto_pairs(models, images=[d for d, _ in pixels])
    plan = plan_models(images, models, [None] * len(images), ConstantHeight(choice["scene_height_m"]), crs=cfg.crs,
                       res=cfg.gsd_m)
    return images, models, plan, pairs


def _make_dsm(images, plan, pairs, folder, res_m):
    """The DSM stage's own tasks, in this process: one DSM per pair, then their fusion."""
    from ..batch.schema import defaults
    from ..batch.stereo import fuse_dsm, pair_dsm, pair_name, stage_options

    crs = plan.crs
    options = stage_options(defaults()["dsm"], res_m)
    done = []
    for i, j in pairs:
        out = folder / "pairs" / f"{pair_name(images[i], images[j])}.tif"
        done.append(pair_dsm(images=[images[i], images[j]], models=[None, None], sensor=None, crs=crs,
                             out=str(out), options=options))
    return done, fuse_dsm(out=str(folder / "dsm.tif"), terrain_out=str(folder / "terrain.tif"), crs=crs, res=res_m,
                          bounds=list(plan.bounds), options=options, deps=done)


def stereo_step(scene, paths, cfg, out, res, echo, *, read, check_ortho, ghost_pixels, step: str) -> None:
    """The demo's DSM step (see the module docstring); figures into ``res.stereo``, misses into ``res.problems``.

    ``read``, ``check_ortho`` ((name, path, excluded pixels) -> misregistration dict) and ``ghost_pixels`` are the
    demo's own measures."""
    import rasterio

    import geoortho

    from ..grid import GeoGrid

    t0 = time.perf_counter()
    registry = geoortho.load_plugins()
    images, models, plan, pairs = _scene_pairs(paths, registry, cfg)
    if not pairs:
        echo(f"{step} DSM from the images skipped (no two images overlap enough)")
        return
    res_m = 2.0 * cfg.gsd_m
    echo(f"{step} a DSM from the images themselves ({len(pairs)} stereo pairs, census + SGM, fused at {res_m:g} m), "
         "and true orthos on it")
    folder = out / "stereo"
    _, fused = _make_dsm(images, plan, pairs, folder, res_m)
    with rasterio.open(fused["dsm"]) as ds:
        height = ds.read(1).astype(np.float64)
        grid = GeoGrid(ds.crs, ds.transform, (ds.height, ds.width))
    covered = pair_coverage(grid, scene.terrain, [(models[i], models[j]) for i, j in pairs])
    d = dsm_against_truth(height, grid, scene.terrain, covered=covered)
    res.stereo = {"pairs": [[images[i], images[j]] for i, j in pairs], "dsm": fused["dsm"],
                  "terrain": fused["terrain"], "res_m": res_m, "against_truth": d}
    echo(f"      DSM against the true DSM: median |dh| {d['median_abs_dh_m']:.3f} m on open ground "
         f"({d['median_abs_dh_m'] / cfg.gsd_m:.2f} GSD), p90 {d['p90_abs_dh_m']:.3f} m, completeness "
         f"{d['completeness']:.1%}, building edges {d['edge_distance_m']:.2f} m from the true ones")
    if not d["median_abs_dh_m"] <= MAX_OPEN_GROUND_DH_GSD * cfg.gsd_m:
        res.problems.append(f"stereo DSM: median |dh| {d['median_abs_dh_m']:.3f} m on open ground (mark: <= "
                            f"{MAX_OPEN_GROUND_DH_GSD} GSD = {MAX_OPEN_GROUND_DH_GSD * cfg.gsd_m:g} m)")
    if not d["completeness"] >= MIN_COMPLETENESS:
        res.problems.append(f"stereo DSM: completeness {d['completeness']:.1%} on open ground (mark: >= "
                            f"{MIN_COMPLETENESS:.0%})")
    _stereo_orthos(scene, paths, cfg, out, res, echo, fused, registry, read=read,
                   check_ortho=check_ortho, ghost_pixels=ghost_pixels)
    res.seconds["stereo"] = time.perf_counter() - t0


def extrapolated_on(grid, dsm_path) -> np.ndarray:
    """Pixels of ``grid`` where the DSM stage's terrain is extrapolated (its ``terrain_fill`` band, nearest cell)."""
    import rasterio

    from ..batch.stereo import EXTRAPOLATED

    with rasterio.open(dsm_path) as ds:
        code = ds.read(ds.descriptions.index("terrain_fill") + 1)
        t = ds.transform
    x, y = grid.xy()
    c = np.floor((x.ravel() - t.c) / t.a).astype(np.int64)
    r = np.floor((y.ravel() - t.f) / t.e).astype(np.int64)
    inside = (r >= 0) & (r < code.shape[0]) & (c >= 0) & (c < code.shape[1])
    out = np.ones(x.size, bool)
    out[inside] = code[r[inside], c[inside]] == EXTRAPOLATED
    return out.reshape(grid.shape)


def _stereo_orthos(scene, paths, cfg, out, res, echo, fused, registry, *, read, check_ortho, ghost_pixels):
    """Each image as a true ortho on the stereo DSM, against the truth, beside the true ortho on the true DSM
    (both where the stereo terrain is not extrapolated: ground some pair sees, and holes inside it)."""
    import geoortho

    folder = out / "stereo" / "true_orthos"
    folder.mkdir(parents=True, exist_ok=True)
    surface = scene.terrain.surface()
    rows, ghosts = {}, {"plain_px": 0, "masked_px": 0, "true_dsm_px": 0}
    for name, image in paths["images"].items():
        op = folder / f"{name}.tif"
        plain = read(out / "orthos" / f"{name}.tif")
        geoortho.orthorectify(image, op, dem=fused["terrain"], dem_vertical="ellipsoid", grid=plain[2],
                              resampling="bilinear", registry=registry, occlusion="mask",
                              quality=folder / f"{name}.quality.tif", overwrite=True)
        far = extrapolated_on(plain[2], fused["dsm"])
        m = check_ortho(name, op, far)
        ref_path = out / "true_orthos" / f"{name}.tif"
        ref = check_ortho(name, ref_path, far)
        kept = [(d, v & ~far, g) for d, v, g in (plain, read(op), read(ref_path))]
        g = ghost_pixels(scene.truth_models[name], surface, kept[0], kept[1])
        ghosts["true_dsm_px"] += ghost_pixels(scene.truth_models[name], surface, kept[0], kept[2])["masked_px"]
        ghosts["plain_px"] += g["plain_px"]
        ghosts["masked_px"] += g["masked_px"]
        rows[name] = {"rms_px": m["rms_px"], "windows": m["windows"], "true_dsm_rms_px": ref["rms_px"],
                      "ghost": g}
        echo(f"      {name}: true ortho on the stereo DSM {m['rms_px']:.3f} px RMS over {m['windows']} windows "
             f"(on the true DSM {ref['rms_px']:.3f} px)")
        if not (m["windows"] >= 5 and m["rms_px"] <= MAX_STEREO_ORTHO_RMS_PX):
            res.problems.append(f"{name}: true ortho on the stereo DSM {m['rms_px']:.3f} px RMS over "
                                f"{m['windows']} windows (mark: <= {MAX_STEREO_ORTHO_RMS_PX} px over >= 5)")
    share = ghosts["masked_px"] / max(ghosts["plain_px"], 1)
    res.stereo.update(orthos=rows, ghosts={**ghosts, "share": share})
    echo(f"      ghost pixels (where the terrain is not extrapolated): plain {ghosts['plain_px']} px, true orthos on "
         f"the stereo DSM {ghosts['masked_px']} px ({share:.1%}), on the true DSM {ghosts['true_dsm_px']} px")
    if share > MAX_STEREO_GHOST_SHARE:
        res.problems.append(f"true orthos on the stereo DSM keep {share:.1%} of the ghost pixels (mark: <= "
                            f"{MAX_STEREO_GHOST_SHARE:.0%})")
