"""Normalized cross-correlation as a matching cost for :func:`geoortho.stereo.sgm.sgm` (``cost="ncc"``).

The cost of disparity ``d`` at a left pixel is ``round(cmax / 2 * (1 - ncc))`` (0..``cmax``, the census scale, so
the SGM penalties keep their meaning), ``ncc`` the zero-mean normalized correlation of the left pixel's square
window with the right one's at ``x - d``: invariant to a gain and an offset between the images, like census, but
weighting the pixels by their contrast instead of only their order. A window with (almost) no variance has
``ncc = 0``; a pixel whose window (left, or right at ``x - d``) touches an invalid pixel has the maximum cost.

Box sums (float64): the left and right windows' means and variances once (OpenCV), the product's window sum per
disparity: with numpy and OpenCV here (:func:`ncc_cost`, the reference), or in C (:func:`ncc_cost_native`, running
sums, the disparities shared among threads).
"""

from __future__ import annotations

import numpy as np

VAR_EPS = 1e-6  # grey levels squared: below it a window is flat


def _shift(a, d):
    """``out[:, x] = a[:, x - d]`` (0 where ``x - d`` is outside)."""
    out = np.zeros_like(a)
    cols = a.shape[1]
    if d >= cols or -d >= cols:
        return out
    if d >= 0:
        out[:, d:] = a[:, :cols - d]
    else:
        out[:, :cols + d] = a[:, -d:]
    return out


def _moments(left, right, okl, okr, half):
    """The images made zero-mean (float64), their window means and variances."""
    import cv2

    k = (2 * half + 1, 2 * half + 1)

    def box(a):
        return cv2.boxFilter(a, cv2.CV_64F, k, normalize=True, borderType=cv2.BORDER_REFLECT)

    L = np.asarray(left, np.float64)
    R = np.asarray(right, np.float64)
    L = L - L[okl].mean() if okl.any() else L
    R = R - R[okr].mean() if okr.any() else R
    mL, mR = box(L), box(R)
    vL = np.maximum(box(L * L) - mL * mL, 0.0)
    vR = np.maximum(box(R * R) - mR * mR, 0.0)
    return L, R, mL, mR, vL, vR, box


def ncc_cost_native(left, right, okl, okr, dmin, nd, *, half=3, cmax=48, pool=None, n=1):
    """:func:`ncc_cost` in C (``geoortho.stereo._sgm_costs``: running window sums per disparity), as the native matcher's
    (rows, cols, lanes(nd)) volume (the lanes past ``nd``: 0)."""
    from . import sgm_native as nat

    L, R, mL, mR, vL, vR, _ = _moments(left, right, okl, okr, half)
    sL = np.where(vL < VAR_EPS, 0.0, np.sqrt(vL))
    sR = np.where(vR < VAR_EPS, 0.0, np.sqrt(vR))
    rows, cols = L.shape
    out = np.zeros((rows, cols, nat.lanes(nd)), np.uint8)
    ok8 = [np.ascontiguousarray(m, bool).view(np.uint8) for m in (okl, okr)]
    args = [np.ascontiguousarray(a) for a in (L, R, mL, mR, sL, sR)] + ok8
    nat._run(pool, lambda k0, k1: nat._sgm_costs.ncc(*args, rows, cols, int(dmin), int(nd), out.shape[2], int(half),
                                               int(cmax), k0, k1, out), nat._bands(nd, n))
    return out


def ncc_cost(left, right, okl, okr, dmin, nd, *, half=3, cmax=48):
    """The (rows, cols, nd) uint8 NCC cost volume of disparities ``dmin .. dmin + nd - 1`` (see the module).

    ``okl``, ``okr``: where the images' whole ``2 half + 1`` windows are valid (the valid masks eroded).
    """
    L, R, mL, mR, vL, vR, box = _moments(left, right, okl, okr, half)
    rows, cols = L.shape
    out = np.empty((rows, cols, nd), np.uint8)
    for i in range(nd):
        d = dmin + i
        Rs, mRs, vRs = _shift(R, d), _shift(mR, d), _shift(vR, d)
        cov = box(L * Rs) - mL * mRs
        den = np.sqrt(vL * vRs)
        flat = (vL < VAR_EPS) | (vRs < VAR_EPS)
        ncc = np.where(flat, 0.0, cov / np.where(flat, 1.0, den))
        c = np.rint(0.5 * cmax * (1.0 - np.clip(ncc, -1.0, 1.0)))
        c[~(okl & _shift(okr, d))] = cmax
        out[:, :, i] = c
    return out
