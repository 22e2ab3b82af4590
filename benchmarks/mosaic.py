"""Mosaic benchmark: geoortho against Orfeo ToolBox's ``otbcli_Mosaic`` (feathering) and ``enblend``, same orthos,
same run.

    .venv/bin/python benchmarks/mosaic.py                 # synthetic block + Pleiades pair, 3 repeats
    .venv/bin/python benchmarks/mosaic.py --repeat 1 --scene synthetic
    .venv/bin/python benchmarks/mosaic.py --pictures docs  # also draw docs/mosaic-synthetic.png
    (docs/mosaic-pleiades.png comes from the commands in docs/mosaic.md: docs/make_pictures.py)
    .venv/bin/python benchmarks/mosaic.py --scene large    # the bounded-memory cases (20 and 200 Mpx)
    .venv/bin/python benchmarks/mosaic.py --scene large --large 6x6 --keep /tmp/orthos   # one size, orthos kept

Scenes: the synthetic block of :mod:`geoortho.mosaic.testscene` (480 x 720 px, 6 orthos with injected gains,
offsets, vignetting and leaning buildings; truth known) and the Pleiades pair's two orthos made with
``gdalwarp -rpc`` on s2p's DSM (needs gdal-bin and the shared data).

Figures, every output brought onto the same grid:

- ``time``: median wall time of the mosaic step (inputs prepared beforehand), every tool a command-line process on
  the same orthos (geoortho with ``--no-quality``: no measurement after the mosaic, as the peers make none), and its
  ratio to geoortho's; ``cpu``: the child's CPU time (user + system), steadier than the wall on a shared machine;
- ``outputs``: what each run wrote. geoortho's default is a COG with overviews, the source-index COG and the seamline
  GeoPackage; OTB and enblend write one plain GTiff. The row ``mosaic only`` is geoortho with ``--no-index
  --no-seamlines --co OVERVIEWS=NONE`` (the same mosaic pixels as the default), the closest to the peers' output;
- the start-up line: each tool's wall and CPU doing nothing (``--version``, ``--help``): the share of a small
  mosaic's time that no mosaic work changes;
- ``vis``: seam visibility, the mean radiometric step across seams in excess of the sources' own steps
  (:func:`geoortho.mosaic.quality.seam_visibility`), the seams of every output found the same way
  (:func:`~geoortho.mosaic.quality.effective_labels`: the source each pixel resembles), both judged against the
  sources each fitted to that output by a gain and offset (:func:`~geoortho.mosaic.quality.fitted_sources`), so a
  tool is measured against its own radiometry;
- ``sharp``: the mosaic's mean gradient magnitude over that of the same pixels taken straight from the fitted
  sources (1: as sharp as the sources; below 1: blurred, as averaging misregistered orthos does);
- synthetic only: ``rmse``, error against the truth ortho on the ground (away from buildings and their lean) after
  one global gain and offset (the radiometric level no overlap can observe), and ``vis_truth``, the step measured
  against the truth.

Large cases (``--scene large``): :mod:`mosaic_large` (bounded memory at 24 and 213 Mpx, and
``otbcli_Mosaic`` on the same orthos in the same run).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import rasterio
from rasterio.enums import Resampling
from rasterio.warp import reproject
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from geoortho.mosaic import mosaic, seams  # noqa: E402
from geoortho.mosaic.inputs import open_orthos  # noqa: E402
from geoortho.mosaic.quality import effective_labels, fitted_sources, seam_visibility  # noqa: E402
from geoortho.mosaic.testscene import make_block  # noqa: E402
from mosaic_large import MOSAIC_ONLY, bench_large  # noqa: E402

DATA = Path(os.environ.get("GEOORTHO_TEST_DATA", ROOT.parent / "shared" / "data"))


def synthetic_scene(work: Path):
    b = make_block(seed=0)
    paths = b.write(work / "synthetic")
    return {"name": "synthetic 480x720, 6 orthos", "orthos": paths["orthos"], "dsm": paths["dsm"], "block": b}


def pleiades_scene(work: Path):
    d = DATA / "pleiades-reunion-pair"
    if not (d / "dsm_s2p.tif").exists() or shutil.which("gdalwarp") is None:
        return None
    out = work / "pleiades"
    out.mkdir(parents=True, exist_ok=True)
    with rasterio.open(d / "dsm_s2p.tif") as ds:
        h = ds.read(1)
        prof = ds.profile
    holes = ~np.isfinite(h)
    idx = ndimage.distance_transform_edt(holes, return_distances=False, return_indices=True)
    prof.update(nodata=None)
    dsm = out / "dsm_filled.tif"
    with rasterio.open(dsm, "w", **prof) as ds:
        ds.write(h[tuple(idx)][None])
    orthos = []
    for name in ("img_01.tif", "img_02.tif"):
        o = out / f"ortho_{name}"
        subprocess.run(["gdalwarp", "-q", "-overwrite", "-rpc", "-to", f"RPC_DEM={dsm}", "-t_srs", "EPSG:32740",
                        "-tr", "0.5", "0.5", "-te", "359746.0", "7651553.5", "360106.5", "7651923.0", "-r", "cubic",
                        "-dstnodata", "0", str(d / name), str(o)], check=True)
        orthos.append(str(o))
    return {"name": "Pleiades pair, 2 orthos 739x721", "orthos": orthos, "dsm": str(dsm), "block": None}


def sources_on_grid(orthos):
    with open_orthos(orthos) as oset:
        g = oset.grid
        imgs = {s.index: oset.read(s, g, 0, 0) for s in oset.sources}
        return g, imgs, oset.dtype


def onto(path, grid, count):
    """A mosaic written by any tool, on ``grid`` (nearest), with its validity."""
    out = np.zeros((count + 1,) + grid.shape, np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(path) as ds:
            if ds.crs is None:  # enblend: same canvas as its inputs
                data = ds.read(out_dtype=np.float32)
                out[:count] = data[:count]
                out[count] = data[count] > 0 if ds.count > count else 1
            else:
                reproject(rasterio.band(ds, list(range(1, count + 1))), out, dst_transform=grid.transform,
                          dst_crs=rasterio.crs.CRS.from_wkt(grid.crs.to_wkt()), dst_alpha=count + 1,
                          resampling=Resampling.nearest)
    return out[:count], out[count] > 0


GEOORTHO = [sys.executable, "-c", "from geoortho.cli import script_main; script_main()"]


def run_geoortho(scene, work, blend, lean=False):
    """``geoortho mosaic`` as a child process, as a user runs it (``--no-quality``: no measurement after the mosaic,
    as the peers make none). ``lean``: only the mosaic, as OTB writes it (no source index, no seamlines, no
    overviews); the default writes the COG with overviews, the index COG and the seamline GeoPackage."""
    out = work / f"geoortho_{blend}{'_lean' if lean else ''}.tif"
    cmd = [*GEOORTHO, "mosaic", *scene["orthos"], "-o", str(out), "--dsm", scene["dsm"], "--blend", blend,
           "--no-quality", "--overwrite", "-q"]
    if lean:
        cmd += MOSAIC_ONLY
    return cmd, out


def outputs_of(path: Path) -> str:
    """What a run wrote: the mosaic's format (COG or GTiff, overviews) and its side files."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(path) as ds:
            layout = ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT", "")
            what = ["COG" if layout == "COG" else ds.driver, f"{len(ds.overviews(1))} ovr"]
    stem = path.with_suffix("")
    sides = (("index", f"{stem}.index.tif"), ("seamlines", f"{stem}.seamlines.gpkg"))
    what += [n for n, f in sides if Path(f).exists()]
    return " + ".join(what)


#: What ``geoortho mosaic`` imports before its first pixel (the mosaic only: no seamline GeoPackage, whose pyogrio
#: adds its own GDAL).
MOSAIC_IMPORTS = "from geoortho.cli import build_cli; import geoortho.cli.cmd_mosaic, geoortho.mosaic.runner"


def startup_seconds(repeat: int) -> dict:
    """Wall time of each tool doing nothing (the interpreter, imports and the command line; OTB's application
    loading): the share of a small mosaic's time no mosaic work changes."""
    cmds = {"geoortho --version": [*GEOORTHO, "--version"], "geoortho mosaic --help": [*GEOORTHO, "mosaic", "--help"],
            "geoortho mosaic's imports": [sys.executable, "-c", MOSAIC_IMPORTS]}
    if shutil.which("otbcli_Mosaic"):
        cmds["otbcli_Mosaic -help"] = ["otbcli_Mosaic", "-help"]
    out = {}
    for name, cmd in cmds.items():
        runs = [timed(cmd, check=False)[:2] for _ in range(repeat)]
        out[name] = (statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs))
    return out


#: GDAL creation options (OTB's extended file name) for OTB to write what geoortho's "mosaic only" writes: a
#: DEFLATE-tiled GeoTIFF, level 4, the integer predictor, 512-pixel blocks (geoortho's is a COG of that).
OTB_DEFLATE = "?&gdal:co:TILED=YES&gdal:co:BLOCKXSIZE=512&gdal:co:BLOCKYSIZE=512&gdal:co:COMPRESS=DEFLATE" \
              "&gdal:co:ZLEVEL=4&gdal:co:PREDICTOR=2"


def run_otb(scene, work, harmo, deflate=False):
    out = work / (("otb_harmo" if harmo else "otb") + ("_deflate" if deflate else "") + ".tif")
    dtype = "uint16" if "Pleiades" in scene["name"] else "uint8"
    cmd = ["otbcli_Mosaic", "-il", *scene["orthos"], "-out", str(out) + (OTB_DEFLATE if deflate else ""), dtype,
           "-comp.feather", "large", "-nodata", "0"]
    if harmo:
        cmd += ["-harmo.method", "band", "-harmo.cost", "rmse"]
    return cmd, out


def otb_version() -> str:
    r = subprocess.run(["otbcli_Mosaic", "-version"], capture_output=True, text=True)
    return (r.stdout + r.stderr).strip().splitlines()[0] if (r.stdout + r.stderr).strip() else "unknown version"


def run_enblend(scene, work, grid, imgs, dtype):
    ins = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, (d, v) in imgs.items():
            p = work / f"enblend_in_{i}.tif"
            top = np.iinfo(np.dtype(dtype)).max
            with rasterio.open(p, "w", driver="GTiff", width=grid.width, height=grid.height, count=d.shape[0] + 1,
                               dtype=dtype, photometric="MINISBLACK", alpha="YES", profile="BASELINE") as ds:
                ds.write(np.clip(np.rint(d), 0, top).astype(dtype), list(range(1, d.shape[0] + 1)))
                ds.write(np.where(v, top, 0).astype(dtype), d.shape[0] + 1)
            ins.append(str(p))
    out = work / "enblend.tif"
    return ["enblend", "-o", str(out), *ins], out


def timed(cmd, check=True) -> tuple[float, float, bytes]:
    """Wall time and CPU time (user + system, the child's) of one run of ``cmd``, and its standard output."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, check=check, capture_output=True)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), r.stdout


def scores(m, v, imgs, block):
    ref = fitted_sources(m, v, imgs)
    lab = effective_labels(m, ref)
    s = {"vis": seam_visibility(m, v, lab, reference=ref)["mean"]}
    # sharpness: gradient energy of the mosaic against the same pixels taken from the (fitted) sources;
    # averaging misregistered images (feathering over a whole overlap) blurs, and shows as < 1
    hard = np.zeros_like(m)
    for i, (d, _) in ref.items():
        hard[:, lab == i] = d[:, lab == i]
    inner = ndimage.binary_erosion(v & (lab >= 0), iterations=2)

    def grad(a):
        return np.hypot(ndimage.sobel(a.mean(axis=0), 0), ndimage.sobel(a.mean(axis=0), 1))[inner].mean()
    s["sharp"] = float(grad(m) / grad(hard))
    if block is not None:
        ground = ~ndimage.binary_dilation(block.buildings, iterations=int(block.max_lean_px) + 2)
        sel = v & ground
        A = np.stack([m[0][sel], np.ones(sel.sum())], axis=1)
        k = np.linalg.lstsq(A, block.truth[0][sel], rcond=None)[0]
        err = m * k[0] + k[1] - block.truth
        s["rmse"] = float(np.sqrt(np.mean(err[:, sel] ** 2)))
        s["vis_truth"] = seam_visibility(m, v & ground, lab, reference=block.truth)["mean"]
    return s


def bench(scene, work, repeat):
    grid, imgs, dtype = sources_on_grid(scene["orthos"])
    count = next(iter(imgs.values()))[0].shape[0]
    runs = {"geoortho multiband+gain+dsm": run_geoortho(scene, work, "multiband"),
            "geoortho feather+gain+dsm": run_geoortho(scene, work, "feather"),
            "geoortho multiband, mosaic only": run_geoortho(scene, work, "multiband", lean=True)}
    if shutil.which("otbcli_Mosaic"):
        runs["otbcli_Mosaic feather large"] = run_otb(scene, work, False)
        runs["otbcli_Mosaic feather large, DEFLATE"] = run_otb(scene, work, False, deflate=True)
        runs["otbcli_Mosaic feather+harmo band"] = run_otb(scene, work, True)
        print(f"OTB: {otb_version()}; otbcli_Mosaic -il ORTHO... -out OUT.tif uint8|uint16 -comp.feather large "
              f"-nodata 0 [-harmo.method band -harmo.cost rmse]; DEFLATE row: OUT.tif{OTB_DEFLATE}")
    else:
        print("otbcli_Mosaic not installed (Debian otb-bin): skipped")
    if shutil.which("enblend"):
        runs["enblend"] = run_enblend(scene, work, grid, imgs, dtype)
    else:
        print("enblend not installed (Debian enblend): skipped")
    rows, stages = [], {}
    for name, (times, out) in interleaved(runs, repeat).items():
        m, v = onto(out, grid, count)
        s = scores(m, v, imgs, scene["block"])
        s["cpu"] = statistics.median(t[1] for t in times)
        rows.append((name, statistics.median(t[0] for t in times), s, outputs_of(out)))
        if name.startswith("geoortho"):
            stages[name] = stage_seconds(times)
    base_t, base = rows[0][1], rows[0][2]
    print(f"\n{scene['name']}  (median of {repeat}; ratios against {rows[0][0]})")
    cols = ["cpu", "vis", "sharp"] + (["vis_truth", "rmse"] if scene["block"] is not None else [])
    print(f"{'method':36s} {'time s':>8s} {'x':>6s} " + " ".join(f"{c:>10s} {'x':>6s}" for c in cols)
          + "  outputs")
    for name, t, s, what in rows:
        line = f"{name:36s} {t:8.2f} {t / base_t:6.2f} "
        line += " ".join(f"{s[c]:10.3f} {s[c] / base[c] if base[c] else float('nan'):6.2f}" for c in cols)
        print(line + f"  {what}")
    print_goal(rows, stages)
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    return grid, imgs, rows


def interleaved(runs: dict, repeat: int) -> dict:
    """Every command run ``repeat`` times, the tools taking turns (so a change of load meets them all): name ->
    (the runs' :func:`timed` results, the output)."""
    times = {name: [] for name in runs}
    for _ in range(repeat):
        for name, (cmd, _) in runs.items():
            times[name].append(timed(cmd))
    return {name: (times[name], out) for name, (_, out) in runs.items()}


def stage_seconds(times) -> dict:
    """Median wall seconds of geoortho's stages over the runs (its JSON report's ``seconds``), and ``start-up``:
    the process's wall time less the report's ``total`` (interpreter, imports, command line, the report itself)."""
    import json

    per = [dict(json.loads(out)["seconds"], process=wall) for wall, _, out in times]
    keys = [k for k in ("plan", "refine", "render", "write", "seamlines", "quality", "total") if k in per[0]]
    med = {k: statistics.median(p[k] for p in per) for k in keys}
    med["start-up"] = statistics.median(p["process"] - p["total"] for p in per)
    return med


def print_goal(rows, stages) -> None:
    """Issue 14's goal, in this run: geoortho's mosaic at least as fast as otbcli_Mosaic, wall and CPU; then where
    geoortho's time goes."""
    by = {name: (t, s["cpu"]) for name, t, s, _ in rows}
    pairs = [("geoortho multiband+gain+dsm", "otbcli_Mosaic feather large"),
             ("geoortho multiband, mosaic only", "otbcli_Mosaic feather large, DEFLATE")]
    for g, o in pairs:
        if g in by and o in by:
            (gw, gc), (ow, oc) = by[g], by[o]
            verdict = "met" if gw <= ow else "NOT met"
            print(f"goal ({g} / {o}): wall {gw / ow:.2f} x, CPU {gc / oc:.2f} x: {verdict}")
    for name, st in stages.items():
        print(f"  {name}, median wall s: " + ", ".join(f"{k} {v:.3f}" for k, v in st.items()))


def pictures(directory: Path, work: Path, scene_syn, scene_pl):
    import cv2

    directory.mkdir(parents=True, exist_ok=True)

    def gray(a, v, lo=None, hi=None):
        if lo is None:
            lo, hi = np.percentile(a[v], [1, 99])
        g = np.clip((a - lo) / (hi - lo) * 255, 0, 255).astype(np.uint8)
        g[~v] = 0
        return np.stack([g] * 3, -1), lo, hi

    def seams_on(rgb, lab, colour=(255, 0, 0)):
        e = seams.label_boundaries(lab)
        out = rgb.copy()
        out[e] = colour
        return out

    def label(img, text):
        img = img.copy()
        cv2.putText(img, text, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(img, text, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 0), 2, cv2.LINE_AA)
        return img

    def save(path, img, width=1400):
        if img.shape[1] > width:
            img = cv2.resize(img, (width, int(round(img.shape[0] * width / img.shape[1]))), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(path), img[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])

    def index(p):
        with rasterio.open(p) as ds:
            a = ds.read(1).astype(np.int64)
            a[a == ds.nodata] = -1
        return a

    if scene_pl is not None:
        r = mosaic(scene_pl["orthos"], work / "pl_pic.tif", dsm=scene_pl["dsm"], quality=False, overwrite=True)
        with rasterio.open(r.path) as ds:
            m, v = ds.read(1).astype(float), ds.dataset_mask() > 0
        raw = mosaic(scene_pl["orthos"], work / "pl_raw.tif", blend="none", balance="none", quality=False,
                     overwrite=True)
        with rasterio.open(raw.path) as ds:
            mr = ds.read(1).astype(float)
        g, lo, hi = gray(m, v)
        gr, _, _ = gray(mr, v, lo, hi)
        lab = index(r.index_path)
        panel = np.concatenate([label(seams_on(gr, index(raw.index_path)), "cut, no balance/blend"),
                                label(g, "geoortho mosaic"), label(seams_on(g, lab), "its seamline")], axis=1)
        save(directory / "mosaic-pleiades-gdalwarp.png", panel)  # docs/mosaic-pleiades.png: docs/make_pictures.py
    if scene_syn is not None:
        from geoortho.mosaic.blend import feather_plain

        b = scene_syn["block"]
        imgs = {k: b.full(k) for k in range(len(b.images))}
        fm, fv = feather_plain(imgs)
        r = mosaic(scene_syn["orthos"], work / "syn_pic.tif", dsm=scene_syn["dsm"], quality=False, overwrite=True)
        nod = mosaic(scene_syn["orthos"], work / "syn_nodsm.tif", blend="none", seams="nadir", quality=False,
                     overwrite=True)
        with rasterio.open(r.path) as ds:
            m, v = ds.read(1).astype(float), ds.dataset_mask() > 0
        t, lo, hi = gray(b.truth[0], np.ones(b.shape, bool))
        f, _, _ = gray(fm[0], fv, lo, hi)
        g, _, _ = gray(m, v, lo, hi)
        bmask = np.zeros(b.shape + (3,), np.uint8)
        bmask[b.buildings] = (200, 200, 200)
        top = np.concatenate([label(t, "truth"), label(f, "plain feathering")], axis=1)
        bot = np.concatenate([label(seams_on(g, index(r.index_path)), "geoortho: seams + gain + multiband"),
                              label(seams_on(seams_on(bmask, index(nod.index_path), (0, 120, 255)),
                                             index(r.index_path)), "seams on buildings: nadir (blue), cut+DSM (red)")],
                             axis=1)
        save(directory / "mosaic-synthetic.png", np.concatenate([top, bot], axis=0), width=1100)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scene", choices=["synthetic", "pleiades", "large", "all"], default="all")
    ap.add_argument("--large", default="3x4,11x11", help="ortho layouts of the large cases (rows x cols, comma list)")
    ap.add_argument("--keep", type=Path, default=None, help="folder keeping (and reusing) the large cases' orthos")
    ap.add_argument("--pictures", type=Path, default=None, help="directory for docs pictures")
    a = ap.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.1f}")
    if a.scene != "large":
        print("every tool runs as a command-line process on the same orthos; start-up, nothing done (median wall / "
              "CPU): " + ", ".join(f"{k} {w:.2f} / {c:.2f} s" for k, (w, c) in startup_seconds(a.repeat).items()))
    with tempfile.TemporaryDirectory(prefix="geoortho-mosaic-bench-") as tmp:
        work = Path(tmp)
        syn = synthetic_scene(work) if a.scene in ("synthetic", "all") else None
        pl = pleiades_scene(work) if a.scene in ("pleiades", "all") else None
        if a.scene in ("pleiades", "all") and pl is None:
            print("Pleiades pair skipped: shared data or gdalwarp missing")
        for sc in (syn, pl):
            if sc is not None:
                w = work / sc["name"].split()[0]
                w.mkdir(exist_ok=True)
                bench(sc, w, a.repeat)
        if a.pictures is not None:
            pictures(a.pictures, work, syn, pl)
            print(f"pictures written to {a.pictures}")
        if a.scene in ("large", "all"):
            layouts = [tuple(int(x) for x in s.split("x")) for s in a.large.split(",") if s]
            bench_large(work, layouts, a.keep)


if __name__ == "__main__":
    main()
