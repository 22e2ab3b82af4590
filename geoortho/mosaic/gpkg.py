"""The seamline GeoPackage written through Python's ``sqlite3``: the tables, geometries and spatial index GDAL's
GPKG driver writes (GeoPackage 1.3, as :func:`geoortho.vectorfile.write_layer` asks of it), without loading pyogrio,
its own GDAL, shapely and pyproj (0.1 s of a small mosaic's wall time, more in CPU).

What GDAL writes, here too: ``gpkg_spatial_ref_sys`` with the three rows the standard requires and the layer's CRS
(its EPSG code and GDAL's WKT of it, as GDAL names it, or srs_id 100000 and the CRS's own WKT when no authority
identifies it at full confidence), ``gpkg_contents`` (with the layer's description and extent),
``gpkg_geometry_columns``, GDAL's ``gpkg_ogr_contents`` (the feature count and its triggers), the feature table
(``fid``, ``geom``, the fields), and the R*Tree spatial index with GDAL's triggers (``gpkg_rtree_index``). Geometries
are GeoPackage blobs: the ``GP`` header (version 0, little endian, the XY envelope, the srs_id) and ISO WKB, the
bytes GDAL stores for the same polygons (``tests/test_mosaic_gpkg.py`` compares the two files). The triggers are
created after the rows (they call GDAL's SQL functions, which a GIS editing the file has).

Reading stays with :mod:`geoortho.vectorfile` (GDAL reads whatever a GIS writes back).
"""

from __future__ import annotations

import re
import sqlite3
import struct

import numpy as np

#: srs_id GDAL gives the first CRS without an authority code.
CUSTOM_SRS_ID = 100000

_SRS_TABLE = ("CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT NOT NULL,srs_id INTEGER NOT NULL PRIMARY KEY,"
              "organization TEXT NOT NULL,organization_coordsys_id INTEGER NOT NULL,definition  TEXT NOT NULL,"
              "description TEXT)")
_CONTENTS = ("CREATE TABLE gpkg_contents (table_name TEXT NOT NULL PRIMARY KEY,data_type TEXT NOT NULL,identifier "
             "TEXT UNIQUE,description TEXT DEFAULT '',last_change DATETIME NOT NULL DEFAULT "
             "(strftime('%Y-%m-%dT%H:%M:%fZ','now')),min_x DOUBLE, min_y DOUBLE,max_x DOUBLE, max_y DOUBLE,srs_id "
             "INTEGER,CONSTRAINT fk_gc_r_srs_id FOREIGN KEY (srs_id) REFERENCES gpkg_spatial_ref_sys(srs_id))")
_OGR_CONTENTS = ("CREATE TABLE gpkg_ogr_contents(table_name TEXT NOT NULL PRIMARY KEY,feature_count INTEGER "
                 "DEFAULT NULL)")
_GEOMETRY_COLUMNS = ("CREATE TABLE gpkg_geometry_columns (table_name TEXT NOT NULL,column_name TEXT NOT NULL,"
                     "geometry_type_name TEXT NOT NULL,srs_id INTEGER NOT NULL,z TINYINT NOT NULL,m TINYINT NOT "
                     "NULL,CONSTRAINT pk_geom_cols PRIMARY KEY (table_name, column_name),CONSTRAINT uk_gc_table_name "
                     "UNIQUE (table_name),CONSTRAINT fk_gc_tn FOREIGN KEY (table_name) REFERENCES "
                     "gpkg_contents(table_name),CONSTRAINT fk_gc_srs FOREIGN KEY (srs_id) REFERENCES "
                     "gpkg_spatial_ref_sys (srs_id))")
_EXTENSIONS = ("CREATE TABLE gpkg_extensions (table_name TEXT,column_name TEXT,extension_name TEXT NOT NULL,"
               "definition TEXT NOT NULL,scope TEXT NOT NULL,CONSTRAINT ge_tce UNIQUE (table_name, column_name, "
               "extension_name))")
_UNDEFINED = [("Undefined Cartesian SRS", -1, "NONE", -1, "undefined",
               "undefined Cartesian coordinate reference system"),
              ("Undefined geographic SRS", 0, "NONE", 0, "undefined",
               "undefined geographic coordinate reference system")]
_WGS84 = "longitude/latitude coordinates in decimal degrees on the WGS 84 spheroid"
_RTREE_DEF = "http://www.geopackage.org/spec120/#extension_rtree"
_SQL_TYPES = {"i": "INTEGER", "u": "INTEGER", "f": "REAL", "O": "TEXT", "U": "TEXT", "b": "BOOLEAN"}


def _rtree_triggers(t: str, g: str) -> list[str]:
    """GDAL's triggers keeping the R*Tree index of table ``t``, geometry column ``g``, up to date."""
    r, fid = f'"rtree_{t}_{g}"', '"fid"'
    box = f'(NEW.{fid},ST_MinX(NEW."{g}"), ST_MaxX(NEW."{g}"),ST_MinY(NEW."{g}"), ST_MaxY(NEW."{g}"))'
    return [
        f'CREATE TRIGGER "rtree_{t}_{g}_insert" AFTER INSERT ON "{t}" WHEN (new."{g}" NOT NULL AND NOT '
        f'ST_IsEmpty(NEW."{g}")) BEGIN INSERT OR REPLACE INTO {r} VALUES {box}; END',
        f'CREATE TRIGGER "rtree_{t}_{g}_update1" AFTER UPDATE OF "{g}" ON "{t}" WHEN OLD.{fid} = NEW.{fid} AND '
        f'(NEW."{g}" NOTNULL AND NOT ST_IsEmpty(NEW."{g}")) BEGIN INSERT OR REPLACE INTO {r} VALUES {box}; END',
        f'CREATE TRIGGER "rtree_{t}_{g}_update2" AFTER UPDATE OF "{g}" ON "{t}" WHEN OLD.{fid} = NEW.{fid} AND '
        f'(NEW."{g}" ISNULL OR ST_IsEmpty(NEW."{g}")) BEGIN DELETE FROM {r} WHERE id = OLD.{fid}; END',
        f'CREATE TRIGGER "rtree_{t}_{g}_update3" AFTER UPDATE ON "{t}" WHEN OLD.{fid} != NEW.{fid} AND '
        f'(NEW."{g}" NOTNULL AND NOT ST_IsEmpty(NEW."{g}")) BEGIN DELETE FROM {r} WHERE id = OLD.{fid}; '
        f'INSERT OR REPLACE INTO {r} VALUES {box}; END',
        f'CREATE TRIGGER "rtree_{t}_{g}_update4" AFTER UPDATE ON "{t}" WHEN OLD.{fid} != NEW.{fid} AND '
        f'(NEW."{g}" ISNULL OR ST_IsEmpty(NEW."{g}")) BEGIN DELETE FROM {r} WHERE id IN (OLD.{fid}, NEW.{fid}); '
        'END',
        f'CREATE TRIGGER "rtree_{t}_{g}_delete" AFTER DELETE ON "{t}" WHEN old."{g}" NOT NULL BEGIN DELETE FROM '
        f'{r} WHERE id = OLD.{fid}; END',
    ]


def _count_triggers(t: str) -> list[str]:
    return [f'CREATE TRIGGER "trigger_{op}_feature_count_{t}" AFTER {op.upper()} ON "{t}" BEGIN UPDATE '
            f"gpkg_ogr_contents SET feature_count = feature_count {sign} 1 WHERE lower(table_name) = lower('{t}'); "
            "END" for op, sign in (("insert", "+"), ("delete", "-"))]


def multipolygon_wkb(polygons) -> bytes:
    """ISO WKB (little endian) of a MultiPolygon: ``polygons`` a list of polygons, each a list of (n, 2) rings,
    the exterior first (coordinates as given, as shapely's WKB keeps them)."""
    parts = [struct.pack("<BII", 1, 6, len(polygons))]
    for rings in polygons:
        parts.append(struct.pack("<BII", 1, 3, len(rings)))
        for ring in rings:
            xy = np.ascontiguousarray(ring, dtype="<f8")
            parts.append(struct.pack("<I", xy.shape[0]))
            parts.append(xy.tobytes())
    return b"".join(parts)


def geometry_blob(polygons, srs_id: int) -> tuple[bytes, tuple[float, float, float, float]]:
    """The GeoPackage blob of a MultiPolygon (header with its XY envelope, then ISO WKB) and the envelope
    ``(min_x, max_x, min_y, max_y)``."""
    xy = np.concatenate([np.asarray(r, np.float64).reshape(-1, 2) for p in polygons for r in p])
    env = (float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()), float(xy[:, 1].max()))
    head = b"GP" + struct.pack("<BBi4d", 0, 0b011, int(srs_id), *env)  # version 0; little endian, XY envelope
    return head + multipolygon_wkb(polygons), env


def srs_row(crs) -> tuple:
    """The ``gpkg_spatial_ref_sys`` row of ``crs`` (anything with ``to_wkt()``) as GDAL makes it, through rasterio's
    GDAL: ``(srs_name, srs_id, organization, organization_coordsys_id, definition, description)``."""
    from rasterio.crs import CRS

    rc = CRS.from_wkt(crs.to_wkt())
    auth = rc.to_authority(confidence_threshold=100)
    if auth is not None and auth[0] == "EPSG":
        code = int(auth[1])
        wkt = CRS.from_epsg(code).to_wkt()
        return (_name(wkt), code, "EPSG", code, wkt, None)
    wkt = rc.to_wkt()
    return (_name(wkt), CUSTOM_SRS_ID, "NONE", CUSTOM_SRS_ID, wkt, None)


def _name(wkt: str) -> str:
    m = re.match(r'\s*\w+\s*\[\s*"([^"]*)"', wkt)
    return m.group(1) if m else "Unknown"


def write_polygons(path, table: str, polygons: list, fields: dict, crs, *, description: str = "") -> None:
    """Write a new GeoPackage at ``path`` (which must not exist) with one MultiPolygon layer.

    Parameters
    ----------
    path : str
    table : str
        Layer name.
    polygons : list
        One MultiPolygon per feature (a list of polygons, each a list of (n, 2) rings).
    fields : dict
        Attribute name -> array, one value per feature (integers, floats or strings).
    crs : object with ``to_wkt()``
    description : str
        ``gpkg_contents.description``.
    """
    srs = srs_row(crs)
    srs_id = srs[1]
    from rasterio.crs import CRS

    blobs = [geometry_blob(p, srs_id) for p in polygons]
    names = list(fields)
    columns = [np.asarray(fields[n]) for n in names]
    con = sqlite3.connect(path, isolation_level=None)
    try:
        # a temporary renamed into place once verified (geoortho.atomic): no journal file and no fsync needed (the
        # database's bytes are the same; a crash leaves a temporary, never a half-written output)
        con.execute("PRAGMA journal_mode = MEMORY")
        con.execute("PRAGMA synchronous = OFF")
        con.execute("PRAGMA application_id = 1196444487")  # 'GPKG'
        con.execute("PRAGMA user_version = 10300")
        con.execute("BEGIN")
        for ddl in (_SRS_TABLE, _CONTENTS, _OGR_CONTENTS, _GEOMETRY_COLUMNS):
            con.execute(ddl)
        rows = _UNDEFINED + [("WGS 84 geodetic", 4326, "EPSG", 4326, CRS.from_epsg(4326).to_wkt(), _WGS84)]
        if srs_id not in (-1, 0, 4326):
            rows.append(srs)
        con.executemany("INSERT INTO gpkg_spatial_ref_sys VALUES (?, ?, ?, ?, ?, ?)", rows)
        cols = "".join(f', "{n}" {_SQL_TYPES.get(c.dtype.kind, "TEXT")}' for n, c in zip(names, columns))
        con.execute(f'CREATE TABLE "{table}" ( "fid" INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL, "geom" '
                    f"MULTIPOLYGON{cols})")
        marks = ", ".join("?" * (len(names) + 1))
        quoted = "".join(f', "{n}"' for n in names)
        values = [(b,) + tuple(_value(c[i]) for c in columns) for i, (b, _) in enumerate(blobs)]
        con.executemany(f'INSERT INTO "{table}" ("geom"{quoted}) VALUES ({marks})', values)
        envs = np.array([e for _, e in blobs], np.float64).reshape(-1, 4)
        extent = ((float(envs[:, 0].min()), float(envs[:, 2].min()), float(envs[:, 1].max()),
                   float(envs[:, 3].max())) if len(envs) else (None,) * 4)
        con.execute("INSERT INTO gpkg_contents (table_name, data_type, identifier, description, last_change, min_x, "
                    "min_y, max_x, max_y, srs_id) VALUES (?, 'features', ?, ?, "
                    "strftime('%Y-%m-%dT%H:%M:%fZ','now'), ?, ?, ?, ?, ?)",
                    (table, table, description, *extent, srs_id))
        con.execute("INSERT INTO gpkg_ogr_contents VALUES (?, ?)", (table, len(blobs)))
        con.execute("INSERT INTO gpkg_geometry_columns VALUES (?, 'geom', 'MULTIPOLYGON', ?, 0, 0)",
                    (table, srs_id))
        con.execute(_EXTENSIONS)
        con.execute("INSERT INTO gpkg_extensions VALUES (?, 'geom', 'gpkg_rtree_index', ?, 'write-only')",
                    (table, _RTREE_DEF))
        con.execute(f'CREATE VIRTUAL TABLE "rtree_{table}_geom" USING rtree(id, minx, maxx, miny, maxy)')
        con.executemany(f'INSERT INTO "rtree_{table}_geom" VALUES (?, ?, ?, ?, ?)',
                        [(k + 1, *e) for k, (_, e) in enumerate(blobs)])
        for ddl in _rtree_triggers(table, "geom") + _count_triggers(table):
            con.execute(ddl)
        con.execute("COMMIT")
    finally:
        con.close()


def _value(v):
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return None if v is None else (v if isinstance(v, (int, float, str)) else str(v))
