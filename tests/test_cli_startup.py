"""What the command line imports before it does anything: a fresh interpreter per case, its ``sys.modules`` after
the command (the cost of start-up is in these imports: docs/mosaic.md, benchmarks/mosaic.py's start-up line)."""

import importlib.metadata
import json
import subprocess
import sys

import pytest

import geoortho

HEAVY = ("numpy", "rasterio", "pyproj", "scipy", "cv2", "importlib.metadata", "geoortho.plugins", "geoortho.mosaic",
         "geoortho.ortho", "shapely", "pyogrio", "maxflow", "pluggy")

PROBE = """
import json, sys
from geoortho.cli import main
try:
    main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
sys.stdout.flush()
print("\\n@@" + json.dumps({"code": code, "modules": sorted(m for m in sys.modules)}))
"""


def imported(*args):
    """The exit code of ``geoortho ARGS...`` run by :func:`geoortho.cli.main` in a fresh interpreter, and the
    modules (of :data:`HEAVY`) it had imported by the end."""
    r = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)], capture_output=True, text=True)
    out = json.loads(r.stdout.rsplit("\n@@", 1)[1])
    return out["code"], {m for m in HEAVY if m in out["modules"]}


def test_version_and_package_import_load_nothing_heavy():
    assert imported("--version") == (0, set())
    r = subprocess.run([sys.executable, "-c", "import sys, geoortho; print(sorted(m for m in sys.modules))"],
                       capture_output=True, text=True, check=True)
    assert not set(HEAVY) & set(eval(r.stdout))


def test_the_version_is_the_installed_distribution_s():
    """``--version`` prints ``geoortho.__version__`` (not importlib.metadata's lookup): the two must agree."""
    assert geoortho.__version__ == importlib.metadata.version("geoortho")


def test_mosaic_help_imports_no_engine():
    assert imported("mosaic", "--help") == (0, set())


def test_the_package_s_names_still_resolve():
    from geoortho import DEM, WGS84, GeoGrid, load_plugins, open_sensor, orthorectify  # noqa: F401

    assert set(geoortho.__all__) <= set(dir(geoortho))
    with pytest.raises(AttributeError):
        geoortho.no_such_name  # noqa: B018


def test_a_mosaic_imports_neither_scipy_nor_plugins_nor_the_ortho_engine(tmp_path):
    """The default mosaic (graph cut on a DSM, gain balance, multiband, quality measures, every output) runs on
    numpy, rasterio and OpenCV: SciPy's filters come from geoortho.mosaic.filters and the C feature transform (SciPy's
    own only without the extension), the cut's moves from the C extension _cut (PyMaxflow only without it), no plugin
    (nor pluggy) loads without --model, the COG codec rules come without the ortho engine, the seamline GeoPackage is
    written through sqlite3 (no pyogrio, shapely), and the orthos' CRS is carried as its WKT (no pyproj)."""
    from geoortho.mosaic import distance, expansion
    from geoortho.mosaic.testscene import make_block

    paths = make_block(shape=(120, 180), layout=(2, 2), n_buildings=6, seed=3).write(tmp_path / "scene")
    code, mods = imported("mosaic", *paths["orthos"], "-o", tmp_path / "m.tif", "--dsm", paths["dsm"], "-q")
    assert code == 0 and {"numpy", "rasterio", "cv2", "geoortho.mosaic"} <= mods
    assert (tmp_path / "m.seamlines.gpkg").exists()
    unwanted = {"geoortho.plugins", "geoortho.ortho", "pyogrio", "shapely", "pluggy", "pyproj"} \
        | ({"scipy"} if distance.NATIVE else set()) | ({"maxflow"} if expansion.NATIVE else set())
    assert not mods & unwanted


def test_a_raster_crs_stands_in_for_its_pyproj_crs():
    """geoortho.crs.RasterCRS (what the mosaic's inputs carry): its WKT without pyproj, and the pyproj CRS
    as_crs made before for everything else (equality, names, axes, other WKT versions), pickled as its WKT."""
    import copy
    import pickle

    import pyproj
    import rasterio.crs

    from geoortho.crs import RasterCRS, as_crs, raster_crs
    from geoortho.grid import GeoGrid, metres_per_unit, unit_name

    rio = rasterio.crs.CRS.from_epsg(32740)
    c = raster_crs(rio)
    assert isinstance(c, RasterCRS) and as_crs(c) is c and raster_crs(c) is c
    assert c.to_wkt() == rio.to_wkt() and c._crs is None  # nothing asked of pyproj yet
    assert c == RasterCRS(rio.to_wkt()) and c._crs is None
    before = pyproj.CRS.from_wkt(rio.to_wkt())  # what as_crs(rio) gives
    assert c == before and before == c and c != pyproj.CRS.from_epsg(32617)
    assert c.name == before.name and c.to_epsg() == 32740 and c.to_wkt("WKT2_2019") == before.to_wkt("WKT2_2019")
    assert hash(c) == hash(before) and str(c) == str(before)
    assert unit_name(c) == "m" and metres_per_unit(c) == 1.0
    for other in (pickle.loads(pickle.dumps(c)), copy.deepcopy(c)):
        assert isinstance(other, RasterCRS) and other.to_wkt() == c.to_wkt() and other == c
    g = GeoGrid(c, rasterio.Affine(0.5, 0, 0, 0, -0.5, 0), (2, 3))
    assert g.crs is c and g.window(0, 0, 1, 1).crs is c
