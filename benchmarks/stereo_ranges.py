"""Disparity ranges: one for the whole pair against coarse to fine (``--ranges pyramid``), time and accuracy.

    .venv/bin/python benchmarks/stereo_ranges.py [--scenes pair,tower,large,pleiades] [--margin 40] [--json OUT]

Each scene's runs share the tie points (and, for the Pleiades pair, the epipolar tiles), so they differ only in the
matching: ``full`` (one SGM over the tie points' range), ``full +M`` (over the tie points' range widened by
``--margin`` px: what a pair whose relief the tie points may not show needs), ``pyramid x4 +M`` / ``pyramid x2 +M``
(that wide range searched at the coarse level, each block's range from it), ``pyramid x4`` (the tie points' range).
Printed per run: the matching's wall and CPU seconds (``match_s``, ``match_cpu_s``: the process's CPU over all
threads), its cost volume (pixels times disparities computed, coarse level and tile context included) and its ratio
to ``full +M``'s, the disparities searched, the DSM's cells and its |dh| against the truth (the synthetic scenes'
true DSM; s2p's ``dsm_s2p.tif`` on its grid for the Pleiades pair) and against ``full +M``'s DSM on the cells both
have.

* ``pair``: the synthetic pair of the tests (``geoortho.synthetic.stereo_scenes.stereo_scene(2)``: 320 x 240,
  ``focal_px=480``, seed 3);
* ``tower``: the same with a 3 x 3 m tower 30 m tall (``stereo_scene(2, tower=True)``): its roof is outside the
  tie points' range; the tower's cells within 1 m of its roof are printed;
* ``large``: ``make_scene(n_images=2, width=1024, height=768, focal_px=1536, seed=3)`` (``benchmarks/stereo.py``'s
  larger pair, without supersampling);
* ``pleiades`` (needs ``GEOORTHO_TEST_DATA``): the Pleiades pair's epipolar tiles (``margin`` is not used: each
  tile's range comes from its heights) with ``full`` and ``pyramid x4`` / ``x2`` inside each tile.

The machine's load average is printed at the start and the end: on a shared machine quote the ratios and CPU times.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

SCENE = dict(workers=1, seed=3, supersample=1, radiometry=False, n_gcp=0, n_check=0)


def _frame_scene(name):
    from geoortho.synthetic import make_scene
    from geoortho.synthetic.stereo_scenes import stereo_scene

    if name in ("pair", "tower"):
        return stereo_scene(2, tower=name == "tower")
    return make_scene(n_images=2, width=1024, height=768, focal_px=1536, **SCENE)


def _against(height, reference, mask=None):
    both = np.isfinite(height) & np.isfinite(reference) & (True if mask is None else mask)
    dh = np.abs(height - reference)[both]
    if not dh.size:
        return {"cells": 0}
    return {"cells": int(both.sum()), "median_abs_dh_m": float(np.median(dh)),
            "p90_abs_dh_m": float(np.percentile(dh, 90))}


def frame_runs(name: str, margin: int) -> dict:
    from scipy.ndimage import map_coordinates

    from geoortho.stereo.dsm import grid_points
    from geoortho.stereo.pipeline import pair_points
    from geoortho.stereo.ties import pair_tie_points

    scene = _frame_scene(name)
    keys = sorted(scene.images)
    images, models, valids = ([scene.images[k] for k in keys], [scene.models[k] for k in keys],
                              [scene.valid[k] for k in keys])
    grey = [np.where(v, im.astype(float).mean(axis=0), np.nan) for im, v in zip(images, valids)]
    ties = pair_tie_points(*grey)
    runs = [("full", {}), (f"full +{margin}", {"margin_px": margin}),
            (f"pyramid x4 +{margin}", {"margin_px": margin, "ranges": "pyramid"}),
            (f"pyramid x2 +{margin}", {"margin_px": margin, "ranges": "pyramid", "pyramid_factor": 2}),
            ("pyramid x4", {"ranges": "pyramid"})]
    out, grid, ref = {"scene": name, "runs": []}, None, None
    roof = scene.terrain.buildings[-1] if name == "tower" else None
    for label, kw in runs:
        t0 = time.perf_counter()
        (lon, lat, h, _), s = pair_points(*images, *models, valid1=valids[0], valid2=valids[1], ties=ties, **kw)
        if grid is None:
            grid = grid_points(lon, lat, h, resolution_m=0.4).grid
            x, y = grid.xy()
            r, c = scene.terrain.grid.rowcol(x.ravel(), y.ravel())
            truth = map_coordinates(scene.terrain.dsm, [r - 0.5, c - 0.5], order=1, mode="nearest").reshape(grid.shape)
            open_ground = ~scene.terrain.building_mask_on(grid)
        dsm = grid_points(lon, lat, h, resolution_m=0.4, grid=grid)
        run = {"run": label, "pair_s": time.perf_counter() - t0, "match_s": s["match_s"],
               "match_cpu_s": s["match_cpu_s"], "cost_volume": s["cost_volume"],
               "disparity_range": s["disparity_range"], "tie_disparity_range": s["tie_disparity_range"],
               "cells_with_height": int(np.isfinite(dsm.height).sum()),
               "truth": _against(dsm.height, truth), "truth_open": _against(dsm.height, truth, open_ground)}
        if "pyramid" in s:
            run["tiles"] = len(s["pyramid"]["tiles"])
            run["median_block_width_px"] = s["pyramid"].get("median_width_px")
        if roof is not None:
            inside = roof.contains(*grid.xy())
            run["tower_within_1m"] = [int((np.abs(dsm.height[inside] - roof.roof_h_m) < 1.0).sum()),
                                      int(inside.sum())]
        if label == f"full +{margin}":
            ref = dsm.height
        if ref is not None:
            run["against_full_wide"] = _against(dsm.height, ref)
        out["runs"].append(run)
    return out


def pleiades_runs(data: Path) -> dict:
    from stereo_satellite import load_pair

    from geoortho.stereo.fusion import satellite_pair_dsm
    from geoortho.stereo.satellite import common_footprint, dsm_difference, epipolar_tiles

    models, images, s2p, grid = load_pair(data)
    tiles = epipolar_tiles(*images, *models)
    fp = common_footprint(grid, *models, images[0].shape, images[1].shape, s2p)
    out, ref = {"scene": "pleiades", "tiles": [list(t.disparity_range) for t in tiles], "runs": []}, None
    for label, kw in (("full", {}), ("pyramid x4", {"ranges": "pyramid"}),
                      ("pyramid x2", {"ranges": "pyramid", "pyramid_factor": 2})):
        t0 = time.perf_counter()
        dsm, s = satellite_pair_dsm(*images, *models, grid=grid, tiles=tiles, **kw)
        run = {"run": label, "pair_s": time.perf_counter() - t0, "match_s": s["match_s"],
               "match_cpu_s": s["match_cpu_s"], "cost_volume": s["cost_volume"],
               "cells_with_height": int(np.isfinite(dsm.height).sum()), "s2p": dsm_difference(dsm.height, s2p, fp)}
        ref = dsm.height if ref is None else ref
        run["against_full"] = _against(dsm.height, ref)
        out["runs"].append(run)
    return out


def _print(result):
    runs = result["runs"]
    base = next((r for r in runs if r["run"].startswith("full +")), runs[0])
    print(f"\n{result['scene']} (tie points' range {runs[0].get('tie_disparity_range', '-')}):")
    print("| run | disparities | cost volume (x base) | match wall / CPU | cells | |dh| vs truth median / p90 | "
          "open ground median | vs the base: median / p90 | tower |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        t = r.get("truth") or r.get("s2p") or {}
        o = r.get("truth_open", {})
        a = r.get("against_full_wide") or r.get("against_full") or {}
        print(f"| {r['run']} | {r.get('disparity_range', '-')} | {r['cost_volume'] / 1e6:.2f} M "
              f"({r['cost_volume'] / base['cost_volume']:.2f}) | {r['match_s']:.2f} / {r['match_cpu_s']:.2f} s | "
              f"{r['cells_with_height']} | {t.get('median_abs_dh_m', float('nan')):.3f} / "
              f"{t.get('p90_abs_dh_m', float('nan')):.3f} m | {o.get('median_abs_dh_m', float('nan')):.3f} m | "
              f"{a.get('median_abs_dh_m', float('nan')):.4f} / {a.get('p90_abs_dh_m', float('nan')):.3f} m | "
              f"{r.get('tower_within_1m', '-')} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="pair,tower,large,pleiades")
    ap.add_argument("--margin", type=int, default=40)
    ap.add_argument("--json", default=None)
    ap.add_argument("--data", default=os.environ.get("GEOORTHO_TEST_DATA",
                                                      str(Path(__file__).resolve().parents[2] / "shared" / "data")))
    args = ap.parse_args(argv)
    print(f"load average at the start: {os.getloadavg()}")
    results = []
    for name in args.scenes.split(","):
        r = pleiades_runs(Path(args.data)) if name == "pleiades" else frame_runs(name, args.margin)
        _print(r)
        results.append(r)
    print(f"\nload average at the end: {os.getloadavg()}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
