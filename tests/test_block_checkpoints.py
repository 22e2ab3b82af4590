"""benchmarks/checkpoints.py: the similarity fit, the ray intersection and the check-point errors that
benchmarks/block.py computes for geoortho and COLMAP alike (fast, numpy only)."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "block_checkpoints", Path(__file__).resolve().parents[1] / "benchmarks" / "checkpoints.py")
cp = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = cp                    # dataclasses look their module up
_spec.loader.exec_module(cp)


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))          # det +1


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3)) * [50, 40, 3]
    rot, scale, t = _rotation(rng), 7.3, np.array([100.0, -20.0, 5.0])
    sim = cp.umeyama(src, scale * src @ rot.T + t)
    assert sim.scale == pytest.approx(scale, rel=1e-12)
    np.testing.assert_allclose(sim.rotation, rot, atol=1e-12)
    np.testing.assert_allclose(sim.translation, t, atol=1e-9)
    assert np.linalg.det(sim.rotation) == pytest.approx(1.0)


def test_umeyama_gives_a_rotation_for_mirrored_points():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(10, 3))
    sim = cp.umeyama(src, src * [1, 1, -1])          # a reflection: the best proper rotation, not the mirror
    assert np.linalg.det(sim.rotation) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="collinear"):
        cp.umeyama(np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [3, 2, 1]))


def test_intersect_rays_finds_the_points_and_flags_single_rays():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(4, 3)) * 10
    origins, dirs, groups = [], [], []
    for g, p in enumerate(pts[:3]):
        for _ in range(g + 2):                          # 2, 3, 4 rays
            o = p + rng.normal(size=3) * 30 + [0, 0, 80]
            origins.append(o), dirs.append((p - o) * rng.uniform(0.5, 2)), groups.append(g)
    origins.append([0, 0, 80.0]), dirs.append(pts[3] - [0, 0, 80.0]), groups.append(3)   # one ray only
    out, count = cp.intersect_rays(origins, dirs, groups, 4)
    np.testing.assert_allclose(out[:3], pts[:3], atol=1e-9)
    assert np.isnan(out[3]).all() and count.tolist() == [2, 3, 4, 1]


def test_point_errors_split_horizontal_and_vertical():
    e = cp.point_errors([[3.0, 4.0, 1.0], [0.0, 0.0, -1.0], [np.nan, 0, 0]], np.zeros((3, 3)))
    assert e["n"] == 2
    assert e["rmse_h_m"] == pytest.approx(np.sqrt(25 / 2)) and e["rmse_v_m"] == pytest.approx(1.0)
    assert e["max_h_m"] == pytest.approx(5.0)


def _block(rng, prior_noise=0.0):
    """Cameras 40 m above a flat ENU ground, GCPs G*, check points C*; a reconstruction in a frame of its own."""
    centres = np.column_stack([rng.uniform(-60, 60, 16), rng.uniform(-60, 60, 16), 40 + rng.normal(0, 1, 16)])
    points = {f"{k[0]}{i}": [*rng.uniform(-50, 50, 2), 0.0] for k in ("G", "C") for i in range(6)}
    names = [f"I{i}.tif" for i in range(16)]
    inv = cp.Similarity(0.1, _rotation(rng), np.array([3.0, 1.0, -2.0]))        # ENU -> the reconstruction's frame
    rays = [(pid, inv.points(c), inv.directions(np.asarray(p) - c)) for pid, p in points.items() for c in centres]
    truth = {"priors": {n: (c + rng.normal(0, prior_noise, 3)).tolist() for n, c in zip(names, centres)},
             "points": points}
    recon = {"centres": {n: inv.points(c).tolist() for n, c in zip(names, centres)},
             "rays": [(pid, o.tolist(), d.tolist()) for pid, o, d in rays]}
    return recon, truth


def test_aligned_check_is_zero_for_an_exact_reconstruction():
    recon, truth = _block(np.random.default_rng(3))
    out = cp.aligned_check(recon, truth)
    assert out["check_n"] == 6 and out["check_gcp_n"] == 6 and out["align_images"] == 16
    assert out["check_h_m"] < 1e-9 and out["check_v_m"] < 1e-9 and out["check_gcp_h_m"] < 1e-9
    assert out["align_gps_rms_m"] < 1e-9


def test_aligned_check_sees_the_priors_noise_and_the_gcps_do_not():
    recon, truth = _block(np.random.default_rng(4), prior_noise=0.5)
    out = cp.aligned_check(recon, truth)
    assert 0.01 < out["check_h_m"] < 1.0 and out["align_gps_rms_m"] > 0.3
    assert out["check_gcp_h_m"] < 1e-9 and out["check_gcp_v_m"] < 1e-9


def test_georeferenced_check_uses_the_rays_as_they_are():
    recon, truth = _block(np.random.default_rng(5))
    enu = [(pid, np.asarray(truth["points"][pid]) + [0, 0, 30], [0.0, 0.0, -1.0]) for pid in truth["points"]]
    tilted = [(pid, np.asarray(truth["points"][pid]) + [20, 0, 30], [-20.0, 0.0, -30.0]) for pid in truth["points"]]
    out = cp.georeferenced_check(enu + tilted, truth)
    assert out["check_n"] == 6 and out["check_h_m"] < 1e-9 and out["check_v_m"] < 1e-9
    shifted = [(pid, np.asarray(o) + [0.3, 0, 0], d) for pid, o, d in enu + tilted]
    out = cp.georeferenced_check(shifted, truth)
    assert out["check_h_m"] == pytest.approx(0.3, abs=1e-9) and out["check_v_m"] < 1e-9
