"""The mosaic's raster outputs: render tiles into a tiled GeoTIFF, then the COGs (the mosaic and its source index).

:func:`tile_products` is one tile as it is written (the mosaic's bands in the orthos' type, the mask, the index);
:func:`_render` renders them on the workers and writes them in order into an intermediate (:func:`_intermediate`:
GDAL's memory for a mosaic of at most :data:`SMALL_MOSAIC_PX` pixels, an uncompressed tiled scratch file beside the
output otherwise), which GDAL's COG driver copies into the outputs (overviews computed there; the same bytes either
way).
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

import numpy as np
import rasterio
import rasterio.errors
import rasterio.shutil
from rasterio.windows import Window

from ..atomic import atomic_output, scratch
from . import engine
from .engine import render_tiles
from .reads import GDAL_IO
from .parallel import ordered_map
from .visible import mark_unseen, unseen_code, unseen_summary

#: Up to this many mosaic pixels, freed arrays are left to glibc's defaults (every array a mosaic this small makes is
#: freed by the end); beyond, :func:`~geoortho.mosaic.parallel.return_freed_memory` fixes glibc's thresholds so the
#: heap stays bounded by the tiles in flight.
SMALL_MOSAIC_PX = 4_000_000


def _cast(data: np.ndarray, dtype: str) -> np.ndarray:
    dt = np.dtype(dtype)
    if np.issubdtype(dt, np.integer):
        info = np.iinfo(dt)
        return np.clip(np.rint(data), info.min, info.max).astype(dt)
    return data.astype(dt)


def index_format(n_sources: int) -> tuple[str, int]:
    """Data type and nodata value of the source-index layer of a mosaic of ``n_sources`` orthos."""
    return ("uint8", 255) if n_sources < 255 else ("uint16", 65535)


def tile_products(oset, p: engine.Plan, tile, options, qset=None) -> tuple:
    """One render tile ``(row_off, col_off, rows, cols)`` as it is written: the mosaic's bands in the orthos' data
    type, the mask (255 valid, 0 not), the source index (``index_format``; with quality layers ``qset``, the pixels
    no image sees get :func:`~geoortho.mosaic.visible.unseen_code`), and the pixels (seen by no image, that some
    ortho covers)."""
    row_off, col_off, rows, cols = tile
    data, labels = engine.render_tile(oset, p, row_off, col_off, rows, cols, options)
    idx_dtype, idx_nodata = index_format(len(oset.sources))
    valid = labels >= 0
    index = np.where(valid, labels, idx_nodata).astype(idx_dtype)
    unseen = mark_unseen(qset, oset.grid, row_off, col_off, valid, index, unseen_code(idx_nodata)) if qset else 0
    return (_cast(data, oset.dtype), np.where(valid, 255, 0).astype(np.uint8), index[None],
            (int(unseen), int(np.count_nonzero(valid)) + int(unseen)))


def _render(oset, p: engine.Plan, config: engine.MosaicConfig, output: Path, index_path: Path | None,
            workers: int = 1, progress=None, creation_options=None, qset=None, rendered=None, seconds=None):
    """Tiles rendered on ``workers`` threads, written in order into tiled GeoTIFFs (:func:`_intermediate`), then
    copied to COGs (the index layer only with an ``index_path``); returns the ``seen_by_no_image`` summary with
    quality layers (:func:`geoortho.mosaic.visible.mark_unseen`), else None.

    ``rendered``: the tiles' :func:`tile_products` already rendered elsewhere (the batch engine's tile tasks), in
    :func:`render_tiles` order, written instead of rendering them here. ``seconds``: a dict given gets the wall time
    of the COG copies as ``"write"``.
    """
    grid = oset.grid
    idx_dtype, idx_nodata = index_format(len(oset.sources))
    common = dict(driver="GTiff", width=grid.width, height=grid.height, crs=rasterio.crs.CRS.from_wkt(
        grid.crs.to_wkt()), transform=grid.transform, tiled=True, blockxsize=512, blockysize=512, BIGTIFF="IF_SAFER")
    small = grid.width * grid.height <= SMALL_MOSAIC_PX
    tiles = render_tiles(grid.shape, int(config.tile_size))
    counts = [0, 0]  # pixels seen by no image, pixels some ortho covers

    def work(tile):
        return tile_products(oset, p, tile, config.blend_options, qset)

    with contextlib.ExitStack() as stack:
        tmp_m = stack.enter_context(_intermediate(output, small))
        tmp_i = None if index_path is None else stack.enter_context(_intermediate(index_path, small))
        with rasterio.open(tmp_m, "w", count=len(p.bands), dtype=oset.dtype, **common) as dm, \
                _maybe_open(tmp_i, count=1, dtype=idx_dtype, nodata=idx_nodata, **common) as di:
            _describe_bands(dm, di, oset, p)
            if progress:
                progress("render", 0, len(tiles))
            made = ordered_map(work, tiles, workers) if rendered is None else rendered
            for k, (tile, (data, mask, index, (unseen, covered))) in enumerate(zip(tiles, made, strict=True)):
                counts[0] += unseen
                counts[1] += covered
                row_off, col_off, rows, cols = tile
                win = Window(col_off, row_off, cols, rows)
                with GDAL_IO:  # no worker flushes these datasets' blocks meanwhile
                    dm.write(data, window=win)
                    dm.write_mask(mask, window=win)
                    if di is not None:
                        di.write(index, window=win)
                if progress:
                    progress("render", k + 1, len(tiles))
        t = time.perf_counter()
        _cog_copies(tmp_m, output, tmp_i, index_path, oset.dtype, workers, creation_options)
        if seconds is not None:
            seconds["write"] = time.perf_counter() - t
    return unseen_summary(counts[0], counts[1], unseen_code(idx_nodata), grid.width * grid.height) if qset else None


@contextlib.contextmanager
def _intermediate(path: Path, in_memory: bool):
    """Where the tiles go before the COG copy: an uncompressed GeoTIFF in GDAL's memory (``/vsimem/``) for a mosaic
    of at most :data:`SMALL_MOSAIC_PX` pixels (no file written), else a scratch file beside ``path`` (disk, not
    memory, holds a large mosaic), also uncompressed: no block is compressed twice (DEFLATE there was a fifth of a
    large mosaic's CPU: 21.1 -> 17.0 s on 24 Mpx; the scratch is the mosaic's raw size, bands x type size bytes per
    pixel, and the index's). The COG is the same, byte for byte."""
    if not in_memory:
        with scratch(path, ".part.tif") as tmp:
            yield tmp
        return
    tmp = f"/vsimem/geoortho-{os.getpid()}-{id(path):x}-{Path(path).name}.part.tif"
    try:
        yield tmp
    finally:
        with contextlib.suppress(rasterio.errors.RasterioIOError):
            rasterio.shutil.delete(tmp, driver="GTiff")


def _describe_bands(dm, di, oset, p: engine.Plan) -> None:
    """The first ortho's band descriptions on the mosaic, the source files as tags of the index layer."""
    descs = oset.sources[0].meta.get("descriptions") or ()
    for k, b in enumerate(p.bands):
        if b < len(descs) and descs[b]:
            dm.set_band_description(k + 1, descs[b])
    if di is not None:
        di.update_tags(**{f"SOURCE_{s.index}": s.path for s in oset.sources})
        di.set_band_description(1, "source index")


def _cog_copies(tmp_m, output: Path, tmp_i, index_path: Path | None, dtype, workers: int, creation_options) -> None:
    """The intermediates copied to the COGs that become the outputs (renamed with the seamlines, by the caller's
    output set): the mosaic with the user's creation options over DEFLATE and average overviews, the index with
    nearest overviews."""
    co = dict(COMPRESS="DEFLATE", BLOCKSIZE=512, OVERVIEW_RESAMPLING="AVERAGE", BIGTIFF="IF_SAFER",
              NUM_THREADS=str(workers))
    co.update({str(k).upper(): str(v) for k, v in dict(creation_options or {}).items()})
    _codec_defaults(co, dtype)
    if tmp_i is not None:
        with atomic_output(index_path, suffix=".cog.tif") as cog_i:
            rasterio.shutil.copy(tmp_i, cog_i, driver="COG", COMPRESS="DEFLATE", BLOCKSIZE=512,
                                 OVERVIEW_RESAMPLING="NEAREST", BIGTIFF="IF_SAFER", NUM_THREADS=workers)
    with atomic_output(output, suffix=".cog.tif") as cog_m:
        rasterio.shutil.copy(tmp_m, cog_m, driver="COG", **co)


@contextlib.contextmanager
def _maybe_open(path, **profile):
    """A dataset opened for writing at ``path``, or None for no path (an output not asked for)."""
    if path is None:
        yield None
        return
    with rasterio.open(path, "w", **profile) as ds:
        yield ds


def _codec_defaults(co: dict, dtype) -> None:
    """The ortho's codec rule for the mosaic too: the predictor of the data type, DEFLATE at level 4 (unless given)."""
    from ..codecs import LEVELS, PREDICTED, predictor

    codec = co["COMPRESS"].lower()
    if codec in PREDICTED:
        co.setdefault("PREDICTOR", str(predictor(dtype)))
    if codec in LEVELS:
        co.setdefault("LEVEL", str(LEVELS[codec]))
