"""Vector files (GeoPackage, GeoJSON, and whatever else GDAL's OGR reads) through pyogrio, with shapely geometries.

This is the one place geoortho reads and writes vector layers: mosaic seamlines (:mod:`geoortho.mosaic.vector`) and
check points (:mod:`geoortho.accuracy.pointfiles`). pyogrio is GDAL's OGR, the library QGIS reads with, so a file a
GIS writes back after editing opens here too; its wheel bundles its own GDAL beside rasterio's, and the two work in one
process (``tests/test_vectorfile.py``).

Coordinates are as stored, x first (GeoPackage and GeoJSON keep longitude first whatever the CRS's axis order).
Measured (M) ordinates are dropped when read, silently: geoortho has no use for them.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .atomic import atomic_output, ordinary_mode
from .crs import as_crs
from .errors import CRSError, InputFileError

if TYPE_CHECKING:
    import pyproj  # annotations only: pyproj loads when a CRS is used (geoortho.crs)

# pyogrio (about 0.5 s to import, most of it looking for pandas) and shapely load on first use, so that commands
# which write no vector file start fast.

# pyogrio converts measured geometries to their XY(Z) type, warning each time; dropping M is what geoortho wants.
_M_WARNING = r"Measured \(M\) geometry types are not supported"
#: The names GDAL gives the GeoPackage "undefined" spatial reference systems (srs_id 0 and -1).
_UNDEFINED = ("Undefined geographic SRS", "Undefined cartesian SRS")


@dataclass(frozen=True)
class Layer:
    """One vector layer as read: ``geometries`` (shapely, None where a feature has none), attribute ``fields``
    (name -> array, one value per feature, in feature order) and the layer's CRS (None when undefined)."""

    name: str
    geometry_type: str
    geometries: np.ndarray
    fields: dict
    crs: pyproj.CRS | None
    fids: np.ndarray

    def field(self, name: str):
        """The field of that name, case-insensitive, or None."""
        lower = {k.lower(): k for k in self.fields}
        key = lower.get(name.lower())
        return None if key is None else self.fields[key]


def _quietly(call, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_M_WARNING, category=UserWarning)
        return call(*args, **kwargs)


def _reason(exc) -> str:
    """GDAL's message on one line, without its advice on driver prefixes."""
    text = " ".join(str(exc).split())
    return text.split("; It might help")[0].rstrip(". ")


def list_layers(path) -> list[tuple[str, str]]:
    """``(layer name, geometry type)`` of every layer of a vector file; :class:`InputFileError` when GDAL cannot open
    it."""
    import pyogrio

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputFileError("no such file", path=path)
    try:
        return [(str(n), str(t)) for n, t in _quietly(pyogrio.list_layers, path)]
    except (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError) as exc:
        raise InputFileError(f"not a vector file GDAL can read ({_reason(exc)})", path=path) from None


def read_layer(path, layer: str) -> Layer:
    """Read one layer of a vector file (geometries, every attribute field, the CRS)."""
    import pyogrio
    import shapely

    path = os.fspath(path)
    try:
        meta, fids, wkb, values = _quietly(pyogrio.raw.read, path, layer=layer, return_fids=True)
    except (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError, pyogrio.errors.FieldError) as exc:
        raise InputFileError(f"cannot read layer {layer!r} ({_reason(exc)})", path=path,
                             field=layer) from None
    try:
        geoms = shapely.from_wkb(wkb) if wkb is not None else np.full(len(fids), None, dtype=object)
    except shapely.errors.ShapelyError as exc:
        raise InputFileError(f"bad geometry in layer {layer!r} ({exc})", path=path, field=layer) from None
    crs = None
    if meta.get("crs"):
        try:
            crs = as_crs(meta["crs"], what="layer CRS")
        except CRSError:
            raise CRSError(f"layer {layer!r} has a CRS PROJ does not know: {str(meta['crs'])[:80]!r}", path=path,
                           field="crs") from None
    if crs is not None and crs.name in _UNDEFINED and crs.to_authority() is None:
        crs = None  # GeoPackage srs_id 0 / -1: GDAL names a placeholder, the file declares no CRS
    fields = {str(name): np.asarray(v) for name, v in zip(meta["fields"], values)}
    return Layer(layer, str(meta.get("geometry_type")), geoms, fields, crs, np.asarray(fids))


def write_layer(path, layer: str, geometries, fields: dict, crs, *, geometry_type: str,
                description: str | None = None) -> None:
    """Write one layer to a new GeoPackage, atomically (temporary file, then rename).

    Parameters
    ----------
    path : path-like
    layer : str
        Layer (table) name.
    geometries : sequence of shapely geometries
    fields : dict
        Attribute name -> array, one value per geometry.
    crs : anything :func:`geoortho.crs.as_crs` takes
    geometry_type : str
        OGR's name of the layer's type, for example ``"MultiPolygon"`` or ``"Point Z"``.
    description : str, optional
        The layer's description (``gpkg_contents.description``).
    """
    import pyogrio
    import shapely

    path = os.fspath(path)
    wkb = shapely.to_wkb(np.asarray(list(geometries), dtype=object), flavor="iso")
    options = {"DESCRIPTION": description} if description else {}
    crs = as_crs(crs)
    auth = crs.to_authority(min_confidence=100)
    crs_text = f"{auth[0]}:{auth[1]}" if auth else crs.to_wkt()  # an authority code lands in gpkg_spatial_ref_sys
    # GeoPackage 1.3 (not GDAL's default 1.4), so a GIS built on an older GDAL opens it without a warning. SQLite
    # creates files 0644 whatever the umask; the output gets an ordinary file's permissions.
    with atomic_output(path, suffix=".gpkg", mode=ordinary_mode(), mkdir=False) as tmp:
        pyogrio.raw.write(tmp, geometry=wkb, field_data=[np.asarray(v) for v in fields.values()],
                          fields=list(fields), geometry_type=geometry_type, crs=crs_text, layer=layer, driver="GPKG",
                          layer_options=options, dataset_options={"VERSION": "1.3"})
