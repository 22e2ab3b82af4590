"""The DSM GeoTIFF that ``geoortho stereo`` and the batch DSM stage write: float32 bands, NaN nodata, tagged with
their vertical datum (the sensor models' ellipsoid)."""

from __future__ import annotations

import os

import numpy as np

TAGS = {"VERTICAL_REFERENCE": "ellipsoid",
        "VERTICAL_DATUM": "the sensor models' ellipsoid (ellipsoidal heights), metres"}


def write_dsm(path, grid, bands: dict) -> None:
    """A float32 GeoTIFF of ``bands`` (name -> array on ``grid``; the names are the band descriptions, and those
    ending in ``_m`` have the unit ``metre``), NaN nodata, tagged ellipsoidal; atomic."""
    import rasterio

    from ..atomic import atomic_output

    data = np.stack([np.asarray(b, np.float32) for b in bands.values()])
    profile = dict(driver="GTiff", width=grid.width, height=grid.height, count=len(bands), dtype="float32",
                   crs=rasterio.crs.CRS.from_wkt(grid.crs.to_wkt()), transform=grid.transform, nodata=float("nan"),
                   tiled=True, blockxsize=256, blockysize=256, compress="deflate")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_output(path) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.write(data)
            dst.update_tags(**TAGS)
            for b, name in enumerate(bands, 1):
                dst.set_band_description(b, name)
                if name.endswith("_m"):  # heights and spreads: metres (the STAC items' raster:bands unit)
                    dst.set_band_unit(b, "metre")
