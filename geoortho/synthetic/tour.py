"""The demo: a synthetic drone block made, orthorectified, mosaicked and assessed against its known truth.

:func:`run_demo` is what ``geoortho demo OUTDIR`` runs. Every step goes through the same public functions (and the
same files) a user would use: the scene is written as files, each image is orthorectified from its image file and
camera sidecar onto the DSM file with :func:`geoortho.orthorectify`, the orthos are mosaicked with
:func:`geoortho.mosaic.mosaic`, and the check points measured in the mosaic are graded by
:func:`geoortho.accuracy.assess` into an HTML report.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio

from ..atomic import check_folder, write_text
from ..crs import as_crs
from ..errors import InputFileError
from ..grid import GeoGrid
from .compare import misregistration, truth_on_grid, window_shift
from .render import visible_from_heights
from .scene import SceneConfig, make_scene, write_scene

#: Pass marks of the demo (output pixels, RMS over windows).
MAX_ORTHO_RMS_PX = 0.1
MAX_MOSAIC_RMS_PX = 0.2


@dataclass
class DemoResult:
    """What the demo made and measured (see :meth:`as_dict`); ``ok`` is False when a figure misses its mark."""

    outdir: Path
    orthos: dict = field(default_factory=dict)
    mosaic: dict = field(default_factory=dict)
    accuracy: dict = field(default_factory=dict)
    batch: dict = field(default_factory=dict)
    stereo: dict = field(default_factory=dict)
    ghosts: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    problems: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        return {"outdir": str(self.outdir), "ok": self.ok, "problems": self.problems, "orthos": self.orthos,
                "mosaic": self.mosaic, "accuracy": self.accuracy, "batch": self.batch, "stereo": self.stereo,
                "ghosts": self.ghosts,
                "seconds": {k: round(v, 2) for k, v in self.seconds.items()}}


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the rendering processes), user plus system."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _read(path):
    with rasterio.open(path) as src:
        data = src.read().astype(np.float64)
        valid = src.dataset_mask() > 0
        grid = GeoGrid(as_crs(src.crs), src.transform, (src.height, src.width))
    return data, valid, grid


def wall_zone(terrain, grid: GeoGrid, distance_m: float) -> np.ndarray:
    """Pixels of ``grid`` within ``distance_m`` of a building's outline: where relief displacement and occlusion
    make any ortho differ from the true orthophoto."""
    x, y = grid.xy()
    out = np.zeros(grid.shape, dtype=bool)
    d = distance_m
    for b in terrain.buildings:
        outer = (x > b.xmin - d) & (x < b.xmax + d) & (y > b.ymin - d) & (y < b.ymax + d)
        inner = (x > b.xmin + d) & (x < b.xmax - d) & (y > b.ymin + d) & (y < b.ymax - d)
        out |= outer & ~inner
    return out


def measure_points(data, valid, grid: GeoGrid, truth, points, *, window_px: int = 32, exclude=None):
    """Where check points appear in an ortho: each point's window is matched against the true orthophoto.

    Returns ``(ids, x, y)`` of the points measured (metres, grid CRS); points whose window is incomplete, excluded or
    not matched are left out.
    """
    import cv2

    w, pad = int(window_px), 4
    han = cv2.createHanningWindow((w, w), cv2.CV_64F)
    a, b = data.mean(axis=0), truth_on_grid(truth, grid).mean(axis=0)
    good = valid & np.isfinite(a) & np.isfinite(b)
    if exclude is not None:
        good &= ~exclude
    ids, xs, ys = [], [], []
    rows, cols = grid.shape
    rr, cc = grid.rowcol(points.x, points.y)
    for i, pid in enumerate(points.ids):
        r0, c0 = int(round(rr[i] - w / 2)), int(round(cc[i] - w / 2))
        if r0 - pad < 0 or c0 - pad < 0 or r0 + w + pad > rows or c0 + w + pad > cols:
            continue
        if not good[r0 - pad:r0 + w + pad, c0 - pad:c0 + w + pad].all():
            continue
        wb = b[r0:r0 + w, c0:c0 + w]
        (dx, dy), resp = window_shift(a[r0 - pad:r0 + w + pad, c0 - pad:c0 + w + pad], wb, pad, window=han)
        if resp < 0.5 or np.hypot(dx, dy) > pad:
            continue
        ids.append(pid)
        xs.append(points.x[i] + dx * grid.resolution[0])
        ys.append(points.y[i] - dy * grid.resolution[1])
    return ids, np.array(xs), np.array(ys)


def run_demo(outdir, *, seed: int = 0, n_images: int = 6, width: int = 400, height: int = 300,
             buildings: bool = True, supersample: int = 2, mosaic: bool = True, report: bool = True,
             batch: bool = True, stereo: bool = True, echo=print, overwrite: bool = False) -> DemoResult:
    """Make a synthetic drone block in ``outdir``, orthorectify, mosaic and assess it. Prints progress with ``echo``.

    A folder that is not empty is refused (:class:`~geoortho.errors.OutputError`, before any work) unless
    ``overwrite``: then the demo's own files in it are replaced.

    Outputs: ``scene/`` (see :mod:`geoortho.synthetic.scene`), ``orthos/NAME.tif``, ``mosaic.tif`` (with its index
    and seamlines), with buildings also ``true_orthos/NAME.tif`` and ``NAME.quality.tif`` (``occlusion="mask"``)
    and ``true_mosaic.tif`` (their true-ortho mosaic), ``checkpoints_measured.csv``, ``accuracy.html`` and
    ``accuracy.json``, ``batch/`` (the same block as one batch job: ``job.yaml`` and its outputs, see
    :mod:`geoortho.batch`), with ``stereo`` and at least two images ``stereo/`` (a DSM from the images themselves
    and true orthos on it, :mod:`geoortho.synthetic.stereo_tour`), and ``demo.json`` with every figure.
    """
    t_all = time.perf_counter()
    cpu0 = _cpu_seconds()
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise InputFileError("the demo output exists and is not a folder", path=out)
    check_folder(out, overwrite=overwrite)
    out.mkdir(parents=True, exist_ok=True)
    res = DemoResult(out)
    # 70 check points: more than half fall near walls or outside the mosaic, leaving the 30 ASPRS asks for.
    cfg = SceneConfig(seed=seed, n_images=n_images, width=width, height=height, buildings=buildings,
                      supersample=supersample, n_check=70)

    scene, paths = _make_scene(cfg, out, res, echo)
    ortho_paths = _orthorectify(paths, cfg, out, res, echo)
    true_paths = _true_orthos(paths, cfg, out, res) if buildings else None
    win = 48 if min(width, height) >= 240 else 32
    _check_orthos(scene, paths, ortho_paths, cfg, win, res, echo)
    if true_paths:
        _ghosts(scene, paths, ortho_paths, true_paths, res, echo)
    mosaic_data = None
    if mosaic:
        mosaic_data = _mosaic(scene, paths, ortho_paths, win, out, res, echo)
        if true_paths:
            _true_mosaic(scene, paths, true_paths, out, res, echo)
    else:
        echo("[4/7] mosaic skipped")
    if report:
        product = mosaic_data if mosaic_data is not None else _read(ortho_paths[0])
        _accuracy(scene, paths, product, cfg, out, res, echo)
    else:
        echo("[5/7] accuracy report skipped")
    if batch:
        _batch(scene, paths, cfg, win, out, res, echo)
    else:
        echo("[6/7] batch job skipped")
    if stereo and true_paths and n_images >= 2:
        _stereo(scene, paths, cfg, win, out, res, echo)
    else:
        echo("[7/7] DSM from the images skipped (it needs buildings and two images)" if stereo
             else "[7/7] DSM from the images skipped")

    res.seconds["total"] = time.perf_counter() - t_all
    res.seconds["cpu"] = _cpu_seconds() - cpu0
    summary = res.as_dict()
    summary["config"] = dataclasses.asdict(cfg)
    write_text(out / "demo.json", json.dumps(summary, indent=2) + "\n")
    return res


def _make_scene(cfg, out, res, echo):
    """Step 1: the scene, made and written as files."""
    t0 = time.perf_counter()
    echo(f"[1/7] making a synthetic drone block: {cfg.n_images} images of {cfg.width} x {cfg.height} px, "
         f"{'with' if cfg.buildings else 'without'} buildings, seed {cfg.seed}")

    def prog(stage, done, total):
        if done:
            echo(f"      rendered {done}/{total} images ({time.perf_counter() - t0:.1f} s)")

    scene = make_scene(cfg, progress=prog)
    paths = write_scene(scene, out / "scene", overwrite=True)  # the folder was checked above
    res.seconds["scene"] = time.perf_counter() - t0
    return scene, paths


def _orthorectify(paths, cfg, out, res, echo):
    """Step 2: an ortho of each image, from the files, through the plugins."""
    import geoortho

    t0 = time.perf_counter()
    echo(f"[2/7] orthorectifying {cfg.n_images} images onto the DSM (bilinear, {cfg.gsd_m:g} m)")
    (out / "orthos").mkdir(exist_ok=True)
    ortho_paths = []
    registry = geoortho.load_plugins()
    for name, image_path in paths["images"].items():
        op = out / "orthos" / f"{name}.tif"
        run = geoortho.orthorectify(image_path, op, dem=str(paths["dsm"]), dem_vertical="ellipsoid",
                                    resolution_m=cfg.gsd_m, resampling="bilinear", registry=registry,
                                    overwrite=True)
        ortho_paths.append(op)
        res.orthos[name] = {"path": str(op), "model_error_px": run.report.max_error_px}
    res.seconds["ortho"] = time.perf_counter() - t0
    return ortho_paths


def _true_orthos(paths, cfg, out, res):
    """Step 2, continued: each image again with ``occlusion="mask"`` and its quality layers (true orthos)."""
    import geoortho

    t0 = time.perf_counter()
    (out / "true_orthos").mkdir(exist_ok=True)
    registry = geoortho.load_plugins()
    outs = []
    for name, image_path in paths["images"].items():
        op = out / "true_orthos" / f"{name}.tif"
        geoortho.orthorectify(image_path, op, dem=str(paths["dsm"]), dem_vertical="ellipsoid",
                              resolution_m=cfg.gsd_m, resampling="bilinear", registry=registry, occlusion="mask",
                              quality=out / "true_orthos" / f"{name}.quality.tif", overwrite=True)
        outs.append(op)
    res.seconds["true_orthos"] = time.perf_counter() - t0
    return outs


def ghost_pixels(model, surface, plain, true) -> dict:
    """Pixels an ortho paints although the camera does not see that ground (a roof painted twice: the ghost),
    against the renderer's true visibility (:func:`geoortho.synthetic.visible`), plain vs ``occlusion="mask"``.

    ``plain`` and ``true`` are ``(data, valid, grid)`` on one grid; the one-pixel boundary of the truly hidden area
    is left out (a pixel there is partly seen).
    """
    from scipy import ndimage

    from .render import visible

    _, seen, grid = plain
    hidden = ~visible(model, surface, grid) & seen
    edge = ndimage.binary_dilation(hidden) & ~ndimage.binary_erosion(hidden)
    core = hidden & ~edge
    n = int(seen.sum())
    return {"plain_px": int(core.sum()), "plain_share": float(core.sum() / max(n, 1)),
            "masked_px": int((core & true[1]).sum()), "pixels": n}


def _ghosts(scene, paths, ortho_paths, true_paths, res, echo):
    """Step 3, continued: the ghost area of the plain and the true orthos, against the renderer's truth."""
    surface = scene.terrain.surface()
    tot = {"plain_px": 0, "masked_px": 0, "pixels": 0}
    for name, op, tp in zip(paths["images"], ortho_paths, true_paths):
        g = ghost_pixels(scene.truth_models[name], surface, _read(op), _read(tp))
        res.orthos[name]["ghost"] = g
        for k in tot:
            tot[k] += g[k]
    share = tot["plain_px"] / max(tot["pixels"], 1)
    res.ghosts = {**tot, "plain_share": share}
    echo(f"      ghost pixels (painted from a roof): plain {tot['plain_px']} px ({share:.2%}), "
         f"--occlusion mask {tot['masked_px']} px")
    if tot["masked_px"] > 0.01 * tot["plain_px"]:  # the mark: recall >= 99 % of the hidden ground
        res.problems.append(f"the true orthos still paint {tot['masked_px']} of {tot['plain_px']} ghost pixels")


def _true_mosaic(scene, paths, true_paths, out, res, echo):
    """Step 4, continued: the true-ortho mosaic (its orthos' quality layers found through their tags) against the
    true orthophoto near walls, beside the plain mosaic."""
    from ..mosaic import mosaic as make_mosaic

    t0 = time.perf_counter()
    mp = out / "true_mosaic.tif"
    mr = make_mosaic([str(p) for p in true_paths], mp, dsm=str(paths["dsm"]), overwrite=True, quality=False)
    near = {k: _near_walls(scene, _read(p)) for k, p in (("plain", out / "mosaic.tif"), ("true", mp))}
    res.mosaic["true_mosaic"] = {"path": str(mp), "near_walls_mae_dn": near,
                                 "seen_by_no_image": mr.seen_by_no_image}
    u = mr.seen_by_no_image
    echo(f"      true-ortho mosaic: {near['true']:.2f} DN from the truth within 4 m of walls (plain mosaic "
         f"{near['plain']:.2f} DN); seen by no image {u['pixels']} px ({u['share']:.2%}, index code "
         f"{u['index_code']})")
    res.seconds["true_mosaic"] = time.perf_counter() - t0


def _near_walls(scene, product) -> float:
    """Mean absolute difference (DN) from the true orthophoto within 4 m of a building wall."""
    data, valid, grid = product
    t = truth_on_grid(scene.truth, grid).astype(np.float64)
    t = t * (255.0 if t.max() <= 1.5 else 1.0)
    zone = wall_zone(scene.terrain, grid, 4.0) & valid
    return float(np.abs(data - t).mean(0)[zone].mean())


def _check_orthos(scene, paths, ortho_paths, cfg, win, res, echo):
    """Step 3: each ortho against the true orthophoto, occlusions excluded."""
    surface = scene.terrain.surface()
    t0 = time.perf_counter()
    echo(f"[3/7] measuring each ortho against the true orthophoto (correlation in {win} px windows, occlusions "
         "excluded)")
    for name, op in zip(paths["images"], ortho_paths):
        m = _ortho_against_truth(scene, surface, name, op, win)
        res.orthos[name].update(m.as_dict())
        echo(f"      {name}: {m.rms_px:.3f} px RMS, {m.max_px:.3f} px max ({m.rms_px * cfg.gsd_m * 100:.2f} cm RMS) "
             f"over {m.n} windows")
        if not (m.n >= 5 and m.rms_px <= MAX_ORTHO_RMS_PX):
            res.problems.append(f"{name}: misregistration {m.rms_px:.3f} px RMS over {m.n} windows "
                                f"(mark: <= {MAX_ORTHO_RMS_PX} px over >= 5)")
    res.seconds["assess_orthos"] = time.perf_counter() - t0


def _ortho_against_truth(scene, surface, name, path, win, exclude=None):
    """An ortho's misregistration against the true orthophoto, the ground its image does not see (and ``exclude``)
    excluded."""
    data, valid, grid = _read(path)
    hidden = ~visible_from_heights(scene.truth_models[name], scene.seen_h_m[name], surface, grid)
    if exclude is not None:
        hidden |= exclude
    return misregistration(data, valid, truth_on_grid(scene.truth, grid), grid, window_px=win, exclude=hidden)


def _stereo(scene, paths, cfg, win, out, res, echo):
    """Step 7: a DSM from the images themselves and true orthos on it (:mod:`geoortho.synthetic.stereo_tour`)."""
    from .stereo_tour import stereo_step

    surface = scene.terrain.surface()
    stereo_step(scene, paths, cfg, out, res, echo, read=_read, ghost_pixels=ghost_pixels, step="[7/7]",
                check_ortho=lambda name, p, ex: _ortho_against_truth(scene, surface, name, p, win, ex).as_dict())


def _mosaic(scene, paths, ortho_paths, win, out, res, echo):
    """Step 4: the mosaic, measured against the truth away from walls; returns its (data, valid, grid)."""
    from ..mosaic import mosaic as make_mosaic

    t0 = time.perf_counter()
    echo("[4/7] mosaicking the orthos (seamlines, gain balance, multiband blending)")
    mp = out / "mosaic.tif"
    mr = make_mosaic([str(p) for p in ortho_paths], mp, dsm=str(paths["dsm"]), overwrite=True)
    mosaic_data = _read(mp)
    m = _mosaic_against_truth(scene, mosaic_data, win, "mosaic", res)
    res.mosaic = {"path": str(mp), **m.as_dict(), "seam_mismatch_m": mr.mismatch}
    echo(f"      mosaic: {m.rms_px:.3f} px RMS, {m.max_px:.3f} px max over {m.n} windows away from walls")
    res.seconds["mosaic"] = time.perf_counter() - t0
    return mosaic_data


def _mosaic_against_truth(scene, mosaic_data, win, label, res):
    """A mosaic's misregistration against the true orthophoto away from walls; a problem when it misses its mark."""
    data, valid, grid = mosaic_data
    m = misregistration(data, valid, truth_on_grid(scene.truth, grid), grid, window_px=win,
                        exclude=wall_zone(scene.terrain, grid, 4.0))
    if not (m.n >= 5 and m.rms_px <= MAX_MOSAIC_RMS_PX):
        res.problems.append(f"{label}: misregistration {m.rms_px:.3f} px RMS over {m.n} windows "
                            f"(mark: <= {MAX_MOSAIC_RMS_PX} px over >= 5)")
    return m


def _batch(scene, paths, cfg, win, out, res, echo):
    """Step 6: the same block as one batch job on a Dask LocalCluster (its cameras are exact: no adjustment)."""
    from ..atomic import write_text as write
    from ..batch import load_job, run, starter_job

    t0 = time.perf_counter()
    echo("[6/7] the same block as one batch job (orthos on one grid, mosaic, report, STAC) on a Dask LocalCluster")
    folder = out / "batch"
    job_path = folder / "job.yaml"
    write(job_path, starter_job(job_path, list(paths["images"].values()), dem=paths["dsm"],
                                dem_vertical="ellipsoid", res=cfg.gsd_m, adjust=False))
    job = load_job(job_path, overrides={"terrain": {"dsm": str(paths["dsm"])}})
    r = run(job, folder / "out", overwrite=True)
    m = _mosaic_against_truth(scene, _read(r.outputs["mosaic"]), win, "batch mosaic", res)
    res.batch = {"job": str(job_path), "report": r.outputs["report"], "mosaic": r.outputs["mosaic"],
                 "stac": r.outputs["stac"], **m.as_dict(), "tasks": len(r.ran)}
    echo(f"      batch mosaic: {m.rms_px:.3f} px RMS over {m.n} windows away from walls; {len(r.ran)} tasks; "
         f"report {r.outputs['report']}")
    res.seconds["batch"] = time.perf_counter() - t0


def _accuracy(scene, paths, product, cfg, out, res, echo):
    """Step 5: check points measured in the mosaic (or the first ortho), graded into the accuracy report."""
    from ..accuracy import assess, write_report
    from ..accuracy.pointfiles import write_prj

    t0 = time.perf_counter()
    echo("[5/7] measuring the check points and writing the accuracy report")
    data, valid, grid = product
    ids, mx, my = measure_points(data, valid, grid, scene.truth, scene.checks,
                                 exclude=wall_zone(scene.terrain, grid, 4.0))
    lines = ["id,x,y,z"] + [f"{i},{x:.4f},{y:.4f}," for i, x, y in zip(ids, mx, my)]
    meas = out / "checkpoints_measured.csv"
    write_text(meas, "\n".join(lines) + "\n")
    write_prj(meas, cfg.crs)  # so `geoortho accuracy` reads both files as they are (docs/demo.md)
    if len(ids) >= 3:
        a = assess(str(paths["check_csv"]), str(meas), gsd_m=cfg.gsd_m, crs=cfg.crs, survey_rmse_h_cm=0.0)
        write_report(a, out / "accuracy.html", out / "accuracy.json",
                     title="geoortho demo: synthetic check points in the mosaic")
        res.accuracy = {"n": a.n, "rmse_h_m": a.rmse_h_m, "report": str(out / "accuracy.html"),
                        "json": str(out / "accuracy.json")}
        echo(f"      {a.n} check points: RMSE_H {a.rmse_h_m * 100:.2f} cm "
             f"({a.rmse_h_m / cfg.gsd_m:.2f} GSD)")
    else:
        res.problems.append(f"only {len(ids)} check points could be measured")
    res.seconds["accuracy"] = time.perf_counter() - t0
