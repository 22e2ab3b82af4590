"""Run a mosaic: the side effects (files, GDAL environment, atomic writes) around :mod:`geoortho.mosaic.engine`.

Outputs, all written to temporary files in the destination directory, verified, and renamed into place together
only when all three are complete (:func:`geoortho.atomic.output_set`: all replaced or none):

- ``MOSAIC``: a Cloud-Optimized GeoTIFF (DEFLATE level 4 with the predictor of the data type, as the orthos;
  512-pixel blocks, average overviews) in the orthos' data type with an internal mask and no nodata value (so 0 is
  a valid value where the mask says so, as in the orthos);
- ``<stem>.index.tif``: the source-index layer, a COG of the 0-based position in the input list of the image each
  pixel came from (uint8, or uint16 beyond 254 images; nodata 255 or 65535: outside every ortho; with quality
  layers, 254 or 65534: inside some ortho's footprint but seen by no image, :mod:`geoortho.mosaic.visible`); tags
  ``SOURCE_<i>`` name the files;
- ``<stem>.seamlines.gpkg``: the seam polygons, one MultiPolygon per source image (:mod:`geoortho.mosaic.vector`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio
from rasterio.enums import Resampling

from .. import temporaries
from ..atomic import check_outputs, output_set
from ..errors import ConfigError, InputFileError
from . import engine, refine
from .engine import render_tiles  # noqa: F401  (its old home)
from .inputs import open_orthos
from .parallel import n_workers, ordered_map, return_freed_memory
from .quality import seam_mismatch, seam_visibility, sole_source
from .vector import polygons_from_labels, read_seamlines, write_seamlines
from .visible import open_quality
from .writer import SMALL_MOSAIC_PX, _render, index_format, tile_products  # noqa: F401  (their old home)

log = logging.getLogger(__name__)



@dataclass
class MosaicResult:
    """What a mosaic run produced and measured.

    Attributes
    ----------
    path, index_path, seamlines_path : pathlib.Path
        (``index_path``, ``seamlines_path``: None when not written, ``write_index`` / ``write_seamlines``)
    shape : tuple of int
        Mosaic (rows, cols).
    seam_factor : int
        Decimation of the seam grid relative to the mosaic grid (1: seams at full resolution).
    gain, offset : ndarray, (images, bands)
        Radiometric corrections applied.
    mismatch : dict
        Geometric seam mismatch summary, ground units (see :func:`geoortho.mosaic.quality.seam_mismatch`).
    visibility : dict
        Radiometric step across the seams of the written mosaic, in its units, on the seam grid, in excess of the
        sources' own steps (``excess_over``: "sources"), or raw when the sources on the seam grid would take more
        than 200 MB.
    seconds : dict
        Wall time of each stage: ``plan`` (reading the orthos onto the seam grid, balance, seams), ``refine``
        (seams refined at full resolution, when decimated), ``render`` (tiles rendered and blended), ``write`` (the
        COG copies of the mosaic and its index), ``seamlines`` (the GeoPackage), ``quality``, and ``total`` (all of
        it; what a ``geoortho mosaic`` process spends besides is its start-up, imports above all, and the report).
    sole_source : dict, optional
        Set when one input supplies every pixel (which, and why: :func:`geoortho.mosaic.quality.sole_source`).
    seen_by_no_image : dict, optional
        With quality layers (:mod:`geoortho.mosaic.visible`): the pixels some ortho covers but no image sees, their
        share of the covered pixels and of the grid, and their code in the index layer.
    quality_layers : list
        The quality file used for each ortho (None for none).
    """

    path: Path
    index_path: Path | None
    seamlines_path: Path | None
    shape: tuple
    seam_factor: int
    gain: np.ndarray
    offset: np.ndarray
    mismatch: dict = field(default_factory=dict)
    visibility: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    sole_source: dict | None = None
    seen_by_no_image: dict | None = None
    quality_layers: list = field(default_factory=list)

    def describe(self) -> dict:
        return {
            "mosaic": str(self.path), "index": _str_or_none(self.index_path),
            "seamlines": _str_or_none(self.seamlines_path),
            "shape": list(self.shape), "seam_factor": self.seam_factor,
            "gain": np.round(self.gain, 6).tolist(), "offset": np.round(self.offset, 6).tolist(),
            "seam_mismatch_m": self.mismatch, "seam_visibility": self.visibility,
            "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
            "sole_source": self.sole_source, "seen_by_no_image": self.seen_by_no_image,
            "quality_layers": self.quality_layers,
        }


def _str_or_none(path):
    return None if path is None else str(path)


def default_paths(output) -> tuple[Path, Path]:
    out = Path(output)
    stem = out.with_suffix("")
    return Path(f"{stem}.index.tif"), Path(f"{stem}.seamlines.gpkg")


def mosaic(orthos, output, *, seamlines=None, blend: str | None = None, balance: str | None = None, dsm=None,
           seams: str | None = None, config: engine.MosaicConfig | None = None, index_path=None, seamlines_path=None,
           crs=None, resolution_m=None, quality: bool = True, models=None, creation_options=None,
           resolution=None, allow_large: bool = False, progress=None, overwrite: bool = False,
           quality_layers="auto", write_index: bool = True, write_seamlines: bool = True) -> MosaicResult:
    """Mosaic orthos into one seamless COG, with a source-index layer and seamline polygons.

    Parameters
    ----------
    orthos : sequence of path-like
        Orthos with masks or nodata (any CRS; warped onto the first one's grid when they differ).
    output : path-like
        The mosaic COG.
    seamlines : path-like, optional
        A seamline GeoPackage (for example this function's own output, edited) to use instead of computing seams.
    blend, balance, seams : str, optional
        Over ``config``'s: blend ``"none"``, ``"feather"`` or ``"multiband"`` (default), balance ``"none"`` or
        ``"gain"`` (default), seams ``"cut"`` (default) or ``"nadir"``.
    dsm : path-like, optional
        A DSM (heights in metres, any vertical datum) so seams avoid buildings and trees.
    config : MosaicConfig, optional
        Every other option; ``blend``, ``balance`` and ``seams``, when given, override its fields.
    index_path, seamlines_path : path-like, optional
        Default ``<stem>.index.tif`` and ``<stem>.seamlines.gpkg`` beside ``output``.
    crs, resolution_m : optional
        Mosaic CRS and pixel size (ground units); default the first ortho's CRS and the finest pixel size.
        (``resolution`` is the old name of ``resolution_m``, still accepted.)
    quality : bool
        Measure seam mismatch and visibility (a few seconds).
    models : sequence, optional
        One sensor model, model file (any image a plugin recognizes) or None per ortho, in the same order: the
        most-nadir partition then uses each model's view angle off nadir instead of the footprint-centre proxy.
    creation_options : mapping, optional
        GDAL creation options of the mosaic COG (``--co KEY=VALUE``), over the defaults (DEFLATE, 512-pixel blocks).
    allow_large : bool
        Allow a mosaic grid of more than 2^31 pixels.
    progress : callable, optional
        ``progress(stage, done, total)`` as seam blocks are refined (stage ``"seams"``) and tiles rendered
        (``"render"``); :class:`geoortho.mosaic.parallel.StderrProgress` prints it.
    overwrite : bool
        Replace existing outputs (else :class:`~geoortho.errors.OutputError` before any work); an output that is
        one of the inputs (an ortho, the seamlines read, the DSM, a model file) is refused either way.
    quality_layers : "auto", "none" or sequence
        The orthos' quality layers (``geoortho ortho --quality``) for a true-ortho mosaic (:mod:`.visible`): seams
        prefer visible, near-nadir sources, and pixels no image sees get their own index code. ``"auto"`` uses the
        files the orthos name (their ``GEOORTHO_QUALITY`` tag), a sequence gives one path or None per ortho.
    write_index, write_seamlines : bool
        Write the source-index layer and the seamline GeoPackage (both by default); without them only the mosaic
        is written (what a peer such as ``otbcli_Mosaic`` writes), and the result's path for each is None.

    Returns
    -------
    MosaicResult
    """
    resolution_m = _old_resolution(resolution_m, resolution)
    config = dataclasses.replace(config or engine.MosaicConfig(), **{k: v for k, v in (
        ("blend", blend), ("balance", balance), ("seams", seams)) if v is not None})
    output, index_path, seamlines_path = _checked_outputs(
        (output, index_path, seamlines_path), (write_index, write_seamlines), overwrite,
        inputs=[list(orthos), seamlines, dsm, models, None if isinstance(quality_layers, str) else quality_layers])
    t, t0 = {}, time.perf_counter()
    with rasterio.Env(**gdal_env()), open_orthos(
            orthos, crs=crs, resolution=resolution_m, allow_large=allow_large) as oset, \
            open_quality(oset, quality_layers) as qset:
        if oset.grid.width * oset.grid.height > SMALL_MOSAIC_PX:
            return_freed_memory()
        paths = [s.path for s in oset.sources]
        user = read_seamlines(seamlines, paths, oset.grid.crs) if seamlines is not None else None
        p = engine.plan(oset, config, dsm=dsm, seamlines=user, models=_open_models(models), quality=qset)
        t["plan"] = time.perf_counter() - t0
        unseen = _write_products(oset, p, config, (output, index_path, seamlines_path), user is None, progress,
                                 creation_options, t, qset)
        result = MosaicResult(output, index_path, seamlines_path, oset.grid.shape, p.factor,
                              p.correction.gain, p.correction.offset, seen_by_no_image=unseen,
                              quality_layers=qset.paths)
        _assess(result, oset, p, _preference(config, models, qset), quality, t)
    t["total"] = time.perf_counter() - t0
    result.seconds = t
    return result


def gdal_env() -> dict:
    """GDAL settings of a mosaic run. GDAL's block cache is most of the memory that is not tiles: 64 MB unless the
    environment says otherwise (rasterio.Env takes GDAL_CACHEMAX in bytes: 64 alone was a 64-byte cache)."""
    cache = {} if os.environ.get("GDAL_CACHEMAX") else {"GDAL_CACHEMAX": 64 << 20}
    return {"GDAL_TIFF_INTERNAL_MASK": True, **cache}


def _assess(result: MosaicResult, oset, p: engine.Plan, preference: str, quality: bool, t: dict) -> None:
    """Whether one input supplies every pixel (warned), and with ``quality`` the seam mismatch and visibility."""
    result.sole_source = sole_source(p.labels, p.layers, [s.path for s in oset.sources], preference)
    if result.sole_source is not None:
        log.warning("mosaic: %s", result.sole_source["why"])  # the CLI prints it as one line
    if quality:
        t2 = time.perf_counter()
        result.mismatch = _mismatch(oset, p)
        result.visibility = _visibility(result.path, p)
        t["quality"] = time.perf_counter() - t2


def _preference(config, models, qset=None) -> str:
    """What the most-nadir partition was computed from, in words."""
    if models is not None and any(m is not None for m in models):
        return "the view angles of the sensor models given"
    if qset:
        return "the view angles of the orthos' quality layers"
    if config.view_angle_band is not None:
        return f"the view-angle band {config.view_angle_band}"
    return "the distance to each ortho's footprint centre, without sensor models"


def _old_resolution(resolution_m, resolution):
    """``resolution`` is the old name of ``resolution_m``: either may be given, not two different values."""
    if resolution is None:
        return resolution_m
    if resolution_m is not None and float(resolution_m) != float(resolution):
        raise ConfigError(f"resolution_m={resolution_m!r} and resolution={resolution!r} (its old name) disagree",
                          field="resolution_m")
    return resolution


def _checked_outputs(paths, wanted, overwrite: bool, inputs):
    """:func:`_output_paths`, None for a side output not ``wanted`` (index, seamlines), checked against ``inputs``
    and existing files (:func:`geoortho.atomic.check_outputs`)."""
    output, index_path, seamlines_path = _output_paths(*paths)
    index_path = index_path if wanted[0] else None
    seamlines_path = seamlines_path if wanted[1] else None
    check_outputs([f for f in (output, index_path, seamlines_path) if f is not None], inputs=inputs,
                  overwrite=overwrite)
    return output, index_path, seamlines_path


def _output_paths(output, index_path, seamlines_path):
    """The mosaic, index and seamline paths (defaults beside the mosaic), checked to be three files."""
    output = Path(output)
    if not output.parent.is_dir():
        raise InputFileError("output directory does not exist", path=output.parent)
    d_index, d_seams = default_paths(output)
    index_path = Path(index_path) if index_path else d_index
    seamlines_path = Path(seamlines_path) if seamlines_path else d_seams
    if len({output.resolve(), index_path.resolve(), seamlines_path.resolve()}) < 3:
        raise ConfigError("the mosaic, index and seamline outputs must be three different files")
    return output, index_path, seamlines_path


def _write_products(oset, p, config, outputs, refinable: bool, progress, creation_options, t: dict, qset=None):
    """Refine the seams (when decimated), render the tiles and write the seamlines: replaced together, or none.

    Returns the ``seen_by_no_image`` summary when ``qset`` holds quality layers (:mod:`.visible`), else None.
    """
    output, index_path, seamlines_path = outputs
    workers = n_workers(config.threads)
    with output_set():  # the mosaic, its index and its seamlines replace earlier ones together, or none does
        try:
            if p.factor > 1 and config.seams == "cut" and refinable and len(oset.sources) > 1:
                t1 = time.perf_counter()
                p.store = refine_seams(oset, p, config, output, workers, progress)
                t["refine"] = time.perf_counter() - t1
            t1 = time.perf_counter()
            unseen = _render(oset, p, config, output, index_path, workers, progress, creation_options, qset,
                             seconds=t)
            t["render"] = time.perf_counter() - t1 - t["write"]
        finally:
            if p.store is not None:
                p.store.close()
                temporaries.remove(p.store.path)
                p.store = None
        if seamlines_path is not None:
            t1 = time.perf_counter()
            write_seamlines(seamlines_path, polygons_from_labels(p.labels, p.seam_grid.transform), oset.grid.crs,
                            [s.path for s in oset.sources])
            t["seamlines"] = time.perf_counter() - t1
    return unseen


def _open_models(models):
    if models is None:
        return None
    from ..plugins import load_plugins

    registry = None
    out = []
    for m in models:
        if m is None or hasattr(m, "ground_to_image"):
            out.append(m)
            continue
        registry = registry or load_plugins()
        out.append(registry.open_sensor(os.fspath(m)))
    return out


def refine_seams(oset, p: engine.Plan, config: engine.MosaicConfig, output: Path, workers: int = 1, progress=None):
    """Full-resolution seams block by block (:mod:`geoortho.mosaic.refine`) into a temporary label raster beside
    ``output`` (a :class:`~geoortho.mosaic.refine.LabelRaster`; the caller closes it and removes its file)."""
    store = refine.LabelRaster(temporaries.temporary_name(output, ".labels.tif"), oset.grid)  # a live temporary
    try:
        todo = refine.blocks(p, config.seam_block)
        n = sum(b[4] for b in todo)
        done = 0
        if progress:
            progress("seams", 0, n)
        for b, labels in zip(todo, ordered_map(lambda b: refine.refine_block(oset, p, config, b), todo, workers)):
            store.write(b[0], b[1], labels)
            if b[4]:
                done += 1
                if progress:
                    progress("seams", done, n)
        store.finish()
    except BaseException:
        store.close()
        temporaries.remove(store.path)
        raise
    return store


def _mismatch(oset, p: engine.Plan) -> dict:
    grid = oset.grid

    def read_window(label, r0, c0, size):
        if r0 < 0 or c0 < 0 or r0 + size > grid.height or c0 + size > grid.width:
            return np.zeros((1, size, size), np.float32), np.zeros((size, size), bool)
        win = grid.window(r0, c0, size, size)
        return engine.read_corrected(oset, p, label, win, r0, c0)

    # 64-pixel windows measure shifts up to 16 px; small or narrow overlaps may only hold 32-pixel ones
    for window in (64, 32):
        s = seam_mismatch(read_window, p.labels, grid.transform, window_px=window, label_factor=p.factor).summary()
        if s["points"]:
            break
    s["window_px"] = window
    return s


def _visibility(output: Path, p: engine.Plan) -> dict:
    sg = p.seam_grid
    with rasterio.open(output) as ds:
        data = ds.read(out_shape=(ds.count,) + sg.shape, resampling=Resampling.average, out_dtype=np.float32)
        mask = ds.dataset_mask(out_shape=sg.shape, resampling=Resampling.nearest) > 0
    reference = None
    if len(p.layers) * data.size <= 10_000_000:  # the sources' own steps, when they fit in memory
        reference = {}
        for ly in p.layers:
            d = np.zeros(data.shape, np.float32)
            v = np.zeros(sg.shape, bool)
            sl = ly.slices()
            d[(slice(None),) + sl] = ly.data
            v[sl] = ly.valid
            reference[ly.index] = (d, v)
    out = seam_visibility(data, mask, p.labels, reference=reference)
    out["excess_over"] = "sources" if reference is not None else "none (texture included: too many sources)"
    return out
