"""The Pleiades pair (La Reunion) through epipolar tiles, against s2p's DSM of the same pair, in one run.

    .venv/bin/python benchmarks/stereo_satellite.py [--tile 512] [--data DIR] [--no-dsm] [--residuals]
        [--lsm-half-size 15]

Prints each tile's stated vertical disparity (the affine model against the RPCs over the tile's height range) and the
bound with the pointing correction's uncertainty, and the tie points' residual rows after the correction, **held
out** (each point checked against a correction fitted without it and without the points whose templates overlap it:
``geoortho.stereo.pointing.holdout_residuals``) for s2p's shift per tile and for the shift plus the pair's column
profile (the default), the RMS of the most precise fifth of them, and, beside them, the NCC-refined SIFT points'
residuals after their median shift (the tiles' correction before least-squares matching). ``--residuals``: the
held-out residuals tabulated against image 1's column (per quarter of the rows), row, the points' heights and their
own standard errors. Then the time of the tiles and of the DSM, and the DSM (gridded onto ``dsm_s2p.tif``'s own grid)
against s2p's on the cells valid in both: median and 90th percentile of |dh|, the median dh, and both DSMs'
completeness inside the pair's common footprint (cells whose ground point, at s2p's height or the median, both
images see).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def load_pair(data: Path):
    """The Pleiades pair of ``data``: its two RPC models, its two images (float64) and s2p's DSM with its grid."""
    import rasterio

    from geoortho.crs import as_crs
    from geoortho.grid import GeoGrid
    from geoortho.plugins import load_plugins

    d = data / "pleiades-reunion-pair"
    reg = load_plugins()
    models = [reg.open_for_image(str(d / n)) for n in ("img_01.tif", "img_02.tif")]
    images = []
    for n in ("img_01.tif", "img_02.tif"):
        with rasterio.open(d / n) as src:
            images.append(src.read(1).astype(np.float64))
    with rasterio.open(d / "dsm_s2p.tif") as src:
        ref = src.read(1).astype(np.float64)
        grid = GeoGrid(as_crs(src.crs.to_wkt()), src.transform, ref.shape)
    return models, images, ref, grid


def _table(title, labels, groups):
    print(title)
    for lab, r in zip(labels, groups):
        a = np.abs(r[np.isfinite(r)])
        if a.size >= 5:
            print(f"  {lab:>14}: n {a.size:4d}  mean {np.nanmean(r):+.3f}  median |r| {np.median(a):.3f}  "
                  f"p95 {np.percentile(a, 95):.3f} px")


def residual_tables(tiles, model1, model2, span, buffer_px):
    """The held-out residuals (shift only, shift + profile) against position, height and the points' precision."""
    from geoortho.stereo.dsm import triangulate
    from geoortho.stereo.pointing import tile_ties, holdout_residuals

    ties = tile_ties(tiles)
    both = {"shift per tile": holdout_residuals(ties, len(tiles), knot_px=None, buffer_px=buffer_px),
            "shift + column profile": holdout_residuals(ties, len(tiles), span=span, buffer_px=buffer_px)}
    xy2 = np.concatenate([t.ties[1] for t in tiles if t.ties and len(t.ties[0])])
    _, _, h, _ = triangulate(model1, model2, ties.xy1, xy2)
    x, y = ties.xy1.T
    for name, (r, ok) in both.items():
        print(f"--- held-out residual rows, {name} (inliers of the fit without them)")
        r = np.where(ok, r, np.nan)
        for q in range(4):
            s = (y >= 256 * q) & (y < 256 * q + 256)
            cols = [(c, s & (x >= c) & (x < c + 64)) for c in range(0, 1024, 64)]
            print(f"  rows {256 * q}-{256 * q + 256}, mean residual per 64 columns: "
                  + " ".join(f"{np.nanmean(r[m]):+.2f}" if np.isfinite(r[m]).sum() >= 3 else "  .  " for _, m in cols))
        _table("  by row (128 px)", [f"rows {a}-{a + 128}" for a in range(0, 1024, 128)],
               [r[(y >= a) & (y < a + 128)] for a in range(0, 1024, 128)])
        hq = np.nanpercentile(h, [0, 25, 50, 75, 100])
        _table("  by height (quartiles of the points')", [f"{a:.0f}-{b:.0f} m" for a, b in zip(hq[:-1], hq[1:])],
               [r[(h >= a) & (h <= b)] for a, b in zip(hq[:-1], hq[1:])])
        sq = np.percentile(ties.sigma, [0, 20, 40, 60, 80, 100])
        _table("  by the points' own standard error (quintiles)",
               [f"{a:.3f}-{b:.3f} px" for a, b in zip(sq[:-1], sq[1:])], [r[(ties.sigma >= a) & (ties.sigma <= b)] for a, b in zip(sq[:-1], sq[1:])])


def _print_tile(t, n):
    p, q = t.pointing, n.pointing
    print(f"tile {t.window}: heights {t.heights[0]:.0f}..{t.heights[1]:.0f} m, stated vertical disparity "
          f"{t.stated_vertical_px:.4f} px, with the correction's uncertainty "
          f"{p.get('vertical_bound_px', np.nan):.4f} px")
    if p.get("corrected"):
        print(f"  LSM ties: {p['ties']} (+{p['outliers']} outliers), sigma_v median {p['sigma_v_median_px']:.3f} px "
              f"(x{p['sigma_scale']:.2f} observed), shift {p['shift_px']:+.3f} px, correction se "
              f"{p['correction_se_px']:.4f} px, profile {p.get('profile_range_px', [0, 0])[0]:+.3f}.."
              f"{p.get('profile_range_px', [0, 0])[1]:+.3f} px")
        for key, name in (("holdout_shift_only", "shift per tile"), ("holdout", "shift + column profile")):
            if f"{key}_p95_abs_px" in p:
                print(f"  held out, {name}: median {p[f'{key}_median_abs_px']:.3f}, p95 {p[f'{key}_p95_abs_px']:.3f} px"
                      f" ({p[f'{key}_n']} points; the most precise fifth, sigma {p[f'{key}_precise_sigma_px']:.3f}:"
                      f" rms {p[f'{key}_precise_rms_px']:.3f} px; the mean per 64-px cell, {p.get(f'{key}_cells', 0)}"
                      f" cells: p95 {p.get(f'{key}_cells_p95_abs_px', np.nan):.3f} px, se"
                      f" {p.get(f'{key}_cells_se_px', np.nan):.3f} px)")
    if q.get("corrected"):
        print(f"  NCC ties: {q['ties']}, shift {q['shift_px']:+.3f} px; after: median "
              f"{q['after_median_abs_px']:.3f}, p95 {q['after_p95_abs_px']:.3f} px (not held out)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tile", type=int, default=512)
    ap.add_argument("--no-dsm", action="store_true", help="the tiles only (no DSM, no comparison with s2p)")
    ap.add_argument("--lsm-half-size", type=int, default=15, help="the least-squares templates' half size (px)")
    ap.add_argument("--residuals", action="store_true", help="tabulate the held-out residuals (position, height)")
    ap.add_argument("--data", default=os.environ.get("GEOORTHO_TEST_DATA",
                                                      str(Path(__file__).resolve().parents[2] / "shared" / "data")))
    args = ap.parse_args(argv)
    from geoortho.stereo.satellite import (common_footprint, dsm_difference, epipolar_tiles, satellite_dsm,
                                           tiles_summary)

    models, images, ref, grid = load_pair(Path(args.data))
    t0, c0 = time.perf_counter(), time.process_time()
    tiles = epipolar_tiles(*images, *models, tile_px=args.tile, lsm_half_size=args.lsm_half_size)
    t1, c1 = time.perf_counter(), time.process_time()
    ncc = epipolar_tiles(*images, *models, tile_px=args.tile, lsm_half_size=None)
    for t, n in zip(tiles, ncc):
        _print_tile(t, n)
    if args.residuals:
        residual_tables(tiles, *models, (0.0, float(images[1].shape[1])), 2 * args.lsm_half_size + 1)
    out = {**tiles_summary(tiles), "tiles_s": round(t1 - t0, 1), "tiles_cpu_s": round(c1 - c0, 1),
           "load_average": os.getloadavg()[0]}
    if not args.no_dsm:
        t2, c2 = time.perf_counter(), time.process_time()
        dsm, summary = satellite_dsm(*images, *models, grid=grid, tiles=tiles)
        t3, c3 = time.perf_counter(), time.process_time()
        fp = common_footprint(grid, *models, images[0].shape, images[1].shape, ref)
        out.update({"dsm_s": round(t3 - t2, 1), "dsm_cpu_s": round(c3 - c2, 1),
                    "matched_fraction": summary["matched_fraction"], "points": summary["points"],
                    "median_ray_miss_m": summary.get("median_ray_miss_m"),
                    "against_s2p": dsm_difference(dsm.height, ref, fp), "load_average_end": os.getloadavg()[0]})
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
