"""The engine's fused per-pixel loop in C (``_native.c``), and the switch between it and the numpy path.

For a unit of work, one call without the GIL computes every pixel's source position (from the lattice, or given
positions), masks what falls outside the image or has no height, resamples with exact double-precision weights,
honours the source mask and rounds to the output type: the work of :mod:`geoortho.ortho.lattice`'s
``Lattice.pixels`` and :func:`geoortho.ortho.resample.resample_window` plus the engine's masking, without their
dozens of passes over float32 temporaries. The numpy path stays the reference (``tests/test_ortho_native.py``
checks one against the other) and the fallback.

``AVAILABLE`` is True when the extension was built (``pip install`` compiles it where a C compiler exists) and
``GEOORTHO_NATIVE=0`` is not set.
"""

from __future__ import annotations

import os

import numpy as np

try:
    from . import _native
except ImportError:  # pragma: no cover - built without a C compiler
    _native = None

DTYPES = {"uint8": 0, "uint16": 1, "int16": 2, "float32": 3}
KERNELS = {"nearest": 0, "bilinear": 1, "cubic": 2, "lanczos": 3}
BUILT = _native is not None
AVAILABLE = BUILT and os.environ.get("GEOORTHO_NATIVE", "1") != "0"


def supports(dtype, bands: int) -> bool:
    """True when the extension can handle sources of this type and band count."""
    return AVAILABLE and np.dtype(dtype).name in DTYPES and 1 <= bands <= 64


def _common(data, svalid, window, image_size, kernel, nodata, shape):
    bands, wr, wc = data.shape
    c0, r0 = window[0], window[1]
    W, H = image_size
    data = np.ascontiguousarray(data)
    sv = None if svalid is None else np.ascontiguousarray(svalid, dtype=bool).view(np.uint8)
    out = np.empty((bands,) + tuple(shape), dtype=data.dtype)
    valid = np.empty(shape, dtype=bool)
    head = (data, sv, DTYPES[data.dtype.name], KERNELS[kernel], bands, wr, wc,
            -0.5 - c0, W - 0.5 - c0, -0.5 - r0, H - 0.5 - r0, out, valid.view(np.uint8), float(nodata),
            shape[0], shape[1])
    return head, out, valid


def _hvalid(hvalid, all_valid):
    if all_valid or hvalid is None:
        return None
    return np.ascontiguousarray(hvalid, dtype=bool).view(np.uint8)


def sample_lattice(data, svalid, window, image_size, lat, h, h_offset, hvalid, kernel, nodata, *, all_heights=False):
    """Resample a source window at the lattice's positions.

    Parameters
    ----------
    data : ndarray (bands, rows, cols) of uint8, uint16, int16 or float32
        The source window whose first pixel is source pixel ``(window[0], window[1])`` (col, row).
    svalid : ndarray of bool or None
        Source validity of the window.
    window : (col_off, row_off, cols, rows)
    image_size : (width, height)
        Positions outside the image are invalid.
    lat : geoortho.ortho.lattice.Lattice
    h : ndarray of float32 (tile rows, tile cols)
        Heights of the pixels minus ``h_offset`` (ellipsoidal metres).
    h_offset : float
    hvalid : ndarray of bool
        Pixels with a height; the others are invalid.
    kernel : str
    nodata : float
        Written where the output is not valid.
    all_heights : bool
        True when every pixel has a height (``hvalid`` is then not read).

    Returns
    -------
    out : ndarray (bands, tile rows, tile cols), the source's dtype
    valid : ndarray of bool (tile rows, tile cols)
    """
    head, out, valid = _common(data, svalid, window, image_size, kernel, nodata, lat.shape)
    c0, r0 = window[0], window[1]
    coef = np.stack([lat.ccol, lat.crow])  # (2, degree + 1, ny, nx), relative to lat.ref
    coef[0, 0] += lat.ref[0] - 0.5 - c0
    coef[1, 0] += lat.ref[1] - 0.5 - r0
    h = np.ascontiguousarray(h, dtype=np.float32)
    inv_hr = 1.0 / lat.hr if lat.hr > 0 else 0.0  # t = 0 on a flat tile, as lattice.normalized_heights
    _native.sample_lattice(*head, _hvalid(hvalid, all_heights), h, lat.hc - h_offset, inv_hr, coef, lat.step,
                           lat.degree, lat.ny, lat.nx)
    return out, valid


def lerp_rows(rows, ok_rows, a, g):
    """The separable DEM sampler's row pass (see ``heights._lerp_rows``) and the extremes of its result.

    Parameters
    ----------
    rows : ndarray of float32 (n, cols)
        DEM rows already interpolated to the tile's columns.
    ok_rows : ndarray of bool (n, cols) or None
    a : ndarray of int (R,)
        Row of ``rows`` above each output row.
    g : ndarray of float32 (R,)
        Weight of row ``a + 1`` (0: row ``a`` alone).

    Returns
    -------
    h : ndarray of float32 (R, cols), 0 where not valid
    valid : ndarray of bool (R, cols)
    stats : (n_valid, i_lo, i_hi)
        Flat indexes of the lowest and highest valid heights (-1 when none is valid).
    """
    rows = np.ascontiguousarray(rows, dtype=np.float32)
    n, cols = rows.shape
    ok = None if ok_rows is None else np.ascontiguousarray(ok_rows, dtype=bool).view(np.uint8)
    a = np.ascontiguousarray(a, dtype=np.int64)
    g = np.ascontiguousarray(g, dtype=np.float32)
    h = np.empty((a.size, cols), dtype=np.float32)
    valid = np.empty((a.size, cols), dtype=bool)
    stats = _native.lerp_rows(rows, ok, n, cols, a, g, a.size, h, valid.view(np.uint8))
    return h, valid, stats


def sample_positions(data, svalid, window, image_size, col, row, hvalid, kernel, nodata):
    """Resample a source window at given source positions ``col, row`` (float64, GDAL convention; NaN: invalid).

    See :func:`sample_lattice` for the other parameters and the results.
    """
    head, out, valid = _common(data, svalid, window, image_size, kernel, nodata, col.shape)
    u = np.ascontiguousarray(col, dtype=np.float64) - (0.5 + window[0])
    v = np.ascontiguousarray(row, dtype=np.float64) - (0.5 + window[1])
    _native.sample_positions(*head, _hvalid(hvalid, False), u, v)
    return out, valid


__all__ = ["AVAILABLE", "BUILT", "lerp_rows", "sample_lattice", "sample_positions", "supports"]
