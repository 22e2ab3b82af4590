"""The ortho engine's pure core: one output tile at a time, and the whole grid as arrays.

No file is written here. A tile needs the sensor model, a source reader (:mod:`geoortho.ortho.source`), a height
sampler (:mod:`geoortho.ortho.heights`), the tile's grid and the :class:`~geoortho.ortho.config.OrthoConfig`:

1. DEM heights at the tile's pixel centres (ellipsoidal metres); missing heights are masked, or an error.
2. Source positions: exact, or from the refined lattice (:mod:`geoortho.ortho.lattice`).
3. Pixels whose position falls outside the source image are masked.
4. The source window those positions need (plus the kernel's margin) is read and resampled.

Steps 2 (per pixel), 3 and 4 run in one C loop without the GIL when the extension is built
(:mod:`geoortho.ortho.native`); the numpy path below is the reference and the fallback.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import sys
from dataclasses import dataclass, field

import numpy as np

from ..errors import DEMCoverageError
from .config import OrthoConfig, output_nodata
from .heights import height_sampler
from .memory import keep_freed_memory
from .quality import HeightRecorder, apply_visibility
from .lattice import exact_map, fit_lattice, normalized_heights
from . import native
from .resample import kernel_offsets, resample_window


@dataclass(frozen=True)
class TileResult:
    """One output tile: pixel values, validity and how its positions were found."""

    row_off: int
    col_off: int
    data: np.ndarray  # (bands, rows, cols), output dtype, nodata where not valid
    valid: np.ndarray  # (rows, cols) bool
    method: str
    error_px: float
    error_at: tuple | None
    model_points: int
    source_window: tuple | None  # (col_off, row_off, cols, rows) read from the source
    quality: np.ndarray | None = None  # (4, rows, cols) float32 layers (geoortho.ortho.quality.BANDS) when asked
    hidden_pixels: int = 0  # pixels with a source whose ground the sensor does not see (when traced)


@dataclass
class ErrorReport:
    """The geometric error achieved over a run (positions, in source pixels)."""

    max_error_px: float = 0.0
    at: tuple | None = None  # (x, y, h_ellipsoid_m) of the worst check point, output CRS
    bound_px: float = 0.0
    tiles: dict = field(default_factory=lambda: collections.Counter())
    model_points: int = 0
    output_pixels: int = 0
    valid_pixels: int = 0
    hidden_pixels: int = 0

    def add(self, t: TileResult):
        self.tiles[t.method] += 1
        self.hidden_pixels += t.hidden_pixels
        self.model_points += t.model_points
        self.output_pixels += t.valid.size
        self.valid_pixels += int(np.count_nonzero(t.valid))
        if t.error_px > self.max_error_px:
            self.max_error_px, self.at = t.error_px, t.error_at

    def as_dict(self) -> dict:
        return {
            "max_error_px": self.max_error_px,
            "bound_px": self.bound_px,
            "path": "exact" if self.bound_px == 0 else "lattice",
            "at_x_y_h": None if self.at is None else [float(v) for v in self.at],
            "tiles": dict(self.tiles),
            "model_points": self.model_points,
            "output_pixels": self.output_pixels,
            "valid_pixels": self.valid_pixels,
            "hidden_pixels": self.hidden_pixels,
        }


def _to_dtype(values, dtype, kernel):
    """Round (half up, as GDAL) and saturate to an integer type, or cast to float32; ``values`` may be reused."""
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        return values.astype(dtype, copy=False)
    values += 0.5
    if dtype.kind == "u" and kernel in ("nearest", "bilinear"):
        return values.astype(dtype)  # convex combinations of the source: in range and >= 0, truncation is floor
    info = np.iinfo(dtype)
    np.floor(values, out=values)
    np.clip(values, info.min, info.max, out=values)
    return values.astype(dtype)


def _window(cmin, cmax, rmin, rmax, kernel, margin):
    lo, hi = kernel_offsets(kernel)
    shift = 0.0 if kernel == "nearest" else 0.5
    c0 = int(np.floor(cmin - shift)) + lo - margin
    c1 = int(np.floor(cmax - shift)) + hi + margin
    r0 = int(np.floor(rmin - shift)) + lo - margin
    r1 = int(np.floor(rmax - shift)) + hi + margin
    return c0, r0, c1 - c0 + 1, r1 - r0 + 1


def ortho_tile(model, reader, heights, tile, config: OrthoConfig, nodata: float, *, dem_name="DEM",
               visibility=None) -> TileResult:
    """Orthorectify one tile; with ``visibility`` (:class:`geoortho.ortho.visibility.Visibility`), mask the hidden
    ground (``config.occlusion == 'mask'``) and add the quality layers (``config.quality_layers``)."""
    if visibility is None:
        return _ortho_tile(model, reader, heights, tile, config, nodata, dem_name=dem_name)
    rec = HeightRecorder(heights)
    t = _ortho_tile(model, reader, rec, tile, config, nodata, dem_name=dem_name)
    return apply_visibility(t, tile.grid, visibility, rec, config, nodata)


def _ortho_tile(model, reader, heights, tile, config: OrthoConfig, nodata: float, *, dem_name="DEM") -> TileResult:
    """Orthorectify one tile (no visibility): its heights, then the lattice path (or the exact one), then resampling.

    Parameters
    ----------
    model : geoortho.sensor.SensorModel
    reader : source reader (see :mod:`geoortho.ortho.source`)
    heights : callable
        ``tile_grid -> (h_ellipsoid_m, valid)``, from :func:`geoortho.ortho.heights.height_sampler`.
    tile : geoortho.grid.Tile
    config : OrthoConfig
    nodata : float
        Value written where the output is not valid.
    """
    th = _tile_heights(heights, tile, config, dem_name)
    if not th.any_h:
        return _empty(tile, reader, nodata)
    fit = None if config.exact else fit_lattice(model, tile.grid, th.h, th.valid, config.max_error_px,
                                                h_offset=th.offset, extremes=th.extremes)
    if fit is not None:
        return _lattice_tile(reader, tile, fit, th, config, nodata)
    return _exact_tile(model, reader, tile, th, config, nodata)


@dataclass
class _TileHeights:
    """A tile's heights (``h`` relative to ``offset``, float32 on the C path), their mask and what is known of them."""

    h: np.ndarray
    offset: float
    valid: np.ndarray
    any_h: bool
    all_h: bool
    extremes: tuple | None


def _tile_heights(heights, tile, config, dem_name) -> _TileHeights:
    g = tile.grid
    relative = None if config.exact else getattr(heights, "relative_stats", None)
    stats = None
    if relative is not None:
        h, h_offset, hvalid, stats = relative(g)  # float32 heights relative to h_offset
    else:
        h, hvalid = heights(g)
        h_offset = 0.0
    if config.dem_holes == "error" and not hvalid.all():
        r, c = np.argwhere(~hvalid)[0]
        x, y = g.xy([r], [c])
        raise DEMCoverageError(
            f"{int((~hvalid).sum())} output pixel(s) of tile at row {tile.row_off}, col {tile.col_off} have no DEM "
            f"height (hole or outside the DEM), first at x {float(x[0])!r}, y {float(y[0])!r} "
            f"({g.crs.name}); use dem_holes='mask' (--dem-holes mask) to mask them",
            path=dem_name,
        )
    if stats is not None:  # the C row pass counted the valid heights and found the extremes
        n_valid, i_lo, i_hi = stats
        return _TileHeights(h, h_offset, hvalid, n_valid > 0, n_valid == hvalid.size, (i_lo, i_hi))
    return _TileHeights(h, h_offset, hvalid, bool(hvalid.any()), bool(hvalid.all()), None)


def _empty(tile, reader, nodata, method="empty", err=0.0, at=None, points=0) -> TileResult:
    rows, cols = tile.grid.shape
    return TileResult(tile.row_off, tile.col_off, np.full((reader.count, rows, cols), nodata, dtype=reader.dtype),
                      np.zeros((rows, cols), dtype=bool), method, err, at, points, None)


def _lattice_tile(reader, tile, fit, th: _TileHeights, config, nodata) -> TileResult:
    """The fast path: each pixel's source position from the fitted lattice at its own height."""
    kernel, W, H = config.resampling, reader.width, reader.height
    lat = fit.lattice
    meta = ("lattice", fit.error_px, fit.error_at, fit.model_points)
    cmin, cmax, rmin, rmax = lat.bounds()
    eps = 1e-3  # float32 rounding of the maps is far below this
    # every position (at any height of the tile's range) is inside the image: only DEM holes are masked
    geom_inside = cmin >= eps and cmax < W - eps and rmin >= eps and rmax < H - eps
    cmin, cmax, rmin, rmax = max(cmin, 0.0), min(cmax, W), max(rmin, 0.0), min(rmax, H)
    if cmin > cmax or rmin > rmax:
        return _empty(tile, reader, nodata, *meta)
    window = _window(cmin, cmax, rmin, rmax, kernel, 1)
    c0, r0 = window[0], window[1]
    if native.supports(reader.dtype, reader.count):
        data, svalid = reader.read(*window)
        out, valid = native.sample_lattice(data, svalid, window, (W, H), lat, th.h, th.offset, th.valid, kernel,
                                           nodata, all_heights=th.all_h)
        return TileResult(tile.row_off, tile.col_off, out, valid, *meta, window)
    u, v = lat.pixels(normalized_heights(lat, th.h, th.valid, th.all_h, th.offset), (c0 + 0.5, r0 + 0.5))
    if th.all_h and geom_inside:
        inside = None
    elif geom_inside:
        inside = th.valid  # positions of pixels without a height (t = 0) are inside the window too
    else:
        inside = th.valid & (u >= -0.5 - c0) & (u < W - 0.5 - c0) & (v >= -0.5 - r0) & (v < H - 0.5 - r0)
        if not inside.any():
            return _empty(tile, reader, nodata, *meta)
        # positions outside the image are clamped into the window, resampled with the rest, then masked
        lo, hi = kernel_offsets(kernel)
        np.clip(u, -lo, window[2] - 1 - hi, out=u)
        np.clip(v, -lo, window[3] - 1 - hi, out=v)
    return _resampled(reader, tile, window, u, v, inside, None, kernel, nodata, meta)


def _exact_tile(model, reader, tile, th: _TileHeights, config, nodata) -> TileResult:
    """The exact path: the model evaluated at every pixel."""
    kernel, W, H = config.resampling, reader.width, reader.height
    cm = exact_map(model, tile.grid, np.where(th.valid, th.offset + th.h.astype(np.float64), np.nan))
    meta = ("exact", 0.0, None, cm.model_points)
    with np.errstate(invalid="ignore"):
        inside = th.valid & (cm.col >= 0) & (cm.col < W) & (cm.row >= 0) & (cm.row < H)
    if not inside.any():
        return _empty(tile, reader, nodata, *meta)
    cs, rs = cm.col[inside], cm.row[inside]
    window = _window(float(cs.min()), float(cs.max()), float(rs.min()), float(rs.max()), kernel, 0)
    c0, r0 = window[0], window[1]
    if native.supports(reader.dtype, reader.count):
        data, svalid = reader.read(*window)
        out, valid = native.sample_positions(data, svalid, window, (W, H), cm.col, cm.row, th.valid, kernel,
                                             nodata)
        return TileResult(tile.row_off, tile.col_off, out, valid, *meta, window)
    u, v = cm.col - (0.5 + c0), cm.row - (0.5 + r0)
    sel = None
    if inside.all():
        inside = None
    else:
        sel = inside.ravel()
        u, v = u.ravel()[sel], v.ravel()[sel]
    return _resampled(reader, tile, window, u, v, inside, sel, kernel, nodata, meta)


def _resampled(reader, tile, window, u, v, inside, sel, kernel, nodata, meta) -> TileResult:
    """Resample the window at (u, v) (numpy path) and lay the values out on the tile, masked."""
    rows, cols = tile.grid.shape
    data, svalid = reader.read(*window)
    values, ok = resample_window(data, svalid, u, v, kernel)
    out_vals = _to_dtype(values, reader.dtype, kernel)
    if sel is None:
        valid = ok if inside is None else ok & inside.ravel()
        if not valid.all():
            np.copyto(out_vals, out_vals.dtype.type(nodata), where=~valid)
        out = out_vals.reshape(reader.count, rows, cols)
        valid = valid.reshape(rows, cols)
    else:
        out = np.full((reader.count, rows * cols), nodata, dtype=reader.dtype)
        flat = np.zeros(rows * cols, dtype=bool)
        idx = np.flatnonzero(sel)[ok]
        out[:, idx] = out_vals[:, ok]
        flat[idx] = True
        out = out.reshape(reader.count, rows, cols)
        valid = flat.reshape(rows, cols)
    return TileResult(tile.row_off, tile.col_off, out, valid, *meta, window)


_blas = {"controller": None, "modules": -1}


def _blas_limit():
    """BLAS pools at one thread (a context manager), through a controller kept while no module was imported since
    it scanned the loaded libraries: each new controller's scan cost ~4 ms, per ortho (a batch job's 200-px orthos
    take ~0.1 s)."""
    from threadpoolctl import ThreadpoolController

    if _blas["controller"] is None or _blas["modules"] != len(sys.modules):
        _blas.update(controller=ThreadpoolController(), modules=len(sys.modules))
    return _blas["controller"].limit(limits=1, user_api="blas")


def iter_tiles(model, reader, dem, grid, config: OrthoConfig, *, nodata=None, dem_name=None):
    """Orthorectify ``grid`` tile by tile on a thread pool; yields :class:`TileResult` in grid order.

    At most twice as many tiles as workers are in flight, so memory stays bounded whatever the grid's size.
    """
    keep_freed_memory()
    if nodata is None:
        nodata = output_nodata(reader.dtype, config, getattr(reader, "nodata", None))
    heights = height_sampler(dem, grid, model.ellipsoid, exact=config.exact)
    dem_name = dem_name or getattr(dem, "description", "DEM")
    vis = None
    if config.visibility:
        from .visibility import Visibility

        vis = Visibility(model, heights, dem, grid, tol_m=config.occlusion_tol_m)
    tiles = grid.tiles(config.work_size_for(grid.shape))
    # parallelism is over tiles: BLAS thread pools (the lattice's small matrix products) would only fight the tile
    # threads for the cores, and busy-wait doing it
    with _blas_limit():
        workers = config.n_workers
        if workers == 1:
            for t in tiles:
                yield ortho_tile(model, reader, heights, t, config, nodata, dem_name=dem_name, visibility=vis)
            return
        pending = collections.deque()
        with cf.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="geoortho-ortho") as pool:
            try:
                for t in tiles:
                    pending.append(pool.submit(ortho_tile, model, reader, heights, t, config, nodata,
                                               dem_name=dem_name, visibility=vis))
                    if len(pending) >= 2 * workers:
                        yield pending.popleft().result()
                while pending:
                    yield pending.popleft().result()
            finally:
                for f in pending:
                    f.cancel()


@dataclass(frozen=True)
class OrthoArrays:
    """An ortho in memory: ``data`` (bands, rows, cols), ``valid`` (rows, cols), its ``grid`` and error report."""

    data: np.ndarray
    valid: np.ndarray
    grid: object
    nodata: float
    report: ErrorReport
    quality: np.ndarray | None = None  # (4, rows, cols) float32 layers with ``quality_layers=True``


def orthorectify_array(model, image, dem, grid, config: OrthoConfig | None = None, **options) -> OrthoArrays:
    """Orthorectify onto ``grid`` and return arrays (no file written).

    Parameters
    ----------
    model : geoortho.sensor.SensorModel
    image : reader or ndarray
        A source reader (:class:`~geoortho.ortho.source.ArrayReader`, :class:`~geoortho.ortho.source.RasterReader`)
        or an array of shape (bands, rows, cols) or (rows, cols) in the model's pixel grid.
    dem : geoortho.dem.DEM or geoortho.dem.ConstantHeight
        Terrain, ellipsoidal heights.
    grid : geoortho.grid.GeoGrid
        Output grid (see :func:`geoortho.ortho.plan.default_grid`).
    config : OrthoConfig, optional
        Or its fields as keyword arguments.
    """
    from .source import ArrayReader

    config = config or OrthoConfig(**options)
    if isinstance(image, np.ndarray):
        image = ArrayReader(image)
    nodata = output_nodata(image.dtype, config, getattr(image, "nodata", None))
    data = np.empty((image.count,) + grid.shape, dtype=image.dtype)
    valid = np.empty(grid.shape, dtype=bool)
    report = ErrorReport(bound_px=config.max_error_px)
    quality = np.empty((4,) + grid.shape, dtype=np.float32) if config.quality_layers else None
    for t in iter_tiles(model, image, dem, grid, config, nodata=nodata):
        r, c = t.row_off, t.col_off
        hh, ww = t.valid.shape
        data[:, r:r + hh, c:c + ww] = t.data
        valid[r:r + hh, c:c + ww] = t.valid
        if quality is not None:
            quality[:, r:r + hh, c:c + ww] = t.quality
        report.add(t)
    return OrthoArrays(data, valid, grid, nodata, report, quality)


__all__ = ["ErrorReport", "OrthoArrays", "TileResult", "iter_tiles", "ortho_tile",
           "orthorectify_array"]
