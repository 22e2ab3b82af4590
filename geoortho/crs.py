"""Coordinate reference systems and transformers: the one place where pyproj transformers are built.

Every transformer is built with ``always_xy=True``: longitude (or easting) first, whatever the CRS's axis order.
Transformers are cached, since building one costs far more than using it.

pyproj itself (0.1-0.2 s of CPU to import, as much as rasterio) loads on first use: a command that only carries the
CRS of its input rasters to its outputs (``geoortho mosaic``) holds them as :class:`RasterCRS` and never loads it.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from .errors import CRSError

if TYPE_CHECKING:
    import pyproj


class RasterCRS:
    """A raster's CRS held as the WKT GDAL gives (``rasterio``'s ``CRS.to_wkt()``), standing in for the pyproj CRS
    :func:`as_crs` makes of it: equal to another of the same WKT without pyproj, and that very pyproj CRS
    (``pyproj.CRS.from_wkt(wkt)``, built on first need) for everything else: equality with other CRSs, names,
    axes, authorities, ``to_wkt(version=...)``. ``to_wkt()`` without arguments gives the raster's own WKT, which
    GDAL reads back as the same CRS. Pickles as its WKT."""

    __slots__ = ("_wkt", "_crs")

    def __init__(self, wkt: str):
        self._wkt = str(wkt)
        self._crs = None

    @property
    def pyproj(self) -> "pyproj.CRS":
        """The pyproj CRS (imports pyproj)."""
        if self._crs is None:
            self._crs = _from_wkt(self._wkt)
        return self._crs

    def to_wkt(self, *args, **kwargs) -> str:
        return self._wkt if not args and not kwargs else self.pyproj.to_wkt(*args, **kwargs)

    def __eq__(self, other):
        if isinstance(other, RasterCRS):
            return other._wkt == self._wkt or self.pyproj == other.pyproj
        return self.pyproj == other

    def __hash__(self):
        return hash(self.pyproj)

    def __getattr__(self, name):
        if name.startswith("__") or name in RasterCRS.__slots__:  # copy/pickle probes, a half-built object
            raise AttributeError(name)
        return getattr(self.pyproj, name)

    def __reduce__(self):
        return (RasterCRS, (self._wkt,))

    def __repr__(self):
        return repr(self.pyproj)

    def __str__(self):
        return str(self.pyproj)


def raster_crs(crs) -> RasterCRS:
    """The CRS of a raster (a rasterio CRS, or anything with ``to_wkt()``) as a :class:`RasterCRS`."""
    if crs is None:
        raise CRSError("CRS: no CRS given")
    return crs if isinstance(crs, RasterCRS) else RasterCRS(crs.to_wkt())


def _from_wkt(wkt: str, what: str = "CRS"):
    import pyproj

    try:
        return pyproj.CRS.from_wkt(wkt)
    except pyproj.exceptions.CRSError as exc:
        raise CRSError(f"{what}: not a valid CRS: {wkt[:80]!r} ({exc})") from None


def as_crs(value, *, what: str = "CRS") -> pyproj.CRS:
    """A pyproj CRS from a CRS, an EPSG code, a string ("EPSG:32740", WKT, PROJ) or a rasterio CRS (a
    :class:`RasterCRS` is returned as it is: it behaves as its pyproj CRS)."""
    if isinstance(value, RasterCRS):
        return value
    import pyproj

    if isinstance(value, pyproj.CRS):
        return value
    if value is None:
        raise CRSError(f"{what}: no CRS given")
    try:
        if hasattr(value, "to_wkt"):
            return pyproj.CRS.from_wkt(value.to_wkt())
        if isinstance(value, int):
            return pyproj.CRS.from_epsg(value)
        return pyproj.CRS.from_user_input(value)
    except pyproj.exceptions.CRSError as exc:
        raise CRSError(f"{what}: not a valid CRS: {value!r} ({exc})") from None


@lru_cache(maxsize=256)
def _transformer(src_wkt: str, dst_wkt: str) -> pyproj.Transformer:
    import pyproj

    return pyproj.Transformer.from_crs(
        pyproj.CRS.from_wkt(src_wkt), pyproj.CRS.from_wkt(dst_wkt), always_xy=True
    )


def transformer(src, dst) -> pyproj.Transformer:
    """A cached ``always_xy`` transformer from ``src`` to ``dst``."""
    return _transformer(as_crs(src).to_wkt(), as_crs(dst).to_wkt())


def transform_xy(src, dst, x, y):
    """Transform x, y (longitude, latitude first for geographic CRSs) and raise on failure instead of returning inf."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if as_crs(src) == as_crs(dst):
        return x.copy(), y.copy()
    xo, yo = transformer(src, dst).transform(x, y, errcheck=False)
    xo = np.asarray(xo, dtype=np.float64)
    yo = np.asarray(yo, dtype=np.float64)
    bad = ~(np.isfinite(xo) & np.isfinite(yo)) & np.isfinite(x) & np.isfinite(y)
    if np.any(bad):
        i = int(np.flatnonzero(bad.ravel())[0])
        raise CRSError(
            f"cannot transform {int(bad.sum())} point(s) from {as_crs(src).name} to {as_crs(dst).name}, "
            f"first ({x.ravel()[i]!r}, {y.ravel()[i]!r})"
        )
    return xo, yo


#: The grid-zone exceptions of UTM: southern Norway (32V widened west to 3 degrees E) and Svalbard (31X, 33X, 35X and
#: 37X widened over the unused 32X, 34X and 36X), as (west, south, east, north, zone) in degrees, west and south
#: inclusive (north too at 84). The EPSG areas of use of the WGS 84 / UTM CRSs are the plain 6-degree zones, so the
#: PROJ database does not know these.
UTM_EXCEPTIONS = (
    (3.0, 56.0, 12.0, 64.0, 32),
    (0.0, 72.0, 9.0, 84.0, 31),
    (9.0, 72.0, 21.0, 84.0, 33),
    (21.0, 72.0, 33.0, 84.0, 35),
    (33.0, 72.0, 42.0, 84.0, 37),
)


@lru_cache(maxsize=1)
def _utm_areas() -> tuple:
    """The WGS 84 / UTM CRSs of the PROJ database as (west, south, east, north, EPSG code) rows (one query, about
    0.25 s, once per process)."""
    from pyproj.database import query_utm_crs_info

    rows = [(*info.area_of_use.bounds, int(info.code)) for info in query_utm_crs_info(datum_name="WGS 84")
            if info.area_of_use is not None and info.auth_name == "EPSG"]
    return tuple(sorted(rows, key=lambda r: r[4]))


def _utm_epsg(lon_deg: float, lat_deg: float) -> int:
    """The EPSG code of the WGS 84 / UTM CRS of a point (north from the equator on), exceptions applied."""
    if not (-80.0 <= lat_deg <= 84.0):
        raise CRSError(f"latitude {lat_deg!r} is outside the UTM range [-80, 84]; use a polar CRS (--crs EPSG:...)")
    lon = (lon_deg + 180.0) % 360.0 - 180.0
    base = 32600 if lat_deg >= 0 else 32700
    for west, south, east, north, zone in UTM_EXCEPTIONS:
        if west <= lon < east and south <= lat_deg and (lat_deg < north or north == 84.0):
            return base + zone
    for west, _south, east, _north, code in _utm_areas():
        if code // 100 == base // 100 and west <= lon < east:
            return code
    raise CRSError(f"the PROJ database has no WGS 84 / UTM zone for ({lon_deg!r}, {lat_deg!r})")


def utm_zone(lon_deg: float, lat_deg: float) -> int:
    """The UTM zone number of a point: the zone whose EPSG area of use (from the PROJ database) holds it, with the
    Norway (32V) and Svalbard (31X-37X) exceptions (:data:`UTM_EXCEPTIONS`)."""
    return _utm_epsg(lon_deg, lat_deg) % 100


def utm_crs(lon_deg: float, lat_deg: float) -> pyproj.CRS:
    """The WGS 84 / UTM CRS (EPSG:326zz north, 327zz south) of the zone containing a point."""
    import pyproj

    return pyproj.CRS.from_epsg(_utm_epsg(lon_deg, lat_deg))


def utm_crs_for_footprint(lon_deg, lat_deg) -> pyproj.CRS:
    """The UTM CRS for a footprint: the zone of its centroid (longitudes averaged on the circle)."""
    lon = np.radians(np.asarray(lon_deg, dtype=np.float64))
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon_c = math.degrees(math.atan2(np.nanmean(np.sin(lon)), np.nanmean(np.cos(lon))))
    return utm_crs(lon_c, float(np.nanmean(lat)))
