"""Exact Euclidean distance transforms through OpenCV (a fifth of SciPy's time, and no SciPy import).

OpenCV's ``distanceTransform`` in its precise mode (``DIST_L2``, ``DIST_MASK_PRECISE``: Felzenszwalb and
Huttenlocher's exact algorithm) gives, for every pixel, the same float32 as ``scipy.ndimage.distance_transform_edt``
cast to float32 (both are the correctly rounded square root of the same integer squared distance; tested).
"""

from __future__ import annotations

import cv2
import numpy as np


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
