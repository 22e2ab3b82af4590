"""Small array steps of the mosaic in the C extension ``geoortho.mosaic._ndi``, each numpy's own result to the bit,
with numpy's expression as the fallback (no C compiler at install, or ``GEOORTHO_NATIVE=0``). No OpenCV, no SciPy:
:mod:`.inputs` imports it.
"""

from __future__ import annotations

import os

import numpy as np

try:
    from . import _ndi
except ImportError:  # pragma: no cover - built without a C compiler
    _ndi = None


def zero_invalid(a: np.ndarray, valid: np.ndarray) -> None:
    """``a[..., ~valid] = 0`` in place (``valid`` of the last axes' shape): +0.0 wherever ``valid`` is False, the same
    bits. A loop of the C extension ``_ndi`` for a C-ordered float32/float64 array (numpy's boolean index costs ten
    times as much, a tenth of a second over a small mosaic's plan), else numpy's assignment itself (also with
    ``GEOORTHO_NATIVE=0``)."""
    valid = np.asarray(valid)
    if (_ndi is not None and os.environ.get("GEOORTHO_NATIVE", "1") != "0" and a.dtype in (np.float32, np.float64)
            and a.flags.c_contiguous and a.flags.writeable and valid.dtype == np.bool_ and valid.size
            and a.shape[a.ndim - valid.ndim:] == valid.shape):
        v = np.ascontiguousarray(valid)
        _ndi.zero_invalid(a, v.view(np.uint8), a.size // v.size, v.size, a.dtype.itemsize)
        return
    a[(Ellipsis, ~valid)] = 0


def labels_present(labels: np.ndarray) -> list[int] | None:
    """The labels >= 0 in an int32 label raster (-1 for none), ascending, by one pass of the C extension ``_ndi``
    (numpy's bincount converts every pixel to intp first: five times as long); None when there is no extension
    (or ``GEOORTHO_NATIVE=0``), another type or a label below -1: the caller computes it with numpy."""
    if _ndi is None or os.environ.get("GEOORTHO_NATIVE", "1") == "0" or labels.dtype != np.int32:
        return None
    return _ndi.labels_present(np.ascontiguousarray(labels))


def labels_in(labels: np.ndarray) -> list[int]:
    """The labels >= 0 present in ``labels`` (small non-negative ints, -1 for none), ascending: ``np.unique``'s
    answer by one counting pass instead of a sort."""
    if labels.size == 0:
        return []
    fast = labels_present(labels)  # the C pass, where it is built
    if fast is not None:
        return fast
    if labels.min() < -1:  # not a label raster as the engine makes them: sort
        return [int(i) for i in np.unique(labels) if i >= 0]
    counts = np.bincount(labels.ravel() + 1, minlength=1)
    return np.flatnonzero(counts[1:]).tolist()


def grown_box(mask: np.ndarray, pad: int, step: int = 1):
    """Slices of the bounding box of a 2-D ``mask``'s True pixels grown by ``pad`` on every side, each start rounded
    down to a multiple of ``step``, within the array; None when no pixel is True."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not rows.size:
        return None
    return tuple(slice(max(0, int(i[0]) - pad) // step * step, min(n, int(i[-1]) + 1 + pad))
                 for i, n in ((rows, mask.shape[0]), (cols, mask.shape[1])))
