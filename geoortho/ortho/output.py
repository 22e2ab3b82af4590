"""What an ortho is written as: the GDAL driver and creation options (pure: no I/O).

The default is a Cloud-Optimized GeoTIFF through GDAL's COG driver, compressed with :data:`DEFAULT_COMPRESS` at
:data:`LEVELS` and the predictor that suits the data type (2, horizontal differencing, for integers; 3, floating point,
for floats), as OpenDroneMap ships its orthophotos; ``driver='GTiff'`` writes a plain tiled GeoTIFF with the same compression. The
user's creation options (``--co KEY=VALUE``) come last and win.

Validity is carried by the internal mask alone (GDAL's per-dataset mask band, 255 valid, 0 not): no nodata value is
declared unless one is asked for, so every value, 0 included, is a valid pixel where the mask says so.
"""

from __future__ import annotations

from ..codecs import DEFAULT_COMPRESS, LEVEL_KEYS, LEVELS, PREDICTED, predictor  # noqa: F401  (their old home)


def compression(config) -> str:
    """The codec asked for (lower case; ``'none'`` for none), the user's ``COMPRESS`` creation option first."""
    co = dict(config.creation_options)
    value = co.get("COMPRESS", config.compress if config.compress is not None else DEFAULT_COMPRESS)
    return str(value).lower()


def _codec_options(config, dtype, threads: int, driver: str) -> dict:
    codec = compression(config)
    out = {"COMPRESS": codec.upper(), "NUM_THREADS": str(threads)}
    if codec in PREDICTED:
        out["PREDICTOR"] = str(predictor(dtype))
    user = dict(config.creation_options)
    level_keys = set(LEVEL_KEYS["COG"].values()) | set(LEVEL_KEYS["GTiff"].values())
    if codec in LEVELS and not level_keys & set(user):
        out[LEVEL_KEYS[driver][codec]] = str(LEVELS[codec])
    return out


def gtiff_options(config, dtype, threads: int, *, final: bool) -> dict:
    """Creation options of the GeoTIFF the engine's tiles are written to.

    ``final``: it is the output (``driver='GTiff'``): compressed as asked. Otherwise it is the COG's uncompressed
    intermediate (the COG driver compresses once, in its own threads).
    """
    ts = config.tile_size
    out = {"tiled": True, "blockxsize": ts, "blockysize": ts, "BIGTIFF": "IF_SAFER"}
    if final:
        out.update(_codec_options(config, dtype, threads, "GTiff"))
        out.update(_user_options(config))
    return out


def cog_options(config, dtype, threads: int) -> dict:
    """Creation options of the COG copy (GDAL's COG driver), the user's last."""
    # the overviews are the intermediate's (built by the runner, average), copied as they are
    out = {"BLOCKSIZE": str(config.tile_size), "OVERVIEWS": "FORCE_USE_EXISTING", "OVERVIEW_RESAMPLING": "AVERAGE",
           "BIGTIFF": "IF_SAFER"}
    out.update(_codec_options(config, dtype, threads, "COG"))
    out.update(_user_options(config))
    return out


def _user_options(config) -> dict:
    return dict(config.creation_options)
