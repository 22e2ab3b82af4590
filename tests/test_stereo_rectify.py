"""Rectification of frame pairs (geoortho.stereo) on a synthetic pair with known truth, against OpenCV."""

import math

import cv2
import numpy as np
import pytest

from geoortho.stereo import (NotCentralError, RectificationError, calibrated_rectification, central_camera,
                             fundamental_matrix, loop_zhang, rectify_pair)
from geoortho.stereo.calibrated import from_rectified, remap_maps, to_rectified
from geoortho.stereo.measures import distortion_measures, homography_map
from geoortho.stereo.rect_family import hartley, minimax_rectification
from geoortho.stereo.uncalibrated import opencv_uncalibrated, to_rectified_h

LENS = dict(k1=-0.12, k2=0.03, p1=8e-4, p2=-5e-4)


@pytest.fixture(scope="module")
def scene():
    from geoortho.synthetic import make_scene

    return make_scene(n_images=2, width=320, height=240, focal_px=480, workers=1, seed=3, supersample=1,
                      radiometry=False)


def _frame(spec, **lens):
    from geoortho_frame.camera import Camera, brown
    from geoortho_frame.model import FrameModel
    from geoortho_frame.pose import Pose

    cam = Camera(spec.width, spec.height, spec.focal_px, spec.focal_px, spec.cx, spec.cy, distortion=brown(**lens))
    return FrameModel(cam, Pose(np.asarray(spec.centre_ecef, float), np.asarray(spec.rotation, float)))


@pytest.fixture(scope="module")
def distorted(scene):
    """The scene's two cameras with a strong lens distortion (2.6 % at the corners), and their images."""
    from geoortho.synthetic import render

    models = [_frame(c, **LENS) for c in scene.cameras]
    surface = scene.terrain.surface()
    return models, [render(m, surface, scene.truth, supersample=1).image for m in models]


def _pinhole_pair(scene):
    names = [c.name for c in scene.cameras]
    return [scene.models[n] for n in names], [scene.images[n] for n in names]


def test_calibrated_pinhole_pair_rows_agree(scene):
    models, images = _pinhole_pair(scene)
    pair = rectify_pair(*images, *models)
    vd = pair.report["vertical_disparity"]
    assert vd["n"] > 200
    assert vd["median_abs_px"] < 0.1 and vd["p95_abs_px"] < 0.5, vd
    # the rectified images hold the originals' content: most pixels valid, dtype and bands kept
    assert pair.images[0].dtype == images[0].dtype and pair.images[0].shape[0] == images[0].shape[0]
    assert all(v.mean() > 0.5 for v in pair.valid)


def test_calibrated_removes_lens_distortion(distorted):
    models, images = distorted
    pair = rectify_pair(*images, *models)
    vd = pair.report["vertical_disparity"]
    assert vd["median_abs_px"] < 0.1 and vd["p95_abs_px"] < 0.5, vd
    # without the lens model (the same cameras as ideal pinholes) the rows disagree by far more
    from geoortho_frame.model import FrameModel

    bare = [FrameModel(m.camera.replace(distortion=type(m.camera.distortion)()), m.pose) for m in models]
    rect = calibrated_rectification(*bare)
    _, r1 = to_rectified(rect, bare[0], 0, *pair_ties(images).xy1.T)
    _, r2 = to_rectified(rect, bare[1], 1, *pair_ties(images).xy2.T)
    assert np.median(np.abs(r1 - r2)) > 5 * vd["median_abs_px"]


_TIES = {}


def pair_ties(images):
    from geoortho.stereo import pair_tie_points

    key = id(images[0])
    if key not in _TIES:
        g = [im.astype(float).mean(axis=0) for im in images]
        _TIES[key] = pair_tie_points(*g)
    return _TIES[key]


def test_maps_equal_opencv_undistort_rectify(distorted):
    """The remap maps, built from the models' own rays, equal cv2.initUndistortRectifyMap with the same lens,
    rotation and rectified camera (OpenCV as the independent reference of the lens model)."""
    models, _ = distorted
    rect = calibrated_rectification(*models)
    for i, m in enumerate(models):
        mc, mr, step, err = remap_maps(rect, m, i)
        assert err <= 0.01
        P = rect.K(i).copy()
        P[:2, 2] -= 0.5  # OpenCV pixel centres
        cm, cr = cv2.initUndistortRectifyMap(m.camera.K_opencv(), m.camera.distortion.cv2_coefficients(),
                                             rect.R_rect @ m.pose.rotation.T, P, rect.size, cv2.CV_32FC1)
        inside = (mc > 0) & (mc < m.width - 1) & (mr > 0) & (mr < m.height - 1)
        assert inside.mean() > 0.5
        assert np.abs(cm - mc)[inside].max() < 0.02 and np.abs(cr - mr)[inside].max() < 0.02


def test_stereo_rectify_is_the_reference(distorted):
    """cv2.stereoRectify on the same cameras: the same rectified x axis (the baseline), a rotation about it that
    differs by little, and as small a vertical disparity on the same tie points."""
    models, images = distorted
    m1, m2 = models
    rect = calibrated_rectification(m1, m2)
    R1, R2 = m1.pose.rotation, m2.pose.rotation
    C1, C2 = m1.pose.centre_m, m2.pose.centre_m
    K1, K2 = m1.camera.K_opencv(), m2.camera.K_opencv()
    D1, D2 = m1.camera.distortion.cv2_coefficients(), m2.camera.distortion.cv2_coefficients()
    Rc1, Rc2, P1, P2, _, _, _ = cv2.stereoRectify(K1, D1, K2, D2, (m1.width, m1.height), R2 @ R1.T,
                                                  (R2 @ (C1 - C2)).reshape(3, 1), flags=0, alpha=-1)
    # OpenCV rectifies along its x or (for a baseline closer to the cameras' y, as here) its y axis
    b = (C2 - C1) / np.linalg.norm(C2 - C1)
    k = int(np.argmax(np.abs((Rc1 @ R1) @ b)))
    assert abs(abs(float((Rc1 @ R1)[k] @ b)) - 1.0) < 1e-9
    assert abs(abs(float(rect.R_rect[0] @ b)) - 1.0) < 1e-12
    assert np.allclose(Rc1 @ R1, Rc2 @ R2, atol=1e-9)  # one common rectified orientation, as here
    twist = math.degrees(math.acos(min(1.0, abs(float((Rc1 @ R1)[2] @ rect.R_rect[2])))))
    assert twist < 5.0
    ties = pair_ties(images)
    u1 = cv2.undistortPoints((ties.xy1 - 0.5).reshape(-1, 1, 2), K1, D1, R=Rc1, P=P1).reshape(-1, 2)
    u2 = cv2.undistortPoints((ties.xy2 - 0.5).reshape(-1, 1, 2), K2, D2, R=Rc2, P=P2).reshape(-1, 2)
    cv_med = float(np.median(np.abs(u1[:, 1 - k] - u2[:, 1 - k])))
    _, r1 = to_rectified(rect, m1, 0, *ties.xy1.T)
    _, r2 = to_rectified(rect, m2, 1, *ties.xy2.T)
    ours = float(np.median(np.abs(r1 - r2)))
    assert cv_med < 0.1 and ours < 0.1
    assert abs(ours - cv_med) < 0.03


def test_round_trip_and_pixel_convention(distorted):
    models, _ = distorted
    rect = calibrated_rectification(*models)
    rng = np.random.default_rng(0)
    col, row = rng.uniform(20, 300, 50), rng.uniform(20, 220, 50)
    for i, m in enumerate(models):
        u, v = to_rectified(rect, m, i, col, row)
        c2, r2 = from_rectified(rect, m, i, u, v)
        assert np.abs(c2 - col).max() < 1e-6 and np.abs(r2 - row).max() < 1e-6
    # a ground point lands on the same rectified row in both images, at every height
    lon, lat = models[0].image_to_ground(160.0, 120.0, 700.0)
    for h in (700.0, 760.0, 800.0):
        rows = [to_rectified(rect, m, i, *m.ground_to_image(lon, lat, h))[1] for i, m in enumerate(models)]
        assert abs(float(rows[0] - rows[1])) < 1e-6


def _projected_pair(yaw2_deg=25.0, tilt_deg=8.0, n=300, seed=0):
    """Two ideal pinholes looking at a random 3-D cloud (a convergent pair turned against each other)."""
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-40, 40, n), rng.uniform(-30, 30, n), rng.uniform(90, 130, n)])
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])

    def rot(yaw, tilt):
        a, b = math.radians(yaw), math.radians(tilt)
        rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
        return rz @ ry

    out = []
    for R, C in ((rot(0, tilt_deg), np.array([-12.0, 0, 0])), (rot(yaw2_deg, -tilt_deg), np.array([12.0, 2, 3]))):
        p = (X - C) @ R.T @ K.T
        out.append(p[:, :2] / p[:, 2:])
    return out[0], out[1], (640, 480)


def test_loop_zhang_rectifies_an_exact_pair():
    p1, p2, size = _projected_pair()
    F, inl = fundamental_matrix(p1, p2)
    assert inl.all()
    rect = loop_zhang(F, size, size)
    _, v1 = to_rectified_h(rect.H[0], *p1.T)
    _, v2 = to_rectified_h(rect.H[1], *p2.T)
    assert np.abs(v1 - v2).max() < 1e-6
    Fr = np.linalg.inv(rect.H[1]).T @ F @ np.linalg.inv(rect.H[0])
    Fr /= Fr[2, 1]
    assert np.allclose(Fr, [[0, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-9)


def _worst(measures):
    return (max(abs(90 - m["orthogonality_deg"]) for m in measures), max(m["aspect_ratio"] - 1 for m in measures),
            max(abs(m["area_ratio"] - 1) for m in measures))


def _shape_error(measures):
    """The combined shape distortion the shear balances: (midline angle off 90 deg, in rad)^2 + log(aspect)^2,
    the worse image's."""
    return max(math.radians(90 - m["orthogonality_deg"]) ** 2 + math.log(m["aspect_ratio"]) ** 2 for m in measures)


@pytest.mark.parametrize("yaw2_deg,tilt_deg", [(5.0, 8.0), (25.0, 8.0), (25.0, 15.0), (60.0, 15.0)])
def test_loop_zhang_shape_against_opencv(yaw2_deg, tilt_deg):
    """Convergent pairs turned against each other: the images' shapes distort less than with OpenCV's
    stereoRectifyUncalibrated on the same points and F (the area is not always better: docs/stereo.md)."""
    p1, p2, size = _projected_pair(yaw2_deg=yaw2_deg, tilt_deg=tilt_deg)
    p1 = p1 + np.random.default_rng(1).normal(0, 0.2, p1.shape)
    F, inl = fundamental_matrix(p1, p2, threshold_px=2.0)
    ours = loop_zhang(F, size, size)
    cv = opencv_uncalibrated(F, p1[inl], p2[inl], size)
    m_ours = [distortion_measures(homography_map(h), *size) for h in ours.H]
    m_cv = [distortion_measures(homography_map(h), *size) for h in cv]
    assert _shape_error(m_ours) < _shape_error(m_cv)
    _, v1 = to_rectified_h(ours.H[0], *p1.T)
    _, v2 = to_rectified_h(ours.H[1], *p2.T)
    assert np.median(np.abs(v1 - v2)) < 0.3  # the points' noise (0.2 px in image 1)


#: the docs' four cases and eight random convergent pairs (yaw 0-60 deg, tilt 0-15 deg)
CONVERGENT = [(5.0, 8.0), (25.0, 8.0), (25.0, 15.0), (60.0, 15.0)] + [
    (round(float(y), 1), round(float(t), 1)) for y, t in np.random.default_rng(7).uniform([0, 0], [60, 15], (8, 2))]


def _noisy_pair(yaw2_deg, tilt_deg):
    p1, p2, size = _projected_pair(yaw2_deg=yaw2_deg, tilt_deg=tilt_deg)
    p1 = p1 + np.random.default_rng(1).normal(0, 0.2, p1.shape)
    F, inl = fundamental_matrix(p1, p2, threshold_px=2.0)
    return p1[inl], p2[inl], size, F


def _worst4(H, size, p1, p2):
    m = [distortion_measures(homography_map(h), *size) for h in H]
    _, v1 = to_rectified_h(H[0], *p1.T)
    _, v2 = to_rectified_h(H[1], *p2.T)
    return (*_worst(m), max(abs(x["midline_ratio"] - 1) for x in m), float(np.median(np.abs(v1 - v2))))


@pytest.mark.parametrize("yaw2_deg,tilt_deg", CONVERGENT)
def test_minimax_rectification_better_than_opencv_on_every_measure(yaw2_deg, tilt_deg):
    """The least-distorting pair of the family (from Loop-Zhang's and our own Hartley pair, not OpenCV's) against
    OpenCV's stereoRectifyUncalibrated on the same points and F: on each measure (the worse image's midline angle off
    90 deg, aspect - 1, |area - 1|, |midline ratio - 1|) at most 0.75 of OpenCV's; the rows still exact (the
    rectified F unchanged) and the points' median vertical disparity within 5 % of OpenCV's."""
    p1, p2, size, F = _noisy_pair(yaw2_deg, tilt_deg)
    rect, info = minimax_rectification(F, p1, p2, size, size)
    ours, cv = _worst4(rect.H, size, p1, p2), _worst4(opencv_uncalibrated(F, p1, p2, size), size, p1, p2)
    print(f"\nyaw {yaw2_deg}, tilt {tilt_deg}: ours {np.round(ours, 4)} OpenCV {np.round(cv, 4)}")
    assert all(a <= 0.75 * b for a, b in zip(ours[:4], cv[:4])), (ours, cv)
    assert ours[4] <= 1.05 * cv[4], (ours, cv)
    assert info["objective"] <= min(s["objective_start"] for s in info["starts"].values())
    Fr = np.linalg.inv(rect.H[1]).T @ F @ np.linalg.inv(rect.H[0])
    assert np.allclose(Fr / Fr[2, 1], [[0, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-8)
    for H, (w, h) in zip(rect.H, (size, size)):  # the whole image inside the frame
        u, v = to_rectified_h(H, np.array([0.0, w, w, 0.0]), np.array([0.0, 0.0, h, h]))
        assert u.min() > -1 and v.min() > -1 and u.max() < rect.size[0] + 1 and v.max() < rect.size[1] + 1


def test_hartley_rectifies_an_exact_pair_like_opencv():
    """Our Hartley pair (an independent start of the search) rectifies exactly, and distorts like OpenCV's
    implementation of the same method (its area differs: the frame's scale)."""
    p1, p2, size = _projected_pair(yaw2_deg=25.0, tilt_deg=8.0)
    F, _ = fundamental_matrix(p1, p2)
    rect = hartley(F, p1, p2, size, size)
    _, v1 = to_rectified_h(rect.H[0], *p1.T)
    _, v2 = to_rectified_h(rect.H[1], *p2.T)
    assert np.abs(v1 - v2).max() < 1e-6
    ours, cv = _worst4(rect.H, size, p1, p2), _worst4(opencv_uncalibrated(F, p1, p2, size), size, p1, p2)
    assert ours[0] == pytest.approx(cv[0], rel=0.05) and ours[1] == pytest.approx(cv[1], rel=0.05)


def test_uncalibrated_on_the_synthetic_pair(scene):
    models, images = _pinhole_pair(scene)
    pair = rectify_pair(*images, method="uncalibrated")
    rep = pair.report
    assert rep["vertical_disparity"]["median_abs_px"] < 0.1 and rep["vertical_disparity"]["p95_abs_px"] < 0.5
    assert all(a <= b for a, b in zip(_worst(rep["distortion"]), _worst(rep["opencv"]["distortion"])))
    assert set(pair.transforms) >= {"homographies", "F", "size"}


def test_not_central_and_bad_geometry(scene):
    from simple_models import ObliqueAffine

    with pytest.raises(NotCentralError):
        central_camera(ObliqueAffine(-45.0, -23.0))
    models, images = _pinhole_pair(scene)
    with pytest.raises(RectificationError, match="apart"):
        calibrated_rectification(models[0], models[0])
    with pytest.raises(Exception, match="calibrated method needs"):
        rectify_pair(*images)
