"""Benchmark: RPC ground to image and image to ground, geoortho against GDAL's RPC transformer in the same run.

    .venv/bin/python benchmarks/rpc.py [--points 1000000] [--repeat 7] [--threads 1 2] [MODEL]
    .venv/bin/python benchmarks/rpc.py --agreement     # accuracy against GDAL for every RPC in the shared data

MODEL defaults to the Pleiades crop ``pleiades-reunion-pair/img_01.tif`` of the shared test data. The ground points
are random over the image footprint (localized from random pixels) at random heights through the RPC's height range,
so both libraries work on the same realistic points. For each method it prints the median wall time of ``--repeat``
runs, the throughput in points per second, and the ratio of GDAL's median time to geoortho's.

* ground to image: ``geoortho.rpc.project`` with ``engine="numpy"`` and ``engine="numba"`` (with 1 and more threads)
  against ``RPCTransformer.rowcol`` (which also floors to integers, as users call it) and against the unrounded
  ``RPCTransformer._transform``; before that, the numba engine's one-off costs in a fresh process: importing numba,
  and the first call (compiling the kernel, or loading it from numba's cache), both with an empty cache directory
  and with the normal (warm) cache;
* image to ground at given heights: ``geoortho.rpc.localize`` (Newton to 1e-10 px, every answer checked) against
  ``RPCTransformer.xy`` (GDAL's iteration, stopped at its default 0.1 px ``RPC_PIXEL_ERROR_THRESHOLD``).

The goal for ground to image is geoortho at least 10 times faster than GDAL. The machine may be shared: the
medians and the ratio measured in one run are what to compare, not absolute times across runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("GEOORTHO_TEST_DATA", ROOT.parent / "shared" / "data"))


def _median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from geoortho.rpc import kernels as k
t1 = time.perf_counter()
a = np.zeros(1000)
k.project(np.ones((4, 20)), 0.0, 0.0, 0.0, False, a, a, a)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def first_call_costs():
    """(import s, first call s) of the numba kernel in fresh processes: empty cache (compile), then warm cache."""
    import subprocess
    import tempfile

    out = {}
    with tempfile.TemporaryDirectory() as cache:
        for label in ("empty cache (compile)", "warm cache (load)"):
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            res = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True,
                                 cwd=ROOT, check=True)
            out[label] = tuple(float(x) for x in res.stdout.split())
    return out


def _interleaved(fns, repeat):
    """Median wall and CPU (process) time of each function, the functions run in turn in every round so that a
    shared machine's load falls on all of them alike."""
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in fns}


AGREEMENT_FILES = [
    "rpc-files/rpc_IKONOS.txt", "rpc-files/20191015_073816_ssc1d3_0011_basic_l1a_panchromatic_dn_RPC.TXT",
    "rpc-files/rpc_PLANET_L1A.txt", "rpc-files/rpc_PLANET_L1B.txt", "rpc-files/rpc_PLEIADES.xml",
    "rpc-files/rpc_SPOT6.xml", "rpc-files/rpc_WV2.xml", "rpc-files/rpc_WV3.xml", "rpc-files/JAX_068_001_RGB.json",
    "rpc-files/gdal-autotest/rpc_vrt_QB02_rpc.txt", "rpc-files/gdal-autotest/transformer_11_rpc.txt",
    "rpc-files/gdal-autotest/transformer_15_rpc.txt", "pleiades-reunion-pair/img_01.tif",
    "pleiades-reunion-pair/img_02.tif",
]


def agreement(n=100_000):
    """Max differences from GDAL at random points through each RPC's validity volume (offset +/- scale), and the
    fit of an RPC to each RPC."""
    from rasterio.transform import RPCTransformer, TransformDirection

    from geoortho.rpc import fit_rpc, localize, project
    from geoortho_rpc import open_rpc
    from geoortho_rpc.writers import _rasterio_rpc

    print(f"{n} random points per RPC through offset +/- scale in lon, lat and h")
    print(f"{'file':<34s} {'max |col,row - GDAL|':>20s} {'GDAL(localize) - px':>20s} {'not solved':>10s} "
          f"{'fit max px':>10s}")
    for name in AGREEMENT_FILES:
        path = DATA / name
        if not path.exists():
            print(f"{name:<34s} missing")
            continue
        model = open_rpc(path, domain_margin=0.0)
        r = model.rpc
        rng = np.random.default_rng(0)
        L, P, H = rng.uniform(-1, 1, (3, n))
        lon, lat, h = r.lon_off + L * r.lon_scale, r.lat_off + P * r.lat_scale, r.height_off + H * r.height_scale
        with RPCTransformer(_rasterio_rpc(r)) as tr:
            gc, gr = tr._transform(lon, lat, h, transform_direction=TransformDirection.reverse)
            c, rr = project(r, lon, lat, h)
            fwd = max(np.abs(c - gc).max(), np.abs(rr - gr).max())
            lo, la, st = localize(r, c, rr, h, margin=0.0)
            ok = st == 0
            bc, br = tr._transform(lo[ok], la[ok], h[ok], transform_direction=TransformDirection.reverse)
            inv = max(np.abs(bc - c[ok]).max(), np.abs(br - rr[ok]).max())
        fit = fit_rpc(open_rpc(path)).check_max_px
        print(f"{name.rsplit('/', 1)[-1][:34]:<34s} {fwd:20.2e} {inv:20.2e} {int((~ok).sum()):10d} {fit:10.1e}")


def _ground_to_image(tr, rpc, lon, lat, h, engines, args):
    """GDAL's RPC transformer against geoortho.rpc.project on every engine and thread count, interleaved."""
    from rasterio.transform import TransformDirection

    from geoortho.rpc import project

    n = lon.size
    fns = {
        "GDAL RPCTransformer.rowcol": lambda: tr.rowcol(lon, lat, h),
        "GDAL RPCTransformer._transform":
            lambda: tr._transform(lon, lat, h, transform_direction=TransformDirection.reverse),
    }
    for eng in engines:
        for k in args.threads:
            fns[f"project {eng} threads={k}"] = lambda k=k, eng=eng: project(rpc, lon, lat, h, threads=k,
                                                                             engine=eng)
    res = _interleaved(fns, args.repeat)
    print("\nground to image                         wall median          CPU median")
    for name, (wall, cpu) in res.items():
        print(f"  {name:<36s} {wall * 1e3:8.2f} ms {n / wall / 1e6:7.2f} Mpt/s  {cpu * 1e3:8.2f} ms")
    g_wall, g_cpu = res["GDAL RPCTransformer.rowcol"]
    for eng in engines:
        ours = {k: v for k, v in res.items() if k.startswith(f"project {eng} ")}
        best = min(ours, key=lambda k: ours[k][0])
        one = ours.get(f"project {eng} threads=1", ours[best])
        print(f"  ratio GDAL rowcol / project {eng}: wall {g_wall / ours[best][0]:.1f}x ({best.rsplit(' ', 1)[1]}), "
              f"wall {g_wall / one[0]:.1f}x and CPU {g_cpu / one[1]:.1f}x with one thread; goal >= 10x")


def _image_to_ground(tr, rpc, col, row, h, args):
    """GDAL's RPC transformer against geoortho.rpc.localize on up to 200,000 points."""
    from rasterio.transform import TransformDirection

    from geoortho.rpc import localize

    n = col.size
    m = min(n, 200_000)
    sub = slice(0, m)
    res = _interleaved({
        "GDAL RPCTransformer.xy (0.1 px)": lambda: tr.xy(row[sub] - 0.5, col[sub] - 0.5, h[sub], offset="center"),
        "geoortho.rpc.localize (1e-10 px)": lambda: localize(rpc, col[sub], row[sub], h[sub]),
    }, args.repeat)
    lon2, lat2, st = localize(rpc, col[sub], row[sub], h[sub])
    good = st == 0
    bc, br = tr._transform(lon2[good], lat2[good], h[sub][good], transform_direction=TransformDirection.reverse)
    err = np.hypot(bc - col[sub][good], br - row[sub][good])
    print(f"\nimage to ground ({m} points)                wall median          CPU median")
    for name, (wall, cpu) in res.items():
        print(f"  {name:<36s} {wall * 1e3:8.2f} ms {m / wall / 1e6:7.2f} Mpt/s  {cpu * 1e3:8.2f} ms")
    (gw, gc_), (ow, oc) = res.values()
    print(f"  ratio GDAL / geoortho: wall {gw / ow:.1f}x, CPU {gc_ / oc:.1f}x; {good.mean() * 100:.2f} % solved, "
          f"GDAL's ground to image of them returns the pixel to {err.max():.1e} px")


def main(argv=None):
    if argv is None and "--agreement" in sys.argv[1:]:
        agreement()
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", nargs="?", default=str(DATA / "pleiades-reunion-pair" / "img_01.tif"))
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, os.cpu_count() or 1])
    ap.add_argument("--sensor", default=None)
    args = ap.parse_args(argv)

    from rasterio.transform import RPCTransformer, TransformDirection

    import geoortho
    from geoortho.rpc import numba_available, project
    from geoortho_rpc.writers import _rasterio_rpc

    if not os.path.exists(args.model):
        sys.exit(f"benchmarks/rpc.py: {args.model} not found (set GEOORTHO_TEST_DATA or give MODEL)")
    model = geoortho.open_sensor(args.model, sensor=args.sensor)
    rpc = model.rpc
    n = args.points
    rng = np.random.default_rng(0)
    col = rng.uniform(0, model.width, n)
    row = rng.uniform(0, model.height, n)
    lo, hi = model.height_range_m()
    h = rng.uniform(lo, hi, n)
    lon, lat = model.image_to_ground(col, row, h)
    ok = np.isfinite(lon)
    lon, lat, h, col, row = lon[ok], lat[ok], h[ok], col[ok], row[ok]
    n = lon.size
    print(f"model {args.model} ({model.width} x {model.height} px), {n} points, median of {args.repeat} runs")

    tr = RPCTransformer(_rasterio_rpc(rpc))
    try:
        # Agreement first, on the benchmark's own points.
        gc, gr = tr._transform(lon, lat, h, transform_direction=TransformDirection.reverse)
        c, r = project(rpc, lon, lat, h)
        print(f"ground to image: max |geoortho - GDAL| = {max(np.abs(c - gc).max(), np.abs(r - gr).max()):.2e} px")

        engines = ["numpy"]
        if numba_available():
            engines.append("numba")
            cn, rn = project(rpc, lon, lat, h, engine="numba")
            c0, r0 = project(rpc, lon, lat, h, engine="numpy")
            print(f"ground to image: max |numba - numpy| = {max(np.abs(cn - c0).max(), np.abs(rn - r0).max()):.2e} px, "
                  f"max |numba - GDAL| = {max(np.abs(cn - gc).max(), np.abs(rn - gr).max()):.2e} px")
            print("numba one-off costs in a fresh process (import numba + kernel module, first call):")
            for label, (imp, first) in first_call_costs().items():
                print(f"  {label:<24s} import {imp * 1e3:7.1f} ms   first call {first * 1e3:8.1f} ms")
            for k in args.threads:  # this process's first call of each kernel, outside the timings
                project(rpc, lon, lat, h, engine="numba", threads=k)
        else:
            print("numba does not import here: numpy engine only")

        _ground_to_image(tr, rpc, lon, lat, h, engines, args)
        _image_to_ground(tr, rpc, col, row, h, args)
    finally:
        tr.close()


if __name__ == "__main__":
    main()
