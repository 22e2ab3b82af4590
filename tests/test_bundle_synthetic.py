"""The sensor-block adjustment on a synthetic frame block with known truth (geoortho.synthetic cameras).

Nine frames (3 strips, 80 % / 70 % overlap, GSD 0.2 m, 1500 tie points) are perturbed by up to a few metres and
~0.6 degrees; tie
points, GCPs and check points are the true projections plus Gaussian noise; GPS priors sit on the true centres plus
noise. The adjustment must recover the true poses and put the check points within 0.2 GSD (RMSE).
"""

import json

import numpy as np
import pytest

from geoortho.bundle import BundleConfig, ControlPoints, LocalFrame, SensorBlock, adjust_block, intersect_rays, \
    write_models, write_report
from geoortho.dem import ConstantHeight
from geoortho.synthetic import drone_block, frame_model
from geoortho.tiepoints import Tracks

GSD = 0.2
GROUND_H = 120.0
TIE_NOISE_PX = 0.3      # automatic tie points
TARGET_NOISE_PX = 0.05  # GCP and check-point targets, measured by centroiding


def _observe(models, lon, lat, h, noise_px, rng, margin=2.0):
    pt, im, xy = [], [], []
    for c, m in enumerate(models):
        col, row = m.ground_to_image(lon, lat, h)
        inside = np.isfinite(col) & (col > margin) & (col < m.width - margin) & (row > margin) & \
            (row < m.height - margin)
        k = np.flatnonzero(inside)
        pt.append(k)
        im.append(np.full(k.size, c))
        xy.append(np.column_stack([col[k], row[k]]) + rng.normal(0, noise_px, (k.size, 2)))
    pt, im, xy = np.concatenate(pt), np.concatenate(im), np.vstack(xy)
    o = np.lexsort((im, pt))
    return pt[o], im[o], xy[o]


@pytest.fixture(scope="module")
def block():
    rng = np.random.default_rng(7)
    specs = drone_block((500_000.0, 4_600_000.0), "EPSG:32617", GROUND_H, n_images=9, gsd_m=GSD, seed=3,
                        forward_overlap=0.8, side_overlap=0.7)
    truth = [frame_model(s) for s in specs]
    # ground points over the block, heights +-10 m
    frame = LocalFrame(specs[4].lon, specs[4].lat, GROUND_H)

    def ground(n):
        enu = np.column_stack([rng.uniform(-45, 45, n), rng.uniform(-40, 40, n), rng.uniform(-10, 10, n)])
        return frame.to_geodetic(enu)

    lon, lat, h = ground(1500)
    pt, im, xy = _observe(truth, lon, lat, h, TIE_NOISE_PX, rng)
    n = np.bincount(pt, minlength=1500)
    tr = Tracks(pt, im, np.zeros_like(pt), xy).select(n[pt] >= 2)

    def control(nc, kind, prefix):
        glon, glat, gh = ground(nc)
        p, i, g = _observe(truth, glon, glat, gh, TARGET_NOISE_PX, rng)
        return ControlPoints(tuple(f"{prefix}{k}" for k in range(nc)), glon, glat, gh, np.full((nc, 3), 0.02),
                             (kind,) * nc, p, tuple(specs[c].name for c in i), g, np.full(p.size, TARGET_NOISE_PX))

    ctl = control(6, "gcp", "G").merged(control(10, "check", "C"))
    # perturbed starting models; GPS = true centre + 0.5 m noise
    start, gps_err = [], []
    for m in truth:
        d = np.r_[rng.uniform(-3, 3, 3), rng.uniform(-0.01, 0.01, 3)]
        p = m.with_parameters(d).nominal()
        gps = rng.normal(0, 0.5, 3)
        # the starting pose is the "GPS" one: shift the perturbed model so that its centre is true + gps noise
        p = p.with_parameters(np.r_[-d[:3] + gps, 0, 0, 0]).nominal()
        start.append(p)
        gps_err.append(gps)
    return dict(truth=truth, start=start, tracks=tr, control=ctl, names=[s.name for s in specs])


@pytest.fixture(scope="module")
def adjusted(block):
    cfg = BundleConfig(tie_sigma_px=TIE_NOISE_PX, parameter_sigma={"east_m": 0.5, "north_m": 0.5, "up_m": 0.5},
                       covariance=True)
    return adjust_block(block["start"], block["tracks"], image_names=block["names"], control=block["control"],
                        terrain=ConstantHeight(GROUND_H), config=cfg)


def _angle_deg(ra, rb):
    c = (np.trace(ra @ rb.T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_start_is_far_from_the_truth(block):
    ang = [_angle_deg(s.pose.rotation, t.pose.rotation) for s, t in zip(block["start"], block["truth"])]
    assert max(ang) > 0.4


def test_recovers_true_poses(adjusted, block):
    """Start: up to 3 m and 0.6 degrees off; after: about a decimetre and a twentieth of a degree (GPS prior 0.5 m,
    tie noise 0.3 px; exact without noise, see below)."""
    for m, t in zip(adjusted.models, block["truth"]):
        assert np.linalg.norm(m.pose.centre_m - t.pose.centre_m) < 0.15
        assert _angle_deg(m.pose.rotation, t.pose.rotation) < 0.1


def test_check_points_within_a_fifth_of_the_gsd(adjusted):
    r = adjusted.report["check_points"]
    assert r["after"]["n"] >= 8  # those seen in two images or more
    assert r["after"]["rmse_3d_m"] <= 0.2 * GSD, r["after"]
    assert r["before"]["rmse_3d_m"] > 5 * GSD  # the perturbed block misplaces them by metres


def test_noise_free_block_is_recovered_exactly(block):
    """The same block with exact observations and exact GPS: poses to a millimetre and a microradian."""
    tr, ctl = block["tracks"].select(block["tracks"].point < 300), block["control"]
    # exact tie observations: intersect the noisy ones with the truth models and project back
    frame = LocalFrame(*block["truth"][4].centre_geodetic[:2], GROUND_H)
    sb = SensorBlock(block["truth"], frame)
    pts, ok = intersect_rays(sb, sb.initial_cameras(), tr.image, tr.point, tr.xy, tr.n_points,
                             ConstantHeight(GROUND_H))
    exact_xy = sb.project(sb.initial_cameras(), pts, tr.image, tr.point)
    c_lon, c_lat, c_h = ctl.lon, ctl.lat, ctl.h
    ctl_xy = np.vstack([np.column_stack(block["truth"][block["names"].index(n)].ground_to_image(
        c_lon[p], c_lat[p], c_h[p])) for p, n in zip(ctl.obs_point, ctl.obs_image)])
    exact_ctl = ControlPoints(ctl.ids, ctl.lon, ctl.lat, ctl.h, ctl.sigma_m, ctl.kind, ctl.obs_point,
                              ctl.obs_image, ctl_xy, ctl.obs_sigma_px)
    start = [s.with_parameters(np.r_[-(s.pose.centre_m - t.pose.centre_m) @ s._enu0.T, 0, 0, 0]).nominal()
             for s, t in zip(block["start"], block["truth"])]
    cfg = BundleConfig(tie_sigma_px=TIE_NOISE_PX, parameter_sigma={"east_m": 0.5, "north_m": 0.5, "up_m": 0.5})
    res = adjust_block(start, Tracks(tr.point, tr.image, tr.keypoint, exact_xy), image_names=block["names"],
                       control=exact_ctl, terrain=ConstantHeight(GROUND_H), config=cfg)
    for m, t in zip(res.models, block["truth"]):
        assert np.linalg.norm(m.pose.centre_m - t.pose.centre_m) < 1e-3
        assert _angle_deg(m.pose.rotation, t.pose.rotation) < 1e-4
    assert res.report["check_points"]["after"]["rmse_3d_m"] < 1e-3


def test_tie_residuals_match_the_noise(adjusted):
    t = adjusted.report["tie_points"]
    assert t["before"]["rms_px"] > 3.0
    assert 0.25 < t["after"]["rms_px"] < 0.45  # 2-D norm of 0.3 px noise: 0.42 px, less what the points absorb
    assert adjusted.after.converged


def test_covariance_is_reported(adjusted):
    std = adjusted.covariance["std"]
    assert len(std) == 9 and set(std[0]) == {"east_m", "north_m", "up_m", "omega_rad", "phi_rad", "kappa_rad"}
    assert all(0 < s["east_m"] < 0.5 for s in std)  # tighter than the GPS prior
    assert 0.5 < adjusted.covariance["sigma0"] < 1.5


def test_outliers_are_rejected_and_reported(block):
    tr = block["tracks"].select(block["tracks"].point < 500)
    xy = tr.xy.copy()
    bad = np.arange(0, tr.xy.shape[0], 97)
    xy[bad] += 15.0
    cfg = BundleConfig(tie_sigma_px=TIE_NOISE_PX, parameter_sigma={"east_m": 0.5, "north_m": 0.5, "up_m": 0.5},
                       reject_sigma=4.0)
    res = adjust_block(block["start"], Tracks(tr.point, tr.image, tr.keypoint, xy), image_names=block["names"],
                       control=block["control"], terrain=ConstantHeight(GROUND_H), config=cfg)
    rej = res.report["rejected"]
    rejected_xy = np.array([o["observed_px"] for o in rej["observations"]])
    found = [np.min(np.abs(rejected_xy - xy[k]).max(axis=1)) < 1e-3 for k in bad]
    assert np.mean(found) >= 0.9, np.mean(found)  # (a 15 px blunder in a long track can hide in its neighbours)
    assert rej["count"] < 3 * bad.size
    assert res.report["check_points"]["after"]["rmse_3d_m"] <= 0.2 * GSD


def test_analytic_jacobians_match_finite_differences(block):
    models = block["start"][:2]
    frame = LocalFrame(*models[0].centre_geodetic[:2], GROUND_H)
    sb = SensorBlock(models, frame)
    cams = sb.initial_cameras() + 1e-3
    pts = np.array([[1.0, 2.0, 3.0], [-5.0, 4.0, -2.0]])
    ci, pi = np.array([0, 1, 1]), np.array([0, 0, 1])
    pred, Jc, Jp = sb.project(cams, pts, ci, pi, jacobians=True)
    for k in range(3):
        step = np.zeros(3)
        step[k] = 1e-3
        num = (sb.project(cams, pts + step, ci, pi) - sb.project(cams, pts - step, ci, pi)) / 2e-3
        np.testing.assert_allclose(Jp[:, :, k], num, rtol=1e-5, atol=1e-5)
    for k, h in enumerate([1e-3] * 3 + [1e-6] * 3):  # metres, radians (ECEF rounding limits small steps)
        step = np.zeros_like(cams)
        step[:, k] = h
        num = (sb.project(cams + step, pts, ci, pi) - sb.project(cams - step, pts, ci, pi)) / (2 * h)
        np.testing.assert_allclose(Jc[:, :, k], num, rtol=1e-4, atol=1e-3)


def test_adjusted_models_and_report_are_written(adjusted, block, tmp_path):
    from geoortho_frame.readers import read_camera_json

    paths = write_models(adjusted.models, [n + ".tif" for n in block["names"]], tmp_path)
    assert len(paths) == 9 and all(p.endswith(".camera.json") for p in paths)
    back = read_camera_json(paths[0])
    np.testing.assert_allclose(back.pose.centre_m, adjusted.models[0].pose.centre_m, atol=1e-6)
    rp = write_report(adjusted.report, tmp_path / "report.json")
    with open(rp) as f:
        d = json.load(f)
    assert d["format"] == "geoortho-bundle-report" and len(d["images"]) == 9
    assert d["images"][0]["tie_after"]["rms_px"] < 1.0


def test_check_points_stated_far_from_the_truth_are_still_measured(block):
    """Check points whose stated coordinates are far from the truth (400 m above the ground, above the cameras, and
    150 m east) are intersected from their rays, not started from those coordinates: their errors are the stated
    offsets, to the block's precision (a start at the stated position is behind the cameras: nothing measured)."""
    c = block["control"]
    frame = LocalFrame(*block["truth"][4].centre_geodetic[:2], GROUND_H)
    chk = np.array([k == "check" for k in c.kind])
    enu = frame.from_geodetic(c.lon, c.lat, c.h)
    shift = np.where(chk[:, None], [150.0, 0.0, 400.0], 0.0)
    lon, lat, h = frame.to_geodetic(enu + shift)
    assert h[chk].min() > max(m.centre_geodetic[2] for m in block["truth"])  # above every camera
    far = ControlPoints(c.ids, lon, lat, h, c.sigma_m, c.kind, c.obs_point, c.obs_image, c.obs_xy, c.obs_sigma_px)
    cfg = BundleConfig(tie_sigma_px=TIE_NOISE_PX, parameter_sigma={"east_m": 0.5, "north_m": 0.5, "up_m": 0.5})
    res = adjust_block(block["start"], block["tracks"], image_names=block["names"], control=far,
                       terrain=ConstantHeight(GROUND_H), config=cfg)
    pts = res.report["check_points"]["points"]
    assert len(pts) >= 8
    # the points' errors in the block's tangent frame: -shift (the frames differ by metres: negligible rotation)
    err = np.array([p["error_enu_m_after"] for p in pts], dtype=float)
    assert np.isfinite(err).all(), err
    assert np.sqrt(np.mean(np.sum((err - [-150.0, 0.0, -400.0]) ** 2, axis=1))) < 0.1, err
