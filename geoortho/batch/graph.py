"""The batch job as a graph of tasks: plan -> adjust (optional) -> DSM (optional: stereo pairs, their fusion; see
:mod:`geoortho.batch.stereo`) -> ortho per image -> seams (the plan, then its refinement in parts) -> mosaic (tile
blocks and the seam measures, then their assembly) -> accuracy -> report.

Each :class:`Task` names a function of :mod:`geoortho.batch.tasks`, its keyword arguments (paths and small values),
the tasks it waits for, and its key (:func:`geoortho.batch.journal.task_key`). The plan is made in the client
(footprints only); the report is written by the client at the end from the tasks' results.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .journal import task_key

#: The stages in order (``--rerun-from STAGE`` reruns that stage and every later one).
STAGES = ("plan", "adjust", "dsm", "ortho", "seams", "mosaic", "accuracy", "report")


@dataclass(frozen=True)
class Task:
    key: str
    stage: str
    name: str
    func: str
    kwargs: dict
    deps: tuple = ()
    threads: int | None = None
    #: scratch for the tasks after it (the mosaic's tile blocks): not redone for a finished job whose scratch is gone
    intermediate: bool = False
    #: its result stands for its stage in the report (not the seams' refine parts nor the seam measures)
    summary: bool = True
    #: Dask's priority (higher first): the STAC tasks' is lower, so a worker makes them when nothing else is ready
    priority: int = 0
    #: tasks it starts after without using their results (not in its key): the STAC tasks wait for the seams'
    #: layer tasks, so they fill the time the seams task leaves a worker idle instead of running between the orthos
    after: tuple = ()


def layout(outdir) -> dict:
    """Where a job's products go (a layout like OpenDroneMap's ``odm_orthophoto/``, ``odm_report/``)."""
    o = os.path.abspath(os.fspath(outdir))
    return {"root": o, "adjust": os.path.join(o, "adjust"), "orthos": os.path.join(o, "orthophotos"),
            "mosaic": os.path.join(o, "orthomosaic", "orthomosaic.tif"), "report": os.path.join(o, "report"),
            "stac": os.path.join(o, "stac"), "journal": os.path.join(o, "journal.jsonl"),
            "job": os.path.join(o, "job.yaml")}


def _ortho_name(image: str, seen: set) -> str:
    stem = os.path.splitext(os.path.basename(image))[0]
    name, k = stem, 1
    while name in seen:
        k += 1
        name = f"{stem}_{k}"
    seen.add(name)
    return name


def build_graph(job, plan, outdir, *, version: str, cores: int = 1) -> list[Task]:
    """Every task of the job, in an order where each task comes after the tasks it waits for."""
    s, out = job.settings, layout(outdir)
    terrain = s["terrain"]
    terrain_files = [p for p in ([terrain["dem"]] if isinstance(terrain["dem"], str) else (terrain["dem"] or []))]
    terrain_files += [terrain["geoid_grid"]]
    tasks: list[Task] = []
    adjust_key = None
    if s["adjust"]["enabled"]:
        kw = dict(images=list(job.images), outdir=out["adjust"], sensor=s["sensor"], terrain=terrain,
                  control=s["control"], adjust=s["adjust"], horizontal_checks=s["accuracy"]["horizontal_only"])
        adjust_key = task_key("adjust", "block", options={k: v for k, v in kw.items() if k != "outdir"},
                              inputs=[*job.images, *terrain_files, s["control"]["gcp"], s["control"]["checkpoints"],
                                      *[i.model for i in plan.images]], version=version)
        tasks.append(Task(adjust_key, "adjust", "block", "adjust", kw, threads=cores))
    dsm = None
    if s["dsm"]["enabled"]:
        from .stereo import dsm_tasks

        dsm = dsm_tasks(tasks, job, plan, out, adjust_key, version=version, cores=cores)
    ortho_terrain = dsm.terrain if dsm and dsm.for_ortho else terrain
    ortho_keys, seen = [], set()
    for im in plan.images:
        name = _ortho_name(im.image, seen)
        kw = dict(image=im.image, model=im.model, out=os.path.join(out["orthos"], f"{name}.tif"),
                  sensor=s["sensor"], terrain=ortho_terrain, crs=plan.crs, res=plan.res, options=s["ortho"])
        deps = ((adjust_key,) if adjust_key else ()) + ((dsm.key,) if dsm else ())
        key = task_key("ortho", name, options={k: v for k, v in kw.items()}, inputs=[im.image, im.model,
                       *terrain_files], deps=deps, version=version)
        tasks.append(Task(key, "ortho", name, "ortho", kw, deps, threads=s["ortho"]["threads"] or 1))
        ortho_keys.append(key)
    ortho_tasks = tasks[-len(ortho_keys):] if ortho_keys else []
    mosaic_key = None
    if s["mosaic"]["enabled"] and ortho_keys:
        seam_dsm = s["terrain"]["dsm"] or (dsm.terrain_file if dsm and dsm.for_ortho else None)
        mosaic_key = _mosaic_tasks(tasks, s, plan, out, ortho_keys, version=version, cores=cores, dsm=seam_dsm)
    if s["accuracy"]["enabled"] and (s["control"]["checkpoints"] or s["control"]["hold_out"]) and adjust_key:
        kw = dict(checkpoints=s["control"]["checkpoints"], control_crs=s["control"]["crs"], crs=plan.crs,
                  out_json=os.path.join(out["report"], "accuracy.json"), options=s["accuracy"],
                  gsd_m=min(i.gsd_m for i in plan.images), terrain=terrain, sensor=s["sensor"])
        deps = (adjust_key,) + ((mosaic_key,) if mosaic_key else ())
        key = task_key("accuracy", "checkpoints", options=kw, inputs=[s["control"]["checkpoints"]], deps=deps,
                       version=version)
        tasks.append(Task(key, "accuracy", "checkpoints", "accuracy", kw, deps))
    # the STAC items start with the seams task (after the layer tasks it waits for): they fill the time that task
    # leaves the other workers idle
    layers = [k for k, t in enumerate(tasks) if t.func == "layers"]
    at = layers[-1] + 1 if layers else len(tasks)
    tasks[at:at] = _stac_tasks(ortho_tasks, out["stac"], after=tuple(tasks[k].key for k in layers),
                               version=version)
    return tasks


#: Orthos whose STAC items one STAC task makes (~20 ms each), and most STAC tasks per job.
ORTHOS_PER_STAC_TASK = 10
MAX_STAC_TASKS = 256
#: The STAC tasks' priority: below every other task's (0), so the workers make the items when the job's chain leaves
#: one of them idle (the seams task: one worker's while the others would wait), never before a task of the chain.
STAC_PRIORITY = -10


def _stac_tasks(orthos: list, stac_dir: str, *, after: tuple = (), version: str) -> list:
    """The orthos' STAC items written into ``stac_dir`` (stage report), each task those of a run of consecutive
    orthos, after them (and after the tasks ``after``)."""
    tasks: list[Task] = []
    if not orthos:
        return tasks
    n = max(1, min(MAX_STAC_TASKS, -(-len(orthos) // ORTHOS_PER_STAC_TASK)))
    per = -(-len(orthos) // n)
    for k in range(n):
        mine = orthos[k * per:(k + 1) * per]
        if not mine:
            continue
        name = f"stac-{k:03d}-of-{n:03d}"
        kw = dict(products=[[t.name, t.kwargs["out"]] for t in mine], stac_dir=stac_dir)
        key = task_key("report", name, options=kw, deps=[t.key for t in mine], version=version)
        tasks.append(Task(key, "report", name, "stac", kw, tuple(t.key for t in mine), threads=1, summary=False,
                          priority=STAC_PRIORITY, after=after))
    return tasks


#: The mosaic options the seams depend on (the blend and the tile size are the tiles' alone).
SEAM_KEYS = ("balance", "seams", "max_seam_pixels", "quality_layers", "seam_block")
#: Those the mosaic grid and the orthos' layers on the seam grid depend on.
GRID_KEYS = ("max_seam_pixels", "quality_layers")


def _mosaic_tasks(tasks: list, s: dict, plan, out: dict, ortho_keys: list, *, version: str, cores: int,
                  dsm=None) -> str:
    """The grid and layer tasks, the seams task, its refine tasks, the tile-block tasks, the seam measures, the
    assembly task and the mosaic's result (the assembly's with the seam measures); returns the result's key.

    The numbers of refine and tile tasks are fixed here from the planned mosaic size (each task takes its share of
    the refinement blocks and render tiles the seams task finds on the mosaic grid, and tasks beyond them have
    nothing to do: the plan's footprints, on the terrain before any adjustment, may be larger than the orthos); the
    blend is an option of the tiles, not of the seams.
    """
    from .tiles import MAX_REFINE_TASKS, MAX_TILE_TASKS, layer_tasks

    m = s["mosaic"]
    work = os.path.join(os.path.dirname(out["mosaic"]), "work")
    seam_options = {k: m[k] for k in SEAM_KEYS}
    # the mosaic grid, then the orthos' layers on the seam grid in parallel parts, then the seams (the serial part)
    kw = dict(workdir=work, options={k: m[k] for k in GRID_KEYS})
    grid_key = task_key("seams", "grid", options=kw, deps=ortho_keys, version=version)
    tasks.append(Task(grid_key, "seams", "grid", "grid", kw, tuple(ortho_keys), threads=1, intermediate=True,
                      summary=False))
    n = layer_tasks(len(ortho_keys))
    layer_keys = []
    for k in range(n):
        name = f"layers-{k:03d}-of-{n:03d}"
        kw = dict(workdir=work, name=name, part=k, parts=n, options={o: m[o] for o in GRID_KEYS})
        key = task_key("seams", name, options=kw, deps=[grid_key], version=version)
        tasks.append(Task(key, "seams", name, "layers", kw, (grid_key,), threads=1, intermediate=True,
                          summary=False))
        layer_keys.append(key)
    kw = dict(workdir=work, dsm=dsm, options=seam_options)  # the stereo DSM: not an input
    seams_key = task_key("seams", "seams", options=kw, inputs=[s["terrain"]["dsm"]], deps=[grid_key, *layer_keys],
                         version=version)
    tasks.append(Task(seams_key, "seams", "seams", "seams", kw, (grid_key, *layer_keys), threads=cores))
    rows, cols = plan.shape_of(plan.bounds)
    sb = int(m["seam_block"])
    n = max(1, min(MAX_REFINE_TASKS, -(-rows // sb) * -(-cols // sb)))
    refine_keys = []
    for k in range(n):
        name = f"refine-{k:03d}-of-{n:03d}"
        kw = dict(workdir=work, name=name, part=k, parts=n, options={o: m[o] for o in SEAM_KEYS})
        key = task_key("seams", name, options=kw, deps=[seams_key], version=version)
        tasks.append(Task(key, "seams", name, "refine", kw, (seams_key,), threads=1, summary=False))
        refine_keys.append(key)
    n = max(1, min(MAX_TILE_TASKS, len(planned_tiles(plan, int(m["tile_size"])))))
    tile_keys = []
    for k in range(n):
        name = f"tiles-{k:03d}-of-{n:03d}"
        kw = dict(workdir=work, name=name, block=k, blocks=n, options=m)
        key = task_key("mosaic", name, options=kw, deps=[seams_key, *refine_keys], version=version)
        tasks.append(Task(key, "mosaic", name, "tiles", kw, (seams_key, *refine_keys), threads=1,
                          intermediate=True))
        tile_keys.append(key)
    # the seam measures (one task of seconds) start first and run beside the refinement, the tiles and the
    # assembly, which does not wait for them: the mosaic's result joins the two
    kw = dict(options={k: m[k] for k in SEAM_KEYS})
    measures_key = task_key("mosaic", "seam-measures", options=kw, deps=[seams_key], version=version)
    tasks.append(Task(measures_key, "mosaic", "seam-measures", "measures", kw, (seams_key,), threads=1,
                      summary=False, priority=1))
    kw = dict(out=out["mosaic"], options=m)
    deps = (seams_key, *tile_keys)
    assembly_key = task_key("mosaic", "assembly", options=kw, deps=list(deps), version=version)
    tasks.append(Task(assembly_key, "mosaic", "assembly", "assemble", kw, deps, threads=cores, summary=False))
    deps = (assembly_key, measures_key)
    key = task_key("mosaic", "orthomosaic", options={}, deps=list(deps), version=version)
    tasks.append(Task(key, "mosaic", "orthomosaic", "mosaic_result", {}, deps, threads=1))
    return key


def planned_tiles(plan, tile_size: int) -> list[tuple]:
    """The render tiles of the planned mosaic that some planned footprint's box meets (the tile tasks share the
    mosaic's tiles that some ortho's box meets)."""
    import math

    from ..mosaic.engine import render_tiles

    x0, y1 = math.floor(plan.bounds[0] / plan.res), math.ceil(plan.bounds[3] / plan.res)
    boxes = []
    for im in plan.images:
        b = im.bounds
        boxes.append((y1 - math.ceil(b[3] / plan.res), math.floor(b[0] / plan.res) - x0,
                      y1 - math.floor(b[1] / plan.res), math.ceil(b[2] / plan.res) - x0))
    return [(r, c, h, w) for r, c, h, w in render_tiles(plan.shape_of(plan.bounds), tile_size)
            if any(r0 < r + h and r1 > r and c0 < c + w and c1 > c for r0, c0, r1, c1 in boxes)]


def downstream(tasks: list[Task], stage: str) -> set:
    """Keys of the tasks of ``stage`` and of every later stage."""
    first = STAGES.index(stage)
    return {t.key for t in tasks if STAGES.index(t.stage) >= first}
