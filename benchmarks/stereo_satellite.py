"""The Pleiades pair (La Reunion) through epipolar tiles, against s2p's DSM of the same pair, in one run.

    .venv/bin/python benchmarks/stereo_satellite.py [--tile 512] [--data DIR] [--no-dsm]

Prints the tiles' stated vertical disparity and the tie points' residual rows after the pointing correction (the tie
points refined by least-squares matching, each with its standard error, after an outlier test; and, beside them,
the NCC-refined SIFT points the tiles used before), the time of the tiles and of the DSM, and the DSM (gridded onto ``dsm_s2p.tif``'s own grid) against s2p's on the cells valid in
both: median and 90th percentile of |dh|, the median dh, and both DSMs' completeness inside the pair's common
footprint (cells whose ground point, at s2p's height or the median, both images see).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tile", type=int, default=512)
    ap.add_argument("--no-dsm", action="store_true", help="the tiles only (no DSM, no comparison with s2p)")
    ap.add_argument("--data", default=os.environ.get("GEOORTHO_TEST_DATA",
                                                      str(Path(__file__).resolve().parents[2] / "shared" / "data")))
    args = ap.parse_args(argv)
    import rasterio

    from geoortho.crs import as_crs
    from geoortho.grid import GeoGrid
    from geoortho.plugins import load_plugins
    from geoortho.stereo.satellite import (common_footprint, dsm_difference, epipolar_tiles, satellite_dsm,
                                           tiles_summary)

    d = Path(args.data) / "pleiades-reunion-pair"
    reg = load_plugins()
    models = [reg.open_for_image(str(d / n)) for n in ("img_01.tif", "img_02.tif")]
    images = []
    for n in ("img_01.tif", "img_02.tif"):
        with rasterio.open(d / n) as src:
            images.append(src.read(1).astype(np.float64))
    with rasterio.open(d / "dsm_s2p.tif") as src:
        ref = src.read(1).astype(np.float64)
        grid = GeoGrid(as_crs(src.crs.to_wkt()), src.transform, ref.shape)
    t0 = time.perf_counter()
    tiles = epipolar_tiles(*images, *models, tile_px=args.tile)
    t1 = time.perf_counter()
    ncc = epipolar_tiles(*images, *models, tile_px=args.tile, lsm_half_size=None)
    for t, n in zip(tiles, ncc):
        p, q = t.pointing, n.pointing
        print(f"tile {t.window}: heights {t.heights[0]:.0f}..{t.heights[1]:.0f} m, stated vertical disparity "
              f"{t.stated_vertical_px:.4f} px")
        if p.get("corrected"):
            print(f"  LSM ties: {p['ties']} (+{p['outliers']} outliers), sigma_v median {p['sigma_v_median_px']:.3f}"
                  f" px (x{p['sigma_scale']:.2f} observed), shift {p['shift_px']:+.3f} +- {p['shift_se_px']:.4f} px; "
                  f"after: median {p['after_median_abs_px']:.3f}, p95 {p['after_p95_abs_px']:.3f}, rms "
                  f"{p['after_rms_px']:.3f} +- {p['after_rms_se_px']:.3f} px (formal noise "
                  f"{p['formal_noise_rms_px']:.3f}, excess {p['excess_rms_px']:.3f})")
        if q.get("corrected"):
            print(f"  NCC ties: {q['ties']}, shift {q['shift_px']:+.3f} px; after: median "
                  f"{q['after_median_abs_px']:.3f}, p95 {q['after_p95_abs_px']:.3f} px")
    out = {**tiles_summary(tiles), "tiles_s": round(t1 - t0, 1)}
    if not args.no_dsm:
        t2 = time.perf_counter()
        dsm, summary = satellite_dsm(*images, *models, grid=grid, tiles=tiles)
        t3 = time.perf_counter()
        fp = common_footprint(grid, *models, images[0].shape, images[1].shape, ref)
        out.update({"dsm_s": round(t3 - t2, 1), "matched_fraction": summary["matched_fraction"],
                    "points": summary["points"], "against_s2p": dsm_difference(dsm.height, ref, fp)})
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
