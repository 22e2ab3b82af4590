"""The rectifying pairs of a fundamental matrix as one family, and the pair in it that distorts the images least.

Every pair of homographies that rectifies ``F`` is any one rectifying pair ``(H1, H2)`` followed by

    A_i = [[a_i, b_i, c_i],
           [0,   e,   f  ],
           [0,   g,   1  ]]          (in normalized rectified coordinates)

per image: each image its own x scale, x shear and x offset (``a_i, b_i, c_i``), both the same y scale and offset
and the same projective part (``e, f, g``): the rows of a point depend on its row alone, and in the same way in
both images, so corresponding points stay on one row exactly (the rectified ``F`` is unchanged; Hartley 1999, Loop
and Zhang 1999 reach their pairs by choosing some of these nine numbers by closed forms). The offsets ``c_i`` and
``f`` matter with ``g``: ``c / (g y + 1)`` shears, ``f`` moves the projective centre.

:func:`minimax_rectification` searches the family for the pair whose **worst** distortion is least: every measure
of :mod:`~.measures` (the midlines' angle, the diagonals' ratio, the area, and the midlines' length ratio, each
image's) divided by the best any starting pair reaches on it, the largest of those ratios minimized (an epigraph
problem, SLSQP). A result at most 1 is no worse than any starting pair on any measure. It starts from several
independent pairs: Loop and Zhang's (:func:`~.uncalibrated.loop_zhang`) and Hartley's (:func:`hartley`, computed
here from ``F`` and the points, not OpenCV's). Constraints: the tie points' RMS row difference no larger than the
best start's, and the projective denominator ``g y + 1`` positive over both images. A pair from the search is kept
only if it is not worse than its start's objective. When no pair reaches 1 (no pair is as good as every start on
every measure), the search is run again towards each start's own measures and the result, no worse than that start
on any measure, with the least objective is taken. The frame (offsets, size) is then fitted without changing the
shape.

Pixels are GDAL's; ``[x2, y2, 1] F [x1, y1, 1]^T = 0``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

from .calibrated import RectificationError
from .uncalibrated import UncalibratedRectification, _apply, _cross, _epipoles, _framed, _outline_pts, loop_zhang

#: Floors of the targets (a start that is perfect on a measure asks no more than this of the search): the midlines'
#: angle (deg), aspect - 1, |area - 1|, |midline ratio - 1|.
FLOORS = {"orthogonality_deg": 0.01, "aspect": 1e-4, "area": 1e-3, "midline": 1e-3}
MEASURES = tuple(FLOORS)


def hartley(F, p1, p2, size1, size2) -> UncalibratedRectification:
    """Hartley's rectification (Hartley and Zisserman, algorithm 11.12.3): image 2's epipole sent to infinity along
    x by a translation, a rotation and ``G = [[1, 0, 0], [0, 1, 0], [-1/f, 0, 1]]``; image 1's matched homography
    ``H_A H_2 M`` with ``M = [e_2]_x F + e_2 v^T`` and the x-affine ``H_A`` fitted by least squares to the points'
    rectified columns. Oriented (no mirror, rows down) and framed as :func:`~.uncalibrated.loop_zhang`."""
    F = np.asarray(F, float)
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    _, e2 = _epipoles(F)
    w2, h2 = float(size2[0]), float(size2[1])
    T = np.array([[1.0, 0, -0.5 * w2], [0, 1.0, -0.5 * h2], [0, 0, 1.0]])
    te = T @ e2
    ang = math.atan2(te[1], te[0])
    R = np.array([[math.cos(ang), math.sin(ang), 0], [-math.sin(ang), math.cos(ang), 0], [0, 0, 1.0]])
    re = R @ te
    G = np.eye(3)
    if abs(re[2]) > 1e-12 * abs(re[0]):
        G[2, 0] = -re[2] / re[0]
    H2 = G @ R @ T
    M = _cross(e2) @ F + np.outer(e2, np.ones(3))
    if abs(np.linalg.det(M)) < 1e-12 * np.linalg.norm(M) ** 3:
        raise RectificationError("Hartley's rectification: M is singular")
    H0 = H2 @ M
    q1, _ = _apply(H0, p1)
    q2, _ = _apply(H2, p2)
    (a, b, c), *_ = np.linalg.lstsq(np.column_stack([q1, np.ones(len(q1))]), q2[:, 0], rcond=None)
    H1 = np.array([[a, b, c], [0, 1.0, 0], [0, 0, 1.0]]) @ H0
    H1, H2 = _oriented(H1, H2, size1, size2)
    return _framed(F, H1, H2, size1, size2, 4.0)


def _jacobian_det(H, size):
    c = np.array([0.5 * size[0], 0.5 * size[1], 1.0])
    q = H @ c
    J = (H[:2, :2] * q[2] - np.outer(q[:2], H[2, :2])) / q[2] ** 2
    return float(np.linalg.det(J)), float(J[1, 1])


def _oriented(H1, H2, size1, size2):
    """Rows running down in image 1 (both images' rows flipped together if not), then no image mirrored."""
    if _jacobian_det(H1, size1)[1] < 0:
        H1, H2 = np.diag([1.0, -1.0, 1.0]) @ H1, np.diag([1.0, -1.0, 1.0]) @ H2
    out = []
    for H, size in ((H1, size1), (H2, size2)):
        out.append(np.diag([-1.0, 1.0, 1.0]) @ H if _jacobian_det(H, size)[0] < 0 else H)
    return out[0], out[1]


def _signed(H, size):
    """The signed distortions of one image under ``H``: midlines' angle off 90 deg (rad), log diagonals' ratio,
    log area ratio, log midline ratio."""
    w, h = float(size[0]), float(size[1])
    pts = np.vstack([[[0, 0], [w, 0], [w, h], [0, h]], [[0.5 * w, 0], [w, 0.5 * h], [0.5 * w, h], [0, 0.5 * h]],
                     _outline_pts(w, h)])
    q, _ = _apply(H, pts)
    qc, qm, qe = q[:4], q[4:8], q[8:]
    x, y = qm[1] - qm[3], qm[2] - qm[0]
    nx, ny = np.linalg.norm(x), np.linalg.norm(y)
    ang = math.asin(max(-1.0, min(1.0, float(x @ y) / (nx * ny))))
    asp = math.log(np.linalg.norm(qc[2] - qc[0]) / np.linalg.norm(qc[3] - qc[1]))
    area = 0.5 * (float(np.dot(qe[:, 0], np.roll(qe[:, 1], -1)) - np.dot(qe[:, 1], np.roll(qe[:, 0], -1))))
    return np.array([ang, asp, math.log(max(area, 1e-12) / (w * h)), math.log(nx / ny / (w / h))])


def _targets(values):
    """Per measure, the best |value| of the starts, floored (in the signed units of :func:`_signed`)."""
    floors = np.array([math.radians(FLOORS["orthogonality_deg"]), math.log1p(FLOORS["aspect"]),
                       math.log1p(FLOORS["area"]), math.log1p(FLOORS["midline"])])
    best = np.min([np.abs(v).max(axis=0) for v in values], axis=0)
    return np.maximum(best, floors)


class _Family:
    """The family around one rectifying pair, in normalized rectified coordinates."""

    def __init__(self, rect: UncalibratedRectification, sizes, p1, p2):
        wd, ht = rect.size
        s = 0.5 * (wd + ht)
        self.N = np.array([[1.0 / s, 0, -0.5 * wd / s], [0, 1.0 / s, -0.5 * ht / s], [0, 0, 1.0]])
        self.Ni = np.linalg.inv(self.N)
        self.H, self.sizes, self.p = rect.H, sizes, (p1, p2)
        # the rectified rows of both outlines (normalized): the projective part's denominator g y + 1 is kept > 0
        self.yn = np.concatenate([_apply(self.N @ H, _outline_pts(*sz))[0][:, 1] for H, sz in zip(rect.H, sizes)])

    def pair(self, th):
        a1, b1, c1, a2, b2, c2, e, f, g = th
        out = []
        for a, b, c, H in ((a1, b1, c1, self.H[0]), (a2, b2, c2, self.H[1])):
            A = np.array([[math.exp(a), b, c], [0, math.exp(e), f], [0, g, 1.0]])
            out.append(self.Ni @ A @ self.N @ H)
        return out

    def signed(self, th):
        vals = [_signed(H, s) for H, s in zip(self.pair(th), self.sizes)]
        return np.array(vals), float(np.min(th[8] * self.yn + 1.0))

    def rms_vertical(self, th):
        """RMS rectified row difference of the tie points (the points' noise times the rows' scale)."""
        v = [_apply(H, p)[0][:, 1] for H, p in zip(self.pair(th), self.p)]
        return float(np.sqrt(np.mean((v[0] - v[1]) ** 2)))


def _search(fam: _Family, tau, rms_max, max_iter):
    th0 = np.zeros(9)
    v0, _ = fam.signed(th0)
    t0 = float(np.max(np.abs(v0) / tau))

    def cons(z):
        v, wmin = fam.signed(z[:9])
        r = (v / tau).ravel()
        return np.concatenate([z[9] - r, z[9] + r, [wmin - 0.25, 1.0 - fam.rms_vertical(z[:9]) / rms_max]])

    bounds = [(-1.5, 1.5)] * 9 + [(0.0, None)]
    res = minimize(lambda z: z[9], np.append(th0, t0), jac=lambda z: np.eye(10)[9], method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": cons}], options={"maxiter": max_iter, "ftol": 1e-10})
    th = res.x[:9] if np.all(np.isfinite(res.x)) else th0
    v, wmin = fam.signed(th)
    t = float(np.max(np.abs(v) / tau))
    if not (wmin > 0 and t <= t0 and fam.rms_vertical(th) <= rms_max * (1 + 1e-6)):
        return th0, t0
    return th, t


def _reframe(F, H1, H2, size1, size2, max_area_ratio):
    """A common vertical shift, each image its own horizontal shift (the shape kept: no scale)."""
    outs = [_apply(H, _outline_pts(*s))[0] for H, s in ((H1, size1), (H2, size2))]
    ymin = min(float(q[:, 1].min()) for q in outs)
    ymax = max(float(q[:, 1].max()) for q in outs)
    widths = [float(q[:, 0].max() - q[:, 0].min()) for q in outs]
    width, height = int(math.ceil(max(widths))), int(math.ceil(ymax - ymin))
    if width * height > max_area_ratio * 0.5 * (size1[0] * size1[1] + size2[0] * size2[1]):
        raise RectificationError(f"the rectified images would be {width} x {height} px: too distorted")
    Hs = [np.array([[1.0, 0, -float(q[:, 0].min()) + 0.5 * (width - wd)], [0, 1.0, -ymin], [0, 0, 1.0]]) @ H
          for H, q, wd in zip((H1, H2), outs, widths)]
    return UncalibratedRectification((Hs[0], Hs[1]), F, (width, height))


def minimax_rectification(F, p1, p2, size1, size2, *, max_iter: int = 200, max_area_ratio: float = 4.0):
    """The least-distorting rectifying pair of ``F`` (see the module docstring), from Loop and Zhang's and Hartley's
    pairs (``p1``, ``p2``: the inlier tie points, for Hartley's x-affine fit and the rows' RMS constraint).

    Returns ``(rect, info)``: an :class:`~.uncalibrated.UncalibratedRectification` and ``info``: each start's
    objective before and after the search, the objective reached (``objective <= 1``: no worse than every start on
    every measure), the start it came from and the starts it is no worse than on every measure (``dominates``)."""
    F = np.asarray(F, float)
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    sizes = (tuple(size1), tuple(size2))
    starts = {"loop_zhang": loop_zhang(F, size1, size2, max_area_ratio=max_area_ratio)}
    try:
        starts["hartley"] = hartley(F, p1, p2, size1, size2)
    except RectificationError:
        pass
    fams = {k: _Family(r, sizes, p1, p2) for k, r in starts.items()}
    measured = {k: f.signed(np.zeros(9))[0] for k, f in fams.items()}
    tau = _targets(list(measured.values()))
    rms_max = min(f.rms_vertical(np.zeros(9)) for f in fams.values())
    info, found = {"starts": {}}, []
    for name, fam in fams.items():  # towards the best of all starts on each measure
        th, t = _search(fam, tau, rms_max, max_iter)
        info["starts"][name] = {"objective_start": float(np.max(np.abs(measured[name]) / tau)), "objective": t}
        found.append((t, name, fam, th))
    if min(f[0] for f in found) > 1.0:  # no pair is as good as every start on every measure: as good as one
        found = []
        for name, fam in fams.items():
            th, _ = _search(fam, _targets([measured[name]]), rms_max, max_iter)
            found.append((float(np.max(np.abs(fam.signed(th)[0]) / tau)), name, fam, th))
    t, name, fam, th = min(found, key=lambda f: f[0])
    v = np.abs(fam.signed(th)[0]).max(axis=0)
    floors = _targets([np.zeros(4)])
    info.update({"objective": t, "from": name,
                 "dominates": [k for k, m in measured.items() if np.all(v <= np.maximum(np.abs(m).max(axis=0),
                                                                                     floors) * (1 + 1e-6))]})
    return _reframe(F, *fam.pair(th), size1, size2, max_area_ratio), info
