"""Open N orthos as sources on one common mosaic grid, with explicit validity masks.

An ortho that already sits on the mosaic grid (same CRS, same pixel size, whole-pixel offset) is read directly by
window; any other is warped onto the grid by GDAL (through :func:`rasterio.warp.reproject`, which honours the
source's nodata value, mask band or alpha band). Validity is carried as a boolean array (``True`` = valid): GDAL's
mask sense (255 valid, 0 invalid) is converted once, here.

Coordinates are the mosaic grid's ``(x, y)`` in its CRS; shapes are ``(rows, cols)``.
"""

from __future__ import annotations

import collections
import itertools
import math
import os
import threading
import warnings
from dataclasses import dataclass, field

import numpy as np
import rasterio
import rasterio.errors
from affine import Affine
from rasterio.enums import Resampling
from rasterio.warp import transform_bounds

from ..crs import as_crs, raster_crs
from ..errors import ConfigError, GeoorthoWarning, InputFileError
from ..grid import GeoGrid, check_size
from ..raster import open_ungeoreferenced
from .reads import _read_aligned, _read_decimated_aligned, _read_warped

#: Below this fraction of the mosaic grid covered by the orthos' footprints, :class:`MosaicCoverageWarning` is given.
MIN_COVERAGE = 0.25


class MosaicCoverageWarning(GeoorthoWarning):
    """The orthos' footprints cover little of the mosaic grid (most of the output would be nodata)."""

_TOL = 1e-6

#: Datasets one thread keeps open at most. GDAL keeps a decoded block per open GeoTIFF dataset once read (0.75 MB for
#: a 512-pixel RGB block), so a handle per ortho per thread would grow with the number of orthos (200 orthos on three
#: threads: 600 MB); a least-recently-used set per thread bounds it, reopening costs about a millisecond. 32, not 12:
#: a row of render tiles across a 121-ortho mosaic meets some 20 orthos, and with 12 handles their blocks were
#: decoded again for the next row (the same tiles rendered 12 % faster; at most 24 MB more per thread).
MAX_OPEN_PER_THREAD = 32
_KEYS = itertools.count()


class _ThreadHandles(threading.local):
    """This thread's open datasets, least recently used first: ``key -> (source, dataset)``."""

    def __init__(self):
        self.open = collections.OrderedDict()


_HANDLES = _ThreadHandles()

@dataclass
class OrthoSource:
    """One input ortho.

    Attributes
    ----------
    index : int
        Position in the input list; the value written to the source-index layer.
    path : str
    dataset : rasterio.DatasetReader
    count : int
        Number of bands.
    aligned : bool
        True when the ortho lies on the mosaic grid (read by window, no resampling).
    row_off, col_off : int
        The ortho's first pixel on the mosaic grid (when aligned) or the first mosaic pixel of its footprint.
    rows, cols : int
        Extent of the ortho's footprint on the mosaic grid, in mosaic pixels.
    """

    index: int
    path: str
    dataset: object
    count: int
    aligned: bool
    row_off: int
    col_off: int
    rows: int
    cols: int
    meta: dict = field(default_factory=dict)
    _extra: list = field(default_factory=list, repr=False, compare=False)
    _lock: object = field(default_factory=threading.Lock, repr=False, compare=False)
    _key: int = field(default_factory=lambda: next(_KEYS), repr=False, compare=False)

    def handle(self):
        """This thread's dataset of the ortho (GDAL dataset handles must not be shared between threads).

        Each thread keeps at most :data:`MAX_OPEN_PER_THREAD` datasets open, least recently used closed first, so
        memory does not grow with the number of orthos. ``dataset``, opened when the set was built, holds the
        metadata and is never read from.
        """
        cache = _HANDLES.open
        hit = cache.get(self._key)
        if hit is not None and not hit[1].closed:
            cache.move_to_end(self._key)
            return hit[1]
        try:
            ds = rasterio.open(self.path)
        except rasterio.errors.RasterioError as exc:
            raise InputFileError(f"cannot reopen ({' '.join(str(exc).split())})", path=self.path) from None
        with self._lock:
            self._extra.append(ds)
        cache[self._key] = (self, ds)
        while len(cache) > MAX_OPEN_PER_THREAD:
            _, (src, old) = cache.popitem(last=False)
            src._forget(old)
        return ds

    def _forget(self, ds):
        with self._lock:
            if ds in self._extra:
                self._extra.remove(ds)
        ds.close()

    def close(self):
        self.dataset.close()
        with self._lock:
            for ds in self._extra:
                ds.close()
            self._extra.clear()
        _HANDLES.open.pop(self._key, None)

    def intersects(self, row_off: int, col_off: int, rows: int, cols: int) -> bool:
        """Whether the footprint box meets the window ``(row_off, col_off, rows, cols)`` of the mosaic grid."""
        return not (row_off >= self.row_off + self.rows or row_off + rows <= self.row_off
                    or col_off >= self.col_off + self.cols or col_off + cols <= self.col_off)


class OrthoSet:
    """The sources of a mosaic and the grid they are read on; a context manager that closes the datasets."""

    def __init__(self, sources: list[OrthoSource], grid: GeoGrid, dtype: str, nodata):
        self.sources = sources
        self.grid = grid
        self.dtype = dtype
        self.nodata = nodata
        self._boxes = None

    def __len__(self):
        return len(self.sources)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        for s in self.sources:
            s.close()

    @property
    def count(self) -> int:
        return self.sources[0].count

    def overlapping(self, row_off: int, col_off: int, rows: int, cols: int) -> list[OrthoSource]:
        """The sources whose footprint box meets a window of the mosaic grid, in input order."""
        if getattr(self, "_boxes", None) is None or len(self._boxes) != len(self.sources):
            self._boxes = np.array([(s.row_off, s.col_off, s.row_off + s.rows, s.col_off + s.cols)
                                    for s in self.sources], np.int64).reshape(-1, 4)
        b = self._boxes
        hit = ((b[:, 0] < row_off + rows) & (b[:, 2] > row_off) & (b[:, 1] < col_off + cols) & (b[:, 3] > col_off))
        return [self.sources[i] for i in np.flatnonzero(hit)]

    def read(self, source: OrthoSource, window: GeoGrid, row_off: int | None = None, col_off: int | None = None,
             *, resampling: Resampling = Resampling.bilinear):
        """Read one source on a window of the mosaic grid (or on any grid, e.g. a decimated one).

        Parameters
        ----------
        source : OrthoSource
        window : GeoGrid
            The target grid. When it is a window of the mosaic grid, pass its ``row_off, col_off`` so aligned
            sources are read without resampling.
        resampling : rasterio.enums.Resampling
            Used only when warping.

        Returns
        -------
        data : ndarray, float32, shape (bands, rows, cols)
            Zero where invalid.
        valid : ndarray, bool, shape (rows, cols)
        """
        rows, cols = window.shape
        if source.aligned and row_off is not None and window.resolution == self.grid.resolution:
            return _read_aligned(source, row_off, col_off, rows, cols)
        return _read_warped(source, window, resampling)

    def read_decimated(self, source: OrthoSource, row_off: int, col_off: int, rows: int, cols: int, factor: int):
        """Read one source on a window of the mosaic grid decimated by ``factor`` (:func:`decimated`), each pixel
        the mean of the valid full-resolution pixels it covers, valid where any of them is.

        Aligned sources are read by plain windowed reads (a strip at a time) and averaged by blocks: no warp to set
        up per source (GDAL's average warp costs about three times the read). Its pixels are the warp's, except at
        the footprint's edge, where the warp also counts pixels just outside a block (a rounding of its source
        window: weights of about 1e-7) and so calls some pixels valid whose block holds no valid pixel.
        Other sources are warped (average).

        Returns
        -------
        data : ndarray, float32, (bands, rows, cols)
            Zero where invalid.
        valid : ndarray, bool, (rows, cols)
        """
        if factor == 1 or not source.aligned:
            window = decimated(self.grid, factor).window(row_off, col_off, rows, cols)
            if factor == 1:
                return self.read(source, window, row_off, col_off)
            return _read_warped(source, window, Resampling.average)
        return _read_decimated_aligned(source, row_off, col_off, rows, cols, factor)


def _grid_of(ds, path) -> tuple:
    if ds.crs is None:
        raise InputFileError("has no CRS; mosaic inputs must be georeferenced orthos", path=path, field="crs")
    t = ds.transform
    if t.b != 0 or t.d != 0 or t.e >= 0:
        raise InputFileError(f"is not north up (transform {tuple(t)[:6]})", path=path, field="transform")
    return raster_crs(ds.crs), t  # pyproj only if the CRSs differ or a CRS is asked more than its WKT


def open_orthos(paths, *, crs=None, resolution=None, allow_large: bool = False) -> OrthoSet:
    """Open orthos and choose the common mosaic grid.

    Parameters
    ----------
    paths : sequence of path-like
        Orthos (GeoTIFF or any raster GDAL reads), all with the same number of bands.
    crs : CRS-like, optional
        Mosaic CRS; default the first ortho's.
    resolution : float, optional
        Mosaic pixel size in CRS units; default the finest input pixel size (in the mosaic CRS).
    allow_large : bool
        Allow a mosaic grid of more than 2^31 pixels (:data:`geoortho.grid.MAX_PIXELS`).

    Returns
    -------
    OrthoSet
        The mosaic grid covers the union of the footprints. When every ortho shares the CRS and pixel size and
        their origins differ by whole pixels, the grid is aligned with them and no pixel is resampled.

    Raises
    ------
    ConfigError
        The same file is given twice, an ortho overlaps none of the others, or the grid is too large.
    InputFileError
        An ortho is missing, unreadable or not a georeferenced north-up raster.
    """
    paths = [os.fspath(p) for p in paths]
    if len(paths) < 1:
        raise ConfigError("mosaic needs at least one ortho")
    _refuse_duplicates(paths)
    datasets = []
    try:
        for p in paths:
            if not os.path.exists(p):
                raise InputFileError("no such file", path=p)
            try:
                # an ungeoreferenced file gets a typed error below instead
                datasets.append(open_ungeoreferenced(p))
            except rasterio.errors.RasterioError as exc:
                raise InputFileError(f"not a raster GDAL can read ({' '.join(str(exc).split())})", path=p) from None
        return _build(paths, datasets, crs, resolution, allow_large)
    except BaseException:
        for d in datasets:
            d.close()
        raise


def _refuse_duplicates(paths):
    """The same file twice (by :func:`os.path.samefile`: links and other spellings too) would be mosaicked twice."""
    seen = {}  # (device, inode), what os.path.samefile compares -> position among the existing inputs
    for p in paths:
        if not os.path.exists(p):
            continue
        st = os.stat(p)
        key = (st.st_dev, st.st_ino)
        if key in seen:
            raise ConfigError(f"the same ortho is given twice (inputs {seen[key] + 1} and {len(seen) + 1})", path=p)
        seen[key] = len(seen)


def _check_overlaps(paths, boxes, rx, ry):
    """Each ortho must meet (overlap or touch, within a pixel) at least one other: a mosaic joins neighbours."""
    if len(boxes) < 2:
        return
    b = np.asarray(boxes, np.float64)
    for i0 in range(0, len(b), 256):  # the pairs' gaps a block of rows at a time (memory ~ 256 x n)
        a = b[i0:i0 + 256]
        gx = np.maximum(b[None, :, 0] - a[:, None, 2], a[:, None, 0] - b[None, :, 2]) / rx
        gy = np.maximum(b[None, :, 1] - a[:, None, 3], a[:, None, 1] - b[None, :, 3]) / ry
        gap = np.maximum(gx, gy)
        gap[np.arange(len(a)), np.arange(i0, i0 + len(a))] = np.inf  # not against itself
        far = np.flatnonzero(gap.min(axis=1) > 1.0)
        if far.size:
            i, nearest = i0 + int(far[0]), float(gap[far[0]].min())
            raise ConfigError(f"the ortho overlaps none of the others (the nearest is {nearest:.0f} mosaic pixels "
                              "away): mosaic orthos that overlap, or make separate mosaics", path=paths[i])


def _coverage(boxes, xmin, ymin, xmax, ymax, n: int = 256) -> float:
    """The fraction of the box ``(xmin, ymin, xmax, ymax)`` that the union of ``boxes`` covers (on an n x n raster)."""
    xs = xmin + (np.arange(n) + 0.5) * (xmax - xmin) / n
    ys = ymin + (np.arange(n) + 0.5) * (ymax - ymin) / n
    cover = np.zeros((n, n), bool)
    for b in boxes:
        cover |= ((ys >= b[1]) & (ys <= b[3]))[:, None] & ((xs >= b[0]) & (xs <= b[2]))[None, :]
    return float(cover.mean())


def _build(paths, datasets, crs, resolution, allow_large=False) -> OrthoSet:
    first = datasets[0]
    count = first.count
    grids = [_grid_of(d, p) for d, p in zip(datasets, paths)]
    for d, p in zip(datasets, paths):
        if d.count != count:
            raise InputFileError(f"has {d.count} bands but {paths[0]} has {count}", path=p, field="count")
    mcrs = as_crs(crs) if crs is not None else grids[0][0]
    rcrs = rasterio.crs.CRS.from_wkt(mcrs.to_wkt())
    same_crs = all(g[0] == mcrs for g in grids)
    if resolution is None:
        if same_crs:
            rx = min(abs(g[1].a) for g in grids)
            ry = min(abs(g[1].e) for g in grids)
        else:
            raise ConfigError("orthos are in different CRSs: give the mosaic resolution (resolution_m=, --res)")
    else:
        rx = ry = float(resolution)
        if not (rx > 0 and math.isfinite(rx)):
            raise ConfigError(f"resolution must be positive, got {resolution!r}")
    boxes = []
    for d, (c, t) in zip(datasets, grids):
        b = d.bounds
        boxes.append(b if c == mcrs else transform_bounds(d.crs, rcrs, *b, densify_pts=21))
    xmin = min(b[0] for b in boxes)
    ymin = min(b[1] for b in boxes)
    xmax = max(b[2] for b in boxes)
    ymax = max(b[3] for b in boxes)
    n_px = (xmax - xmin) / rx * ((ymax - ymin) / ry)
    if not n_px < 1e30:
        raise ConfigError(f"a resolution of {rx:g} gives {n_px:.3g} mosaic pixels", field="--res")
    _check_overlaps(paths, boxes, rx, ry)
    covered = _coverage(boxes, xmin, ymin, xmax, ymax)
    if covered < MIN_COVERAGE:
        warnings.warn(MosaicCoverageWarning(
            f"the orthos' footprints cover {covered:.0%} of the mosaic grid (less than {MIN_COVERAGE:.0%}): most of "
            "the mosaic will be nodata"), stacklevel=3)
    # Anchor the grid on the first ortho's pixel edges, so that orthos already on one grid need no resampling.
    t0 = grids[0][1]
    ax, ay = (t0.c, t0.f) if same_crs else (0.0, 0.0)
    c0 = math.floor((xmin - ax) / rx + _TOL)
    c1 = math.ceil((xmax - ax) / rx - _TOL)
    r0 = math.floor((ay - ymax) / ry + _TOL)
    r1 = math.ceil((ay - ymin) / ry - _TOL)
    check_size((r1 - r0, c1 - c0), allow_large=allow_large, what=f"mosaic grid at {rx:g} x {ry:g}",
               option="--res")
    transform = Affine(rx, 0.0, ax + c0 * rx, 0.0, -ry, ay - r0 * ry)
    grid = GeoGrid(mcrs, transform, (r1 - r0, c1 - c0))
    sources = []
    for i, (d, p, (c, t), b) in enumerate(zip(datasets, paths, grids, boxes)):
        fc = (t.c - transform.c) / rx
        fr = (transform.f - t.f) / ry
        aligned = (c == mcrs and abs(t.a - rx) < _TOL * rx and abs(-t.e - ry) < _TOL * ry
                   and abs(fc - round(fc)) < 1e-3 and abs(fr - round(fr)) < 1e-3)
        if aligned:
            ro, co, nr, nc = int(round(fr)), int(round(fc)), d.height, d.width
        else:
            co = max(0, math.floor((b[0] - transform.c) / rx))
            ro = max(0, math.floor((transform.f - b[3]) / ry))
            nc = min(grid.width, math.ceil((b[2] - transform.c) / rx)) - co
            nr = min(grid.height, math.ceil((transform.f - b[1]) / ry)) - ro
        meta = {"descriptions": d.descriptions, "dtype": d.dtypes[0], "nodata": d.nodata,
                "colorinterp": d.colorinterp}
        sources.append(OrthoSource(i, p, d, count, aligned, ro, co, nr, nc, meta))
    dtypes = {d.dtypes[0] for d in datasets}
    dtype = dtypes.pop() if len(dtypes) == 1 else "float32"
    return OrthoSet(sources, grid, dtype, first.nodata)


def decimated(grid: GeoGrid, factor: int) -> GeoGrid:
    """The grid with pixels ``factor`` times larger, covering at least the same area, same origin."""
    factor = int(factor)
    if factor < 1:
        raise ConfigError(f"decimation factor must be >= 1, got {factor}")
    if factor == 1:
        return grid
    rows = -(-grid.shape[0] // factor)
    cols = -(-grid.shape[1] // factor)
    return GeoGrid(grid.crs, grid.transform @ Affine.scale(factor), (rows, cols))
