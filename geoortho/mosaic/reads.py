"""Pixel reads of the mosaic's sources: a window of the mosaic grid read directly (a source on that grid), warped
by GDAL (any other), or decimated by block means for the seam grid, each as float32 zeroed where invalid and a
boolean validity (``True`` = valid), under the run's GDAL lock (:data:`GDAL_IO`).

The sources are :class:`~geoortho.mosaic.inputs.OrthoSource` (each thread's own dataset handle: ``handle()``);
:class:`~geoortho.mosaic.inputs.OrthoSet`'s ``read`` and ``read_decimated`` call these.
"""

from __future__ import annotations

import contextlib
import threading
from typing import TYPE_CHECKING

import numpy as np
import rasterio
import rasterio.errors
from rasterio.warp import reproject
from rasterio.windows import Window

from ..errors import InputFileError
from .arrays import zero_invalid

if TYPE_CHECKING:  # annotations only: inputs imports this module
    from ..grid import GeoGrid
    from .inputs import OrthoSource

#: Held by every GDAL read and write of a mosaic run (sources, seam labels, the outputs being written). GDAL's block
#: cache is shared by all threads: a thread reading an ortho may have to flush another dataset's dirty blocks, such as
#: the mosaic the main thread is writing tile by tile, while that thread writes to it. Reads are a small part of a
#: tile's work (the blend and the graph cut run outside the lock).
GDAL_IO = threading.RLock()

_UNLOCKED = threading.local()


@contextlib.contextmanager
def reads_unlocked():
    """This thread's aligned reads of orthos without :data:`GDAL_IO`, for the plan's layers: they are read on a
    thread pool before any of the mosaic's outputs is opened, so no block of theirs can be flushed meanwhile (and
    GDAL's own read-write mutex guards a dataset that another caller writes). Other threads keep the lock, and warps
    keep it everywhere (:func:`_read_warped`)."""
    before = getattr(_UNLOCKED, "on", False)
    _UNLOCKED.on = True
    try:
        yield
    finally:
        _UNLOCKED.on = before


def _io_lock():
    return contextlib.nullcontext() if getattr(_UNLOCKED, "on", False) else GDAL_IO



#: Full-resolution pixels read at once by :meth:`OrthoSet.read_decimated` (a strip of the source at a time).
DECIMATE_STRIP_PIXELS = 4_000_000


def _block_mean(data, valid, factor: int):
    """Means of the valid pixels of each ``factor x factor`` block (float64 sums, so integer pixels sum exactly, as
    GDAL's average does); valid where any pixel of the block is. ``data`` is zero where invalid."""
    nb, h, w = data.shape
    h, w = h // factor, w // factor
    f = factor
    # each block's rows summed first (over contiguous rows), then its columns: two passes, not factor**2
    total = data[:, :h * f, :w * f].reshape(nb, h, f, w * f).sum(axis=2, dtype=np.float64).reshape(nb, h, w, f)
    total = total.sum(axis=3)
    n = valid[:h * f, :w * f].reshape(h, f, w * f).sum(axis=1, dtype=np.int32).reshape(h, w, f).sum(axis=2)
    ok = n > 0
    total /= np.maximum(n, 1)
    return total.astype(np.float32), ok


def _read_decimated_aligned(s: OrthoSource, row_off, col_off, rows, cols, factor):
    data = np.zeros((s.count, rows, cols), np.float32)
    valid = np.zeros((rows, cols), bool)
    step = max(1, DECIMATE_STRIP_PIXELS // max(1, cols * factor * factor))
    for r in range(0, rows, step):
        n = min(step, rows - r)
        d, v = _read_aligned(s, (row_off + r) * factor, col_off * factor, n * factor, cols * factor)
        data[:, r:r + n], valid[r:r + n] = _block_mean(d, v, factor)
    return data, valid


def _read_aligned(s: OrthoSource, row_off, col_off, rows, cols):
    r0 = max(row_off, s.row_off)
    c0 = max(col_off, s.col_off)
    r1 = min(row_off + rows, s.row_off + s.rows)
    c1 = min(col_off + cols, s.col_off + s.cols)
    if r1 <= r0 or c1 <= c0:
        return np.zeros((s.count, rows, cols), np.float32), np.zeros((rows, cols), bool)
    win = Window(c0 - s.col_off, r0 - s.row_off, c1 - c0, r1 - r0)
    try:
        with _io_lock():
            ds = s.handle()
            block = ds.read(window=win, out_dtype=np.float32)
            mask = ds.dataset_mask(window=win)
    except rasterio.errors.RasterioError as exc:
        raise InputFileError(f"cannot read pixels: {_reason(exc)}", path=s.path) from None
    ok = mask > 0
    if not np.issubdtype(np.dtype(s.meta.get("dtype", "float32")), np.integer):  # integers are finite
        ok &= np.all(np.isfinite(block), axis=0)
    zero_invalid(block, ok)
    if (r0, c0, r1, c1) == (row_off, col_off, row_off + rows, col_off + cols):
        return block, ok  # the source covers the whole window
    data = np.zeros((s.count, rows, cols), np.float32)
    valid = np.zeros((rows, cols), bool)
    sl = (slice(r0 - row_off, r1 - row_off), slice(c0 - col_off, c1 - col_off))
    data[(slice(None),) + sl] = block
    valid[sl] = ok
    return data, valid


def _read_warped(s: OrthoSource, window: GeoGrid, resampling):
    rows, cols = window.shape
    dst = np.zeros((s.count + 1, rows, cols), np.float32)
    try:
        # always under the lock, even in reads_unlocked: rasterio silences its NotGeoreferencedWarning about the
        # destination array by swapping the process-wide warning filters, and two warps at once restore each
        # other's filters mid-call (the warning escaped, an error under the test suite's filters)
        with GDAL_IO:
            _warp(s, window, dst, resampling)
    except rasterio.errors.RasterioError as exc:
        raise InputFileError(f"cannot warp onto the mosaic grid: {_reason(exc)}", path=s.path) from None
    valid = dst[-1] > 0
    data = dst[:-1]
    valid &= np.all(np.isfinite(data), axis=0)
    zero_invalid(data, valid)
    return data, valid


def _warp(s: OrthoSource, window: GeoGrid, dst, resampling):
    reproject(
        source=rasterio.band(s.handle(), list(range(1, s.count + 1))),
        destination=dst,
        dst_transform=window.transform,
        dst_crs=rasterio.crs.CRS.from_wkt(window.crs.to_wkt()),
        dst_alpha=s.count + 1,
        resampling=resampling,
        init_dest_nodata=True,
    )


def _reason(exc: BaseException) -> str:
    """rasterio's error text, with GDAL's own reason where rasterio only says "See previous exception" (a read of a
    truncated file: "IReadBlock failed at X offset 1, Y offset 0: TIFFReadEncodedTile() failed")."""
    text = " ".join(str(exc).split())
    cause = exc.__cause__ or exc.__context__
    if "previous exception" in text and cause is not None:
        return f"{text.split('.')[0]}: {' '.join(str(cause).split())}"
    return text
