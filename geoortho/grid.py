"""Output grids: a grid is a value (CRS, affine transform, shape) with alignment and tiling as methods.

Shapes are ``(rows, cols)``; coordinates are ``(x, y)``. Grids are north up. Pixel centres are at half-integer pixel
coordinates, as in GDAL: the centre of the first pixel is ``transform * (0.5, 0.5)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from affine import Affine

from .crs import as_crs
from .errors import ConfigError

if TYPE_CHECKING:
    import pyproj  # annotations only: pyproj loads when a CRS is used (geoortho.crs)

#: Largest output grid, in pixels, made without ``allow_large`` (``--allow-large``): 2^31, the most a signed 32-bit
#: index reaches; above it a mistaken resolution (metres taken as degrees, a typo) would run for hours or fill a disk.
MAX_PIXELS = 2**31


def unit_name(crs) -> str:
    """The short name of a CRS's horizontal unit, as a summary prints it: ``m``, ``deg``, ``ft``, ``us-ft`` ..."""
    crs = as_crs(crs)
    axes = crs.axis_info or (crs.geodetic_crs.axis_info if crs.geodetic_crs else [])
    name = (axes[0].unit_name if axes else "") or ""
    short = {"metre": "m", "meter": "m", "degree": "deg", "foot": "ft", "US survey foot": "us-ft",
             "kilometre": "km"}
    return short.get(name, name or "units")


def metres_per_unit(crs) -> float:
    """How many metres one horizontal unit of a projected CRS is (1 for metres, 0.3048 for feet)."""
    crs = as_crs(crs)
    axes = crs.axis_info
    return float(axes[0].unit_conversion_factor) if axes and axes[0].unit_conversion_factor else 1.0


def check_size(shape, *, allow_large: bool = False, what: str = "output grid", option: str = "--res") -> None:
    """Refuse a grid of more than :data:`MAX_PIXELS` pixels unless ``allow_large``.

    Raises
    ------
    ConfigError
        Naming the size and ``option``, the option that would make it smaller.
    """
    rows, cols = (int(v) for v in shape)
    if rows * cols > MAX_PIXELS and not allow_large:
        raise ConfigError(f"the {what} would be {cols} x {rows} = {rows * cols:.3g} pixels, more than 2^31: choose a "
                          f"coarser {option} or smaller bounds, or give --allow-large", field=option)


def apply_affine(transform: Affine, x, y):
    """``transform`` applied to arrays of x (columns) and y (rows): the vectorized ``transform * (x, y)``."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    t = transform
    return t.a * x + t.b * y + t.c, t.d * x + t.e * y + t.f


@dataclass(frozen=True)
class Tile:
    """A window of a grid: ``row_off, col_off`` of its first pixel and its ``grid``."""

    row_off: int
    col_off: int
    grid: "GeoGrid"


@dataclass(frozen=True)
class GeoGrid:
    """A north-up raster grid.

    Attributes
    ----------
    crs : pyproj.CRS
    transform : affine.Affine
        Maps (col, row) pixel-corner coordinates to (x, y).
    shape : tuple of int
        ``(rows, cols)``.
    """

    crs: pyproj.CRS
    transform: Affine
    shape: tuple[int, int]

    def __post_init__(self):
        object.__setattr__(self, "crs", as_crs(self.crs))
        rows, cols = (int(v) for v in self.shape)
        if rows <= 0 or cols <= 0:
            raise ConfigError(f"grid shape must be positive, got {self.shape}")
        object.__setattr__(self, "shape", (rows, cols))
        t = self.transform
        if t.b != 0 or t.d != 0 or t.a <= 0 or t.e >= 0:
            raise ConfigError(f"grids are north up with positive x and negative y steps, got {tuple(t)[:6]}")

    @classmethod
    def from_bounds(cls, bounds, resolution, crs, *, align: bool = True) -> "GeoGrid":
        """A grid covering ``bounds = (xmin, ymin, xmax, ymax)`` at ``resolution`` (one value or (x, y)).

        With ``align`` the bounds are snapped outwards to multiples of the resolution, so that grids of the same
        resolution made from different footprints share pixel edges.
        """
        rx, ry = (resolution, resolution) if np.isscalar(resolution) else resolution
        rx, ry = float(rx), float(ry)
        if not (rx > 0 and ry > 0 and math.isfinite(rx) and math.isfinite(ry)):
            raise ConfigError(f"resolution must be positive, got {resolution!r}")
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        if not (xmax > xmin and ymax > ymin) or not math.isfinite((xmax - xmin) / rx + (ymax - ymin) / ry):
            raise ConfigError(f"bounds must be finite with xmin < xmax and ymin < ymax, got {bounds!r}",
                              field="bounds")
        if align:
            eps = 1e-9
            xmin = math.floor(xmin / rx + eps) * rx
            ymin = math.floor(ymin / ry + eps) * ry
            xmax = math.ceil(xmax / rx - eps) * rx
            ymax = math.ceil(ymax / ry - eps) * ry
        cols = max(1, round((xmax - xmin) / rx))
        rows = max(1, round((ymax - ymin) / ry))
        return cls(crs, Affine(rx, 0.0, xmin, 0.0, -ry, ymax), (rows, cols))

    @property
    def width(self) -> int:
        return self.shape[1]

    @property
    def height(self) -> int:
        return self.shape[0]

    @property
    def resolution(self) -> tuple[float, float]:
        """(x step, y step), both positive."""
        return (self.transform.a, -self.transform.e)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the pixel edges."""
        t = self.transform
        return (t.c, t.f + t.e * self.shape[0], t.c + t.a * self.shape[1], t.f)

    def window(self, row_off: int, col_off: int, rows: int, cols: int) -> "GeoGrid":
        """The sub-grid starting at pixel (row_off, col_off), clipped to this grid."""
        r1 = min(self.shape[0], row_off + rows)
        c1 = min(self.shape[1], col_off + cols)
        t = self.transform @ Affine.translation(col_off, row_off)
        return GeoGrid(self.crs, t, (r1 - row_off, c1 - col_off))

    def tiles(self, size: int = 512):
        """Tiles of at most ``size`` x ``size`` pixels, row by row."""
        size = int(size)
        if size <= 0:
            raise ConfigError(f"tile size must be positive, got {size}")
        for r in range(0, self.shape[0], size):
            for c in range(0, self.shape[1], size):
                yield Tile(r, c, self.window(r, c, size, size))

    def xy(self, rows=None, cols=None):
        """x and y of pixel centres: for given (row, col) index arrays, or the whole grid as 2-D arrays."""
        t = self.transform
        if rows is None and cols is None:
            c = np.arange(self.shape[1], dtype=np.float64) + 0.5
            r = np.arange(self.shape[0], dtype=np.float64) + 0.5
            x = t.c + t.a * c
            y = t.f + t.e * r
            return np.broadcast_to(x[None, :], self.shape), np.broadcast_to(y[:, None], self.shape)
        r = np.asarray(rows, dtype=np.float64) + 0.5
        c = np.asarray(cols, dtype=np.float64) + 0.5
        return t.c + t.a * c, t.f + t.e * r

    def rowcol(self, x, y):
        """Fractional (row, col) pixel-corner coordinates of points: the centre of the first pixel is (0.5, 0.5)."""
        inv = ~self.transform
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return inv.d * x + inv.e * y + inv.f, inv.a * x + inv.b * y + inv.c

    def describe(self) -> dict:
        return {
            "crs": self.crs.to_string(),
            "transform": list(self.transform)[:6],
            "shape": list(self.shape),
            "resolution": list(self.resolution),
            "bounds": list(self.bounds),
        }
