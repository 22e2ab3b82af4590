"""A bundle-adjustment problem: parameter blocks, observations, weights, fixed blocks, priors and check points.

The description is generic so that the same solver adjusts BAL cameras and, later, geoortho sensor models:

* **Camera blocks**: ``cameras`` is ``(ncam, p)``; every camera has ``p`` parameters (any ``p``: 9 for BAL, 2..6 for
  an RPC bias, 6+ for a frame camera). Cameras with fewer parameters than others are padded and the padding fixed
  through ``fixed_camera_params``.
* **Point blocks**: ``points`` is ``(npts, 3)`` in the model's Cartesian frame (BAL: the scene frame; sensor blocks: a
  local east-north-up frame in metres, so that the 3 coordinates have comparable scales).
* **Observations**: ``observed[k]`` is the image position of point ``pt_idx[k]`` in camera ``cam_idx[k]`` (pixels), with
  standard deviations ``sigma_px`` (residuals are divided by them before the loss).
* **Residual model**: an object with ``n_camera_params`` and ``project(cameras, points, cam_idx, pt_idx, jacobians=)``
  returning the predicted positions ``(nobs, 2)`` and, with ``jacobians=True``, the analytic Jacobians
  ``(nobs, 2, p)`` and ``(nobs, 2, 3)``. A sensor-model adapter builds these from ``SensorModel.derivatives()``.
* **Fixed** camera parameters and points do not move (a GCP known exactly, a padded parameter, a reference camera).
* **Priors**: ``camera_prior`` and ``point_prior`` (:class:`Prior`) add ``((x - mean) / sigma)^2`` terms, e.g. GPS
  camera centres or surveyed ground control with their standard deviations; ``sigma = inf`` means no prior.
* **Check points** (``check_points``) never enter the fit: their observations are set aside and, after the fit, the
  points are intersected from the adjusted cameras and compared with their stated coordinates in ``points``. The
  intersection starts at ``check_start`` where it is given and finite (e.g. the intersection of the points' rays),
  else at the stated coordinates: a stated position far from where the rays meet (a placeholder height above the
  cameras, a blunder in the file) is no start for it.
* ``active`` marks the observations that enter the fit (outlier rejection turns some off).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..errors import ConfigError


class ResidualModel(Protocol):
    """What the solver needs from a camera model."""

    n_camera_params: int

    def project(self, cameras, points, cam_idx, pt_idx, *, jacobians: bool = False):
        """``pred`` (nobs, 2) in pixels, plus ``J_cam`` (nobs, 2, p) and ``J_pt`` (nobs, 2, 3) when ``jacobians``."""


@dataclass(frozen=True)
class Prior:
    """Independent Gaussian priors on the rows of a parameter array.

    Attributes
    ----------
    mean : ndarray, shape (n, k)
        Prior values, in the parameters' units.
    sigma : ndarray, shape (n, k)
        Standard deviations in the same units; ``inf`` where there is no prior.
    """

    mean: np.ndarray
    sigma: np.ndarray

    def weights(self, shape) -> tuple[np.ndarray, np.ndarray]:
        """``(mean, 1 / sigma^2)`` broadcast to ``shape`` (zero weight where sigma is inf)."""
        mean = np.broadcast_to(np.asarray(self.mean, dtype=np.float64), shape)
        sigma = np.broadcast_to(np.asarray(self.sigma, dtype=np.float64), shape)
        if np.any(~(sigma > 0)):
            raise ConfigError("prior standard deviations must be positive (inf for none)", field="sigma")
        return mean, 1.0 / (sigma * sigma)


@dataclass
class Problem:
    """A bundle-adjustment problem (see the module docstring)."""

    cameras: np.ndarray
    points: np.ndarray
    cam_idx: np.ndarray
    pt_idx: np.ndarray
    observed: np.ndarray
    model: ResidualModel
    sigma_px: np.ndarray | float | None = None
    fixed_camera_params: np.ndarray | None = None
    fixed_points: np.ndarray | None = None
    camera_prior: Prior | None = None
    point_prior: Prior | None = None
    check_points: np.ndarray | None = None
    check_start: np.ndarray | None = None
    active: np.ndarray | None = None
    camera_parameter_names: tuple[str, ...] = field(default=())

    def __post_init__(self):
        self.cameras = np.array(self.cameras, dtype=np.float64, ndmin=2)
        self.points = np.array(self.points, dtype=np.float64, ndmin=2)
        self.cam_idx = np.asarray(self.cam_idx, dtype=np.intp).reshape(-1)
        self.pt_idx = np.asarray(self.pt_idx, dtype=np.intp).reshape(-1)
        self.observed = np.asarray(self.observed, dtype=np.float64)
        ncam, p = self.cameras.shape
        npts = self.points.shape[0]
        nobs = self.cam_idx.size
        if p != self.model.n_camera_params:
            raise ConfigError(f"cameras have {p} parameters, the model expects {self.model.n_camera_params}",
                              field="cameras")
        if self.points.shape != (npts, 3):
            raise ConfigError(f"points must be (n, 3), got {self.points.shape}", field="points")
        if self.pt_idx.size != nobs or self.observed.shape != (nobs, 2):
            raise ConfigError("cam_idx, pt_idx and observed (n, 2) must describe the same observations",
                              field="observed")
        if nobs == 0:
            raise ConfigError("no observations", field="observed")
        if self.cam_idx.min() < 0 or self.cam_idx.max() >= ncam:
            raise ConfigError("camera index out of range", field="cam_idx")
        if self.pt_idx.min() < 0 or self.pt_idx.max() >= npts:
            raise ConfigError("point index out of range", field="pt_idx")
        if not np.all(np.isfinite(self.observed)):
            raise ConfigError("observations must be finite", field="observed")
        if self.sigma_px is not None:
            s = np.asarray(self.sigma_px, dtype=np.float64)
            s = np.broadcast_to(s[:, None] if s.ndim == 1 else s, (nobs, 2)).copy()
            if np.any(~(s > 0)) or not np.all(np.isfinite(s)):
                raise ConfigError("observation standard deviations must be positive and finite", field="sigma_px")
            self.sigma_px = s
        self.fixed_camera_params = _mask(self.fixed_camera_params, (ncam, p), "fixed_camera_params")
        self.fixed_points = _mask(self.fixed_points, (npts,), "fixed_points")
        self.check_points = _mask(self.check_points, (npts,), "check_points")
        if self.check_start is not None:
            self.check_start = np.asarray(self.check_start, dtype=np.float64)
            if self.check_start.shape != (npts, 3):
                raise ConfigError(f"check_start must be (n, 3) like points, got {self.check_start.shape}",
                                  field="check_start")
        self.active = ~np.zeros(nobs, bool) if self.active is None else _mask(self.active, (nobs,), "active")

    @property
    def n_cameras(self) -> int:
        return self.cameras.shape[0]

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def n_observations(self) -> int:
        return self.cam_idx.size

    def fit_mask(self) -> np.ndarray:
        """Observations that enter the fit: active and not of a check point."""
        return self.active & ~self.check_points[self.pt_idx]

    def replace(self, **changes) -> "Problem":
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def residuals(self, cameras=None, points=None) -> np.ndarray:
        """Residuals ``predicted - observed`` of every observation, in pixels, shape (nobs, 2)."""
        cameras = self.cameras if cameras is None else cameras
        points = self.points if points is None else points
        return self.model.project(cameras, points, self.cam_idx, self.pt_idx) - self.observed

    def cost(self, cameras=None, points=None) -> float:
        """``0.5 * sum(r^2)`` over the fitted observations, with weights and without loss or priors."""
        r = self.residuals(cameras, points)
        if self.sigma_px is not None:
            r = r / self.sigma_px
        m = self.fit_mask()
        return 0.5 * float(np.einsum("ij,ij->", r[m], r[m]))


def _mask(value, shape, name):
    if value is None:
        return np.zeros(shape, dtype=bool)
    m = np.asarray(value, dtype=bool)
    try:
        return np.broadcast_to(m, shape).copy()
    except ValueError:
        raise ConfigError(f"expected a boolean mask of shape {shape}, got {m.shape}", field=name) from None
