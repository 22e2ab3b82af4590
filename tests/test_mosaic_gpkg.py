"""The seamline GeoPackage written through sqlite3 (geoortho.mosaic.gpkg) holds what GDAL's GPKG driver writes for
the same layer (geoortho.vectorfile.write_layer, through pyogrio): the same rows in every table, geometry blobs byte
for byte, the same spatial index."""

import sqlite3

import numpy as np
import pyproj
import pytest
import shapely
from affine import Affine

from geoortho.crs import RasterCRS
from geoortho.mosaic import gpkg, vector
from geoortho.vectorfile import write_layer

TABLES = ["gpkg_spatial_ref_sys", "gpkg_geometry_columns", "gpkg_extensions", "gpkg_ogr_contents", "seamlines",
          "rtree_seamlines_geom", "sqlite_sequence"]


def _labels():
    lab = np.zeros((40, 50), np.int32)
    lab[:, 25:] = 1
    lab[10:20, 5:15] = 2  # an island: a polygon with a hole in label 0
    lab[30:, 40:] = -1
    lab[2:6, 30:34] = 0  # label 0 in two parts
    return lab


def _reference(path, polygons, crs, sources):
    """What vector.write_seamlines wrote before: GDAL through pyogrio."""
    labels = sorted(polygons)
    write_layer(path, "seamlines",
                [shapely.MultiPolygon([shapely.Polygon(p[0], p[1:]) for p in polygons[k]]) for k in labels],
                {"source_index": np.array(labels, dtype=np.int64),
                 "source_path": np.array([str(sources[k]) for k in labels], dtype=object)},
                crs, geometry_type="MultiPolygon", description="mosaic seamlines: the area each source image supplies")


def _rows(path):
    con = sqlite3.connect(path)
    try:
        out = {t: con.execute(f"SELECT * FROM {t}").fetchall() for t in TABLES}
        c = con.execute("SELECT * FROM gpkg_contents").fetchall()
        out["gpkg_contents"] = [r[:4] + r[5:] for r in c]  # without last_change (a time)
        out["pragmas"] = [con.execute(f"PRAGMA {p}").fetchall() for p in ("application_id", "user_version")]
        out["schema"] = sorted(con.execute("SELECT type, name, sql FROM sqlite_master WHERE name NOT LIKE "
                                           "'%tile_matrix%'").fetchall())
        return out
    finally:
        con.close()


CRSS = {"epsg": pyproj.CRS.from_epsg(32740),
        "raster": RasterCRS(__import__("rasterio").crs.CRS.from_epsg(32617).to_wkt()),
        "custom": pyproj.CRS.from_proj4("+proj=tmerc +lat_0=0 +lon_0=55.5 +k=1 +x_0=500000 +y_0=0 +ellps=WGS84 "
                                        "+units=m")}


@pytest.mark.parametrize("which", sorted(CRSS))
def test_the_sqlite_geopackage_is_gdal_s(tmp_path, which):
    crs = CRSS[which]
    polys = vector.polygons_from_labels(_labels(), Affine(0.5, 0, 359746.0, 0, -0.5, 7651923.0))
    sources = ["/a/one.tif", "/a/two.tif", "/a/three.tif"]
    _reference(tmp_path / "gdal.gpkg", polys, crs, sources)
    vector.write_seamlines(tmp_path / "ours.gpkg", polys, crs, sources)
    want, got = _rows(tmp_path / "gdal.gpkg"), _rows(tmp_path / "ours.gpkg")
    if which == "custom":
        # no authority code: the CRS's WKT as each GDAL writes it (pyogrio's also names the base CRS EPSG:4326)
        (a, b), = [(r, q) for r, q in zip(want["gpkg_spatial_ref_sys"], got["gpkg_spatial_ref_sys"]) if r[1] > 4326]
        assert a[:4] == b[:4] == ("unknown", 100000, "NONE", 100000)
        assert pyproj.CRS.from_wkt(a[4]) == pyproj.CRS.from_wkt(b[4]) == crs
        want["gpkg_spatial_ref_sys"].remove(a)
        got["gpkg_spatial_ref_sys"].remove(b)
    for key in want:
        assert got[key] == want[key], key
    back = vector.read_seamlines(tmp_path / "ours.gpkg", sources, crs)
    assert np.array_equal(vector.labels_from_polygons(back, (40, 50), Affine(0.5, 0, 359746.0, 0, -0.5, 7651923.0)),
                          _labels())


def test_geometry_blobs_are_shapely_s_wkb():
    rng = np.random.default_rng(0)
    ring = np.c_[rng.uniform(0, 1, 5), rng.uniform(0, 1, 5)]
    ring = np.r_[ring, ring[:1]]
    hole = ring * 0.1 + 0.4
    polys = [[ring, hole], [ring + 3.0]]
    want = shapely.to_wkb(shapely.MultiPolygon([shapely.Polygon(p[0], p[1:]) for p in polys]), flavor="iso",
                          byte_order=1)
    assert gpkg.multipolygon_wkb(polys) == want
    blob, env = gpkg.geometry_blob(polys, 32740)
    assert blob[:4] == b"GP\x00\x03" and blob.endswith(want)
    xy = np.concatenate([ring, hole, ring + 3.0])
    assert env == (xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(), xy[:, 1].max())
