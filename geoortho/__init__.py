"""geoortho: sensor-model plugins, DEM sampling, orthorectification, bundle adjustment, mosaicking, accuracy.

The Python API is the same set of functions the CLI wraps::

    import geoortho
    model = geoortho.open_sensor("img_01.tif")             # picks the plugin by sniffing
    dem = geoortho.DEM("dsm.tif", vertical="ellipsoid")     # heights always come out ellipsoidal
    col, row = model.ground_to_image(lon, lat, h)           # GDAL pixel convention, lon first
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import GeoorthoError

#: The API's names, each imported from its module on first use (PEP 562): ``import geoortho``, and the command line
#: that imports it, load neither numpy, rasterio, pyproj, pluggy nor the plugins until something asks for them.
_LAZY = {
    "DEM": "dem", "ConstantHeight": "dem", "open_dem": "dem",
    "Derivatives": "sensor", "Parameter": "sensor", "SensorModel": "sensor", "Status": "sensor",
    "Ellipsoid": "body", "WGS84": "body",
    "GeoGrid": "grid",
    "load_plugins": "plugins", "open_sensor": "plugins",
    "orthorectify": "ortho",
    "hookimpl": "hookspecs",  # pluggy (30 ms) only for a plugin's module, not for a built-in command
}

__all__ = [
    "DEM",
    "ConstantHeight",
    "Derivatives",
    "Ellipsoid",
    "GeoGrid",
    "GeoorthoError",
    "Parameter",
    "SensorModel",
    "Status",
    "WGS84",
    "hookimpl",
    "load_plugins",
    "open_dem",
    "open_sensor",
    "orthorectify",
]


def __getattr__(name):
    # The API's names and the ortho engine (OpenCV, thread pools) load on first use, so `import geoortho` and the CLI
    # start fast. Subpackages (geoortho.ortho, geoortho.mosaic, ...) are importable as attributes too.
    import importlib

    if name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    import importlib.util

    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'geoortho' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
