"""Ortho throughput: geoortho vs gdalwarp vs Orthority on the Pleiades scene scaled up by K.

img_01 of ``pleiades-reunion-pair`` is resampled by K in each axis and its RPC's offsets and scales are scaled to
match, so the geometry stays exact (GDAL's half-pixel convention: SAMP_OFF' = K SAMP_OFF + (K - 1) / 2,
SAMP_SCALE' = K SAMP_SCALE, likewise LINE). Every tool orthorectifies it on the same grid (the DSM's extent in UTM
40S at 0.5 / K m, bilinear, the DSM's ellipsoidal heights, uncompressed tiled GeoTIFF, no overviews) in its own
process; the script prints output megapixels per second, geoortho's throughput ratio to each peer, peak memory
(max RSS of the process) and the geometric error each tool achieves, measured with a coordinate image (bands =
source col + 0.5, row + 0.5) cropped around a 512 x 512 px window of the output grid, against the exact model at
the output pixel centres and DSM heights.

Wall-clock throughput is what users see; on a shared machine it depends on the load, so CPU seconds (user +
system, from ``/usr/bin/time``) are printed too, and ratios are given for both.

``geoortho-occlusion`` is the same as ``geoortho`` with ``--occlusion mask`` (lines of sight traced over the DSM, hidden
ground masked) and ``geoortho-quality`` adds ``--quality`` (the four float32 quality layers written too); their wall
time, CPU time and peak memory are printed as ratios to the plain ortho of the same run.

Run (quick mode: ``--k 1 4``)::

    .venv/bin/python benchmarks/ortho.py                 # K = 1, 4, 8
    .venv/bin/python benchmarks/ortho.py --k 1 4         # quick
    .venv/bin/python benchmarks/ortho.py --k 8 --repeat 3 --tools geoortho gdalwarp   # medians of 3 runs

``geoortho-numpy`` is geoortho with its C per-pixel loop switched off (``GEOORTHO_NATIVE=0``): the numpy reference
path, measured in the same run. ``geoortho`` writes what the peers write (``--of GTiff --compress none
--no-overviews``); ``geoortho-cog`` is a plain ``geoortho ortho`` (its default output: a COG, ZSTD with predictor 2,
overviews) and ``geoortho-cog-deflate`` the same with DEFLATE: what the default output costs, and the file sizes
(printed for every tool) that it buys.

Peers: ``gdalwarp`` (Debian gdal-bin; run as is and with ``-multi -wo NUM_THREADS=ALL_CPUS``) and Orthority's
``oty rpc`` from a separate virtual environment (``--oty /tmp/oty-venv/bin/oty``; ``python -m venv /tmp/oty-venv &&
/tmp/oty-venv/bin/pip install orthority``). A missing peer is skipped with a note.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DSM_BOUNDS = (359746.0, 7651553.5, 360106.5, 7651923.0)
CRS = "EPSG:32740"


def data_dir() -> Path:
    return Path(os.environ.get("GEOORTHO_TEST_DATA", ROOT.parent / "shared" / "data")).resolve() / "pleiades-reunion-pair"


def scaled_rpc_tags(tags: dict, k: int, col_off: int = 0, row_off: int = 0) -> dict:
    """RPC tags for img_01 resampled by ``k`` (then cropped at ``col_off, row_off`` of the scaled image)."""
    t = dict(tags)
    for off, scale, crop in (("SAMP_OFF", "SAMP_SCALE", col_off), ("LINE_OFF", "LINE_SCALE", row_off)):
        t[off] = repr(k * float(tags[off]) + (k - 1) / 2.0 - crop)
        t[scale] = repr(k * float(tags[scale]))
    return t


def make_scaled_image(src_path: Path, out: Path, k: int):
    import cv2
    import rasterio

    if out.exists():
        return out
    with rasterio.open(src_path) as src:
        img = src.read(1)
        tags = src.tags(ns="RPC")
    big = img if k == 1 else cv2.resize(img, (img.shape[1] * k, img.shape[0] * k), interpolation=cv2.INTER_LINEAR)
    import warnings

    tmp = out.with_suffix(".tmp.tif")
    with rasterio.Env(CPL_LOG="OFF"), warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)  # an image with RPCs, no geotransform
        with rasterio.open(tmp, "w", driver="GTiff", width=big.shape[1], height=big.shape[0], count=1,
                           dtype=big.dtype, tiled=True, blockxsize=512, blockysize=512, BIGTIFF="IF_SAFER") as dst:
            dst.write(big, 1)
            dst.update_tags(ns="RPC", **scaled_rpc_tags(tags, k))
    os.replace(tmp, out)
    return out


def grid_for(k: int):
    from geoortho.grid import GeoGrid

    return GeoGrid.from_bounds(DSM_BOUNDS, 0.5 / k, CRS)


def error_window(grid, size=512):
    r0 = max(0, grid.height // 2 - size // 2)
    c0 = max(0, grid.width // 2 - size // 2)
    return grid.window(r0, c0, size, size)


def make_coordinate_crop(src_path: Path, out: Path, k: int, sub, dem):
    """A float32 coordinate image (global col + 0.5, row + 0.5) cropped around what ``sub`` sees, with RPC tags."""
    import rasterio

    import geoortho
    from geoortho.ortho import exact_map

    model = geoortho.open_sensor(make_scaled_image(src_path, out.parent / f"img_01_k{k}.tif", k))
    x, y = sub.xy()
    h, v = dem.heights_xy(x, y, sub.crs)
    m = exact_map(model, sub, np.where(v, h, np.nan))
    c0 = max(0, int(np.floor(np.nanmin(m.col))) - 16)
    r0 = max(0, int(np.floor(np.nanmin(m.row))) - 16)
    c1 = min(model.width, int(np.ceil(np.nanmax(m.col))) + 16)
    r1 = min(model.height, int(np.ceil(np.nanmax(m.row))) + 16)
    cc, rr = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
    with rasterio.open(src_path) as src:
        tags = src.tags(ns="RPC")
    import warnings

    with warnings.catch_warnings(), rasterio.open(out, "w", driver="GTiff", width=c1 - c0, height=r1 - r0,
                                                  count=2, dtype="float32", tiled=True, blockxsize=256,
                                                  blockysize=256) as dst:
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        dst.write(np.stack([cc, rr]).astype(np.float32))
        dst.update_tags(ns="RPC", **scaled_rpc_tags(tags, k, c0, r0))
    return out, model, (c0, r0, c1, r1)


def position_error(path: Path, model, dem, crop, margin=1.5):
    """Max and median distance between the positions a tool sampled and the exact model's, in source pixels."""
    import rasterio

    from geoortho.grid import GeoGrid
    from geoortho.ortho import exact_map

    with rasterio.open(path) as ds:
        g = GeoGrid(ds.crs, ds.transform, ds.shape)
        col, row = ds.read().astype(np.float64)[:2]
        mask = ds.read_masks(1) > 0
    x, y = g.xy()
    h, v = dem.heights_xy(x, y, g.crs)
    m = exact_map(model, g, np.where(v, h, np.nan))
    c0, r0, c1, r1 = crop
    with np.errstate(invalid="ignore"):
        ok = (mask & v & np.isfinite(col) & (m.col > c0 + margin) & (m.col < c1 - margin)
              & (m.row > r0 + margin) & (m.row < r1 - margin))
    if not ok.any():
        return float("nan"), float("nan"), 0
    e = np.hypot(col - m.col, row - m.row)[ok]
    return float(e.max()), float(np.median(e)), int(ok.sum())


def run(cmd, env=None):
    """Run a command; return (wall s, peak RSS MB, CPU s = user + system) of that process (via /usr/bin/time)."""
    timer = "/usr/bin/time" if os.path.exists("/usr/bin/time") else None
    full = [timer, "-f", "MAXRSS_KB=%M CPU_S=%U+%S", *cmd] if timer else cmd
    t0 = time.perf_counter()
    p = subprocess.run(full, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed ({p.returncode}): {p.stderr.strip()[-800:]}")
    rss = cpu = float("nan")
    for line in p.stderr.splitlines():
        if line.startswith("MAXRSS_KB="):
            kb, cpu_s = line.split()
            rss = int(kb.split("=", 1)[1]) / 1024.0
            cpu = sum(float(v) for v in cpu_s.split("=", 1)[1].split("+"))
    if not timer:
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    run.last_stderr = p.stderr
    return dt, rss, cpu


def repeated(n, measure):
    """Run ``measure()`` (a tuple of figures) ``n`` times; the median of each figure."""
    runs = [measure() for _ in range(max(1, n))]
    return tuple(float(np.median([r[i] for r in runs])) for i in range(len(runs[0])))


def engine_seconds(stderr: str) -> float:
    """The run time geoortho's CLI reports in its summary line (without Python's start-up and imports)."""
    import re

    m = re.search(r"; ([0-9.]+) s \(", stderr)
    return float(m.group(1)) if m else float("nan")


#: geoortho's output options per tool: the peers' output, the default output, the default with DEFLATE.
GEOORTHO_OUTPUT = {
    "geoortho": ["--of", "GTiff", "--compress", "none", "--no-overviews"],
    "geoortho-numpy": ["--of", "GTiff", "--compress", "none", "--no-overviews"],
    "geoortho-cog": [],
    "geoortho-cog-deflate": ["--compress", "deflate"],
    # occlusion-aware (a true ortho): the peers' output, hidden ground masked; and with the quality layers too
    "geoortho-occlusion": ["--of", "GTiff", "--compress", "none", "--no-overviews", "--occlusion", "mask"],
    "geoortho-quality": ["--of", "GTiff", "--compress", "none", "--no-overviews", "--occlusion", "mask",
                         "--quality"],  # + the layers' path
}


def geoortho_cmd(src, out, dsm, grid, extra=("--of", "GTiff", "--compress", "none", "--no-overviews")):
    xmin, ymin, xmax, ymax = grid.bounds
    return [str(ROOT / ".venv" / "bin" / "geoortho"), "ortho", str(src), "-o", str(out), "--dem", str(dsm),
            "--dem-vertical", "ellipsoid", "--crs", CRS, "--res", repr(grid.resolution[0]),
            "--bounds", repr(xmin), repr(ymin), repr(xmax), repr(ymax), "-r", "bilinear", "--overwrite", *extra]


def gdalwarp_cmd(src, out, dsm, grid, multi=False, nodata="0"):
    xmin, ymin, xmax, ymax = grid.bounds
    cmd = ["gdalwarp", "-q", "-overwrite", "-rpc", "-to", f"RPC_DEM={dsm}", "-t_srs", CRS,
           "-te", repr(xmin), repr(ymin), repr(xmax), repr(ymax), "-tr", repr(grid.resolution[0]),
           repr(grid.resolution[1]), "-r", "bilinear", "-wo", "SKIP_NOSOURCE=NO", "-wm", "2048", "-et", "0",
           "-dstnodata", nodata, "-co", "TILED=YES", "-co", "BLOCKXSIZE=512", "-co", "BLOCKYSIZE=512",
           "-co", "BIGTIFF=IF_SAFER"]
    if multi:
        cmd += ["-multi", "-wo", "NUM_THREADS=ALL_CPUS"]
    return cmd + [str(src), str(out)]


def oty_cmd(oty, src, outdir, dsm, grid):
    """Orthority on the same resolution, aligned pixels and DEM (its extent: the DEM's); uncompressed tiled GeoTIFF."""
    return [oty, "rpc", "--dem", str(dsm), "--crs", CRS, "--res", repr(grid.resolution[0]), "--aligned-pixels",
            "--interp", "bilinear", "--dem-interp", "bilinear", "--no-build-ovw", "--write-mask",
            "-co", "TILED=YES", "-co", "BLOCKXSIZE=512", "-co", "BLOCKYSIZE=512", "-co", "BIGTIFF=IF_SAFER",
            "--out-dir", str(outdir), "--overwrite", str(src)]


def _print_ratios(results, k):
    """The ratios of K's rows: geoortho against each peer, the occlusion and quality runs and the COGs against
    plain geoortho and gdalwarp."""
    mine = [r for r in results if r["k"] == k and r["tool"] == "geoortho"]
    if mine:
        for r in results:
            if r["k"] == k and r["tool"] != "geoortho":
                me = mine[0]
                print(f"  geoortho / {r['tool']}: {me['mpx_per_s'] / r['mpx_per_s']:.1f}x wall-clock throughput "
                      # a peer's in-run time is its wall time, except geoortho-numpy's (both without start-up)
                      f"(in-run {(r['in_run_seconds'] if r['in_run_seconds'] == r['in_run_seconds'] else r['seconds']) / me['in_run_seconds']:.1f}x), "
                      f"{me['mpx_per_cpu_s'] / r['mpx_per_cpu_s']:.1f}x per CPU second")
    for occ in (r for r in results if r["k"] == k and r["tool"] in ("geoortho-occlusion", "geoortho-quality")):
        if mine:
            me = mine[0]
            print(f"  {occ['tool']} / geoortho: {occ['seconds'] / me['seconds']:.2f}x wall time (in-run "
                  f"{occ['in_run_seconds'] / me['in_run_seconds']:.2f}x), {occ['cpu_s'] / me['cpu_s']:.2f}x CPU "
                  f"time; peak {occ['peak_rss_mb']:.0f} MB (goal at K = 8: <= 1.5x wall time, < 1 GB)")
    for cog in (r for r in results if r["k"] == k and r["tool"].startswith("geoortho-cog")):
        for peer in (r for r in results if r["k"] == k and r["tool"].startswith("gdalwarp")):
            print(f"  {cog['tool']} / {peer['tool']}: {cog['mpx_per_s'] / peer['mpx_per_s']:.1f}x wall-clock "
                  f"throughput, {cog['mpx_per_cpu_s'] / peer['mpx_per_cpu_s']:.1f}x per CPU second; file "
                  f"{cog['size_mb'] / peer['size_mb']:.2f} x the peer's")
    if mine:
        print(f"  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs: wall-clock figures are only "
              f"comparable within one run)")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--k", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--workdir", default="/tmp/geoortho-bench-ortho")
    ap.add_argument("--oty", default="/tmp/oty-venv/bin/oty")
    ap.add_argument("--tools", nargs="+", default=["geoortho", "geoortho-occlusion", "geoortho-numpy", "gdalwarp",
                                                   "gdalwarp-multi", "orthority"],
                    help="geoortho, geoortho-occlusion (--occlusion mask), geoortho-quality (and --quality), "
                         "geoortho-numpy (its numpy path: GEOORTHO_NATIVE=0), geoortho-cog (the default "
                         "output), geoortho-cog-deflate, gdalwarp, gdalwarp-multi, orthority")
    ap.add_argument("--json", default=None, help="Also write the results as JSON here.")
    ap.add_argument("--repeat", type=int, default=1,
                    help="Runs per tool and K; the medians of wall, CPU and peak memory are printed (default 1).")
    return ap


def main(argv=None):
    args = _parser().parse_args(argv)

    import geoortho

    d = data_dir()
    img1, dsm = d / "img_01.tif", d / "dsm_s2p.tif"
    if not img1.exists():
        sys.exit(f"shared data not found at {d} (set GEOORTHO_TEST_DATA)")
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    dem = geoortho.DEM(dsm, vertical="ellipsoid")
    tools = [t for t in args.tools]
    if ("gdalwarp" in tools or "gdalwarp-multi" in tools) and not shutil.which("gdalwarp"):
        print("note: gdalwarp not found (apt-get install gdal-bin); skipped")
        tools = [t for t in tools if not t.startswith("gdalwarp")]
    if "orthority" in tools and not os.path.exists(args.oty):
        print(f"note: Orthority not found at {args.oty}; skipped")
        tools.remove("orthority")
    results = []
    for k in args.k:
        src = make_scaled_image(img1, work / f"img_01_k{k}.tif", k)
        grid = grid_for(k)
        sub = error_window(grid)
        coord, model, crop = make_coordinate_crop(img1, work / f"coord_k{k}.tif", k, sub, dem)
        mpx = grid.width * grid.height / 1e6
        print(f"\nK = {k}: source {model.width} x {model.height} px, output {grid.width} x {grid.height} px "
              f"({mpx:.1f} Mpx) at {grid.resolution[0]:g} m")
        for tool in tools:
            engine = float("nan")
            out = work / f"{tool}_k{k}.tif"
            cout = work / f"{tool}_coord_k{k}.tif"
            if tool.startswith("geoortho"):
                # geoortho-numpy: the same engine with its C loop switched off (the numpy reference path)
                env = dict(os.environ, GEOORTHO_NATIVE="0") if tool == "geoortho-numpy" else None
                extra = GEOORTHO_OUTPUT[tool]
                if tool == "geoortho-quality":
                    extra = [*extra, str(work / f"quality_k{k}.tif")]
                dt, rss, cpu, engine = repeated(args.repeat, lambda: (*run(geoortho_cmd(src, out, dsm, grid, extra),
                                                                           env), engine_seconds(run.last_stderr)))
                run(geoortho_cmd(coord, cout, dsm, sub), env)
                out_mpx = mpx
            elif tool.startswith("gdalwarp"):
                multi = tool == "gdalwarp-multi"
                dt, rss, cpu = repeated(args.repeat, lambda: run(gdalwarp_cmd(src, out, dsm, grid, multi)))
                run(gdalwarp_cmd(coord, cout, dsm, sub, multi, nodata="nan"))
                out_mpx = mpx
            else:
                odir = work / f"oty_k{k}"
                odir.mkdir(exist_ok=True)
                dt, rss, cpu = repeated(args.repeat, lambda: run(oty_cmd(args.oty, src, odir, dsm, grid)))
                produced = sorted(odir.glob("*.tif"))
                import rasterio

                with rasterio.open(produced[0]) as ds:
                    out_mpx = ds.width * ds.height / 1e6
                cdir = work / f"oty_coord_k{k}"
                cdir.mkdir(exist_ok=True)
                run(oty_cmd(args.oty, coord, cdir, dsm, grid))
                cout = sorted(cdir.glob("*.tif"))[0]
            emax, emed, n = position_error(cout, model, dem, crop)
            size_mb = (out if out.exists() else produced[0]).stat().st_size / 1e6
            results.append({"k": k, "tool": tool, "mpx": out_mpx, "seconds": dt, "mpx_per_s": out_mpx / dt,
                            "size_mb": size_mb,
                            "cpu_s": cpu, "mpx_per_cpu_s": out_mpx / cpu, "peak_rss_mb": rss,
                            "in_run_seconds": engine,
                            "max_error_px": emax, "median_error_px": emed, "error_pixels": n})
            print(f"  {tool:15s} {dt:7.2f} s {out_mpx / dt:7.2f} Mpx/s | cpu {cpu:7.2f} s {out_mpx / cpu:6.2f} Mpx/cpu-s"
                  f" | peak {rss:6.0f} MB | {size_mb:7.1f} MB file | error max {emax:.4f} px, median {emed:.1e} px"
                  f" ({n} px)")
            if engine == engine:
                print(f"  {'':15s} in-run {engine:.2f} s {out_mpx / engine:7.2f} Mpx/s (without Python start-up)")
        _print_ratios(results, k)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main()
