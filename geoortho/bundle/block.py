"""The sensor-block adjustment: any sensor models, tie points, ground control, camera priors and check points.

:func:`adjust_block` is the pure core (models, tie-point tracks and control points in; adjusted models, solver results
and a report out). It builds a :class:`geoortho.adjust.Problem` whose camera blocks are the models' own adjustable
parameters (:meth:`~geoortho.sensor.SensorModel.parameters`) and whose points are ENU metres of a local frame
(:class:`~geoortho.bundle.local.LocalFrame`), and solves it with :func:`geoortho.adjust.solve_with_rejection`.

* **Tie points** start at the least-squares intersection of their rays (each ray traced between two heights through
  ``image_to_ground``, so any sensor model works), or on the terrain along the first ray when the rays are nearly
  parallel or the intersection does not project back into every image.
* **GCPs** have priors on their stated coordinates (``sigma_m`` east, north, up) and their image observations enter
  the fit; **check points** never do: after the fit they are intersected from the adjusted models (cameras held
  fixed, starting from the intersection of their rays, not from their stated coordinates) and their errors are
  reported in metres (east, north, up).
* **Camera priors**: every parameter gets a prior around its starting value with the standard deviation given by name
  in :attr:`BundleConfig.parameter_sigma`, else the model's own default (:meth:`SensorModel.prior_sigmas`, which
  also turns :attr:`BundleConfig.position_sigma_m` into a prior on a sensor position, e.g. a drone's GPS), otherwise
  a weak one (``weak_prior * Parameter.scale``) that only fixes the gauge of a block without control.
* **Terrain prior** (optional, :attr:`BundleConfig.terrain_sigma_m`): tie-point heights are pulled towards the
  terrain, which fixes the block's height where nothing else does.
* **Before / after**: the same problem is first solved with every camera held fixed (only the points move, by least
  squares, without the terrain prior), which gives the residuals of the models as they were; then everything is
  adjusted, with a robust loss and rejection of observations above ``reject_sigma``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..adjust import Loss, Prior, Problem, SolverOptions, solve, solve_with_rejection
from ..dem import ConstantHeight
from ..errors import ConfigError
from .adapter import SensorBlock
from .control import ControlPoints
from .local import LocalFrame
from .rays import intersect_rays, on_terrain


@dataclass(frozen=True)
class BundleConfig:
    """Settings of :func:`adjust_block`.

    Attributes
    ----------
    tie_sigma_px : float
        Standard deviation of a tie-point image coordinate (pixels).
    parameter_sigma : dict
        Prior standard deviation by parameter name, around the starting value (e.g. ``{"east_m": 3.0}``), in the
        parameter's unit. ``0`` holds a parameter fixed. It overrides the models' own (``prior_sigmas()``).
    position_sigma_m : (float, float, float) or None
        A prior on each sensor position that has one (east, north, up metres; a frame camera's GPS centre), passed
        to :meth:`~geoortho.sensor.SensorModel.prior_sigmas`.
    weak_prior : float or None
        Parameters without a sigma (here or from the model) get a prior of ``weak_prior * Parameter.scale``
        (for the gauge only: frame angles 1 rad, positions 1 km); None: no prior.
    loss, loss_scale : str, float
        Robust loss on whitened residuals (see :class:`geoortho.adjust.Loss`).
    reject_sigma : float or None
        Reject observations whose whitened residual norm exceeds this after the fit, and solve again.
    max_iterations : int
    init : {'rays', 'dem'}
        How tie points start (see the module docstring).
    covariance : bool
        Also compute the standard deviations of the adjusted parameters.
    function_tolerance : float
        Relative cost change that ends each round of the adjustment.
    terrain_sigma_m : float or None
        Give every tie point a prior on its height: the terrain's height under its starting position, with this
        standard deviation (metres). It ties the block to the stated terrain where nothing else fixes its height
        (no GCPs; GPS altitudes of unknown datum; the along-track parallax of an RPC pair). None: no prior.
    """

    tie_sigma_px: float = 1.0
    parameter_sigma: dict = field(default_factory=dict)
    position_sigma_m: tuple | None = None
    weak_prior: float | None = 1e3
    loss: str = "huber"
    loss_scale: float = 2.0
    reject_sigma: float | None = 3.0
    max_iterations: int = 50
    init: str = "rays"
    covariance: bool = False
    terrain_sigma_m: float | None = None
    #: Relative cost change that ends a round (Ceres's 1e-6 spends most of a block's iterations on a robust loss's
    #: linear tail: on Toledo, 20 of 40 iterations for 4e-6 of the cost).
    function_tolerance: float = 1e-5
    #: The reduced camera system's solver (:class:`geoortho.adjust.SolverOptions`): auto, dense, sparse or pcg.
    linear_solver: str = "auto"

    def __post_init__(self):
        if not self.tie_sigma_px > 0:
            raise ConfigError("tie_sigma_px must be positive", field="tie_sigma_px")
        if self.init not in ("rays", "dem"):
            raise ConfigError(f"init must be 'rays' or 'dem', got {self.init!r}", field="init")
        if self.terrain_sigma_m is not None and not self.terrain_sigma_m > 0:
            raise ConfigError("terrain_sigma_m must be positive", field="terrain_sigma_m")
        if self.reject_sigma is not None and not self.reject_sigma > 0:
            raise ConfigError("reject_sigma must be positive", field="reject_sigma")
        if self.position_sigma_m is not None and not (len(self.position_sigma_m) == 3
                                                      and all(v > 0 for v in self.position_sigma_m)):
            raise ConfigError("position_sigma_m needs three positive values (east, north, up metres)",
                              field="position_sigma_m")
        for k, v in self.parameter_sigma.items():
            if not (v >= 0):
                raise ConfigError(f"prior sigma of {k} must be >= 0", field="parameter_sigma")


@dataclass
class BlockResult:
    """What :func:`adjust_block` returns.

    Attributes
    ----------
    models : list of SensorModel
        Adjusted models (same order as the input).
    initial_models : list of SensorModel
    frame : LocalFrame
        Frame of ``problem.points`` (ENU metres).
    problem : Problem
    before, after : SolverResult
        Cameras fixed (points only), and the full adjustment.
    kinds : ndarray of str, shape (npts,)
        ``tie``, ``gcp`` or ``check`` per point.
    point_ids : list of str
    report : dict
        See :func:`geoortho.bundle.report.block_report`.
    """

    models: list
    initial_models: list
    frame: LocalFrame
    problem: Problem
    before: object
    after: object
    kinds: np.ndarray
    point_ids: list
    image_names: list
    report: dict = field(default_factory=dict)
    covariance: dict | None = None


def _centre_frame(models, terrain) -> LocalFrame:
    lons, lats, hs = [], [], []
    for m in models:
        lon, lat, h = m.image_to_ground_dem(m.width / 2.0, m.height / 2.0, terrain)
        if not np.isfinite(lon):
            h = float(np.mean(m.height_range_m()))
            lon, lat = m.image_to_ground(m.width / 2.0, m.height / 2.0, h)
        lons.append(float(lon))
        lats.append(float(lat))
        hs.append(float(h))
    if not np.isfinite(lons).any():
        raise ConfigError("no image centre reaches the ground: cannot place the local frame", field="models")
    return LocalFrame.around(lons, lats, hs, models[0].ellipsoid)


def _image_index(names, image):
    import os

    keys = {}
    for k, n in enumerate(names):
        base = os.path.basename(n)
        for key in (n, base, os.path.splitext(base)[0], base.lower(), os.path.splitext(base)[0].lower()):
            keys.setdefault(key, k)
    base = os.path.basename(image)
    for key in (image, base, os.path.splitext(base)[0], base.lower(), os.path.splitext(base)[0].lower()):
        if key in keys:
            return keys[key]
    return -1


def adjust_block(models, tracks=None, *, image_names=None, control: ControlPoints | None = None, terrain=None,
                 config: BundleConfig | None = None, progress=None, intrinsics: str = "none") -> BlockResult:
    """Adjust a block of sensor models (see the module docstring).

    Parameters
    ----------
    models : sequence of SensorModel
        Starting models; their :meth:`~geoortho.sensor.SensorModel.parameters` are adjusted.
    tracks : geoortho.tiepoints.Tracks, optional
        Tie-point observations (image indices into ``models``, ``(col, row)`` GDAL convention).
    image_names : sequence of str, optional
        Names matched against the control points' image names (default: the models' ``source``).
    control : ControlPoints, optional
        GCPs and check points (their ``kind``).
    terrain : DEM or ConstantHeight, optional
        For the local frame, the tie-point starting heights and the fallback start on the terrain.
    config : BundleConfig, optional
    progress : callable, optional
        Called with each :class:`geoortho.adjust.IterationLog`.
    intrinsics : {'none', 'per_image', 'shared'}
        Self-calibration (the models' intrinsic groups: for frame cameras focal length, principal point, Brown k1,
        k2), in each image's block or shared per camera; see :mod:`geoortho.bundle.intrinsics`.

    Returns
    -------
    BlockResult
    """
    from . import intrinsics as intr
    from .report import block_report

    cfg = config or BundleConfig()
    models = list(models)
    mode = intr.check_mode(intrinsics)
    kw = dict(image_names=image_names, control=control, terrain=terrain, config=config, progress=progress)
    if mode == "shared":
        return _adjust_shared(models, tracks, **kw)
    start_models = models
    if mode == "per_image":
        models = intr.with_intrinsics(models)
    names = _image_names(image_names, models)
    if terrain is None:
        terrain = ConstantHeight(float(np.mean([np.mean(m.height_range_m()) for m in models])))
    frame = _centre_frame(models, terrain)
    block = SensorBlock(models, frame)
    cams0 = block.initial_cameras()
    obs = _observations(tracks, control if control is not None else ControlPoints.empty(), names, cfg)
    pts = _starting_points(block, cams0, obs, terrain, cfg)
    obs, pts, start = _usable_observations(block, cams0, obs, pts, terrain, cfg)
    problem, gcp_prior = _problem(block, cams0, obs, pts, terrain, cfg, check_start=start)
    before, after, cov = _solve(problem, gcp_prior, block, cfg, progress)
    result = BlockResult(models=block.adjusted(after.cameras), initial_models=start_models, frame=frame,
                         problem=problem, before=before, after=after, kinds=obs.kinds, point_ids=obs.point_ids,
                         image_names=names, covariance=cov)
    result.report = block_report(result, unmatched_images=obs.unmatched)
    return result


def _adjust_shared(models, tracks, **kw) -> BlockResult:
    """Shared self-calibration in two stages (see :mod:`geoortho.bundle.intrinsics`)."""
    from . import intrinsics as intr

    groups = intr.camera_groups(models)
    first = adjust_block(models, tracks, intrinsics="per_image", **kw)
    shared = intr.with_shared(models, groups, intr.shared_intrinsics(first.models, groups))
    result = adjust_block(shared, tracks, intrinsics="none", **kw)
    result.initial_models = models
    result.report["intrinsics"] = {"mode": "shared", "groups": [int(g) for g in groups]}
    return result


def _image_names(image_names, models) -> list:
    names = list(image_names) if image_names is not None else [str(m.source or f"image{k}")
                                                                for k, m in enumerate(models)]
    if len(names) != len(models):
        raise ConfigError(f"{len(names)} image names for {len(models)} models", field="image_names")
    return names


@dataclass
class _Observations:
    """Image observations (tie points first, then control) and their points, as the solver will number them."""

    cam_idx: np.ndarray
    pt_idx: np.ndarray
    xy: np.ndarray
    sigma_px: np.ndarray
    n_tie: int
    kinds: np.ndarray          # per point: tie, gcp, check
    point_ids: list
    ground: np.ndarray         # per point: stated (lon, lat, h) of control, NaN for ties
    sigma_m: np.ndarray        # per point: control ground sigmas (inf for ties)
    unmatched: list

    def subset(self, usable, keep_pt):
        """Observations ``usable`` and points ``keep_pt``, points renumbered, sorted by camera."""
        new_index = np.cumsum(keep_pt) - 1
        cam, pt = self.cam_idx[usable], new_index[self.pt_idx[usable]]
        order = np.argsort(cam, kind="stable")
        return _Observations(cam[order], pt[order], self.xy[usable][order], self.sigma_px[usable][order],
                             self.n_tie, self.kinds[keep_pt], [p for p, k in zip(self.point_ids, keep_pt) if k],
                             self.ground[keep_pt], self.sigma_m[keep_pt], self.unmatched)


def _observations(tracks, control: ControlPoints, names, cfg: BundleConfig) -> _Observations:
    cam_l, pt_l, xy_l, sig_l = [], [], [], []
    n_tie = 0
    if tracks is not None and tracks.point.size:
        n_tie = tracks.n_points
        cam_l.append(tracks.image)
        pt_l.append(tracks.point)
        xy_l.append(tracks.xy)
        sig_l.append(np.full(tracks.point.size, cfg.tie_sigma_px))
    unmatched = []
    if control.obs_point.size:
        ci = np.array([_image_index(names, im) for im in control.obs_image], dtype=np.intp)
        unmatched = sorted({control.obs_image[k] for k in np.flatnonzero(ci < 0)})
        m = ci >= 0
        cam_l.append(ci[m])
        pt_l.append(control.obs_point[m] + n_tie)
        xy_l.append(control.obs_xy[m])
        sig_l.append(control.obs_sigma_px[m])
    if not cam_l:
        raise ConfigError("no observations: give tie points or control points", field="tracks")
    n_ctl = len(control)
    ground = np.full((n_tie + n_ctl, 3), np.nan)
    sigma_m = np.full((n_tie + n_ctl, 3), np.inf)
    if n_ctl:
        ground[n_tie:] = np.column_stack([control.lon, control.lat, control.h])
        sigma_m[n_tie:] = control.sigma_m
    return _Observations(np.concatenate(cam_l).astype(np.intp), np.concatenate(pt_l).astype(np.intp),
                         np.vstack(xy_l), np.concatenate(sig_l), n_tie,
                         np.array(["tie"] * n_tie + list(control.kind), dtype=object),
                         [f"T{k}" for k in range(n_tie)] + list(control.ids), ground, sigma_m, unmatched)


def _starting_points(block, cams0, obs: _Observations, terrain, cfg: BundleConfig) -> np.ndarray:
    """ENU starts: control at its stated coordinates, ties at their rays' intersection (else on the terrain)."""
    n_tie, npts = obs.n_tie, len(obs.kinds)
    pts = np.full((npts, 3), np.nan)
    if npts > n_tie:
        g = obs.ground[n_tie:]
        pts[n_tie:] = block.frame.from_geodetic(g[:, 0], g[:, 1], g[:, 2])
    if n_tie:
        t = obs.pt_idx < n_tie
        sel = (obs.cam_idx[t], obs.pt_idx[t], obs.xy[t], n_tie, terrain)
        if cfg.init == "rays":
            p, ok = intersect_rays(block, cams0, *sel)
        else:
            p, ok = np.full((n_tie, 3), np.nan), np.zeros(n_tie, bool)
        pts[:n_tie] = p
        if not ok.all():
            pts[:n_tie][~ok] = on_terrain(block, cams0, *sel)[~ok]
    return pts


def _usable_observations(block, cams0, obs: _Observations, pts, terrain, cfg: BundleConfig):
    """Keep observations that project at the start (restarting far-off ties on the terrain, check points from
    :func:`_check_starts`) and points with rays enough (ties and check points two, GCPs any); returns the subset,
    its points (unknown starts at 0) and the check points' starts."""
    npts = len(obs.kinds)
    start = _check_starts(block, cams0, obs, pts, terrain)
    pred = block.project(cams0, np.nan_to_num(start), obs.cam_idx, obs.pt_idx)
    if obs.n_tie:
        # a tie point whose start is far off in some image was intersected wrongly: start it on the terrain instead
        err = np.hypot(*(pred - obs.xy).T)
        far = (obs.pt_idx < obs.n_tie) & ~(err < 50.0 * cfg.tie_sigma_px + 20.0)
        if far.any():
            redo = np.unique(obs.pt_idx[far])
            alt = on_terrain(block, cams0, obs.cam_idx, obs.pt_idx, obs.xy, npts, terrain)
            pts[redo] = start[redo] = alt[redo]
            pred = block.project(cams0, np.nan_to_num(start), obs.cam_idx, obs.pt_idx)
    usable = np.isfinite(pred).all(axis=1) & np.isfinite(start[obs.pt_idx]).all(axis=1)
    counts = np.bincount(obs.pt_idx[usable], minlength=npts)
    usable &= ~((obs.kinds[obs.pt_idx] != "gcp") & (counts[obs.pt_idx] < 2))  # tie and check points need two rays
    counts = np.bincount(obs.pt_idx[usable], minlength=npts)
    keep_pt = (counts > 0) | (obs.kinds == "gcp")
    pts, start = pts[keep_pt], start[keep_pt]
    pts[~np.isfinite(pts)] = 0.0
    return obs.subset(usable, keep_pt), pts, start


def _check_starts(block, cams0, obs: _Observations, pts, terrain):
    """``pts`` with each check point where its intersection will start: the least-squares intersection of its rays
    (the models as they start), else its stated coordinates, else on the terrain along its first ray, the first of
    these in front of every camera that sees it. The stated coordinates only grade a check point: they may be far
    from where its rays meet (a placeholder height above the cameras, a blunder in the file)."""
    chk = obs.kinds == "check"
    start = pts.copy()
    if not chk.any():
        return start
    m = chk[obs.pt_idx]
    ci, pi = obs.cam_idx[m], obs.pt_idx[m]
    sel = (ci, pi, obs.xy[m], len(obs.kinds), terrain)
    todo = chk.copy()
    for cand in (intersect_rays(block, cams0, *sel)[0], pts, on_terrain(block, cams0, *sel)):
        finite = np.isfinite(cand).all(axis=1)
        pred = block.project(cams0, np.nan_to_num(cand), ci, pi)
        behind = np.bincount(pi[~np.isfinite(pred).all(axis=1)], minlength=len(chk)) > 0
        good = todo & finite & ~behind
        start[good] = cand[good]
        todo &= ~good
    return start


def camera_priors(block, cams0, cfg: BundleConfig):
    """Prior sigmas and held-fixed flags of every camera parameter: ``cfg.parameter_sigma`` by name, else the
    model's :meth:`~geoortho.sensor.SensorModel.prior_sigmas`, else the weak gauge prior; sigma 0 holds fixed."""
    prior_sigma = np.full(cams0.shape, np.inf)
    fixed = block.padding().copy()
    for c, m in enumerate(block.models):
        sigmas = {**m.prior_sigmas(position_sigma_m=cfg.position_sigma_m), **cfg.parameter_sigma}
        for k, p in enumerate(m.parameters()):
            s = sigmas.get(p.name)
            if s is None:
                s = np.inf if cfg.weak_prior is None else cfg.weak_prior * p.scale
            if s == 0:
                fixed[c, k] = True
            else:
                prior_sigma[c, k] = s
    return prior_sigma, fixed


def _problem(block, cams0, obs: _Observations, pts, terrain, cfg: BundleConfig, check_start=None):
    """The solver's problem, and the point prior of the "before" solve (the GCPs' only: no terrain prior)."""
    prior_sigma, fixed = camera_priors(block, cams0, cfg)
    frame, kinds = block.frame, obs.kinds
    gcp_mask = kinds == "gcp"
    point_sigma = np.where(gcp_mask[:, None], obs.sigma_m, np.inf)
    point_mean = pts.copy()
    gcp_prior = Prior(mean=pts.copy(), sigma=point_sigma.copy())
    if cfg.terrain_sigma_m is not None and np.any(kinds == "tie"):
        tie = np.flatnonzero(kinds == "tie")
        lon, lat, _ = frame.to_geodetic(pts[tie])
        th, valid = terrain.heights(lon, lat, ellipsoid=frame.ellipsoid)
        ok = valid & np.isfinite(th)
        point_mean[tie[ok], 2] = frame.from_geodetic(lon[ok], lat[ok], th[ok])[:, 2]
        point_sigma[tie[ok], 2] = cfg.terrain_sigma_m
    fixed_pts = gcp_mask & np.all(point_sigma == 0, axis=1)
    point_sigma = np.where(point_sigma == 0, np.inf, point_sigma)
    return Problem(cameras=cams0, points=pts, cam_idx=obs.cam_idx, pt_idx=obs.pt_idx, observed=obs.xy, model=block,
                   sigma_px=obs.sigma_px, fixed_camera_params=fixed, fixed_points=fixed_pts,
                   camera_prior=Prior(mean=cams0.copy(), sigma=prior_sigma),
                   point_prior=Prior(mean=point_mean, sigma=point_sigma), check_points=kinds == "check",
                   check_start=check_start, camera_parameter_names=tuple(f"p{k}" for k in range(block.n_camera_params))), gcp_prior


def _solve(problem: Problem, gcp_prior: Prior, block, cfg: BundleConfig, progress):
    """Before (cameras fixed, points only, GCP priors only), then the full adjustment; covariance if asked.

    The before solve is least squares (a forward intersection: a robust loss converges linearly there, 50 iterations
    for what least squares does in 2)."""
    loss = Loss(cfg.loss, cfg.loss_scale)
    before = solve(problem.replace(fixed_camera_params=np.ones_like(problem.fixed_camera_params),
                                   point_prior=gcp_prior),
                   SolverOptions(max_iterations=cfg.max_iterations, linear_solver=cfg.linear_solver, callback=progress,
                                 label="before (cameras held)"))
    start = problem.replace(points=_restore(problem, before.points))
    options = SolverOptions(max_iterations=cfg.max_iterations, loss=loss, function_tolerance=cfg.function_tolerance,
                            linear_solver=cfg.linear_solver, callback=progress, label="of the block")
    if cfg.reject_sigma is None:
        after = solve(start, options)
    else:
        after = solve_with_rejection(start, options, threshold=cfg.reject_sigma)
    cov = None
    if cfg.covariance:
        from .covariance import parameter_covariance

        cov = parameter_covariance(problem.replace(cameras=after.cameras, points=after.points,
                                                   active=_active(problem, after)), block)
    return before, after, cov


def _restore(problem, points):
    pts = points.copy()
    pts[problem.check_points] = problem.points[problem.check_points]
    return pts


def _active(problem, result):
    a = problem.active.copy()
    a[result.rejected] = False
    return a
