"""The large cases of ``benchmarks/mosaic.py --scene large``: bounded memory at production size, and
``otbcli_Mosaic`` on the same orthos in the same run.

    .venv/bin/python benchmarks/mosaic.py --scene large                       # 24 and 213 Mpx
    .venv/bin/python benchmarks/mosaic.py --scene large --large 11x11 --keep /tmp/orthos   # one size, orthos kept

Each case (:mod:`geoortho.mosaic.largescene`: 1650-pixel orthos with 22 % overlap, their own gains and offsets,
over a procedural truth) runs ``geoortho mosaic`` (multiband, gain, graph-cut seams, every core, ``--no-quality``),
again with only the mosaic written as OTB writes it (``mosaic only``: :data:`MOSAIC_ONLY`, the same pixels), and
then, where it is installed, ``otbcli_Mosaic -comp.feather large -nodata 0`` writing a DEFLATE-tiled GeoTIFF
(OTB's default RAM budget and threads), each as a child process. Reported per tool: wall and CPU time, the
child's peak RSS (the ``VmHWM`` of it and its child processes, summed, sampled every 0.2 s), and over 24 windows of
1024 px read back from the mosaic the RMSE against the truth after one global gain and offset; for geoortho also the
seam visibility against the truth (its index gives the seams; OTB writes none), the peak RSS reached by the end of
each stage and the wall time by stage.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rasterio
import rasterio.windows

from geoortho.mosaic.quality import seam_visibility

#: OTB writes what geoortho's mosaic is (a DEFLATE-tiled GeoTIFF), through its extended file name.
OTB_DEFLATE = "?&gdal:co:TILED=YES&gdal:co:BLOCKXSIZE=512&gdal:co:BLOCKYSIZE=512&gdal:co:COMPRESS=DEFLATE" \
              "&gdal:co:ZLEVEL=4&gdal:co:PREDICTOR=2&gdal:co:BIGTIFF=IF_SAFER"


#: geoortho's options for the row "mosaic only": its output as OTB's (one tiled GeoTIFF, DEFLATE, no overviews),
#: the same mosaic pixels as its default outputs (COG with overviews, source index, seamlines).
MOSAIC_ONLY = ["--no-index", "--no-seamlines", "--co", "OVERVIEWS=NONE"]


def _tree(pid: int) -> list:
    """``pid`` and its descendants (``otbcli_Mosaic`` is a shell script that starts OTB's launcher as a child)."""
    out, todo = [], [pid]
    while todo:
        q = todo.pop()
        out.append(q)
        try:
            for task in os.listdir(f"/proc/{q}/task"):
                with open(f"/proc/{q}/task/{task}/children") as f:
                    todo += [int(c) for c in f.read().split()]
        except OSError:
            pass
    return out


def _hwm_mb(pid: int) -> float:
    """The process's peak RSS so far (``VmHWM``), MB; 0 once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return next((int(x.split()[1]) / 1024 for x in f if x.startswith("VmHWM")), 0.0)
    except OSError:
        return 0.0


def _follow_and_sample(p, stages):
    """Threads following the child's progress lines (standard error) and sampling its VmHWM into ``stages``."""
    state = {"stage": "plan"}

    def follow():
        for line in p.stderr:
            words = line.decode(errors="replace").split()
            if len(words) > 3 and words[2] in ("seams", "render"):
                state["stage"] = words[2] if not (words[2] == "render" and words[3] == "100.0%") else "end"

    def sample():
        while p.poll() is None:
            hwm = sum(_hwm_mb(pid) for pid in _tree(p.pid))
            stages[state["stage"]] = max(stages.get(state["stage"], 0.0), hwm)
            time.sleep(0.2)

    threads = [threading.Thread(target=follow, daemon=True), threading.Thread(target=sample, daemon=True)]
    for th in threads:
        th.start()
    return threads


def run_child(cmd, stages=None):
    """Run ``cmd``; wall time, CPU time and peak RSS (MB) of the child process, and its standard output.

    With a dict ``stages``, the child's progress lines (standard error) are followed and its peak RSS so far
    (``VmHWM``) sampled every 0.2 s: ``stages[stage]`` is the peak reached by the end of each stage ("plan" until
    the first progress line, "seams", "render", then "end": overviews, index, seamlines), and the peak returned is
    the largest of them (not wait4's ``ru_maxrss``, which includes this process's own peak: see below).
    """
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE if stages is not None else
                         subprocess.DEVNULL)
    if stages is not None:
        _follow_and_sample(p, stages)
    out = p.stdout.read()
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode:
        raise SystemExit(f"{cmd[0]} failed with exit code {p.returncode}")
    rss = ru.ru_maxrss / 1024
    if stages:
        # wait4's ru_maxrss is no measure here: Linux carries the spawning process's own high-water mark into the
        # child's at exec, and this process holds the large scenes (it reported 1935 MB for a 213 Mpx mosaic whose
        # own VmHWM was 570-588 MB, /usr/bin/time -v of the same command). The child's VmHWM, sampled every 0.2 s
        # until it exits, is the peak.
        rss = max(stages.values())
    return time.perf_counter() - t, ru.ru_utime + ru.ru_stime, rss, out


def large_scores(path, index_path, scene, windows=24, size=1024, seed=0):
    """RMSE against the truth (one global gain and offset) and, with an index, seam visibility against it, on
    sampled windows (the same windows for every tool on the same grid). Without an index (OTB's mosaic, whose
    nodata 0 is untagged) a pixel is valid where it is not 0 (the orthos' values are 1-255)."""
    from geoortho.mosaic.largescene import ORIGIN, RES, truth

    rng = np.random.default_rng(seed)
    ms, ts, vis, edges = [], [], [], []
    with rasterio.open(path) as ds, (rasterio.open(index_path) if index_path else _Null()) as di:
        r_off = int(round((ORIGIN[1] - ds.transform.f) / RES))
        c_off = int(round((ds.transform.c - ORIGIN[0]) / RES))
        for _ in range(windows):
            r0 = int(rng.integers(0, max(1, ds.height - size)))
            c0 = int(rng.integers(0, max(1, ds.width - size)))
            win = rasterio.windows.Window(c0, r0, min(size, ds.width), min(size, ds.height))
            m = ds.read(1, window=win).astype(np.float64)
            v = (ds.read_masks(1, window=win) > 0) & (m != 0 if di is None else True)
            t = truth(r_off + r0, c_off + c0, m.shape[0], m.shape[1], scene.seed).astype(np.float64)
            ms.append(m[v])
            ts.append(t[v])
            if di is None:
                continue
            lab = di.read(1, window=win).astype(np.int64)
            lab[lab == di.nodata] = -1
            sv = seam_visibility(m[None], v, lab, reference=t[None])
            if sv["edges"]:
                vis.append(sv["mean"] * sv["edges"])
                edges.append(sv["edges"])
    m, t = np.concatenate(ms), np.concatenate(ts)
    k = np.linalg.lstsq(np.stack([m, np.ones_like(m)], axis=1), t, rcond=None)[0]
    rmse = float(np.sqrt(np.mean((m * k[0] + k[1] - t) ** 2)))
    return rmse, (float(sum(vis) / max(1, sum(edges))) if di is not None else float("nan"))


class _Null:
    """A context manager standing for no index."""

    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _row(name, n, mpx, gen, wall, cpu, rss, rmse, vis):
    vis_s = f"{vis:9.2f}" if vis == vis else f"{'-':>9s}"
    print(f"{name:46s} {n:6d} {mpx:6.0f} {gen:7.1f} {wall:7.1f} {cpu:7.1f} {rss:8.0f} {rmse:6.2f} {vis_s} "
          f"{os.getloadavg()[0]:5.1f}", flush=True)


def _unlink(*paths):
    for f in paths:
        if f.exists():
            f.unlink()


def bench_large(work: Path, layouts, keep: Path | None):
    from geoortho.mosaic.largescene import make_large_scene

    otb = shutil.which("otbcli_Mosaic")
    print(f"\nLarge synthetic mosaics (each tool a child process, {os.cpu_count()} CPUs; one run each"
          + ("" if otb else "; otbcli_Mosaic not installed (Debian otb-bin): its rows skipped") + ")")
    print(f"{'case':46s} {'orthos':>6s} {'Mpx':>6s} {'gen s':>7s} {'wall s':>7s} {'cpu s':>7s} {'peak MB':>8s} "
          f"{'rmse':>6s} {'vis_truth':>9s} {'load':>5s}")
    for layout in layouts:
        d = (keep or work) / f"large_{layout[0]}x{layout[1]}"
        t = time.perf_counter()
        scene = make_large_scene(d, layout=layout)
        gen = time.perf_counter() - t
        case = f"{layout[0]}x{layout[1]} orthos of 1650 px"
        out = work / f"large_{layout[0]}x{layout[1]}.tif"
        index = Path(f"{out.with_suffix('')}.index.tif")
        cmd = [sys.executable, "-c", "from geoortho.cli import script_main; script_main()", "mosaic", *scene.paths,
               "-o", str(out), "--no-quality"]
        stages = {}
        wall, cpu, rss, report = run_child(cmd, stages)
        rmse, vis = large_scores(out, index, scene)
        _row(f"{case}: geoortho", len(scene.orthos), scene.megapixels, gen, wall, cpu, rss, rmse, vis)
        print("    peak RSS by the end of each stage (MB): "
              + ", ".join(f"{k} {v:.0f}" for k, v in stages.items()), flush=True)
        print("    wall s by stage (the mosaic's report): " + ", ".join(
            f"{k} {v:.1f}" for k, v in json.loads(report).get("seconds", {}).items()), flush=True)
        _unlink(out, index, Path(f"{out.with_suffix('')}.seamlines.gpkg"))
        # the same mosaic pixels as OTB writes them: one tiled GeoTIFF, no overviews, no index, no seamlines
        wall_1, cpu_1, rss_1, _ = run_child(cmd + MOSAIC_ONLY, {})
        rmse_1, _ = large_scores(out, None, scene)
        _row(f"{case}: geoortho, mosaic only", len(scene.orthos), scene.megapixels, gen, wall_1, cpu_1, rss_1,
             rmse_1, float("nan"))
        _unlink(out)
        if otb:
            o = work / f"otb_{layout[0]}x{layout[1]}.tif"
            ostages = {}
            wall_o, cpu_o, rss_o, _ = run_child([otb, "-il", *scene.paths, "-out", str(o) + OTB_DEFLATE, "uint8",
                                                 "-comp.feather", "large", "-nodata", "0"], ostages)
            rmse_o, _ = large_scores(o, None, scene)
            _row(f"{case}: otbcli_Mosaic", len(scene.orthos), scene.megapixels, gen, wall_o, cpu_o, rss_o, rmse_o,
                 float("nan"))
            print(f"    geoortho / otbcli_Mosaic: wall {wall / wall_o:.2f} x, CPU {cpu / cpu_o:.2f} x, "
                  f"peak memory {rss / rss_o:.2f} x; mosaic only: wall {wall_1 / wall_o:.2f} x, "
                  f"CPU {cpu_1 / cpu_o:.2f} x", flush=True)
            _unlink(o)
