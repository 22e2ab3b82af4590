"""Least-squares matching (Gruen 1985): tie points refined to a few hundredths of a pixel, with their precision.

For each point, a square template of image 1 (whole pixels, centred on the pixel nearest the point: the template
is not interpolated) is matched to image 2 through an affine geometry and a linear radiometry,

    T(d) = r0 + r1 * I2(c + A d)        d = the template's pixel offsets,

solved by Gauss-Newton on the grey values (image 2 and its gradients sampled by cubic splines at the exact
positions). ``A`` is either free (the 2-D affine LSM: eight unknowns) or, given the direction ``m`` of image 2's
epipolar lines, ``A = A0 + m w^T``: the start's affine ``A0`` (the pair's local affine geometry) changed only along
the epipolar lines (six unknowns). The second is the epipolar pair's exact local model (relief moves a point along
its epipolar line only), so a slope or a depth edge inside the template cannot pull the match across the lines,
which is what a vertical-disparity check measures. ``along_degree=2`` lets the displacement along the lines be a
quadratic function of the template's offsets (three more unknowns): relief that is not a plane inside the template
(a ridge, a bush) moves its pixels along the lines by more than an affine, and what the affine cannot take leaks
across the lines through the texture's diagonal structure.

The precision of ``c`` is the least-squares one, ``sigma0^2 (J^T J)^-1`` (``sigma0``: the residuals' standard
deviation, grey values); it ignores the noise's spatial correlation, so callers scale it by the spread actually
observed (:func:`robust_mean`). A point is rejected (``ok`` False) when the iteration does not converge, it moves
more than ``max_shift_px`` from its start, ``A`` scales areas by more than 2 or less than 1/2 against the start,
the final correlation is below ``min_ncc``, its standard error exceeds ``max_sigma_px``, or either window has no
texture or leaves the image.

Positions are GDAL pixel coordinates ``(col, row)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LSMResult:
    """Refined matches: ``xy1`` (image 1, the template centres: whole pixel centres), ``xy2`` (image 2), ``cov2``
    (n, 2, 2) covariance of ``xy2`` (px^2), ``ncc`` (final correlation), ``sigma0`` (residual std, grey values),
    ``ok`` (passed the tests of the module docstring)."""

    xy1: np.ndarray
    xy2: np.ndarray
    cov2: np.ndarray
    ncc: np.ndarray
    sigma0: np.ndarray
    ok: np.ndarray


def _spline(img):
    from scipy import ndimage

    return ndimage.spline_filter(img, order=3)


def _sample(coef, x, y):
    """Cubic-spline samples at GDAL pixel positions (``coef``: the image's spline coefficients); NaN within 2 px of
    the edges or where the image has no pixels."""
    from scipy import ndimage

    xi, yi = x - 0.5, y - 0.5
    rows, cols = coef.shape
    out = ndimage.map_coordinates(coef, [yi.ravel(), xi.ravel()], order=3, prefilter=False, mode="nearest")
    out = out.reshape(x.shape)
    out[(xi < 2) | (yi < 2) | (xi > cols - 3) | (yi > rows - 3) | ~np.isfinite(out)] = np.nan
    return out


def lsm_refine(image1, image2, xy1, xy2, *, jacobian=None, along=None, half_size: int = 10, max_iter: int = 20,
               tol_px: float = 1e-3, max_shift_px: float = 1.5, min_ncc: float = 0.8,
               max_sigma_px: float = 0.1, chunk: int = 256, along_degree: int = 1) -> LSMResult:
    """Least-squares matching of points ``xy1`` (image 1) started at ``xy2`` (image 2); see the module docstring.

    Parameters
    ----------
    image1, image2 : ndarray (rows, cols)
        Single-band images, any numeric dtype; NaN where there are no pixels.
    xy1, xy2 : ndarray (n, 2)
        Matched positions (GDAL pixels). ``xy1`` is moved to its nearest pixel centre and ``xy2`` with it (through
        ``jacobian``).
    jacobian : ndarray (2, 2) or (n, 2, 2), optional
        The local affine ``d(xy2) / d(xy1)`` to start from (default: identity).
    along : ndarray (2,) or (n, 2), optional
        Image 2's epipolar direction: ``A`` then changes along it only (six unknowns instead of eight).
    half_size : int
        Template of ``2 half_size + 1`` pixels square.
    along_degree : int
        With ``along``: 1, the displacement along the epipolar direction affine in the template's offsets; 2, a
        quadratic (see the module docstring).
    """
    a = np.asarray(image1, np.float64)
    b = np.asarray(image2, np.float64)
    bad = ~np.isfinite(b)
    b0 = np.where(bad, 0.0, b)
    gy2, gx2 = np.gradient(b0)
    coefs = [_spline(g) for g in (b0, gx2, gy2)]
    if bad.any():
        for c in coefs:
            c[bad] = np.nan
    xy1 = np.asarray(xy1, float).reshape(-1, 2)
    n = xy1.shape[0]
    J0 = np.broadcast_to(np.eye(2) if jacobian is None else np.asarray(jacobian, float), (n, 2, 2))
    m = None if along is None else np.broadcast_to(np.asarray(along, float), (n, 2))
    c1 = np.floor(xy1) + 0.5
    start = np.asarray(xy2, float).reshape(-1, 2) + np.einsum("nij,nj->ni", J0, c1 - xy1)
    if n == 0:
        return LSMResult(c1, start, np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0), np.zeros(0, bool))
    quad = m is not None and along_degree >= 2
    out = [_refine_chunk(a, coefs, c1[s:s + chunk], start[s:s + chunk], J0[s:s + chunk],
                         None if m is None else m[s:s + chunk], half_size, max_iter, tol_px, quad)
           for s in range(0, n, chunk)]
    xy, cov, ncc, s0, conv, A = (np.concatenate([o[i] for o in out]) for i in range(6))
    sig = np.sqrt(np.maximum(cov[:, 0, 0], cov[:, 1, 1]))
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.abs(np.linalg.det(A) / np.linalg.det(J0))
        ok = (conv & (np.hypot(*(xy - start).T) <= max_shift_px) & (scale > 0.5) & (scale < 2.0)
              & (ncc >= min_ncc) & (sig <= max_sigma_px))
    return LSMResult(c1, xy, cov, ncc, s0, ok)


def _templates(a, c1, d):
    ii = (np.floor(c1[:, 1])[:, None] + d[:, 1]).astype(int)
    jj = (np.floor(c1[:, 0])[:, None] + d[:, 0]).astype(int)
    inside = (ii.min(axis=1) >= 0) & (ii.max(axis=1) < a.shape[0]) & (jj.min(axis=1) >= 0) & \
        (jj.max(axis=1) < a.shape[1])
    T = np.full((c1.shape[0], d.shape[0]), np.nan)
    T[inside] = a[ii[inside], jj[inside]]
    with np.errstate(invalid="ignore"):
        usable = np.all(np.isfinite(T), axis=1) & (np.nan_to_num(T.std(axis=1)) > 0)
    return T, usable


def _quadratic(dn):
    """The template's normalized offsets' second-order monomials (N, 3): x^2, x y, y^2."""
    return np.stack([dn[:, 0] ** 2, dn[:, 0] * dn[:, 1], dn[:, 1] ** 2], axis=1)


def _columns(I2, gx, gy, dn, r1, m, quad=False):
    """d(model) / d(unknowns) for every template pixel of every point: (n, N, 8) for a free ``A``
    (cx, cy, A's four entries, r0, r1) or (n, N, 6) along ``m`` (cx, cy, w0, w1, r0, r1), (n, N, 9) with ``quad``
    (cx, cy, w0, w1, q0, q1, q2, r0, r1)."""
    n, N = I2.shape
    ex, ey = r1[:, None] * gx, r1[:, None] * gy
    if m is None:
        cols = [ex, ey, ex * dn[:, 0], ex * dn[:, 1], ey * dn[:, 0], ey * dn[:, 1]]
    else:
        em = ex * m[:, 0, None] + ey * m[:, 1, None]
        cols = [ex, ey, em * dn[:, 0], em * dn[:, 1]]
        if quad:
            cols += [em * q for q in _quadratic(dn).T]
    return np.stack(cols + [np.ones((n, N)), I2], axis=-1)


def _refine_chunk(a, coefs, c1, c2, J0, m, h, max_iter, tol_px, quad=False):
    n = c1.shape[0]
    off = np.arange(-h, h + 1, dtype=np.float64)
    dy, dx = np.meshgrid(off, off, indexing="ij")
    d = np.column_stack([dx.ravel(), dy.ravel()])
    T, active = _templates(a, c1, d)
    dn = d / h  # normalized offsets: the affine's entries scaled by h
    c, An = c2.copy(), (J0 * h).copy()
    r0, r1 = np.zeros(n), np.ones(n)
    q2 = _quadratic(dn) if quad else None
    Q = np.zeros((n, 3))  # the quadratic's coefficients (along m, in px)
    conv = np.zeros(n, bool)
    cov = np.full((n, 2, 2), np.nan)
    ncc, s0 = np.full(n, np.nan), np.full(n, np.nan)
    for it in range(max_iter + 1):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        pos = c[idx, None, :] + dn @ An[idx].transpose(0, 2, 1)
        if quad:
            pos = pos + (Q[idx] @ q2.T)[..., None] * m[idx][:, None, :]
        I2, gx, gy = (_sample(k, pos[..., 0], pos[..., 1]) for k in coefs)
        bad = ~np.all(np.isfinite(I2) & np.isfinite(gx) & np.isfinite(gy), axis=1)
        bad[~bad] = np.ptp(I2[~bad], axis=1) <= 1e-9 * np.abs(I2[~bad]).max(axis=1).clip(1.0)  # no texture
        active[idx[bad]] = False
        idx, I2, gx, gy = idx[~bad], I2[~bad], gx[~bad], gy[~bad]
        if it == 0:  # the radiometry's start: the template's mean and spread
            r1[idx] = T[idx].std(axis=1) / np.maximum(I2.std(axis=1), 1e-12)
            r0[idx] = T[idx].mean(axis=1) - r1[idx] * I2.mean(axis=1)
        J = _columns(I2, gx, gy, dn, r1[idx], None if m is None else m[idx], quad)
        model = r0[idx, None] + r1[idx, None] * I2
        r = T[idx] - model
        Jt = J.transpose(0, 2, 1)
        N = Jt @ J
        with np.errstate(invalid="ignore", divide="ignore"):
            N_inv = np.linalg.pinv(N)
        step = (N_inv @ (Jt @ r[..., None]))[..., 0]
        done = np.hypot(step[:, 0], step[:, 1]) < tol_px
        fin = idx[done]  # converged: the precision from this last linearization
        if fin.size:
            s2 = (r[done] ** 2).sum(axis=1) / max(1, T.shape[1] - J.shape[2])
            cov[fin] = s2[:, None, None] * N_inv[done][:, :2, :2]
            s0[fin] = np.sqrt(s2)
            tc = T[fin] - T[fin].mean(axis=1, keepdims=True)
            mc = model[done] - model[done].mean(axis=1, keepdims=True)
            ncc[fin] = (tc * mc).sum(axis=1) / np.sqrt((tc * tc).sum(axis=1) * (mc * mc).sum(axis=1))
            conv[fin], active[fin] = True, False
        go, st = idx[~done], step[~done]
        c[go] += st[:, :2]
        if m is None:
            An[go] += st[:, 2:6].reshape(-1, 2, 2)
        else:
            An[go] += m[go][:, :, None] * st[:, None, 2:4]
            if quad:
                Q[go] += st[:, 4:7]
        r0[go] += st[:, -2]
        r1[go] += st[:, -1]
    return c, cov, ncc, s0, conv, An / h


def robust_mean(values, sigmas, *, k: float = 3.0, max_rounds: int = 10):
    """The weighted mean of ``values`` (weights ``1 / sigma^2``) after an outlier test, its standard error, and the
    inlier mask.

    ``sigmas`` (the points' formal precisions) are first scaled by the factor the spread of the values around their
    median asks for (the median of ``|v - median| / sigma`` over its normal value 0.6745: formal precisions are
    optimistic); a value more than ``k`` scaled sigmas from the weighted mean is an outlier; repeated until no
    change. Returns ``(mean, standard_error, inliers, scale)``."""
    v, s = np.asarray(values, float), np.asarray(sigmas, float)
    keep = np.isfinite(v) & np.isfinite(s) & (s > 0)
    mean, scale = float(np.median(v[keep])) if keep.any() else float("nan"), 1.0
    for _ in range(max_rounds):
        if keep.sum() < 3:
            break
        scale = max(1.0, float(np.median(np.abs(v[keep] - mean) / s[keep])) / 0.6745)
        w = 1.0 / (scale * s[keep]) ** 2
        mean = float((w * v[keep]).sum() / w.sum())
        new = np.isfinite(v) & np.isfinite(s) & (s > 0) & (np.abs(v - mean) <= k * scale * s)
        if np.array_equal(new, keep):
            break
        keep = new
    w = 1.0 / (scale * s[keep]) ** 2
    return mean, (float(1.0 / np.sqrt(w.sum())) if keep.any() else float("nan")), keep, scale
