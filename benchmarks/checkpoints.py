"""Check points for the block benchmark, one code path for every tool (numpy only).

A tool's cameras are given as rays: for each image observation of a check point, the ray's origin and direction in
the block's local east-north-up frame (metres). COLMAP's reconstruction is in a frame of its own: it is brought into
the ENU frame first by the similarity (:func:`umeyama`) that best maps its camera centres onto the GPS priors (or its
triangulated GCPs onto their stated coordinates). Each check point is then intersected from its rays
(:func:`intersect_rays`: the point nearest to all of them in least squares) and compared with the truth
(:func:`point_errors`: RMSE horizontal and vertical). Nothing is fitted to the check points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Similarity:
    """``x -> scale * rotation @ x + translation``."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def points(self, xyz) -> np.ndarray:
        return self.scale * np.asarray(xyz, float) @ self.rotation.T + self.translation

    def directions(self, d) -> np.ndarray:
        return np.asarray(d, float) @ self.rotation.T


def umeyama(src, dst) -> Similarity:
    """The similarity minimising ``sum |dst - (s R src + t)|^2`` (Umeyama 1991; a proper rotation, det R = +1).

    ``src``, ``dst``: (n, 3) corresponding points, n >= 3 and not collinear."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or src.shape[0] < 3:
        raise ValueError(f"umeyama needs two (n >= 3, 3) arrays of the same shape, got {src.shape} and {dst.shape}")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    x, y = src - mu_s, dst - mu_d
    u, d, vt = np.linalg.svd(y.T @ x / src.shape[0])
    sign = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2] = -1.0
    if d[1] <= 1e-12 * max(d[0], 1e-300):
        raise ValueError("umeyama: the points are collinear (or all equal)")
    rot = (u * sign) @ vt
    var_s = float(np.mean(np.sum(x * x, axis=1)))
    scale = float(np.sum(d * sign) / var_s)
    return Similarity(scale, rot, mu_d - scale * rot @ mu_s)


def intersect_rays(origins, directions, groups, n_groups: int):
    """The least-squares intersection of the rays of each group: the point minimising the sum of squared distances
    to its rays. ``origins``, ``directions``: (m, 3); ``groups``: (m,) integers in ``[0, n_groups)``.

    Returns ``(points (n_groups, 3), rays (n_groups,))``; NaN where a group has fewer than two rays or they are
    parallel."""
    o, d = np.asarray(origins, float), np.asarray(directions, float)
    g = np.asarray(groups, np.intp)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    a = np.eye(3)[None] - d[:, :, None] * d[:, None, :]          # projector orthogonal to each ray
    lhs = np.zeros((n_groups, 3, 3))
    rhs = np.zeros((n_groups, 3))
    np.add.at(lhs, g, a)
    np.add.at(rhs, g, np.einsum("mij,mj->mi", a, o))
    count = np.bincount(g, minlength=n_groups)
    out = np.full((n_groups, 3), np.nan)
    ok = count >= 2
    ok[ok] = np.linalg.cond(lhs[ok]) < 1e10
    out[ok] = np.linalg.solve(lhs[ok], rhs[ok][:, :, None])[:, :, 0]
    return out, count


def point_errors(estimated, truth) -> dict:
    """RMSE horizontal (east-north) and vertical (up), in metres, of ``estimated - truth`` ((n, 3) ENU) over the
    points that were intersected (finite); ``n`` of them and the largest horizontal error."""
    e = np.asarray(estimated, float) - np.asarray(truth, float)
    e = e[np.all(np.isfinite(e), axis=1)]
    if not e.shape[0]:
        return {"n": 0, "rmse_h_m": None, "rmse_v_m": None, "rmse_3d_m": None, "max_h_m": None}
    h2 = np.sum(e[:, :2] ** 2, axis=1)
    return {"n": int(e.shape[0]), "rmse_h_m": float(np.sqrt(h2.mean())), "rmse_v_m": float(np.sqrt(np.mean(e[:, 2] ** 2))),
            "rmse_3d_m": float(np.sqrt(np.mean(h2 + e[:, 2] ** 2))), "max_h_m": float(np.sqrt(h2.max()))}


def check_point_errors(rays, truth: dict, similarity: Similarity | None = None) -> dict:
    """Intersect the check points of ``truth`` (id -> ENU (3,)) from ``rays`` (a list of ``(id, origin, direction)``
    in the tool's frame) after ``similarity`` (None: the rays are already in the ENU frame), and compare."""
    ids = sorted(truth)
    index = {k: i for i, k in enumerate(ids)}
    sel = [r for r in rays if r[0] in index]
    if not sel:
        return point_errors(np.empty((0, 3)), np.empty((0, 3)))
    o = np.array([r[1] for r in sel], float)
    d = np.array([r[2] for r in sel], float)
    if similarity is not None:
        o, d = similarity.points(o), similarity.directions(d)
    pts, _ = intersect_rays(o, d, [index[r[0]] for r in sel], len(ids))
    return point_errors(pts, np.array([truth[k] for k in ids], float))


def _figures(err: dict, prefix: str = "check") -> dict:
    return {f"{prefix}_h_m": err["rmse_h_m"], f"{prefix}_v_m": err["rmse_v_m"], f"{prefix}_n": err["n"]}


def georeferenced_check(rays, truth: dict) -> dict:
    """A georeferenced tool (geoortho): its rays are in the ENU frame already. ``truth``: the block's
    ``truth.json`` (``points``: GCP ids ``G*`` and check-point ids ``C*`` -> ENU)."""
    checks = {k: v for k, v in truth["points"].items() if k.startswith("C")}
    return _figures(check_point_errors(rays, checks))


def aligned_check(recon: dict, truth: dict) -> dict:
    """A reconstruction in a frame of its own (COLMAP's ``rays.json``: ``centres`` name -> (3,), ``rays``), aligned to
    the ENU frame by the similarity of its camera centres onto the GPS priors (``check_*``; the RMS distance of the
    aligned centres from the priors: ``align_gps_rms_m``), and, for comparison, by the similarity of its triangulated
    GCPs onto their stated coordinates (``check_gcp_*``)."""
    names = sorted(set(recon["centres"]) & set(truth["priors"]))
    src = np.array([recon["centres"][n] for n in names], float)
    dst = np.array([truth["priors"][n] for n in names], float)
    sim = umeyama(src, dst)
    out = {**_figures(check_point_errors(recon["rays"], {k: v for k, v in truth["points"].items() if k[0] == "C"},
                                         sim)),
           "align_gps_rms_m": float(np.sqrt(np.mean(np.sum((sim.points(src) - dst) ** 2, axis=1)))),
           "align_images": len(names)}
    gids = sorted(k for k in truth["points"] if k[0] == "G")
    index = {k: i for i, k in enumerate(gids)}
    g = [r for r in recon["rays"] if r[0] in index]
    if g:
        pts, _ = intersect_rays([r[1] for r in g], [r[2] for r in g], [index[r[0]] for r in g], len(gids))
        ok = np.all(np.isfinite(pts), axis=1)
        if ok.sum() >= 3:
            sim_g = umeyama(pts[ok], np.array([truth["points"][k] for k in gids], float)[ok])
            checks = {k: v for k, v in truth["points"].items() if k[0] == "C"}
            out.update(_figures(check_point_errors(recon["rays"], checks, sim_g), "check_gcp"))
            out["align_gcps"] = int(ok.sum())
    return out
