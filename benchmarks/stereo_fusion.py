"""Multi-pair fusion and DEM-predicted disparity ranges against the synthetic scenes' true DSMs, in one command.

    .venv/bin/python benchmarks/stereo_fusion.py [--scenes triplet,block4,tower,pleiades3] [--json OUT.json]

* ``triplet``: three images along one strip (``make_scene(n_images=3, width=320, height=240, focal_px=480,
  seed=3)``); ``block4``: a 2 x 2 block (``n_images=4``), pairs capped at 2 and 3 per image. For each: every chosen
  pair's own DSM and the fused DSMs (``points`` and ``dsms`` fusion, unweighted and weighted by base/height squared)
  on one grid against the truth: cells with a height, median and p90 |dh| (all cells; open ground), and on each
  pair's own cells the fused DSM's median / p90 beside the pair's.
* ``tower``: a pair with a 3 x 3 m tower 30 m tall in the middle (too small for the tie points): the tower's cells
  within 1 m of its roof without and with a DEM (the true DSM; the true DSM at 2 m posts, block maximum and block
  mean; margin 5 m), and the cells with a height.
* ``pleiades3`` (needs ``GEOORTHO_TEST_DATA``): the shared data has no satellite triplet, so two overlapping crops of
  the Pleiades pair's img_01 (one acquisition: that pair is refused for its base/height) and the part of img_02 that
  sees both; each pair's DSM and the fused one against s2p's ``dsm_s2p.tif`` on its grid.

Times are wall seconds on whatever machine runs it (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from geoortho.synthetic.stereo_scenes import scene_arrays, stereo_scene, truth_on  # noqa: E402


def _stats(err, ok, open_ground):
    if not ok.any():
        return {"cells": 0}
    return {"cells": int(ok.sum()), "median_abs_dh_m": float(np.median(err[ok])),
            "p90_abs_dh_m": float(np.percentile(err[ok], 90)),
            "open_median_abs_dh_m": float(np.median(err[ok & open_ground]))}


def fusion_scene(n_images: int, cap: int) -> dict:
    from geoortho.stereo.fusion import fused_dsm

    scene = stereo_scene(n_images)
    images, models, valids = scene_arrays(scene)
    out = {"images": n_images, "max_pairs_per_image": cap, "runs": []}
    for fusion in ("points", "dsms"):
        for weighting in ("none", "base_to_height"):
            t0 = time.perf_counter()
            per_pair = []
            dsm, summary = fused_dsm(images, models, valids=valids, fusion=fusion, weighting=weighting,
                                     max_pairs_per_image=cap, pair_dsms=per_pair)
            wall = time.perf_counter() - t0
            truth, buildings = truth_on(scene, dsm.grid)
            err = np.abs(dsm.height - truth)
            ok = np.isfinite(err)
            run = {"fusion": fusion, "weighting": weighting, "wall_s": wall, **_stats(err, ok, ~buildings),
                   "pairs": []}
            for choice, d in per_pair:
                e = np.abs(d.height - truth)
                own = np.isfinite(e)
                run["pairs"].append({"pair": [choice.i, choice.j], "overlap": choice.overlap,
                                     "base_to_height": float(choice.base_to_height),
                                     **_stats(e, own, ~buildings),
                                     "fused_on_its_cells": _stats(err, own & ok, ~buildings)})
            out["runs"].append(run)
    return out


def _coarse_dem(terrain, k, how):
    """The terrain's DSM on posts ``k`` times coarser (block maximum or mean), as an in-memory DEM."""
    from affine import Affine

    from geoortho.grid import GeoGrid
    from geoortho.synthetic.terrain import RasterSurface

    rows, cols = (n // k * k for n in terrain.dsm.shape)
    blocks = terrain.dsm[:rows, :cols].reshape(rows // k, k, cols // k, k)
    values = blocks.max(axis=(1, 3)) if how == "max" else blocks.mean(axis=(1, 3))
    t = terrain.grid.transform
    grid = GeoGrid(terrain.grid.crs, Affine(t.a * k, 0.0, t.c, 0.0, t.e * k, t.f), values.shape)
    return RasterSurface(grid, values)


def tower_scene() -> dict:
    from geoortho.stereo.pipeline import stereo_dsm

    scene = stereo_scene(2, tower=True)
    images, models, valids = scene_arrays(scene)
    roof = scene.terrain.buildings[-1]
    out = {"roof_h_m": roof.roof_h_m, "runs": []}
    dems = [("tie points", None), ("DEM: the true DSM (0.25 m posts), margin 5 m", scene.terrain.surface())]
    for how in ("max", "mean"):
        dems.append((f"DEM: the true DSM at 2 m posts (block {how}), margin 5 m", _coarse_dem(scene.terrain, 8, how)))
    for name, dem in dems:
        t0 = time.perf_counter()
        dsm, s = stereo_dsm(images[0], images[1], models[0], models[1], valid1=valids[0], valid2=valids[1],
                            resolution_m=0.4, dem=dem)
        wall = time.perf_counter() - t0
        x, y = dsm.grid.xy()
        inside = roof.contains(x, y)
        truth, buildings = truth_on(scene, dsm.grid)
        err = np.abs(dsm.height - truth)
        ok = np.isfinite(err)
        out["runs"].append({"ranges": name, "wall_s": wall, "disparity_range": s["disparity_range"],
                            "tie_disparity_range": s.get("tie_disparity_range"), "tower_cells": int(inside.sum()),
                            "tower_within_1m": int((np.abs(dsm.height[inside] - roof.roof_h_m) < 1.0).sum()),
                            "tiles": len(s.get("dem_ranges", {}).get("tiles", [])), **_stats(err, ok, ~buildings)})
    return out


def _on_grid(height, grid, ref):
    from rasterio.warp import Resampling, reproject

    out = np.full((ref.height, ref.width), np.nan, np.float32)
    reproject(height.astype(np.float32), out, src_transform=grid.transform, src_crs=ref.crs,
              dst_transform=ref.transform, dst_crs=ref.crs, resampling=Resampling.nearest, src_nodata=np.nan,
              dst_nodata=np.nan)
    return out


def pleiades_three(data_dir) -> dict:
    """Two overlapping crops of img_01 (one acquisition) and the part of img_02 seeing both, fused by pair DSMs;
    each DSM against s2p's (``dsm_s2p.tif``) on its grid, nearest."""
    import tempfile

    import rasterio

    from geoortho.plugins import load_plugins
    from geoortho.stereo.fusion import fused_dsm
    from geoortho.stereo.satellite import dsm_difference
    from geoortho_rpc.writers import write_rpc_crop

    d = os.path.join(data_dir, "pleiades-reunion-pair")
    reg = load_plugins()
    m1, m2 = (reg.open_for_image(os.path.join(d, n)) for n in ("img_01.tif", "img_02.tif"))
    lon, lat = m1.image_to_ground(np.array([384.0, 736.0]), np.array([384.0, 640.0]), 2320.0)
    x2, y2 = m2.ground_to_image(lon, lat, 2320.0)
    c2, r2 = int(x2.min()) - 60, int(y2.min()) - 60
    with tempfile.TemporaryDirectory() as tmp:
        crops = [(os.path.join(d, "img_01.tif"), 384, 384, 224, 256), (os.path.join(d, "img_01.tif"), 512, 384, 224, 256),
                 (os.path.join(d, "img_02.tif"), c2, r2, int(x2.max()) + 60 - c2, int(y2.max()) + 60 - r2)]
        images, models = [], []
        for k, (src, *win) in enumerate(crops):
            path = os.path.join(tmp, f"{k}.tif")
            write_rpc_crop(src, path, *win)
            models.append(reg.open_for_image(path))
            with rasterio.open(path) as ds:
                images.append(ds.read(1).astype(np.float64))
        from geoortho.crs import as_crs

        t0 = time.perf_counter()
        per_pair = []
        dsm, summary = fused_dsm(images, models, resolution_m=0.5, crs=as_crs("EPSG:32740"), pair_dsms=per_pair)
        wall = time.perf_counter() - t0
    with rasterio.open(os.path.join(d, "dsm_s2p.tif")) as ref:
        s2p = ref.read(1)
        fused = _on_grid(dsm.height, dsm.grid, ref)
        pairs = [(c, _on_grid(p.height, p.grid, ref)) for c, p in per_pair]
    fp = np.isfinite(fused) | np.any([np.isfinite(p) for _, p in pairs], axis=0)  # where any DSM has a height
    out = {"wall_s": wall, "scene_height_m": summary["scene_height_m"], "pairs": summary["pairs"],
           "fused": dsm_difference(fused, s2p, footprint=fp),
           "per_pair": [{"pair": [c.i, c.j], **dsm_difference(p, s2p, footprint=fp)} for c, p in pairs]}
    return out


def _print_fusion(res):
    print(f"\n{res['images']} images, at most {res['max_pairs_per_image']} pairs per image")
    print("| DSM | cells | median abs dh | p90 | open ground median | on the pair's cells: fused median / p90 | time |")
    print("|---|---|---|---|---|---|---|")
    first = res["runs"][0]
    for p in first["pairs"]:
        f = p["fused_on_its_cells"]
        print(f"| pair {p['pair'][0]}-{p['pair'][1]} (overlap {p['overlap']:.2f}, B/H {p['base_to_height']:.3f}) | "
              f"{p['cells']} | {p['median_abs_dh_m']:.3f} m | {p['p90_abs_dh_m']:.3f} m | "
              f"{p['open_median_abs_dh_m']:.3f} m | {f['median_abs_dh_m']:.3f} / {f['p90_abs_dh_m']:.3f} m "
              f"(points, none) | |")
    for r in res["runs"]:
        worst = max(p["fused_on_its_cells"]["median_abs_dh_m"] - p["median_abs_dh_m"] for p in r["pairs"])
        print(f"| fused: {r['fusion']}, weighting {r['weighting']} | {r['cells']} | {r['median_abs_dh_m']:.3f} m | "
              f"{r['p90_abs_dh_m']:.3f} m | {r['open_median_abs_dh_m']:.3f} m | worst (fused - pair) median "
              f"{worst:+.3f} m | {r['wall_s']:.1f} s |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="triplet,block4,tower,pleiades3")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f} {os.getloadavg()[2]:.1f}, "
          f"{os.cpu_count()} CPUs")
    results = {}
    scenes = args.scenes.split(",")
    if "triplet" in scenes:
        results["triplet"] = fusion_scene(3, 2)
        _print_fusion(results["triplet"])
    if "block4" in scenes:
        results["block4"] = [fusion_scene(4, 2), fusion_scene(4, 3)]
        for r in results["block4"]:
            _print_fusion(r)
    if "tower" in scenes:
        results["tower"] = tower_scene()
        print(f"\ntower (roof {results['tower']['roof_h_m']:.1f} m)")
        print("| ranges from | disparities | tower cells within 1 m of the roof | cells | median abs dh | p90 | time |")
        print("|---|---|---|---|---|---|---|")
        for r in results["tower"]["runs"]:
            print(f"| {r['ranges']} | {r['disparity_range'][0]}..{r['disparity_range'][1]} px | "
                  f"{r['tower_within_1m']} of {r['tower_cells']} | {r['cells']} | {r['median_abs_dh_m']:.3f} m | "
                  f"{r['p90_abs_dh_m']:.3f} m | {r['wall_s']:.1f} s |")
    if "pleiades3" in scenes:
        data = os.environ.get("GEOORTHO_TEST_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared",
                                                                 "data"))
        r = results["pleiades3"] = pleiades_three(data)
        print(f"\nPleiades, 3 images (two crops of img_01, one of img_02; scene height {r['scene_height_m']:.0f} m)")
        for p in r["pairs"]:
            print(f"  pair {p['images']}: {'selected' if p['selected'] else 'not used'}: {p['reason']}")
        print("| DSM vs dsm_s2p.tif | cells compared | median abs dh | p90 | completeness (cells any DSM has) |")
        print("|---|---|---|---|---|")
        for name, x in [(f"pair {p['pair']}", p) for p in r["per_pair"]] + [("fused (dsms)", r["fused"])]:
            print(f"| {name} | {x['cells_compared']} | {x['median_abs_dh_m']:.3f} m | {x['p90_abs_dh_m']:.3f} m | "
                  f"{x['completeness']:.1%} |")
        print(f"fused in {r['wall_s']:.1f} s")
    print(f"\nload average at the end {os.getloadavg()[0]:.1f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
