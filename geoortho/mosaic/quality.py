"""Mosaic quality along the seams.

- :func:`seam_mismatch`: the geometric mismatch of the two images on either side of a seam, as ASPRS's 2014
  positional accuracy standard asks for seamlines: at points sampled along every seam, the shift that best
  registers one image's window on the other's (phase correlation, sub-pixel), in ground units.
- :func:`seam_visibility`: the radiometric step across seams: at each seam edge, the difference between the
  mosaic's local mean on one side and on the other (means over the pixels of each side within ``radius_px``).
  Texture alone gives a small step; an unbalanced or unblended seam gives a large one.
- :func:`effective_labels`: for a mosaic made by another tool, the source each pixel most resembles, so its seam
  visibility can be measured the same way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np

from . import filters  # scipy.ndimage's values, without importing SciPy


@dataclass(frozen=True)
class Mismatch:
    """Seam mismatch at sampled seam points.

    Attributes
    ----------
    x, y : ndarray
        Seam point (mosaic CRS units).
    pair : ndarray, int, (n, 2)
        Labels on the two sides.
    dx_m, dy_m : ndarray
        Shift of the second image relative to the first, ground units (x east, y north).
    response : ndarray
        Phase-correlation peak strength (0..1); low values mean the window had too little texture.
    limit_m : float
        Largest shift a window can measure (a quarter of the window); points beyond it are counted, not averaged.
    """

    x: np.ndarray
    y: np.ndarray
    pair: np.ndarray
    dx_m: np.ndarray
    dy_m: np.ndarray
    response: np.ndarray
    limit_m: float = np.inf

    def summary(self, min_response: float = 0.1) -> dict:
        d = np.hypot(self.dx_m, self.dy_m)
        ok = self.response >= min_response
        beyond = int((ok & (d > self.limit_m)).sum())
        d = d[ok & (d <= self.limit_m)]
        if d.size == 0:
            return {"points": 0, "beyond_limit": beyond}
        return {"points": int(d.size), "rms_m": float(np.sqrt(np.mean(d ** 2))), "median_m": float(np.median(d)),
                "p95_m": float(np.percentile(d, 95)), "max_m": float(d.max()), "beyond_limit": beyond,
                "limit_m": float(self.limit_m)}


def seam_points(labels: np.ndarray, step_px: int):
    """Seam pixels (row, col) and the label pairs across them, about one every ``step_px`` pixels of seam."""
    r, c, pa, pb = _seam_edges(labels)
    p = np.stack([pa, pb], axis=1)
    if r.size == 0:
        return r, c, p.reshape(0, 2)
    key = np.stack([r // step_px, c // step_px, np.minimum(p[:, 0], p[:, 1]), np.maximum(p[:, 0], p[:, 1])], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    return r[first], c[first], p[first]


def seam_mismatch(read_window, labels: np.ndarray, transform, *, window_px: int = 64, step_px: int = 48,
                  max_points: int = 300, label_factor: int = 1) -> Mismatch:
    """Geometric mismatch along seams by phase correlation in windows.

    Parameters
    ----------
    read_window : callable
        ``read_window(label, row0, col0, size) -> (data (bands, size, size), valid)`` on the mosaic grid.
    labels : ndarray, int, (rows, cols)
        Seam labels on a grid ``label_factor`` times coarser than the mosaic grid.
    transform : affine.Affine
        The mosaic grid's transform (ground units per pixel give the result's units).
    window_px : int
        Correlation window, mosaic pixels.
    """
    r, c, p = seam_points(labels, max(1, step_px // label_factor))
    if r.size > max_points:
        k = np.linspace(0, r.size - 1, max_points).astype(int)
        r, c, p = r[k], c[k], p[k]
    win = np.float32(cv2.createHanningWindow((window_px, window_px), cv2.CV_32F))
    out = {k: [] for k in ("x", "y", "pair", "dx", "dy", "resp")}
    for rr, cc, (a, b) in zip(r, c, p):
        r0 = int((rr + 0.5) * label_factor) - window_px // 2
        c0 = int((cc + 0.5) * label_factor) - window_px // 2
        da, va = read_window(int(a), r0, c0, window_px)
        db, vb = read_window(int(b), r0, c0, window_px)
        if not (va.all() and vb.all()):
            continue
        ia = da.mean(axis=0).astype(np.float32)
        ib = db.mean(axis=0).astype(np.float32)
        if ia.std() == 0 or ib.std() == 0:
            continue
        ia = (ia - ia.mean()) / ia.std()
        ib = (ib - ib.mean()) / ib.std()
        (sx, sy), resp = cv2.phaseCorrelate(ia, ib, win)
        for _ in range(2):  # refine: undo the estimate, measure what is left (phase correlation is biased low)
            back = np.float32([[1, 0, -sx], [0, 1, -sy]])
            ib2 = cv2.warpAffine(ib, back, (window_px, window_px), flags=cv2.INTER_CUBIC,
                                 borderMode=cv2.BORDER_REFLECT)
            (ex, ey), resp = cv2.phaseCorrelate(ia, ib2, win)
            sx, sy = sx + ex, sy + ey
        x = transform.c + transform.a * (c0 + window_px / 2)
        y = transform.f + transform.e * (r0 + window_px / 2)
        out["x"].append(x)
        out["y"].append(y)
        out["pair"].append((a, b))
        out["dx"].append(sx * transform.a)
        out["dy"].append(sy * transform.e)
        out["resp"].append(resp)
    f = lambda k: np.asarray(out[k], np.float64)  # noqa: E731
    limit = window_px / 4 * max(abs(transform.a), abs(transform.e))
    return Mismatch(f("x"), f("y"), np.asarray(out["pair"], np.int64).reshape(-1, 2), f("dx"), f("dy"), f("resp"),
                    limit)


def _seam_edges(lab):
    """Every pair of 4-neighbour pixels with different valid labels: (row, col) of the first and both labels."""
    rows, cols, pa, pb = [], [], [], []
    for dr, dc in ((0, 1), (1, 0)):
        a = lab[: lab.shape[0] - dr, : lab.shape[1] - dc]
        b = lab[dr:, dc:]
        m = (a != b) & (a >= 0) & (b >= 0)
        rr, cc = np.nonzero(m)
        rows.append(rr)
        cols.append(cc)
        pa.append(a[rr, cc])
        pb.append(b[rr, cc])
    return tuple(map(np.concatenate, (rows, cols, pa, pb)))


def _side_mean(x, side, size):
    """Mean of ``x`` (bands, rows, cols) over the pixels of ``side`` within a box; NaN where none."""
    w = filters.uniform_filter(side.astype(np.float64), size)
    s = np.stack([filters.uniform_filter(np.where(side, band, 0.0), size) for band in x])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(w > 1e-9, s / w, np.nan)


def _boxes(lab: np.ndarray) -> dict:
    """``label -> (row slice, column slice)``: the bounding box of every label >= 0 of ``lab`` (what
    ``scipy.ndimage.find_objects(lab + 1)`` gives, by label)."""
    flat = np.flatnonzero(lab.ravel() >= 0)
    if flat.size == 0:
        return {}
    labs = lab.ravel()[flat]
    r, c = np.divmod(flat, lab.shape[1])
    n = int(labs.max()) + 1
    lo = np.full((2, n), np.iinfo(np.int64).max, np.int64)
    hi = np.full((2, n), -1, np.int64)
    for k, v in enumerate((r, c)):
        np.minimum.at(lo[k], labs, v)
        np.maximum.at(hi[k], labs, v)
    return {i: (slice(int(lo[0, i]), int(hi[0, i]) + 1), slice(int(lo[1, i]), int(hi[1, i]) + 1))
            for i in range(n) if hi[0, i] >= 0}


def seam_steps(mosaic: np.ndarray, valid: np.ndarray, labels: np.ndarray, radius_px: int = 3,
               reference=None) -> np.ndarray:
    """Radiometric step at every seam edge, in excess of the scene's own, averaged over bands.

    At a seam edge between sides A (label a) and B (label b), the step is the difference of the mosaic's local
    means over A and over B (box of ``2 radius_px + 1``). The scene's own step across the same line is removed:

    - ``reference`` an array (bands, rows, cols), e.g. a truth ortho: its own step;
    - ``reference`` a dict ``label -> (data, valid)`` of the source images: the mean of images a's and b's own
      steps (each image measured on both sides). A hard seam between two images whose levels differ by ``k``
      then shows a step of ``k`` whatever the texture; a seamless mosaic shows about 0;
    - ``None``: nothing is removed (texture adds to the figure).

    Returns
    -------
    ndarray, float64
        One value per seam edge (NaN where a reference image is missing on a side), in the mosaic's units.
    """
    m = np.asarray(mosaic)
    if m.ndim == 2:
        m = m[None]
    size = 2 * int(radius_px) + 1
    lab = np.where(valid, labels, -1)
    rr, cc, pa, pb = _seam_edges(lab)
    if rr.size == 0:
        return np.zeros(0)
    ref_arr = None if reference is None or isinstance(reference, dict) else np.asarray(reference)
    if ref_arr is not None and ref_arr.ndim == 2:
        ref_arr = ref_arr[None]
    nb = m.shape[0]
    step = np.zeros((nb, rr.size))
    # Each label's side means on its own bounding box grown by radius + 1 (every edge it is on lies within one
    # pixel of it; the boxes around those edges stay inside), sampled at its edges: memory is one label's box at a
    # time, not a grid per label.
    objects = _boxes(lab)
    for i in np.unique(np.r_[pa, pb]):
        sl = tuple(slice(max(0, a.start - radius_px - 1), min(n, a.stop + radius_px + 1))
                   for a, n in zip(objects[i], lab.shape))
        side = lab[sl] == i
        ea, eb = np.flatnonzero(pa == i), np.flatnonzero(pb == i)
        e = np.r_[ea, eb]
        sign = np.r_[np.ones(ea.size), -np.ones(eb.size)]  # i's side is A (first pixel's) or B
        y, x = rr[e] - sl[0].start, cc[e] - sl[1].start

        def at(img, where):
            return _side_mean(np.asarray(img[(slice(None),) + sl], np.float64), where, size)[:, y, x]

        step[:, e] += sign * at(m, side)
        if ref_arr is not None:
            step[:, e] -= sign * at(ref_arr, side)
        elif reference is not None:
            # the mean of both images' own steps: on side i, images i and the partner of each edge
            partner = np.r_[pb[ea], pa[eb]]
            own = np.full((nb, e.size), np.nan)
            if i in reference:
                d, v = reference[i]
                own = at(d, side & v[sl])
                for k in np.unique(partner):
                    sel = partner == k
                    if k in reference:
                        dk, vk = reference[k]
                        own[:, sel] += at(dk, side & vk[sl])[:, sel]
                    else:
                        own[:, sel] = np.nan
            step[:, e] -= sign * 0.5 * own
    return np.abs(step).mean(axis=0)


def seam_visibility(mosaic, valid, labels, radius_px: int = 3, reference=None) -> dict:
    """Summary of :func:`seam_steps`: mean, median and 95th percentile, and the number of seam edges measured."""
    s = seam_steps(mosaic, valid, labels, radius_px, reference)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return {"edges": 0, "mean": 0.0, "median": 0.0, "p95": 0.0}
    return {"edges": int(s.size), "mean": float(s.mean()), "median": float(np.median(s)),
            "p95": float(np.percentile(s, 95))}


def fitted_sources(mosaic: np.ndarray, valid: np.ndarray, images: dict, *, max_samples: int = 200_000) -> dict:
    """The sources, each mapped by the gain and offset (per band) that best fit it to the mosaic.

    A mosaic made by another tool may have balanced its sources differently; fitted sources let
    :func:`effective_labels` and :func:`seam_visibility` judge it against its own radiometry, not the raw inputs'.
    """
    m = np.asarray(mosaic, np.float64)
    out = {}
    rng = np.random.default_rng(0)
    for i, (d, v) in images.items():
        sel = np.flatnonzero((v & valid).ravel())
        if sel.size > max_samples:
            sel = rng.choice(sel, max_samples, replace=False)
        d = np.asarray(d, np.float64)
        fit = np.empty_like(d)
        for b in range(d.shape[0]):
            x = d[b].ravel()[sel]
            y = m[b].ravel()[sel]
            if sel.size < 2 or np.ptp(x) == 0:
                g, o = 1.0, 0.0
            else:
                g, o = np.polyfit(x, y, 1)
            fit[b] = g * d[b] + o
        out[i] = (fit.astype(np.float32), v)
    return out


def effective_labels(mosaic: np.ndarray, images: dict, *, smooth_px: int = 7) -> np.ndarray:
    """For each pixel, the source whose (locally averaged) values are nearest the mosaic's.

    Parameters
    ----------
    mosaic : ndarray, (bands, rows, cols)
    images : dict
        ``label -> (data, valid)`` on the mosaic's grid.

    Returns
    -------
    ndarray, int32
        -1 where no source is valid.
    """
    m = np.asarray(mosaic, np.float32)
    best = np.full(m.shape[1:], np.inf, np.float32)
    lab = np.full(m.shape[1:], -1, np.int32)
    for i, (d, v) in images.items():
        diff = np.abs(np.asarray(d, np.float32) - m).mean(axis=0)
        diff = filters.uniform_filter(diff, smooth_px)
        diff[~v] = np.inf
        better = diff < best
        best[better] = diff[better]
        lab[better] = i
    from scipy import ndimage  # for other tools' mosaics (benchmarks), not the mosaic's own path

    return ndimage.median_filter(lab, size=3)


def sole_source(labels: np.ndarray, layers, paths, preference: str) -> dict | None:
    """When one input supplies every pixel of a mosaic of several: which, and why (else None).

    Parameters
    ----------
    labels : ndarray, int
        The seam grid's labels (source index, -1 where none).
    layers : list of seams.Layer
        The sources on the seam grid (validity and nadir preference).
    paths : sequence of str
        Input paths, by source index.
    preference : str
        What the nadir preference was computed from (for the message).

    Returns
    -------
    dict or None
        ``index``, ``path``, ``covered`` (for every other input, the fraction of its valid pixels that the chosen
        one is valid at too), ``preferred`` (``"strictly"``, ``"tied"`` or ``"mixed"``: how its nadir preference
        compares with the others' where they overlap) and ``why`` (one sentence).
    """
    used = np.unique(labels[labels >= 0])
    if len(layers) < 2 or used.size != 1:
        return None
    w = int(used[0])
    by_index = {ly.index: ly for ly in layers}
    win = by_index[w]
    shape = labels.shape
    mine_valid = np.zeros(shape, bool)
    mine_valid[win.slices()] = win.valid
    mine_cost = np.full(shape, np.inf, np.float32)
    mine_cost[win.slices()] = np.where(win.valid, win.nadir, np.inf) if win.nadir is not None else 0.0
    covered, strict, tied = {}, True, True
    for ly in layers:
        if ly.index == w:
            continue
        v = np.zeros(shape, bool)
        v[ly.slices()] = ly.valid
        covered[paths[ly.index]] = round(float((v & mine_valid).sum() / max(v.sum(), 1)), 4)
        if ly.nadir is not None:
            cost = np.full(shape, np.inf, np.float32)
            cost[ly.slices()] = ly.nadir
            both = v & mine_valid
            strict &= bool(np.all(mine_cost[both] < cost[both] - 1e-6))
            tied &= bool(np.allclose(mine_cost[both], cost[both], atol=1e-6))
    preferred = "strictly" if strict else ("tied" if tied else "mixed")
    reason = {"strictly": f"it is the more nadir everywhere they overlap ({preference})",
              "tied": f"the nadir preference ({preference}) is equal everywhere, as their footprints are the same, "
                      "and ties go to the first input",
              "mixed": f"the seam optimisation kept it everywhere ({preference})"}[preferred]
    share = ", ".join(f"{os.path.basename(p)} {100 * c:.0f} %" for p, c in covered.items())
    why = (f"{os.path.basename(paths[w])} supplies every pixel: it is valid wherever the other orthos are "
           f"(their valid pixels it covers: {share}) and {reason}; no seams, so no seam figures.")
    if preferred == "tied":
        why += " To choose between orthos of one footprint give --model (their view angles); to mosaic them, " \
               "orthorectify each onto its own part of the grid (--bounds)."
    return {"index": w, "path": paths[w], "covered": covered, "preferred": preferred, "why": why}
