"""The image filters of the mosaic's plan, with ``scipy.ndimage``'s values to the bit and without importing SciPy
(0.25-0.3 s of CPU, as much as the rest of a small mosaic's imports; docs/mosaic.md "Start-up").

Each follows SciPy's arithmetic (``scipy/ndimage/src/ni_filters.c``): lines extended by reflection (``mode="reflect"``,
``d c b a | a b c d | d c b a``), computed in float64 and stored in the input's type after each axis, axes in order.
``tests/test_mosaic_ndi.py`` compares every function with SciPy's on random arrays of both float types, odd and
even sizes, lines shorter than the filter.

- :func:`uniform_filter`: SciPy's running sum (the first window summed from 0.0, then ``sum += new - old``) and its
  division by the size per pixel;
- :func:`sobel`: SciPy's symmetric and antisymmetric correlation formulas (``x * 0 + (left - right) * -1``, then
  ``x * 2 + (left + right) * 1``);

  both in the C extension ``geoortho.mosaic._ndi`` (SciPy's line loop; :data:`geoortho.mosaic.distance.NATIVE`),
  else in numpy, 3-6x slower, with the same operations in the same order (``add.accumulate`` for the running sum);
- :func:`minimum_filter`, :func:`maximum_filter` (rectangular windows) and :func:`binary_erosion` (SciPy's default
  cross, ``border_value=0``): order-free, through OpenCV's morphology.
"""

from __future__ import annotations

import cv2
import numpy as np

from . import distance

_UNIFORM, _DIFF, _SMOOTH = 0, 1, 2


def _native(a: np.ndarray, axis: int, kind: int, size: int = 3) -> np.ndarray | None:
    """One pass of the C line filter over a 2-D float array (None when the extension is not there)."""
    if not distance.NATIVE or a.ndim != 2 or a.dtype not in (np.float32, np.float64):
        return None
    a = np.ascontiguousarray(a)
    out = np.empty_like(a)
    distance._ndi.line_filter(a, out, a.shape[0], a.shape[1], axis, int(a.dtype == np.float64), kind, int(size))
    return out


def _reflect(a: np.ndarray, before: int, after: int, axis: int) -> np.ndarray:
    pad = [(0, 0)] * a.ndim
    pad[axis] = (before, after)
    return np.pad(a, pad, mode="symmetric")


def _uniform1d(a: np.ndarray, size: int, axis: int) -> np.ndarray:
    out = _native(a, axis, _UNIFORM, size)
    if out is not None:
        return out
    x = np.moveaxis(a, axis, -1).astype(np.float64)
    n = x.shape[-1]
    before = size // 2
    p = _reflect(x, before, size - before - 1, -1)
    total = np.zeros(x.shape[:-1], np.float64)
    for k in range(size):
        total = total + p[..., k]
    steps = np.empty(x.shape, np.float64)
    steps[..., 0] = total
    steps[..., 1:] = p[..., size:size + n - 1] - p[..., :n - 1]
    sums = np.add.accumulate(steps, axis=-1)
    return np.moveaxis((sums / size).astype(a.dtype), -1, axis)


def uniform_filter(a: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.uniform_filter(a, size)`` of a float array (the mean over a ``size`` window, each axis)."""
    a = np.asarray(a)
    if a.dtype.kind != "f":
        raise TypeError(f"uniform_filter takes a float array, got {a.dtype}")
    size = int(size)
    if size <= 1:
        return a.copy()
    for axis in range(a.ndim):
        a = _uniform1d(a, size, axis)
    return a


def sobel(a: np.ndarray, axis: int) -> np.ndarray:
    """``scipy.ndimage.sobel(a, axis)`` of a 2-D float array: the derivative along ``axis``, smoothed across it."""
    a = np.asarray(a)
    if a.ndim != 2 or a.dtype.kind != "f":
        raise TypeError(f"sobel takes a 2-D float array, got {a.ndim}-D {a.dtype}")
    out = _native(a, axis, _DIFF)
    if out is not None:
        return _native(out, 1 - axis, _SMOOTH)
    x = a.astype(np.float64)
    p = _reflect(x, 1, 1, axis)
    left, right = (p[:-2], p[2:]) if axis == 0 else (p[:, :-2], p[:, 2:])
    out = (x * 0.0 + (left - right) * -1.0).astype(a.dtype)
    other = 1 - axis
    x = out.astype(np.float64)
    p = _reflect(x, 1, 1, other)
    left, right = (p[:-2], p[2:]) if other == 0 else (p[:, :-2], p[:, 2:])
    return (x * 2.0 + (left + right) * 1.0).astype(a.dtype)


def _rect_morphology(op, a: np.ndarray, size: int) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2 or a.dtype not in (np.float32, np.float64):
        raise TypeError(f"takes a 2-D float array, got {a.ndim}-D {a.dtype}")
    size = int(size)
    if size <= 1:
        return a.copy()
    # OpenCV's anchor is the kernel's centre, (size - 1) // 2: SciPy's for odd sizes, one before it for even ones
    anchor = size // 2
    kernel = np.ones((size, size), np.uint8)
    return op(np.ascontiguousarray(a), kernel, anchor=(anchor, anchor), borderType=cv2.BORDER_REFLECT)


def minimum_filter(a: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.minimum_filter(a, size=size)`` of a 2-D float array without NaN."""
    return _rect_morphology(cv2.erode, a, size)


def maximum_filter(a: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.maximum_filter(a, size=size)`` of a 2-D float array without NaN."""
    return _rect_morphology(cv2.dilate, a, size)


_CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)


def binary_erosion(mask: np.ndarray, iterations: int = 1) -> np.ndarray:
    """``scipy.ndimage.binary_erosion(mask, iterations=iterations, border_value=0)`` of a 2-D mask (the default
    cross: a pixel stays True when it and its four neighbours are, outside the array counting as False)."""
    m = np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
    if m.ndim != 2:
        raise TypeError(f"binary_erosion takes a 2-D mask, got {m.ndim}-D")
    if iterations < 1:
        raise ValueError("iterations must be >= 1 (SciPy's 'until nothing changes' is not needed here)")
    out = cv2.erode(m, _CROSS, iterations=int(iterations), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return out.view(bool)
