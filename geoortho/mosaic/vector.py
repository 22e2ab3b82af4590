"""Seamline polygons: one (multi)polygon per source image, in a GeoPackage layer (written by :mod:`.gpkg`, read
through :mod:`geoortho.vectorfile`).

The layer is ``seamlines`` with the fields ``source_index`` and ``source_path`` and MultiPolygon geometries in the
mosaic CRS's ``(x, y)``. Reading accepts what a user's GIS writes back after editing: any vector file GDAL reads, a
layer named ``seamlines`` or else its first polygon layer, Polygon or MultiPolygon geometries (Z and M ordinates are
dropped), matched to the sources by ``source_path`` (the file name is enough) or ``source_index``.
"""

from __future__ import annotations

import os

import numpy as np
import rasterio.features
from affine import Affine

from ..atomic import atomic_output, ordinary_mode
from ..errors import InputFileError
from ..vectorfile import list_layers, read_layer

TABLE = "seamlines"


# --- polygons from labels ------------------------------------------------------------------------------------------


def polygons_from_labels(labels: np.ndarray, transform: Affine) -> dict:
    """Polygons of each label region (``label -> list of polygons``), in the CRS of ``transform``."""
    out: dict[int, list] = {}
    lab = labels.astype(np.int32)
    for geom, value in rasterio.features.shapes(lab, mask=lab >= 0, connectivity=4, transform=transform):
        out.setdefault(int(value), []).append([np.asarray(r, np.float64) for r in geom["coordinates"]])
    return out


def labels_from_polygons(polygons: dict, shape, transform: Affine) -> np.ndarray:
    """Rasterize ``label -> list of polygons`` (later labels win where polygons overlap); -1 elsewhere."""
    shapes = []
    for label, polys in polygons.items():
        for p in polys:
            geom = {"type": "Polygon", "coordinates": [np.asarray(r).tolist() for r in p]}
            shapes.append((geom, int(label)))
    if not shapes:
        return np.full(shape, -1, np.int32)
    return rasterio.features.rasterize(shapes, out_shape=shape, transform=transform, fill=-1, dtype="int32")


# --- GeoPackage files ----------------------------------------------------------------------------------------------


def write_seamlines(path, polygons: dict, crs, source_paths) -> None:
    """Write ``label -> list of polygons`` to a GeoPackage, atomically (temporary file, then rename).

    Parameters
    ----------
    path : path-like
    polygons : dict
        From :func:`polygons_from_labels`; coordinates in ``crs``.
    crs : pyproj.CRS or geoortho.crs.RasterCRS
    source_paths : sequence of str
        Source file of each label.

    Written by :mod:`.gpkg` (sqlite3: what GDAL's GPKG driver writes, without pyogrio, shapely and pyproj).
    """
    from .gpkg import write_polygons

    labels = sorted(polygons)
    fields = {"source_index": np.array(labels, dtype=np.int64),
              "source_path": np.array([str(source_paths[k]) for k in labels], dtype=object)}
    # SQLite creates files 0644 whatever the umask; the output gets an ordinary file's permissions
    with atomic_output(path, suffix=".gpkg", mode=ordinary_mode(), mkdir=False) as tmp:
        write_polygons(tmp, TABLE, [polygons[k] for k in labels], fields, crs,
                       description="mosaic seamlines: the area each source image supplies")


def read_seamlines(path, source_paths, crs=None) -> dict:
    """Read seam polygons back (for example after editing in a GIS).

    Parameters
    ----------
    path : path-like
        A GeoPackage (or any vector file GDAL reads) with a polygon layer: ``seamlines``, or else its first one.
    source_paths : sequence of str
        The mosaic's sources; features name theirs by ``source_path`` (the file name is enough) or
        ``source_index``.
    crs : pyproj.CRS, optional
        The mosaic CRS; a layer declaring another CRS is refused (polygons are not reprojected).

    Returns
    -------
    dict
        ``label -> list of polygons``, in the order of the features (later features win where they overlap).

    Raises
    ------
    InputFileError
        Not a vector file, no polygon layer, or a feature naming no source.
    """
    path = os.fspath(path)
    layers = list_layers(path)
    polygonal = [n for n, t in layers if "polygon" in t.lower() or t.lower() == "unknown"]
    if not polygonal:
        raise InputFileError("has no polygon layer", path=path, field="layers")
    layer = read_layer(path, TABLE if TABLE in polygonal else polygonal[0])
    if crs is not None and layer.crs is not None and not layer.crs.equals(crs, ignore_axis_order=True):
        raise InputFileError(f"polygons are in {_name(layer.crs)} but the mosaic is in {_name(crs)}; reproject them",
                             path=path, field="crs")
    names, indices = layer.field("source_path"), layer.field("source_index")
    if names is None and indices is None:
        raise InputFileError("features need a source_path or source_index attribute", path=path, field=layer.name)
    by_name = {os.path.basename(p): i for i, p in enumerate(source_paths)}
    by_full = {str(p): i for i, p in enumerate(source_paths)}
    out: dict[int, list] = {}
    for n, geom in enumerate(layer.geometries):
        attrs = {"source_path": None if names is None else names[n],
                 "source_index": None if indices is None else indices[n]}
        label = _match(attrs, by_full, by_name, len(source_paths))
        if label is None:
            raise InputFileError(f"feature {n + 1} names no mosaic source ({attrs})", path=path, field=layer.name)
        if geom is None or geom.is_empty:
            continue
        out.setdefault(label, []).extend(_rings(geom, n, path))
    return out


def _name(crs) -> str:
    auth = crs.to_authority()
    return f"{auth[0]}:{auth[1]}" if auth else crs.name


def _rings(geom, n, path) -> list:
    """The polygons of a (Multi)Polygon as lists of (x, y) rings (Z dropped)."""
    import shapely

    if geom.geom_type == "Polygon":
        parts = [geom]
    elif geom.geom_type == "MultiPolygon":
        parts = list(geom.geoms)
    else:
        raise InputFileError(f"feature {n + 1}: a {geom.geom_type}, not a Polygon or MultiPolygon", path=path,
                             field="geometry")
    return [[shapely.get_coordinates(r) for r in (p.exterior, *p.interiors)] for p in parts]


def _match(attrs, by_full, by_name, n):
    p = attrs.get("source_path")
    if p is not None and str(p) not in ("", "None", "nan"):
        if str(p) in by_full:
            return by_full[str(p)]
        if os.path.basename(str(p)) in by_name:
            return by_name[os.path.basename(str(p))]
    i = attrs.get("source_index")
    try:
        i = None if i is None or str(i).strip() == "" else int(float(i))
    except ValueError:
        return None
    if i is not None and 0 <= i < n:
        return i
    return None
