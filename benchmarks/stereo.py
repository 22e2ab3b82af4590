"""Dense matching on a rectified synthetic pair: geoortho's census + SGM against OpenCV's StereoSGBM, in one run.

    .venv/bin/python benchmarks/stereo.py [--sizes 320x240,1024x768 | --width W --height H] [--repeat 3]

The pair is geoortho.synthetic's two-image block (known DSM), rectified by ``geoortho.stereo.rectify_pair``
(calibrated). The true disparity of every left rectified pixel comes from the truth: its ray meets the true DSM
(``geoortho.synthetic.intersect_rays``), the point is projected into the right image, and pixels the right camera
does not see (occluded: its own ray meets the surface elsewhere) are left out. Both matchers get the same rectified
8-bit images and disparity range (from the tie points), and each result is also refined by ``refine_lk``.
Printed per pair size and method: wall and CPU time (medians of ``--repeat`` runs; the CPU time is the process's,
all threads; numba compiled beforehand), completeness (share
of evaluable pixels with a disparity), median |error|, share of errors over 1 px, and the DSM from it against the true
DSM on open ground (cells more than 2 m from a building), the mean distance of its building edges from the true ones;
geoortho's time per step (cost, aggregation, winners and checks), each geoortho variant's time as a multiple of SGBM's
at that size, and the whole images -> DSM chain's time. geoortho's default: the C kernel when built, 8 paths, on the
CPUs the process may use (SGBM's HH mode runs on one).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _truth_disparity(rect, models, surface, shape, step=1):
    from geoortho.stereo.calibrated import from_rectified, to_rectified
    from geoortho.synthetic import intersect_rays

    rows, cols = shape
    v, u = np.mgrid[0:rows:step, 0:cols:step]
    uu, vv = u.ravel() + 0.5, v.ravel() + 0.5
    c1, r1 = from_rectified(rect, models[0], 0, uu, vv)
    inside = (c1 > 0) & (c1 < models[0].width) & (r1 > 0) & (r1 < models[0].height)
    truth = np.full(uu.size, np.nan)
    idx = np.flatnonzero(inside)
    lon, lat, h = intersect_rays(models[0], surface, c1[idx], r1[idx])
    c2, r2 = models[1].ground_to_image(lon, lat, h)
    seen = (c2 > 0) & (c2 < models[1].width) & (r2 > 0) & (r2 < models[1].height)
    lon2, lat2, h2 = np.full(idx.size, np.nan), np.full(idx.size, np.nan), np.full(idx.size, np.nan)
    k = np.flatnonzero(seen)
    lon2[k], lat2[k], h2[k] = intersect_rays(models[1], surface, c2[k], r2[k])
    same = seen & (np.abs(h2 - h) < 0.05) & (np.hypot((lon2 - lon) * 1e5, (lat2 - lat) * 1e5) < 0.05)
    u2, _ = to_rectified(rect, models[1], 1, c2, r2)
    truth[idx[same]] = uu[idx[same]] - u2[same]
    return truth.reshape(v.shape)


def _dsm_error(rect, models, disparity, terrain):
    from scipy.ndimage import binary_dilation, map_coordinates

    from geoortho.stereo.dsm import grid_points, points_from_disparity

    lon, lat, h, _ = points_from_disparity(rect, models[0], models[1], disparity)
    g = grid_points(lon, lat, h, resolution_m=terrain.grid.transform.a, crs=terrain.grid.crs)
    x, y = g.grid.xy()
    r, c = terrain.grid.rowcol(x, y)
    truth = map_coordinates(terrain.dsm, [r - 0.5, c - 0.5], order=1, mode="nearest")
    near = binary_dilation(terrain.building_mask_on(g.grid), iterations=int(round(2.0 / g.grid.transform.a)))
    ok = np.isfinite(g.height) & ~near
    dh = np.abs(g.height - truth)[ok]
    return (float(np.median(dh)), float(np.percentile(dh, 90)), float(ok.sum() / (~near).sum()),
            _edge_error(g, terrain))


def _edge_error(g, terrain):
    """Mean distance (metres) from the DSM's building edges (cells over 1.5 m above the true bare earth, next to
    cells below) to the true footprints' edges (``geoortho.stereo.dsm.edge_distance``)."""
    from scipy.ndimage import map_coordinates

    from geoortho.stereo.dsm import edge_distance

    x, y = g.grid.xy()
    r, c = terrain.grid.rowcol(x, y)
    dtm = map_coordinates(terrain.dtm, [r - 0.5, c - 0.5], order=1, mode="nearest")
    return edge_distance(g.height, dtm, terrain.building_mask_on(g.grid), cell_m=g.grid.transform.a)


def _timed(fn, repeat, cpu=None):
    """The result and the median wall time of ``repeat`` runs (``cpu``: a list that gets the median CPU time of the
    process, all threads)."""
    times, cpus, out = [], [], None
    for _ in range(repeat):
        c, t = time.process_time(), time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    if cpu is not None:
        cpu.append(statistics.median(cpus))
    return out, statistics.median(times)


def _pair(width, height, seed):
    """The rectified synthetic pair, its truth and the disparity range from the tie points."""
    from geoortho.stereo import calibrated_rectification, pair_tie_points, rectify_pair
    from geoortho.stereo.calibrated import to_rectified
    from geoortho.synthetic import make_scene

    scene = make_scene(n_images=2, width=width, height=height, focal_px=1.5 * width, workers=1, seed=seed,
                       supersample=2, radiometry=False, n_gcp=0, n_check=0)
    names = [c.name for c in scene.cameras]
    models = [scene.models[n] for n in names]
    images = [scene.images[n] for n in names]
    t0 = time.perf_counter()
    ties = pair_tie_points(*[im.astype(float).mean(axis=0) for im in images])
    pair = rectify_pair(*images, *models, ties=ties)
    rect = calibrated_rectification(*models)
    t_rect = time.perf_counter() - t0
    u1, _ = to_rectified(rect, models[0], 0, *ties.xy1.T)
    u2, _ = to_rectified(rect, models[1], 1, *ties.xy2.T)
    dd = u1 - u2
    d_range = int(np.floor(dd.min())) - 4, int(np.ceil(dd.max())) + 4
    L = np.clip(pair.images[0].astype(np.float32).mean(axis=0), 0, 255).astype(np.uint8)
    R = np.clip(pair.images[1].astype(np.float32).mean(axis=0), 0, 255).astype(np.uint8)
    truth = _truth_disparity(rect, models, scene.terrain.surface(), L.shape)
    return scene, models, rect, L, R, pair.valid, truth, d_range, t_rect


def _methods(L, R, vl, vr, d_range, threads):
    """(label, matcher, its phase times or None) of the compared matchers; the first is geoortho's default."""
    import cv2

    from geoortho.stereo.sgm import sgm

    dmin, dmax = d_range
    nd = int(np.ceil((dmax - dmin + 1) / 16.0) * 16)
    sgbm = cv2.StereoSGBM_create(minDisparity=dmin, numDisparities=nd, blockSize=5, P1=8 * 25, P2=32 * 25,
                                 uniquenessRatio=10, disp12MaxDiff=1, mode=cv2.STEREO_SGBM_MODE_HH)

    rows, cols = L.shape
    xx = np.arange(cols, dtype=np.float32)[None, :]

    def run_sgbm():
        d = sgbm.compute(L, R).astype(np.float32) / 16.0
        d[(d < dmin) | ~vl] = np.nan
        # as geoortho's matcher: no disparity whose right pixel is not in the right image (SGBM has no masks)
        xr = np.floor(xx - np.nan_to_num(d) + 0.5).astype(np.int64)
        seen = (xr >= 0) & (xr < cols)
        seen[seen] = vr[np.nonzero(seen)[0], xr[seen]]
        d[~seen] = np.nan
        return d

    def ours(phases=None, **kw):
        kw.setdefault("threads", threads)
        return lambda: sgm(L, R, d_range, valid_left=vl, valid_right=vr, timings=phases, **kw).disparity

    n = threads or "all"
    out = [(f"geoortho census+SGM ({n} thr)", ours, {}),
           ("geoortho census+SGM (1 thread)", lambda phases: ours(phases, threads=1), {}),
           ("geoortho census+SGM 5 paths", lambda phases: ours(phases, paths=5), {}),
           ("geoortho NCC+SGM", lambda phases: ours(phases, cost="ncc"), {}),
           ("geoortho reference (numba)", lambda phases: ours(phases, kernel="reference"), {}),
           ("cv2.StereoSGBM (HH, block 5)", lambda phases: run_sgbm, None)]
    return out


def _run_size(width, height, args):
    from geoortho.stereo.dsm import grid_points, points_from_disparity
    from geoortho.stereo.sgm import refine_lk

    scene, models, rect, L, R, (vl, vr), truth, (dmin, dmax), t_rect = _pair(width, height, args.seed)
    evaluable = np.isfinite(truth) & vl
    print(f"\npair: {width} x {height} px, rectified {L.shape[1]} x {L.shape[0]}, disparities {dmin}..{dmax}, "
          f"{int(evaluable.sum())} evaluable pixels; rectify {t_rect:.2f} s")
    rows, phases = [], []
    for label, make, ph in _methods(L, R, vl, vr, (dmin, dmax), args.threads):
        fn = make(ph)
        fn()  # numba compiles (or loads its cache) once
        cpu = []
        d, t = _timed(fn, args.repeat, cpu)
        if ph is not None:
            phases.append((label, dict(ph)))
        variants = [(label, d, t, cpu[0])]
        if label.startswith("geoortho census+SGM (") or label.startswith("cv2"):
            dl, tl = _timed(lambda: refine_lk(L, R, d), args.repeat, cpu)
            variants.append((label + " + refine_lk", dl, t + tl, cpu[0] + cpu[1]))
        for name, dm, tt, tc in variants:
            e = np.abs(dm - truth)[evaluable]
            has = np.isfinite(e)
            med, p90, comp, edge = _dsm_error(rect, models, dm, scene.terrain)
            rows.append((name, tt, has.mean(), np.median(e[has]), (e[has] > 1).mean(), med, p90, comp, edge, tc))
    print(f"{'method':40s} {'time s':>7s} {'cpu s':>7s} {'complete':>9s} {'med|err|':>9s} {'>1px':>7s} "
          f"{'DSM med|dh|':>12s} {'p90':>6s} {'cells':>6s} {'edges m':>8s}")
    for r in rows:
        print(f"{r[0]:40s} {r[1]:7.3f} {r[9]:7.3f} {r[2]:9.3f} {r[3]:9.3f} {r[4]:7.3f} {r[5]:10.3f} m {r[6]:6.3f} "
              f"{r[7]:6.3f} {r[8]:8.3f}")
    for label, ph in phases:  # the last repeat's
        print(f"  phases of {label}: " + ", ".join(f"{k} {v:.3f} s" for k, v in ph.items()))
    t_sgbm = next(r[1] for r in rows if r[0].startswith("cv2") and "refine" not in r[0])
    c_sgbm = next(r[9] for r in rows if r[0].startswith("cv2") and "refine" not in r[0])
    ratios = {r[0]: r[1] / t_sgbm for r in rows if r[0].startswith("geoortho") and "refine" not in r[0]}
    print(f"time / SGBM's at {width} x {height}: " + "; ".join(f"{k} {v:.2f}" for k, v in ratios.items()))
    print(f"CPU time / SGBM's (all threads; robust on a loaded machine): "
          + "; ".join(f"{r[0]} {r[9] / c_sgbm:.2f}" for r in rows if r[0].startswith("geoortho")
                      and "refine" not in r[0]))
    print(f"GSD {scene.config.gsd_m} m (half: {scene.config.gsd_m / 2} m)")
    t = time.perf_counter()
    d = _methods(L, R, vl, vr, (dmin, dmax), args.threads)[0][1](None)()
    lon, lat, h, _ = points_from_disparity(rect, models[0], models[1], d)
    grid_points(lon, lat, h, resolution_m=0.25, crs=scene.terrain.grid.crs)
    print(f"images -> DSM chain: {t_rect + time.perf_counter() - t:.2f} s (tie points, rectification, matching, "
          "triangulation, gridding)")
    return ratios


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=None, help="one pair of this size (default: the --sizes)")
    ap.add_argument("--height", type=int, default=None)
    ap.add_argument("--sizes", default="320x240,1024x768", help="pairs to run, WxH comma-separated")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="geoortho's threads (default: the CPUs it may use)")
    args = ap.parse_args(argv)
    import os

    from geoortho.stereo import sgm_native

    if args.width or args.height:
        sizes = [(args.width or 480, args.height or 360)]
    else:
        sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    print(f"geoortho kernel: {'C (geoortho.stereo._sgm)' if sgm_native.AVAILABLE else 'numba reference'}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    summary = [(w, h, _run_size(w, h, args)) for w, h in sizes]
    print()
    for w, h, ratios in summary:
        k = next(iter(ratios))
        print(f"{w} x {h}: {k} takes {ratios[k]:.2f} x SGBM's time (goal: <= 2)")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
