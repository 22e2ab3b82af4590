"""The mosaic as Dask tasks: the grid, the seam-grid layers in parts, the seams' plan, their refinement in parts, tile
blocks, the seam measures, the assembly.

- **grid** (one task): the orthos opened and checked once (:func:`geoortho.mosaic.inputs.open_orthos`), their
  quality layers and the seam grid's decimation, saved for the tasks after it, which reopen the orthos lazily.
- **layers** (:func:`layer_tasks` tasks): each reads every n-th ortho onto the seam grid
  (:func:`geoortho.mosaic.engine.read_layers`), so that part of the plan runs in parallel.
- **seams** (one task): :func:`geoortho.mosaic.engine.plan` from those layers (balance and seams on the seam grid),
  saved (a pickle)
  with where every ortho lies on the mosaic grid, and, when the seam grid is decimated, the refinement blocks
  (:func:`geoortho.mosaic.refine.blocks`, ``seam_block`` pixels) that a coarse seam crosses.
- **refine** (several tasks, stage seams): each refines its share of those blocks at full resolution
  (:func:`geoortho.mosaic.refine.refine_block`, given the plan: blocks are independent) into one ``.npy`` of labels
  per block; :class:`BlockLabels` reads them back by window, as ``geoortho mosaic`` reads its label raster.
- **tiles** (one task per block of render tiles): the tiles of :func:`geoortho.mosaic.engine.render_tiles`, each
  rendered by :func:`geoortho.mosaic.runner.tile_products` into a ``.npz`` file; a worker keeps the plan and the
  orthos it has opened for its next tile task, and opens only the orthos its tiles meet.
- **measures** (one task, started first beside the refinement, the tiles and the assembly): the seams' geometric
  mismatch.
- **assemble** (one task): the tiles written in order into the mosaic COG and its index by the mosaic's own writer
  (:func:`geoortho.mosaic.runner._render` with ``rendered=``), the seamlines, and the quality figures, replaced
  together as ``geoortho mosaic`` replaces them; it does not wait for the seam measures, which
  :func:`mosaic_result` (the last task) joins to its result.

The tiles and the seam labels are the ones ``geoortho mosaic`` renders in one process with the same ``seam_block``,
so the mosaic is the same (tested); a resume after kill -9 refines and renders again only the blocks that had not
finished. The tile files are removed once the job has finished.
"""

from __future__ import annotations

import dataclasses
import os
import pickle

import numpy as np

#: Most tile tasks per mosaic (blocks of several tiles above it: a task's overhead stays small next to its work).
MAX_TILE_TASKS = 256
#: Most refine tasks per mosaic (each refines every n-th refinement block).
MAX_REFINE_TASKS = 64
#: Orthos whose seam-grid layers one layer task reads (a few tenths of a second of warping), and most layer tasks.
ORTHOS_PER_LAYER_TASK = 25
MAX_LAYER_TASKS = 16


#: The job's mosaic options that are :class:`~geoortho.mosaic.engine.MosaicConfig` fields (the others keep theirs).
CONFIG_KEYS = ("blend", "balance", "seams", "tile_size", "max_seam_pixels", "seam_block")


def mosaic_config(options: dict, threads=None):
    from ..mosaic.engine import MosaicConfig

    return MosaicConfig(threads=threads, **{k: options[k] for k in CONFIG_KEYS if options.get(k) is not None})


def covered_tiles(oset, shape, config) -> list[tuple]:
    """The render tiles of a mosaic of ``shape`` whose window, halo included (as
    :func:`geoortho.mosaic.engine.render_tile` reads it), meets some ortho's footprint box, in render order: the
    others are empty (no source, zeros, masked), so no task renders them."""
    from ..mosaic.engine import render_tiles

    options = config.blend_options
    halo, step = options.halo_px, (2 ** int(options.levels) if options.mode == "multiband" else 1)
    out = []
    for t in render_tiles(tuple(shape), int(config.tile_size)):
        r, c, h, w = t
        r0, c0 = max(0, (r - halo) // step * step), max(0, (c - halo) // step * step)
        r1, c1 = min(shape[0], r + h + halo), min(shape[1], c + w + halo)
        if oset.overlapping(r0, c0, r1 - r0, c1 - c0):
            out.append(t)
    return out


def block_tiles(tiles: list, block: int, blocks: int) -> list[tuple]:
    """Block ``block`` of ``blocks`` runs of ``tiles`` (the last runs may be empty when the mosaic has fewer tiles
    than planned)."""
    per = -(-len(tiles) // max(1, blocks))
    return tiles[block * per:(block + 1) * per]


def _env():
    import rasterio

    from ..mosaic.runner import gdal_env

    return rasterio.Env(**gdal_env())  # as geoortho mosaic's


def _layout(oset) -> dict:
    """Where each ortho lies on the mosaic grid: enough to reopen the set lazily in another process."""
    return {"grid": oset.grid, "dtype": oset.dtype, "nodata": oset.nodata,
            "sources": [dict(index=s.index, path=s.path, count=s.count, aligned=s.aligned, row_off=s.row_off,
                             col_off=s.col_off, rows=s.rows, cols=s.cols, meta=s.meta) for s in oset.sources]}


class _Unopened:
    """Stands for an ortho's metadata dataset: tiles read through each thread's own handles
    (``OrthoSource.handle``), opened when a tile first reads the ortho."""

    def close(self):
        pass


def reopen(layout: dict):
    """The :class:`~geoortho.mosaic.inputs.OrthoSet` of ``layout``; each ortho is opened when a tile first reads it."""
    from ..mosaic.inputs import OrthoSet, OrthoSource

    sources = [OrthoSource(dataset=_Unopened(), **s) for s in layout["sources"]]
    return OrthoSet(sources, layout["grid"], layout["dtype"], layout["nodata"])


class BlockLabels:
    """Full-resolution seam labels from the refine tasks' blocks (``.npy`` files of int32 labels, -1 outside), the
    seam grid's upsampled labels elsewhere: what :class:`geoortho.mosaic.refine.LabelRaster` holds after
    ``geoortho mosaic``'s refinement, read by window."""

    def __init__(self, upsampled, blocks):
        self.upsampled = upsampled
        self.blocks = [(int(r), int(c), int(h), int(w), path) for (r, c, h, w), path in blocks]

    def read(self, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        out = self.upsampled(r0, c0, r1, c1)
        for r, c, h, w, path in self.blocks:
            a0, b0, a1, b1 = max(r0, r), max(c0, c), min(r1, r + h), min(c1, c + w)
            if a1 > a0 and b1 > b0:
                block = np.load(path, mmap_mode="r")
                out[a0 - r0:a1 - r0, b0 - c0:b1 - c0] = block[a0 - r:a1 - r, b0 - c:b1 - c]
        return out

    def close(self):
        pass


def refine_share(blocks: list, part: int, parts: int) -> list:
    """Part ``part`` of ``parts`` of the refinement blocks that a coarse seam crosses (every ``parts``-th: the
    blocks of a row of the mosaic go to different tasks)."""
    return blocks[part::max(1, parts)]


def layer_tasks(n_orthos: int) -> int:
    """How many tasks read the orthos' layers on the seam grid (:data:`ORTHOS_PER_LAYER_TASK` each, at most
    :data:`MAX_LAYER_TASKS`): fixed by the number of orthos, never by the cluster's size, so task keys stay put."""
    return max(1, min(MAX_LAYER_TASKS, -(-int(n_orthos) // ORTHOS_PER_LAYER_TASK)))


def _dump(path: str, value):
    from ..atomic import atomic_output

    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
    return path


def _load(path: str):
    with open(path, "rb") as f:
        return pickle.load(f)


def grid(*, workdir, options, threads=None, deps=()):
    """The mosaic grid of the orthos (the results of the ortho tasks, in order: :func:`~geoortho.mosaic.inputs.
    open_orthos` checks them), their quality layers and the seam grid's decimation, saved for the layer tasks and
    the seams task, which reopen the orthos lazily from it."""
    from ..mosaic.engine import seam_factor
    from ..mosaic.inputs import open_orthos
    from ..mosaic.visible import open_quality

    orthos = [d["path"] for d in deps if d.get("path")]
    config = mosaic_config(options, threads)
    os.makedirs(workdir, exist_ok=True)
    with _env(), open_orthos(orthos) as oset, open_quality(oset, options.get("quality_layers", "auto")) as qset:
        saved = {"layout": _layout(oset), "quality": qset.paths if qset else None,
                 "factor": seam_factor(oset.grid, config.max_seam_pixels, oset.sources)}
    path = _dump(os.path.join(workdir, "grid.pickle"), saved)
    return {"outputs": [path], "grid": path, "orthos": len(orthos)}


def layers(*, workdir, name, part, parts, options, threads=None, deps=()):
    """Part ``part`` of ``parts`` of the orthos' layers on the seam grid: :func:`geoortho.mosaic.engine.read_layers`
    of every ``parts``-th ortho (``deps``: the grid task's result), pickled for the seams task."""
    from ..mosaic import engine
    from ..mosaic.inputs import OrthoSet, decimated

    config = mosaic_config(options, threads)
    g = _load(deps[0]["grid"])
    oset = reopen(g["layout"])
    mine = oset.sources[part::max(1, parts)]
    quality = g["quality"]
    if quality:
        picked = {s.index for s in mine}
        quality = [q if i in picked else None for i, q in enumerate(quality)]
    qset = _quality(oset, quality)
    factor = g["factor"]
    try:
        with _env():
            found = engine.read_layers(OrthoSet(mine, oset.grid, oset.dtype, oset.nodata),
                                       decimated(oset.grid, factor), factor, config,
                                       engine._output_bands(oset, config), quality=qset)
    finally:
        close((None, oset, qset))
    path = _dump(os.path.join(workdir, f"{name}.pickle"), {"factor": factor, "layers": found})
    return {"outputs": [path], "path": path}


def seams(*, workdir, dsm, options, threads=None, deps=()):
    """Balance and seams of every ortho on the seam grid (``deps``: the grid task's result, then the layer tasks'),
    the plan file, and the blocks a coarse seam crosses, which the refine tasks refine at full resolution when the
    seam grid is decimated."""
    from ..mosaic import engine, refine
    from ..mosaic.parallel import return_freed_memory

    config = mosaic_config(options, threads)
    return_freed_memory()
    g = _load(deps[0]["grid"])
    oset = reopen(g["layout"])
    qset = _quality(oset, g["quality"])
    parts = [_load(d["path"]) for d in deps[1:]]
    found = sorted((ly for part in parts for ly in part["layers"]), key=lambda ly: ly.index)
    if [ly.index for ly in found] != [s.index for s in oset.sources] or any(p["factor"] != g["factor"]
                                                                          for p in parts):
        found = None  # not the layers of this grid (never expected): the plan reads them itself
    try:
        with _env():
            p = engine.plan(oset, config, dsm=dsm, quality=qset, layers=found)
        todo = []
        if p.factor > 1 and config.seams == "cut" and len(oset.sources) > 1:
            todo = [list(b[:4]) for b in refine.blocks(p, config.seam_block) if b[4]]
        quality = qset.paths if qset else None
        plan_path = _dump(os.path.join(workdir, "plan.pickle"), {"plan": p, "layout": g["layout"],
                                                                  "quality": quality})
        shape = list(oset.grid.shape)
    finally:
        close((None, oset, qset))
    return {"outputs": [plan_path], "plan": plan_path, "refine": todo, "shape": shape, "seam_factor": p.factor,
            "quality_layers": quality or [None] * len(oset.sources)}


def refine(*, workdir, name, part, parts, options, threads=None, deps=()):
    """Part ``part`` of ``parts`` of the seams' full-resolution refinement (:func:`geoortho.mosaic.refine.refine_block`
    of each of its blocks, given the seams task's plan), one ``.npy`` file of labels per block."""
    from ..atomic import atomic_output
    from ..mosaic.refine import refine_block

    config = mosaic_config(options, threads)
    mine = refine_share(deps[0]["refine"], part, parts)
    paths = []
    with _env():
        p, oset, _ = load_plan(deps[0]["plan"])
        p = dataclasses.replace(p, store=None)  # from the coarse labels only
        for r, c, h, w in mine:
            labels = refine_block(oset, p, config, (r, c, h, w, True)).astype(np.int32)
            path = os.path.join(workdir, f"labels-{r}-{c}-{h}-{w}.npy")
            with atomic_output(path, suffix=".npy") as tmp:
                np.save(tmp, labels)
            paths.append(path)
    return {"outputs": paths, "blocks": [[list(b), q] for b, q in zip(mine, paths)]}


_cache = {"key": None, "value": None}


def load_plan(path: str, *, render: bool = True):
    """The seams task's plan, the orthos reopened lazily and their quality layers (None without); kept for this
    worker's next task on the same plan."""
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if render and _cache["key"] == key:
        return _cache["value"]
    with open(path, "rb") as f:
        saved = pickle.load(f)
    p = saved["plan"]
    if render:  # the seam grid's pixels are for the quality figures only
        p = dataclasses.replace(p, layers=[dataclasses.replace(ly, data=None, features=None) for ly in p.layers])
    oset = reopen(saved["layout"])
    value = (p, oset, _quality(oset, saved.get("quality")))
    if render:
        old = _cache["value"]
        _cache.update(key=key, value=value)
        if old is not None:
            close(old)
    return value


def close(loaded):
    """Close what :func:`load_plan` opened (``(plan or None, orthos, quality layers or None)``)."""
    p, oset, qset = loaded
    oset.close()
    if qset is not None:
        qset.close()
    if p is not None and p.store is not None:
        p.store.close()


def _quality(oset, paths):
    """The quality layers the seams task used (checked there), reopened on the lazily opened orthos."""
    if not paths or not any(paths):
        return None
    from ..mosaic.visible import QualitySet, QualitySource

    return QualitySet([None if q is None else QualitySource(q, s) for q, s in zip(paths, oset.sources)])


def tiles(*, workdir, name, block, blocks, options, threads=None, deps=()):
    """Render block ``block`` of ``blocks`` of the mosaic's render tiles into ``workdir/<name>.npz`` (``deps``: the
    seams task's result, then the refine tasks')."""
    from ..atomic import atomic_output
    from ..mosaic.runner import tile_products

    config = mosaic_config(options, threads)
    arrays = {}
    with _env():
        p, oset, qset = load_plan(deps[0]["plan"])
        mine = block_tiles(covered_tiles(oset, deps[0]["shape"], config), block, blocks)
        refined = [b for d in deps[1:] for b in d["blocks"]]
        p = dataclasses.replace(p, store=BlockLabels(p.upsampled, refined) if refined else None)
        for k, t in enumerate(mine):
            data, mask, index, counts = tile_products(oset, p, t, config.blend_options, qset)
            arrays.update({f"data{k}": data, f"mask{k}": mask, f"index{k}": index, f"counts{k}": np.array(counts)})
    path = os.path.join(workdir, f"{name}.npz")
    with atomic_output(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)
    return {"outputs": [path], "path": path, "tiles": [list(t) for t in mine]}


def _rendered(blocks, tiles, oset, bands: int):
    """Every tile's :func:`~geoortho.mosaic.runner.tile_products`, in the render order of ``tiles``: from the tile
    blocks' files (``blocks``: the tile tasks' results, in order; one file open at a time), and for the tiles no
    task rendered (no ortho near them) what rendering them gives: zeros, masked, no source."""
    from ..mosaic.runner import index_format

    where = {tuple(t): (b["path"], k) for b in blocks for k, t in enumerate(b["tiles"])}
    idx_dtype, idx_nodata = index_format(len(oset.sources))
    path, z = None, None
    try:
        for t in tiles:
            hit = where.get(tuple(t))
            if hit is None:
                rows, cols = t[2], t[3]
                yield (np.zeros((bands, rows, cols), oset.dtype), np.zeros((rows, cols), np.uint8),
                       np.full((1, rows, cols), idx_nodata, idx_dtype), (0, 0))
                continue
            if hit[0] != path:
                if z is not None:
                    z.close()
                path, z = hit[0], np.load(hit[0])
            k = hit[1]
            yield z[f"data{k}"], z[f"mask{k}"], z[f"index{k}"], tuple(int(v) for v in z[f"counts{k}"])
    finally:
        if z is not None:
            z.close()


def measures(*, options, threads=None, deps=()):
    """The seams' geometric mismatch (:func:`geoortho.mosaic.runner._mismatch`: the orthos on either side of each
    seam matched), from the seams task's plan alone: a task beside the tiles, not after them."""
    from ..mosaic.runner import _mismatch

    with _env():
        p, oset, _ = load_plan(deps[0]["plan"])
        return {"outputs": [], "seam_mismatch_m": _mismatch(oset, p)}


def assemble(*, out, options, threads=None, deps=()):
    """The mosaic COG, its index and seamlines from the seams task and the tile blocks (``deps``, in that order);
    the seam measures are joined to its result by :func:`mosaic_result`."""
    from ..atomic import output_set
    from ..mosaic.quality import sole_source
    from ..mosaic.engine import render_tiles
    from ..mosaic.runner import MosaicResult, _output_paths, _preference, _render, _visibility
    from ..mosaic.vector import polygons_from_labels, write_seamlines

    config = mosaic_config(options, threads)
    output, index_path, seamlines_path = _output_paths(out, None, None)
    with _env():
        loaded = load_plan(deps[0]["plan"], render=False)
        p, oset, qset = loaded
        try:
            paths = [s.path for s in oset.sources]
            with output_set():
                unseen = _render(oset, p, config, output, index_path, workers=threads or 1, qset=qset,
                                 rendered=_rendered(deps[1:], render_tiles(oset.grid.shape, int(config.tile_size)),
                                                    oset, len(p.bands)))
                write_seamlines(seamlines_path, polygons_from_labels(p.labels, p.seam_grid.transform),
                                oset.grid.crs, paths)
            result = MosaicResult(output, index_path, seamlines_path, oset.grid.shape, p.factor,
                                  p.correction.gain, p.correction.offset, seen_by_no_image=unseen,
                                  quality_layers=deps[0].get("quality_layers") or [None] * len(paths))
            result.sole_source = sole_source(p.labels, p.layers, paths, _preference(config, None, qset))
            result.visibility = _visibility(output, p)
        finally:
            close(loaded)
    from .report import stac_item

    d = result.describe()
    return {"outputs": [d["mosaic"], d["index"], d["seamlines"]], **d, "stac": stac_item(d["mosaic"], "orthomosaic")}


def mosaic_result(*, threads=None, deps=()):
    """The mosaic's result: the assembly's (``deps[0]``) with the seam measures' (``deps[1]``) geometric mismatch,
    as ``geoortho mosaic`` describes its mosaic."""
    assembly, measured = deps
    return {**assembly, "seam_mismatch_m": measured["seam_mismatch_m"]}


def in_one_process(*, out, dsm, options, threads=None, deps=()):
    """The mosaic grid, the seam-grid layers, the seams, their refinement, every tile block, the seam measures and
    the assembly, one after the other in this process (the tasks a job runs on its cluster); the grid's, the layers'
    and the tile files are removed once they have been used.
    Returns the assembly's result."""
    from ..mosaic.engine import render_tiles

    workdir = os.path.join(os.path.dirname(os.path.abspath(out)), "work")
    g = grid(workdir=workdir, options=options, threads=threads, deps=deps)
    ls = layers(workdir=workdir, name="layers-000-of-001", part=0, parts=1, options=options, deps=[g])
    try:
        s = seams(workdir=workdir, dsm=dsm, options=options, threads=threads, deps=[g, ls])
    finally:
        for path in (g["grid"], ls["path"]):
            os.remove(path)
    r = refine(workdir=workdir, name="refine-000-of-001", part=0, parts=1, options=options, deps=[s])
    n = max(1, min(MAX_TILE_TASKS, len(render_tiles(s["shape"], mosaic_config(options).tile_size))))
    blocks = [tiles(workdir=workdir, name=f"tiles-{k:03d}-of-{n:03d}", block=k, blocks=n, options=options,
                    deps=[s, r]) for k in range(n)]
    try:
        m = measures(options=options, deps=[s])
        return mosaic_result(deps=[assemble(out=out, options=options, threads=threads, deps=[s, *blocks]), m])
    finally:
        for b in blocks:
            if os.path.exists(b["path"]):
                os.remove(b["path"])
