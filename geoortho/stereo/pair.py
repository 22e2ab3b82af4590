"""``rectify_pair``: a frame pair rectified, calibrated (from the two sensor models) or uncalibrated (from tie points
alone), with the report that says how well: the residual vertical disparity of independent tie points and each
image's distortion measures (:mod:`geoortho.stereo.measures`).

Pure: arrays and models in, arrays and dicts out (the files are :mod:`geoortho.cli.cmd_rectify`'s business).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import ConfigError
from .calibrated import RectificationError, calibrated_rectification, remap_maps, to_rectified
from .measures import distortion_measures, homography_map, vertical_disparity
from .ties import PairTies, pair_tie_points
from .rect_family import minimax_rectification
from .uncalibrated import fundamental_matrix, opencv_uncalibrated, to_rectified_h

METHODS = ("calibrated", "uncalibrated")
_INTERP = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}


@dataclass
class RectifiedPair:
    """A rectified pair.

    Attributes
    ----------
    images : (ndarray, ndarray)
        The rectified images, ``(bands, rows, cols)`` in the input dtype (0 where ``valid`` is False).
    valid : (ndarray, ndarray)
        Where each rectified image has pixels (bool, ``(rows, cols)``).
    method : str
        ``"calibrated"`` or ``"uncalibrated"``.
    transforms : dict
        What maps an original pixel to a rectified one (JSON-ready): the rectified cameras, or the homographies.
    report : dict
        ``vertical_disparity`` (of tie points not used to build the rectification), ``distortion`` (per image),
        ``tie_points`` (counts) and, for the uncalibrated method, ``opencv`` (the same measures of OpenCV's
        ``stereoRectifyUncalibrated`` on the same points).
    """

    images: tuple
    valid: tuple
    method: str
    transforms: dict
    report: dict = field(default_factory=dict)


def _bands(image):
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3:
        raise ConfigError(f"an image must be (rows, cols) or (bands, rows, cols), got shape {a.shape}", field="image")
    return a


def _grey(a, valid):
    g = a.astype(np.float64).mean(axis=0)
    return np.where(valid, g, np.nan)


def _remap(a, valid, map_c, map_r, interpolation):
    flag = _INTERP[interpolation]
    out = np.stack([cv2.remap(np.nan_to_num(b.astype(np.float32)), map_c, map_r, flag,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0) for b in a])
    v = cv2.remap(valid.astype(np.float32), map_c, map_r, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                  borderValue=0) > 0.999
    if np.issubdtype(a.dtype, np.integer):
        info = np.iinfo(a.dtype)
        out = np.clip(np.round(out), info.min, info.max)
    out = out.astype(a.dtype)
    out[:, ~v] = 0
    return out, v


def _homography_maps(H, size):
    w, h = size
    uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    c, r = to_rectified_h(np.linalg.inv(H), uu, vv)
    return (c - 0.5).astype(np.float32), (r - 0.5).astype(np.float32)


def _check_ties(ties: PairTies, need: int):
    if ties.xy1.shape[0] < need:
        raise RectificationError(f"only {ties.xy1.shape[0]} tie points between the images (need {need}): they "
                                 f"do not overlap enough, or have too little texture ({ties.counts})")


def _calibrated(a1, a2, v1, v2, model1, model2, ties, interpolation, map_tol_px):
    rect = calibrated_rectification(model1, model2)
    out, valid, maps = [], [], []
    for i, (a, v, m) in enumerate(((a1, v1, model1), (a2, v2, model2))):
        mc, mr, step, err = remap_maps(rect, m, i, map_tol_px=map_tol_px)
        o, ok = _remap(a, v, mc, mr, interpolation)
        out.append(o)
        valid.append(ok)
        maps.append({"lattice_step_px": step, "interpolation_error_px": err})
    _check_ties(ties, 8)
    _, r1 = to_rectified(rect, model1, 0, *ties.xy1.T)
    _, r2 = to_rectified(rect, model2, 1, *ties.xy2.T)
    report = {
        "vertical_disparity": vertical_disparity(r1, r2),
        "distortion": [distortion_measures(lambda c, r, m=m, i=i: to_rectified(rect, m, i, c, r), m.width, m.height)
                       for i, m in enumerate((model1, model2))],
        "maps": maps,
        "centre_ray_fit_m": [c.ray_fit_m for c in rect.cameras],
        "baseline_m": float(np.linalg.norm(rect.cameras[1].centre_ecef - rect.cameras[0].centre_ecef)),
    }
    return tuple(out), tuple(valid), {"method": "calibrated", **rect.as_dict()}, report


def _measures_h(H1, H2, size1, size2, check):
    _, r1 = to_rectified_h(H1, *check[0].T)
    _, r2 = to_rectified_h(H2, *check[1].T)
    return {"vertical_disparity": vertical_disparity(r1, r2),
            "distortion": [distortion_measures(homography_map(H), *s) for H, s in ((H1, size1), (H2, size2))]}


def _uncalibrated(a1, a2, v1, v2, ties, interpolation, seed):
    _check_ties(ties, 30)
    fit, check = ties.split(seed)
    F, inl = fundamental_matrix(*fit, seed=seed)
    size1, size2 = (a1.shape[2], a1.shape[1]), (a2.shape[2], a2.shape[1])
    rect, search = minimax_rectification(F, fit[0][inl], fit[1][inl], size1, size2)
    out, valid = [], []
    for a, v, H in ((a1, v1, rect.H[0]), (a2, v2, rect.H[1])):
        o, ok = _remap(a, v, *_homography_maps(H, rect.size), interpolation)
        out.append(o)
        valid.append(ok)
    report = _measures_h(*rect.H, size1, size2, check)
    cv_h = opencv_uncalibrated(F, fit[0][inl], fit[1][inl], size1)
    report["opencv"] = {"method": "cv2.stereoRectifyUncalibrated", **_measures_h(*cv_h, size1, size2, check)}
    report["fundamental_inliers"] = [int(inl.sum()), int(inl.size)]
    report["search"] = search
    return tuple(out), tuple(valid), {"method": "uncalibrated", **rect.as_dict()}, report


def rectify_pair(image1, image2, model1=None, model2=None, *, method: str = "calibrated", valid1=None, valid2=None,
                 ties: PairTies | None = None, interpolation: str = "linear", map_tol_px: float = 0.01,
                 seed: int = 0) -> RectifiedPair:
    """Rectify a frame pair so that corresponding points share a row.

    Parameters
    ----------
    image1, image2 : ndarray
        ``(rows, cols)`` or ``(bands, rows, cols)``, any numeric dtype (NaN counts as no pixel).
    model1, model2 : geoortho.sensor.SensorModel, optional
        The images' frame models (needed by ``method="calibrated"``; any plugin's central-projection model).
    method : {'calibrated', 'uncalibrated'}
        From the models (their lens distortion removed in the same resampling), or from tie points alone through
        the fundamental matrix and the least-distorting pair of homographies (:mod:`~.rect_family`).
    valid1, valid2 : ndarray of bool, optional
        Where the images have pixels (default: finite values).
    ties : PairTies, optional
        Tie points to use (default: :func:`~geoortho.stereo.ties.pair_tie_points` of the images). The calibrated
        method measures its vertical disparity on all of them; the uncalibrated one fits on half and measures on
        the other half.
    interpolation : {'nearest', 'linear', 'cubic'}
    map_tol_px : float
        Largest interpolation error of the calibrated maps between their exactly computed lattice nodes (pixels).
    """
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r} (choose from {', '.join(METHODS)})", field="method")
    if interpolation not in _INTERP:
        raise ConfigError(f"unknown interpolation {interpolation!r} (choose from {', '.join(_INTERP)})",
                          field="interpolation")
    a1, a2 = _bands(image1), _bands(image2)
    v1 = np.isfinite(a1).all(axis=0) if valid1 is None else np.asarray(valid1, bool) & np.isfinite(a1).all(axis=0)
    v2 = np.isfinite(a2).all(axis=0) if valid2 is None else np.asarray(valid2, bool) & np.isfinite(a2).all(axis=0)
    if method == "calibrated":
        if model1 is None or model2 is None:
            raise ConfigError("the calibrated method needs both images' sensor models", field="model")
        for m, a, k in ((model1, a1, 1), (model2, a2, 2)):
            if (m.width, m.height) != (a.shape[2], a.shape[1]):
                raise ConfigError(f"image {k} is {a.shape[2]} x {a.shape[1]} px but its model is {m.width} x "
                                  f"{m.height}", path=m.source, field="size")
    if ties is None:
        ties = pair_tie_points(_grey(a1, v1), _grey(a2, v2), valid1=v1, valid2=v2, seed=seed)
    if method == "calibrated":
        imgs, valid, transforms, report = _calibrated(a1, a2, v1, v2, model1, model2, ties, interpolation,
                                                      map_tol_px)
    else:
        imgs, valid, transforms, report = _uncalibrated(a1, a2, v1, v2, ties, interpolation, seed)
    report["tie_points"] = ties.counts
    return RectifiedPair(imgs, valid, method, transforms, report)
