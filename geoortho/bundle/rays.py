"""Rays of image observations through any sensor model: their least-squares intersection and where the first one meets
the terrain (ENU metres of a block's local frame).

Each ray is traced between two heights through ``image_to_ground``, so any sensor model works.
"""

from __future__ import annotations

import numpy as np

from .adapter import SensorBlock


def _height_span(model, terrain):
    lo, hi = terrain.height_bounds_m(ellipsoid=model.ellipsoid)
    lo, hi = float(lo) - 50.0, float(hi) + 50.0
    mlo, mhi = model.height_range_m()
    lo, hi = max(lo, mlo), min(hi, mhi)
    if not hi > lo:
        lo, hi = mlo, mhi
    return lo, hi


def intersect_rays(block: SensorBlock, cameras, cam_idx, pt_idx, xy, n_points, terrain):
    """Least-squares intersection of the rays of each point's observations, ENU metres (n_points, 3).

    Returns ``(points, ok)``; ``ok`` is False where a point has fewer than two usable rays or they are nearly parallel.
    """
    frame = block.frame
    A = np.zeros((n_points, 3, 3))
    b = np.zeros((n_points, 3))
    for c in range(len(block.models)):
        sel = np.flatnonzero(cam_idx == c)
        if sel.size == 0:
            continue
        m = block.model(c, cameras[c])
        lo, hi = _height_span(m, terrain)
        l1, a1 = m.image_to_ground(xy[sel, 0], xy[sel, 1], hi)
        l2, a2 = m.image_to_ground(xy[sel, 0], xy[sel, 1], lo)
        p1 = frame.from_geodetic(l1, a1, np.full(sel.size, hi))
        p2 = frame.from_geodetic(l2, a2, np.full(sel.size, lo))
        d = p2 - p1
        nd = np.linalg.norm(d, axis=1)
        good = np.isfinite(nd) & (nd > 0)
        d[good] /= nd[good, None]
        proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        proj[~good] = 0.0
        np.add.at(A, pt_idx[sel], proj)
        np.add.at(b, pt_idx[sel], np.einsum("nij,nj->ni", proj, np.where(good[:, None], p1, 0.0)))
    ev = np.linalg.eigvalsh(A)
    ok = ev[:, 0] > 1e-6 * np.maximum(ev[:, 2], 1e-300)
    pts = np.full((n_points, 3), np.nan)
    if ok.any():
        pts[ok] = np.linalg.solve(A[ok], b[ok][:, :, None])[:, :, 0]
    return pts, ok


def on_terrain(block, cameras, cam_idx, pt_idx, xy, n_points, terrain):
    """Each point on the terrain along the ray of its first observation, ENU metres (NaN where it misses)."""
    pts = np.full((n_points, 3), np.nan)
    first = np.full(n_points, -1)
    order = np.argsort(pt_idx, kind="stable")
    uniq, start = np.unique(pt_idx[order], return_index=True)
    first[uniq] = order[start]
    for c in range(len(block.models)):
        sel = np.flatnonzero(first >= 0)
        sel = sel[cam_idx[first[sel]] == c]
        if sel.size == 0:
            continue
        o = first[sel]
        lon, lat, h = block.model(c, cameras[c]).image_to_ground_dem(xy[o, 0], xy[o, 1], terrain)
        pts[sel] = frame_points(block.frame, lon, lat, h)
    return pts


def frame_points(frame, lon, lat, h):
    return frame.from_geodetic(np.asarray(lon), np.asarray(lat), np.asarray(h))
