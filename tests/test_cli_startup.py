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
    """The default mosaic (graph cut on a DSM, gain balance, multiband, quality measures) runs on numpy, rasterio,
    pyproj and OpenCV: SciPy's filters come from geoortho.mosaic.filters and the C feature transform (SciPy's own
    only without the extension), the cut's moves from the C extension _cut (PyMaxflow only without it), no plugin
    (nor pluggy) loads without --model, and the COG codec rules come without the ortho engine. The seamline
    GeoPackage (pyogrio) is left out here with --no-seamlines."""
    from geoortho.mosaic import distance, expansion
    from geoortho.mosaic.testscene import make_block

    paths = make_block(shape=(120, 180), layout=(2, 2), n_buildings=6, seed=3).write(tmp_path / "scene")
    code, mods = imported("mosaic", *paths["orthos"], "-o", tmp_path / "m.tif", "--dsm", paths["dsm"], "-q",
                          "--no-seamlines")
    assert code == 0 and {"numpy", "rasterio", "cv2", "geoortho.mosaic"} <= mods
    unwanted = {"geoortho.plugins", "geoortho.ortho", "pyogrio", "shapely", "pluggy"} \
        | ({"scipy"} if distance.NATIVE else set()) | ({"maxflow"} if expansion.NATIVE else set())
    assert not mods & unwanted
