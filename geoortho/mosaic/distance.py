"""Exact Euclidean distance transforms through OpenCV (a fifth of SciPy's time, and no SciPy import).

OpenCV's ``distanceTransform`` in its precise mode (``DIST_L2``, ``DIST_MASK_PRECISE``: Felzenszwalb and
Huttenlocher's exact algorithm) gives, for every pixel, the same float32 as ``scipy.ndimage.distance_transform_edt``
cast to float32 (both are the correctly rounded square root of the same integer squared distance; tested).

:func:`nearest_indices` is SciPy's feature transform (``distance_transform_edt(..., return_indices=True)``: the
nearest pixel outside a mask, with SciPy's choice among equidistant ones, which OpenCV's labels do not reproduce) in
the C extension ``geoortho.mosaic._ndi``, a port of SciPy's own loop; without the extension (no C compiler at install,
or ``GEOORTHO_NATIVE=0``) SciPy computes it, imported then. Either way the same indices (tested).
"""

from __future__ import annotations

import os

import cv2
import numpy as np

try:
    from . import _ndi
except ImportError:  # pragma: no cover - built without a C compiler
    _ndi = None

#: True when :func:`nearest_indices` runs the C port rather than SciPy.
NATIVE = _ndi is not None and os.environ.get("GEOORTHO_NATIVE", "1") != "0"


def edt32(mask: np.ndarray) -> np.ndarray:
    """Distance (float32, pixels) of each True pixel of ``mask`` to the nearest False pixel; 0 on False pixels.

    ``mask`` must hold at least one False pixel (as for SciPy, distances to nothing are not defined).
    """
    return cv2.distanceTransform(np.ascontiguousarray(mask, dtype=np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def edt64(mask: np.ndarray) -> np.ndarray:
    """:func:`edt32` as float64, the values of ``scipy.ndimage.distance_transform_edt`` itself (the square root of
    the integer squared distance, recovered exactly from the float32 for distances under 2048 pixels)."""
    d = edt32(mask).astype(np.float64)
    return np.sqrt(np.rint(d * d))


def nearest_indices(mask: np.ndarray) -> np.ndarray:
    """Row and column (int32, shape ``(2, rows, cols)``) of the nearest pixel where ``mask`` is False, for every pixel
    (its own on False pixels): ``scipy.ndimage.distance_transform_edt(mask, return_distances=False,
    return_indices=True)``, the same pixel among equidistant ones.

    ``mask`` is 2-D and must hold at least one False pixel.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"nearest_indices takes a 2-D mask, got shape {mask.shape}")
    if not NATIVE:
        from scipy import ndimage

        return ndimage.distance_transform_edt(mask, return_distances=False, return_indices=True)
    out = np.zeros((2,) + mask.shape, np.int32)
    _ndi.feature_transform(np.ascontiguousarray(mask, dtype=bool).view(np.uint8), mask.shape[0], mask.shape[1], out)
    return out
