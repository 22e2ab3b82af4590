"""The solver on synthetic blocks with known truth: recovery, control, check points, priors, robust losses, rejection."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geoortho.adjust import IterationLog, Loss, Prior, Problem, SolveSummary, SolverOptions, solve, \
    solve_with_rejection
from geoortho.adjust.bal import BALCameraModel
from geoortho.errors import ConfigError

SIGMA_PX = 0.3


def _look_at(center, target):
    """BAL camera (looks down -z) at ``center`` looking at ``target``: (rotation vector, translation)."""
    z = center - target
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    return Rotation.from_matrix(R).as_rotvec(), -R @ center


def synthetic_block(seed=0, ncam=8, npts=300, noise_px=SIGMA_PX):
    """A ring of cameras 20 m from a 10 m cloud of points; every camera sees every point."""
    rng = np.random.default_rng(seed)
    cams = np.zeros((ncam, 9))
    for k in range(ncam):
        a = 2 * np.pi * k / ncam
        c = np.array([20 * np.cos(a), 20 * np.sin(a), 8.0 + rng.normal()])
        cams[k, :3], cams[k, 3:6] = _look_at(c, rng.normal(scale=0.5, size=3))
    cams[:, 6] = 800.0
    pts = rng.uniform(-5, 5, size=(npts, 3))
    ci, pi = np.meshgrid(np.arange(ncam), np.arange(npts), indexing="ij")
    ci, pi = ci.ravel(), pi.ravel()
    model = BALCameraModel()
    obs = model.project(cams, pts, ci, pi) + rng.normal(scale=noise_px, size=(ci.size, 2))
    return cams, pts, ci, pi, obs, rng


def _perturbed(cams, pts, rng, rot=0.01, trans=0.3, point=0.2):
    c = cams.copy()
    c[:, :3] += rng.normal(scale=rot, size=(c.shape[0], 3))
    c[:, 3:6] += rng.normal(scale=trans, size=(c.shape[0], 3))
    p = pts + rng.normal(scale=point, size=pts.shape)
    return c, p


def _centres(cams):
    R = Rotation.from_rotvec(cams[:, :3]).as_matrix()
    return -np.einsum("nji,nj->ni", R, cams[:, 3:6])


def _control_block(seed=0, **kw):
    """Perturbed block with 12 control points (prior sigma 1 mm), 10 check points; f, k1, k2 fixed."""
    cams, pts, ci, pi, obs, rng = synthetic_block(seed, **kw)
    c0, p0 = _perturbed(cams, pts, rng)
    control = np.zeros(pts.shape[0], bool)
    control[:12] = True
    check = np.zeros(pts.shape[0], bool)
    check[12:22] = True
    p0[check] = pts[check]                        # check points carry their known (surveyed) coordinates
    sigma = np.where(control[:, None], 1e-3, np.inf) * np.ones(3)
    fixed = np.zeros((cams.shape[0], 9), bool)
    fixed[:, 6:] = True
    problem = Problem(cameras=c0, points=p0, cam_idx=ci, pt_idx=pi, observed=obs, model=BALCameraModel(),
                      sigma_px=SIGMA_PX, fixed_camera_params=fixed,
                      point_prior=Prior(mean=np.where(control[:, None], pts, 0.0), sigma=sigma),
                      check_points=check)
    return problem, cams, pts


def test_block_with_control_recovers_truth_and_reports_check_points():
    problem, cams, pts, = _control_block()
    res = solve(problem)
    assert res.converged
    # Camera centres to a few mm (20 m away, 0.3 px noise at f = 800 px: 1 px ~ 2.5 cm).
    assert np.abs(_centres(res.cameras) - _centres(cams)).max() < 0.02
    free = ~(problem.check_points)
    assert np.sqrt(np.mean((res.points[free] - pts[free]) ** 2)) < 0.01
    # Fixed intrinsics did not move.
    np.testing.assert_array_equal(res.cameras[:, 6:], problem.cameras[:, 6:])
    # Residual RMS = noise * sqrt(redundancy / residuals) (chi-square with m - n degrees of freedom).
    m = 2 * int(problem.fit_mask().sum())
    n = 6 * problem.n_cameras + 3 * int((~problem.check_points).sum())
    rms = np.sqrt(np.mean(res.residuals_px[problem.fit_mask()] ** 2))
    assert rms == pytest.approx(SIGMA_PX * np.sqrt((m - n) / m), rel=0.03)
    # Check points: intersected from the adjusted cameras, never fitted; errors well under a GSD (~2.5 cm).
    assert res.check_point_errors.shape == (10, 3)
    assert np.sqrt(np.mean(res.check_point_errors ** 2)) < 0.2 * 0.025
    # The check points' own observations stayed out of the fit: same answer with them removed.
    keep = ~problem.check_points[problem.pt_idx]
    other = solve(problem.replace(cam_idx=problem.cam_idx[keep], pt_idx=problem.pt_idx[keep],
                                  observed=problem.observed[keep], sigma_px=None, check_points=None,
                                  active=None).replace(sigma_px=SIGMA_PX))
    np.testing.assert_allclose(other.cameras, res.cameras, atol=1e-7)


def test_camera_priors_fix_the_gauge():
    cams, pts, ci, pi, obs, rng = synthetic_block(1, ncam=6, npts=150)
    c0, p0 = _perturbed(cams, pts, rng)
    sig = np.full(cams.shape, np.inf)
    sig[:, 3:6] = 0.01                                 # "GPS" on translations, 1 cm
    mean = cams + np.where(np.isfinite(sig), rng.normal(scale=0.01, size=cams.shape), 0.0)
    fixed = np.zeros(cams.shape, bool)
    fixed[:, 6:] = True
    problem = Problem(cameras=c0, points=p0, cam_idx=ci, pt_idx=pi, observed=obs, model=BALCameraModel(),
                      sigma_px=SIGMA_PX, fixed_camera_params=fixed, camera_prior=Prior(mean=mean, sigma=sig))
    res = solve(problem)
    assert res.converged
    assert np.abs(res.cameras[:, 3:6] - cams[:, 3:6]).max() < 0.05
    assert res.final_cost > 0.5 * problem.cost(res.cameras, res.points)      # the prior terms are in the cost


def test_robust_loss_and_rejection_handle_outliers():
    problem, cams, pts = _control_block(2)
    rng = np.random.default_rng(5)
    obs = problem.observed.copy()
    bad = rng.choice(np.flatnonzero(problem.fit_mask()), size=obs.shape[0] // 20, replace=False)
    obs[bad] += rng.choice([-1, 1], size=(bad.size, 2)) * rng.uniform(15, 40, size=(bad.size, 2))
    noisy = problem.replace(observed=obs)
    err = {}
    for loss in ("trivial", "huber", "cauchy", "soft_l1"):
        res = solve(noisy, SolverOptions(loss=Loss(loss, 2.0)))
        err[loss] = np.abs(_centres(res.cameras) - _centres(cams)).max()
    assert err["trivial"] > 0.05
    for loss in ("huber", "cauchy", "soft_l1"):
        assert err[loss] < 0.5 * err["trivial"], err
    assert err["cauchy"] < 0.03
    res = solve_with_rejection(noisy, SolverOptions(loss=Loss("cauchy", 2.0)), threshold=4.0)
    rejected = set(res.rejected.tolist())
    assert len(rejected & set(bad.tolist())) >= 0.97 * bad.size                # outliers found ...
    assert len(rejected - set(bad.tolist())) <= 0.002 * obs.shape[0]          # ... and few inliers lost
    assert np.abs(_centres(res.cameras) - _centres(cams)).max() < 0.02
    assert res.initial_cost > res.final_cost


def test_loss_functions_match_ceres_definitions():
    s = np.array([0.0, 0.25, 1.0, 4.0, 100.0])
    a = 2.0
    u = s / a**2
    expect = {"trivial": s,
              "huber": a**2 * np.where(u <= 1, u, 2 * np.sqrt(u) - 1),
              "cauchy": a**2 * np.log1p(u),
              "soft_l1": a**2 * 2 * (np.sqrt(1 + u) - 1)}
    for name, rho in expect.items():
        loss = Loss(name, a)
        r0, r1, r2 = loss.evaluate(s)
        np.testing.assert_allclose(r0, rho, rtol=1e-14)
        h = 1e-6
        np.testing.assert_allclose(r1, (loss.evaluate(s + h)[0] - loss.evaluate(np.maximum(s - h, 0))[0])
                                   / (s + h - np.maximum(s - h, 0)), rtol=1e-5)
        if name != "huber":
            d1 = lambda x: loss.evaluate(x)[1]  # noqa: E731
            np.testing.assert_allclose(r2[1:], (d1(s[1:] + h) - d1(s[1:] - h)) / (2 * h), rtol=1e-4, atol=1e-12)
    with pytest.raises(ConfigError, match="unknown loss"):
        Loss("tukey")
    with pytest.raises(ConfigError, match="loss_scale"):
        Loss("huber", 0.0)


def test_convergence_tests_and_log():
    problem, _, _ = _control_block(3, ncam=5, npts=80)
    res = solve(problem, SolverOptions(max_iterations=2))
    assert res.termination == "max_iterations" and res.iterations == 2
    assert [row.iteration for row in res.log] == [0, 1, 2]
    assert all(np.isfinite([row.cost, row.gradient_norm, row.step_norm, row.tr_radius]).all() for row in res.log)
    assert "iter" in res.log[0].HEADER and len(res.log[1].line().split()) == 9
    res = solve(problem, SolverOptions(function_tolerance=0.0, parameter_tolerance=1e-6, max_iterations=100))
    assert res.termination in ("parameter_tolerance", "gradient_tolerance")
    seen = []
    solve(problem, SolverOptions(max_iterations=3, callback=seen.append, label="test"))
    assert len(seen) == 5 and all(isinstance(r, IterationLog) for r in seen[:4])
    assert isinstance(seen[4], SolveSummary) and seen[4].iterations == 3 and "adjustment test: 3 iterations" in \
        seen[4].line()
    already = solve(problem.replace(cameras=res.cameras, points=res.points),
                    SolverOptions(gradient_tolerance=1e30))
    assert already.termination == "gradient_tolerance" and already.iterations == 0


def test_memory_is_linear_in_observations():
    """No (nobs x nparams) array: the biggest per-iteration array grows with the pairs of observations."""
    import tracemalloc
    problem, _, _ = _control_block(4, ncam=8, npts=600)
    tracemalloc.start()
    solve(problem, SolverOptions(max_iterations=2))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    nobs, nparams = problem.n_observations, 9 * problem.n_cameras + 3 * problem.n_points
    dense_jacobian = 2 * nobs * nparams * 8
    assert peak < 0.1 * dense_jacobian


def test_problem_validation():
    cams, pts, ci, pi, obs, _ = synthetic_block(0, ncam=3, npts=10)
    model = BALCameraModel()
    with pytest.raises(ConfigError, match="cameras have 6 parameters"):
        Problem(cameras=cams[:, :6], points=pts, cam_idx=ci, pt_idx=pi, observed=obs, model=model)
    with pytest.raises(ConfigError, match="point index"):
        Problem(cameras=cams, points=pts, cam_idx=ci, pt_idx=pi + 100, observed=obs, model=model)
    with pytest.raises(ConfigError, match="sigma_px"):
        Problem(cameras=cams, points=pts, cam_idx=ci, pt_idx=pi, observed=obs, model=model, sigma_px=0.0)
    with pytest.raises(ConfigError, match="fixed_points"):
        Problem(cameras=cams, points=pts, cam_idx=ci, pt_idx=pi, observed=obs, model=model, fixed_points=[True, False])
    with pytest.raises(ConfigError, match="linear solver"):
        SolverOptions(linear_solver="qr")


def test_check_point_with_one_ray_reports_nan_not_a_crash():
    """After rejection a check point may keep a single ray: it cannot be intersected, so its error is NaN."""
    problem = _control_block(seed=3)[0]
    single = 12  # the first check point
    keep = (problem.pt_idx != single) | (problem.cam_idx == 0)
    problem = Problem(cameras=problem.cameras, points=problem.points, cam_idx=problem.cam_idx[keep],
                      pt_idx=problem.pt_idx[keep], observed=problem.observed[keep], model=problem.model,
                      sigma_px=SIGMA_PX, fixed_camera_params=problem.fixed_camera_params,
                      point_prior=problem.point_prior, check_points=problem.check_points)
    result = solve(problem)
    err = result.check_point_errors
    assert np.isnan(err[0]).all() and np.isfinite(err[1:]).all()


def test_check_point_whose_rays_do_not_meet_is_not_measured():
    """A check point marked where two cameras' rays are parallel (marks of two different features) has no
    intersection: its error is NaN (not measured), not wherever Gauss-Newton had wandered off to; the others stay."""
    problem, cams, pts = _control_block()
    d = pts[0] - _centres(cams)[0]
    d /= np.linalg.norm(d)
    far = _centres(cams)[4] + 1e9 * d  # camera 4's pixel of camera 0's ray direction
    m = BALCameraModel()
    k = 12  # the first check point: observed in cameras 0 and 4 only
    obs_k = np.vstack([m.project(cams, pts[None, 0], np.array([0]), np.array([0])),
                       m.project(cams, far[None], np.array([4]), np.array([0]))])
    keep = problem.pt_idx != k
    p = problem.replace(cam_idx=np.r_[problem.cam_idx[keep], 0, 4], pt_idx=np.r_[problem.pt_idx[keep], k, k],
                        observed=np.vstack([problem.observed[keep], obs_k]), active=None, sigma_px=SIGMA_PX)
    res = solve(p)
    assert np.isnan(res.check_point_errors[0]).all(), res.check_point_errors[0]
    assert np.isfinite(res.check_point_errors[1:]).all()
    assert np.sqrt(np.mean(res.check_point_errors[1:] ** 2)) < 0.2 * 0.025
