"""The TIFF codec rules every geoortho raster writer follows (the ortho's, the mosaic's): the default codec, its level
and the predictor of the data type. A module of its own so that a writer gets them without importing an engine.
"""

from __future__ import annotations

import numpy as np

#: Compression of a plain ``geoortho ortho``: see docs/ortho.md ("Output") for the DEFLATE vs ZSTD measurement.
DEFAULT_COMPRESS = "deflate"
#: Compression level used when none is given: DEFLATE 4 costs half the CPU of GDAL's default 6 for 7 % more bytes
#: (benchmarks/ortho_output.py); other codecs keep GDAL's defaults.
LEVELS = {"deflate": 4}
#: The creation option that sets the level, per driver and codec.
LEVEL_KEYS = {"COG": {"deflate": "LEVEL", "zstd": "LEVEL", "lzma": "LEVEL"},
              "GTiff": {"deflate": "ZLEVEL", "zstd": "ZSTD_LEVEL", "lzma": "LZMA_PRESET"}}
#: Codecs that take a TIFF predictor.
PREDICTED = ("deflate", "zstd", "lzw", "lzma")


def predictor(dtype) -> int:
    """The TIFF predictor for ``dtype``: 3 (floating point) for floats, 2 (horizontal) for integers."""
    return 3 if np.dtype(dtype).kind == "f" else 2
