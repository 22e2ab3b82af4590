"""The batch job's tasks: each takes paths and small values and returns JSON-able results (with ``outputs``).

They run inside Dask workers, so they open every file themselves (rasterio datasets are never pickled) and never
print. Bad input raises :class:`geoortho.errors.GeoorthoError` inside the task; :func:`run_task` turns it into an
``{"error": ...}`` result, so the engine stops the job with that one line instead of retrying it (retries are for
transient failures: a lost worker, an I/O hiccup).
"""

from __future__ import annotations

import math
import os
import threading
import time

from ..errors import GeoorthoError


#: What a worker process keeps between its tasks: what is costly to set up and the same for every task of a job
#: (the plugin registry, thread-pool controllers, opened terrain). Tasks stay functions of their arguments.
_kept: dict = {}
_kept_lock = threading.Lock()


def _thread_limit(func_name: str):
    """BLAS/OpenMP pools at one thread for the task. The libraries are found once per kind of task and process (a
    scan of the loaded libraries costs tens of milliseconds), after its first task loaded them."""
    from threadpoolctl import ThreadpoolController, threadpool_limits

    controller = _kept.get(("threads", func_name))
    if controller is None:
        return threadpool_limits(limits=1), lambda: _kept.setdefault(("threads", func_name), ThreadpoolController())
    return controller.limit(limits=1), lambda: None


def run_task(func_name: str, kwargs: dict, threads: int | None = None, *deps, after=None):
    """Run one task in this worker (``deps``: the results of the tasks it waits for, in order; ``after``: those of
    tasks it only starts after, unused)."""
    t0 = time.perf_counter()
    failed = next((d for d in deps if isinstance(d, dict) and "error" in d), None)
    if failed is not None:
        return {"error": failed["error"], "skipped": True, "seconds": 0.0}
    limit, after = _thread_limit(func_name)
    try:
        with limit:
            result = TASKS[func_name](**kwargs, **({"deps": list(deps)} if deps else {}), threads=threads)
    except GeoorthoError as exc:
        return {"error": exc.one_line(), "seconds": time.perf_counter() - t0}
    after()
    result["seconds"] = time.perf_counter() - t0
    return result


def warm_up():
    """What a worker's first task would otherwise pay: the engines' imports and the plugin registry."""
    import geoortho.mosaic.runner  # noqa: F401
    import geoortho.ortho.runner  # noqa: F401

    _registry()
    return True


def _registry():
    """The plugin registry, loaded once per worker process (entry points and plugin imports: ~0.1-0.3 s)."""
    from ..plugins import load_plugins

    with _kept_lock:
        if "registry" not in _kept:
            _kept["registry"] = load_plugins()
        return _kept["registry"]


def _terrain(terrain: dict):
    """The job's terrain, opened once per worker thread and kept while its files are unchanged (a DEM's height
    range is read once, not by every ortho)."""
    import json

    from ..dem import open_dem
    from .journal import file_identity

    dem = terrain.get("dem")
    files = ([dem] if isinstance(dem, str) else list(dem or [])) + [terrain.get("geoid_grid")]
    key = ("terrain", threading.get_ident(), json.dumps(terrain, sort_keys=True, default=str),
           json.dumps([file_identity(f) for f in files if f]))
    found = _kept.get(key)
    if found is None:
        found = open_dem(([dem] if isinstance(dem, str) else dem) if dem else None,
                         height_m=terrain.get("height_m"), vertical=terrain.get("dem_vertical"),
                         geoid_grid=terrain.get("geoid_grid"))
        with _kept_lock:
            for k in [k for k in _kept if k[0] == "terrain" and k[1] == key[1]]:
                del _kept[k]  # one terrain per thread: a job has one
            _kept[key] = found
    return found


def _model_for(image: str, model_path: str | None, sensor: str | None, registry=None):
    registry = registry or _registry()
    if model_path:
        return registry.open_for_image(image, model=model_path, sensor=sensor)
    return registry.open_sensor(image, sensor=sensor)


def adjust(*, images, outdir, sensor, terrain, control, adjust, horizontal_checks=False, threads=None, deps=()):
    """The bundle adjustment of the whole block: adjusted models into ``outdir``; returns image -> model file."""
    from ..bundle.runner import BlockJob, run_block
    from ..tiepoints import TiePointConfig
    from .control import block_control

    tp = TiePointConfig(**({"max_pairs_per_image": adjust["max_pairs_per_image"]}
                           if adjust.get("max_pairs_per_image") else {}))
    ground = _terrain(terrain)
    ctl = block_control(control, outdir, ground, horizontal_checks=horizontal_checks)
    derived = ctl.pop("derived")
    job = BlockJob(images=tuple(images), outdir=outdir, sensor=sensor, **ctl,
                   gps_sigma_m=tuple(adjust["gps_sigma_m"]) if adjust.get("gps_sigma_m") else None,
                   adjust_groups=(adjust["rpc_adjustment"], "pose"), intrinsics=adjust["intrinsics"], tiepoints=tp,
                   overwrite=True)
    result = run_block(_registry(), job, terrain=ground)
    written = result.report["outputs"]["models"]
    manifest = result.report["outputs"]["manifest"]
    report = os.path.join(outdir, "report.json")
    return {"models": dict(zip(images, written)), "manifest": manifest, "report": report, "control": derived,
            "ortho_terrain": result.report.get("terrain", {}).get("offered_to_ortho"),
            "outputs": [*written, manifest, report] + ([derived] if derived else []),
            "summary": {k: result.report[k] for k in ("tie_points", "check_points", "gcps") if k in result.report}}


def ortho(*, image, model, out, sensor, terrain, crs, res, options, threads=None, deps=()):
    """One image onto the job's common grid (its CRS and pixel lattice), with its adjusted model when there is one."""
    from ..ortho import OrthoConfig, orthorectify

    if deps and deps[0].get("models"):  # the adjusted model, on the ground the adjustment found
        model = deps[0]["models"].get(image, model)
        offered = deps[0].get("ortho_terrain") or {}
        if terrain.get("height_m") is not None and offered.get("height_m") is not None:
            terrain = {**terrain, "height_m": offered["height_m"]}
    m = _model_for(image, model, sensor)
    config = OrthoConfig(resampling=options["resampling"], max_error_px=options["max_error_px"],
                         dem_holes=options["dem_holes"], threads=options.get("threads") or threads,
                         occlusion=options.get("occlusion", "none"))
    quality = f"{os.path.splitext(out)[0]}.quality.tif" if options.get("quality") else None
    run = orthorectify(m, out, image=image, dem=_terrain(terrain), crs=crs, resolution_m=res, config=config,
                       overwrite=True, quality=quality)
    r = run.report
    return {"outputs": [out] + ([quality] if quality else []), "path": out, "model": model,
            "shape": [run.grid.height, run.grid.width],
            "valid_fraction": r.valid_pixels / max(r.output_pixels, 1),
            "max_error_px": None if math.isnan(r.max_error_px) else r.max_error_px}


def stac(*, products, stac_dir, threads=None, deps=()):
    """The STAC items of ``products`` (``[name, path]`` pairs: orthos their tasks wrote), written where the job's
    catalog in ``stac_dir`` links them (the client writes the catalog)."""
    from .report import write_items

    written = write_items(dict(products), stac_dir)
    return {"outputs": written, "written": {name: path for (name, _), path in zip(products, written)}}


def mosaic(*, out, dsm, options, threads=None, deps=()):
    """The whole mosaic of the orthos (the results of the ortho tasks, in order) in this process: the seams, every
    tile block and the assembly one after the other (the job runs them as separate tasks)."""
    from .tiles import in_one_process

    return {**in_one_process(out=out, dsm=dsm, options=options, threads=threads, deps=deps),
            "models": [d.get("model") for d in deps if d.get("path")]}


def accuracy(*, checkpoints, control_crs, crs, out_json, options, gsd_m, terrain=None, sensor=None, threads=None,
             deps=()):
    """ASPRS grading of the product at the check points, measured through the adjusted block (or, heights
    unknown, as the orthos place them: the adjusted models onto the orthos' terrain)."""
    from .accuracy import grade_checkpoints

    adjust_result, mosaic_result = deps[0], (deps[1] if len(deps) > 1 else None)
    files = adjust_result.get("control") or checkpoints  # the control CSV holds the check points when written
    plotted = None
    if options.get("horizontal_only") and terrain is not None:
        offered = adjust_result.get("ortho_terrain") or {}
        if terrain.get("height_m") is not None and offered.get("height_m") is not None:
            terrain = {**terrain, "height_m": offered["height_m"]}  # the ground the orthos used
        models = {im: _model_for(im, m, sensor) for im, m in adjust_result["models"].items()}
        plotted = (models, _terrain(terrain))
    return grade_checkpoints(files, control_crs, adjust_result["report"], out_json, crs=crs,
                             options=options, gsd_m=gsd_m, mosaic=mosaic_result, plotted=plotted)


def _mosaic_task(name):
    def run(**kwargs):
        from . import tiles

        return getattr(tiles, name)(**kwargs)

    run.__name__ = name
    return run


TASKS = {"adjust": adjust, "ortho": ortho, "accuracy": accuracy, "stac": stac,
         **{name: _mosaic_task(name) for name in ("grid", "layers", "seams", "refine", "tiles", "measures",
                                                    "assemble", "mosaic_result")}}


def _dsm_task(name):
    def run(**kwargs):
        from . import stereo

        return stereo.TASKS[name](**kwargs)

    run.__name__ = name
    return run


TASKS.update({name: _dsm_task(name) for name in ("dsm_pair", "dsm_fuse")})
