"""The rigorous pushbroom (line-scan) sensor model: pure numpy, no file I/O.

A line-scan image is built one row at a time. Row ``row`` (GDAL convention: the centre of the first row is 0.5) is
exposed at time ``t(row)`` (:class:`LineTiming`); at that time the camera is at ``P(t)`` (body-fixed metres,
:class:`Ephemeris`) with the rotation ``M(t)`` from the camera frame to the body-fixed frame (:class:`Attitude`), and
the detector of column ``col`` looks along ``M(t) @ camera.look(col)`` (:mod:`.camera`).

* Image to ground follows that ray to the ellipsoid at the wanted height (exactly: the surface of points at
  geodetic height ``h``, found by Newton steps from the (a + h, b + h) ellipsoid that USGS CSM uses, with which it
  coincides on spheres).
* Ground to image solves for the row whose scan plane holds the point (secant iterations on the along-track
  offset of the point in the focal plane, from an initial guess by a projective fit of the model, with a bracketing
  fallback for points where the secant fails: flipped flight directions and jittery attitude), then reads the
  column from the detector coordinate.
* Optional light-path corrections (:mod:`.corrections`).
* Adjustable parameters (:meth:`PushbroomModel.parameters`): position offsets in the orbital frame (in-track,
  cross-track, radial, metres) and their drifts (m/s), attitude offsets (roll, pitch, yaw about the camera axes,
  radians) and their rates (rad/s); times are measured from the exposure time of the image's middle row.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from geoortho.body import WGS84, Ellipsoid
from geoortho.errors import ConfigError, ModelFormatError
from geoortho.sensor import Derivatives, Parameter, SensorModel, Status

from . import corrections as corr_mod
from .corrections import Corrections
from .interp import lagrange_quaternions, lagrange_uniform, quat_to_matrix, slerp

# -- time, position, attitude -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LineTiming:
    """Exposure time of image rows: a table of line rates.

    Segment ``k`` starts at row ``rows[k]``; a row in it is exposed at
    ``times[k] + periods[k] * (row - rows[k] + offset)`` seconds. One segment is a constant line rate. CSM ISDs use
    their ``line_scan_rate`` table with ``offset = 0.5`` (their lines are 1-based ISIS lines); DigitalGlobe uses one
    segment starting at row 0.5 with the first-line time and ``offset = 0``.
    """

    rows: np.ndarray
    times: np.ndarray
    periods: np.ndarray
    offset: float = 0.0

    def __post_init__(self):
        arrs = [np.atleast_1d(np.asarray(getattr(self, k), dtype=np.float64)) for k in ("rows", "times", "periods")]
        if not (arrs[0].size == arrs[1].size == arrs[2].size >= 1) or not all(np.all(np.isfinite(a)) for a in arrs):
            raise ModelFormatError("line timing: rows, times and periods must be finite and of one length >= 1")
        if np.any(np.diff(arrs[0]) <= 0):
            raise ModelFormatError("line timing: segment start rows must increase")
        if np.any(arrs[2] == 0) or not (np.all(arrs[2] > 0) or np.all(arrs[2] < 0)):
            raise ModelFormatError("line timing: line periods must be non-zero and of one sign")
        for k, a in zip(("rows", "times", "periods"), arrs):
            a.setflags(write=False)
            object.__setattr__(self, k, a)

    def time(self, row):
        row = np.asarray(row, dtype=np.float64)
        k = np.clip(np.searchsorted(self.rows, row, side="right") - 1, 0, self.rows.size - 1)
        return self.times[k] + self.periods[k] * (row - self.rows[k] + self.offset)

    def to_dict(self):
        return {"rows": self.rows.tolist(), "times": self.times.tolist(), "periods": self.periods.tolist(),
                "offset": self.offset}


@dataclass(frozen=True)
class Ephemeris:
    """Uniformly sampled camera positions (and optionally velocities) in the body-fixed frame, metres and m/s.

    Interpolated by Lagrange polynomials of ``order`` nodes, the way USGS CSM does (see
    :func:`geoortho_pushbroom.interp.lagrange_uniform`). Without velocities they come from differentiating the
    position interpolation.
    """

    t0: float
    dt: float
    positions: np.ndarray
    velocities: np.ndarray | None = None
    order: int = 8

    def __post_init__(self):
        p = np.asarray(self.positions, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2 or not np.all(np.isfinite(p)):
            raise ModelFormatError(f"ephemeris: expected finite positions of shape (n >= 2, 3), got {p.shape}")
        if not (np.isfinite(self.dt) and self.dt > 0 and np.isfinite(self.t0)):
            raise ModelFormatError(f"ephemeris: sampling interval must be positive, got {self.dt}")
        object.__setattr__(self, "positions", p)
        if self.velocities is not None:
            v = np.asarray(self.velocities, dtype=np.float64)
            if v.shape != p.shape or not np.all(np.isfinite(v)):
                raise ModelFormatError("ephemeris: velocities must match the positions' shape")
            object.__setattr__(self, "velocities", v)

    @property
    def t_end(self):
        return self.t0 + (self.positions.shape[0] - 1) * self.dt

    def position(self, t):
        return lagrange_uniform(self.positions, self.t0, self.dt, t, self.order)

    def velocity(self, t):
        if self.velocities is not None:
            return lagrange_uniform(self.velocities, self.t0, self.dt, t, self.order)
        e = 1e-3 * self.dt
        return (self.position(np.asarray(t) + e) - self.position(np.asarray(t) - e)) / (2 * e)

    def to_dict(self):
        d = {"t0": self.t0, "dt": self.dt, "order": self.order, "positions": self.positions.tolist()}
        if self.velocities is not None:
            d["velocities"] = self.velocities.tolist()
        return d


@dataclass(frozen=True)
class Attitude:
    """Uniformly sampled quaternions ``(w, x, y, z)`` of the rotation from the platform frame to the body-fixed frame.

    ``method`` is ``"lagrange"`` (normalized Lagrange of ``order`` nodes, as USGS CSM) or ``"slerp"``. ``mount`` is a
    fixed rotation from the camera frame to the platform frame (identity when the quaternions already give the
    camera's attitude), so ``M(t) = R(q(t)) @ mount`` takes camera-frame vectors to the body-fixed frame.
    """

    t0: float
    dt: float
    quaternions: np.ndarray
    method: str = "lagrange"
    order: int = 8
    mount: np.ndarray | None = None

    def __post_init__(self):
        q = np.asarray(self.quaternions, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != 4 or q.shape[0] < 2 or not np.all(np.isfinite(q)):
            raise ModelFormatError(f"attitude: expected finite quaternions of shape (n >= 2, 4), got {q.shape}")
        if np.any(np.linalg.norm(q, axis=1) < 1e-6):
            raise ModelFormatError("attitude: a quaternion has zero length")
        if not (np.isfinite(self.dt) and self.dt > 0 and np.isfinite(self.t0)):
            raise ModelFormatError(f"attitude: sampling interval must be positive, got {self.dt}")
        if self.method not in ("lagrange", "slerp"):
            raise ConfigError(f"attitude interpolation must be 'lagrange' or 'slerp', got {self.method!r}")
        object.__setattr__(self, "quaternions", q)
        if self.mount is not None:
            m = np.asarray(self.mount, dtype=np.float64).reshape(3, 3)
            if not np.allclose(m @ m.T, np.eye(3), atol=1e-6):
                raise ModelFormatError("attitude: the camera mount matrix is not a rotation")
            object.__setattr__(self, "mount", m)

    @property
    def t_end(self):
        return self.t0 + (self.quaternions.shape[0] - 1) * self.dt

    def matrix(self, t):
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        if self.method == "slerp":
            times = self.t0 + self.dt * np.arange(self.quaternions.shape[0])
            q = slerp(times, self.quaternions, t)
        else:
            q = lagrange_quaternions(self.quaternions, self.t0, self.dt, t, self.order)
        m = quat_to_matrix(q)
        return m if self.mount is None else m @ self.mount

    def with_method(self, method: str) -> "Attitude":
        return replace(self, method=method)

    def to_dict(self):
        d = {"t0": self.t0, "dt": self.dt, "method": self.method, "order": self.order,
             "quaternions_wxyz": self.quaternions.tolist()}
        if self.mount is not None:
            d["mount"] = self.mount.tolist()
        return d


def euler_matrix(a):
    """CSM's ``calculateRotationMatrixFromEuler`` of angles (n, 3) (radians): Rz(c) @ Ry(b) @ Rx(a); (n, 3, 3)."""
    ca, sa = np.cos(a[:, 0]), np.sin(a[:, 0])
    cb, sb = np.cos(a[:, 1]), np.sin(a[:, 1])
    cc, sc = np.cos(a[:, 2]), np.sin(a[:, 2])
    m = np.empty(a.shape[:1] + (3, 3))
    m[:, 0, 0] = cb * cc
    m[:, 0, 1] = -ca * sc + sa * sb * cc
    m[:, 0, 2] = sa * sc + ca * sb * cc
    m[:, 1, 0] = cb * sc
    m[:, 1, 1] = ca * cc + sa * sb * sc
    m[:, 1, 2] = -sa * cc + ca * sb * sc
    m[:, 2, 0] = -sb
    m[:, 2, 1] = sa * cb
    m[:, 2, 2] = ca * cb
    return m


PARAMETER_NAMES = (
    "pos_in_track_m", "pos_cross_track_m", "pos_radial_m",
    "pos_in_track_rate_m_s", "pos_cross_track_rate_m_s", "pos_radial_rate_m_s",
    "roll_rad", "pitch_rad", "yaw_rad",
    "roll_rate_rad_s", "pitch_rate_rad_s", "yaw_rate_rad_s",
)


def _intersect(ellipsoid: Ellipsoid, p, d, h):
    """Nearest forward intersection of rays p + s d (d unit) with the surface at geodetic height h; (X, status)."""
    a, b = ellipsoid.a_m + h, ellipsoid.b_m + h
    k = (a * a) / (b * b)
    at = d[:, 0] ** 2 + d[:, 1] ** 2 + k * d[:, 2] ** 2
    bt = 2.0 * (d[:, 0] * p[:, 0] + d[:, 1] * p[:, 1] + k * d[:, 2] * p[:, 2])
    ct = p[:, 0] ** 2 + p[:, 1] ** 2 + k * p[:, 2] ** 2 - a * a
    disc = bt * bt - 4 * at * ct
    status = np.zeros(p.shape[0], dtype=np.int8)
    status[~(disc >= 0)] = Status.MISSED_TERRAIN
    sq = np.sqrt(np.maximum(disc, 0.0))
    s1 = (-bt - sq) / (2 * at)
    s2 = (-bt + sq) / (2 * at)
    s = np.where(s1 > 0, s1, s2)
    status[(status == 0) & ~(s > 0)] = Status.BEHIND_SENSOR
    s = np.where(status == 0, s, 0.0)
    # Newton steps along the ray to the exact geodetic height (a no-op on spheres).
    if ellipsoid.e2 > 0:
        for _ in range(3):
            x = p + s[:, None] * d
            lon, lat, hh = ellipsoid.ecef_to_geodetic(x[:, 0], x[:, 1], x[:, 2])
            lo, la = np.radians(lon), np.radians(lat)
            up = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], axis=1)
            dh = np.sum(d * up, axis=1)
            s = s - np.where(dh != 0, (hh - h) / np.where(dh != 0, dh, 1.0), 0.0)
    return p + s[:, None] * d, status


class PushbroomModel(SensorModel):
    """A rigorous line-scan camera (see the module docstring).

    Parameters
    ----------
    width, height : int
        Image size in columns and rows.
    timing : LineTiming
    ephemeris : Ephemeris
    attitude : Attitude
    camera : geoortho_pushbroom.camera.FocalPlane or geoortho_pushbroom.camera.LookAngles
    ellipsoid : geoortho.body.Ellipsoid
        The body's reference ellipsoid; positions are in its body-fixed frame (metres).
    height_range_m : (float, float)
        Ellipsoidal heights the model is meant for (used by RPC fitting and the contract tests).
    corrections : Corrections
        Light-path corrections (all off by default).
    parameter_values : sequence of 12 floats, optional
        Current values of the adjustable parameters (see :data:`PARAMETER_NAMES`), zero by default.
    """

    name = "pushbroom"

    def __init__(self, *, width, height, timing: LineTiming, ephemeris: Ephemeris, attitude: Attitude, camera,
                 ellipsoid: Ellipsoid = WGS84, height_range_m=(-500.0, 9000.0), corrections: Corrections | None = None,
                 parameter_values=None, source=None, metadata: dict | None = None, tol_px: float = 1e-9):
        self.width, self.height = int(width), int(height)
        if self.width <= 0 or self.height <= 0:
            raise ModelFormatError(f"image size must be positive, got {self.width} x {self.height}")
        self.timing, self.ephemeris, self.attitude, self.camera = timing, ephemeris, attitude, camera
        self.ellipsoid = ellipsoid
        lo, hi = (float(v) for v in height_range_m)
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ModelFormatError(f"height range must have min < max, got {(lo, hi)}")
        self._height_range = (lo, hi)
        self.corrections = corrections or Corrections()
        v = np.zeros(len(PARAMETER_NAMES)) if parameter_values is None else np.asarray(parameter_values, float)
        if v.shape != (len(PARAMETER_NAMES),) or not np.all(np.isfinite(v)):
            raise ConfigError(f"expected {len(PARAMETER_NAMES)} finite parameter values, got {v.shape}")
        self._params = v
        self.source = source
        self.metadata = dict(metadata or {})
        self.tol_px = float(tol_px)
        self.t_center = float(timing.time(0.5 * self.height))
        t_lo = max(ephemeris.t0, attitude.t0)
        t_hi = min(ephemeris.t_end, attitude.t_end)
        self._t_domain = (t_lo, t_hi)
        self._scales = None
        self._approx = None

    # -- small helpers ---------------------------------------------------------------------------------------------

    def height_range_m(self):
        return self._height_range

    def _copy(self, **kw):
        args = dict(width=self.width, height=self.height, timing=self.timing, ephemeris=self.ephemeris,
                    attitude=self.attitude, camera=self.camera, ellipsoid=self.ellipsoid,
                    height_range_m=self._height_range, corrections=self.corrections, parameter_values=self._params,
                    source=self.source, metadata=self.metadata, tol_px=self.tol_px)
        args.update(kw)
        m = type(self)(**args)
        if "ephemeris" not in kw and "attitude" not in kw and "timing" not in kw and "camera" not in kw:
            m._scales = self._scales
        return m

    def with_corrections(self, corrections: Corrections) -> "PushbroomModel":
        """The same camera with other light-path corrections."""
        return self._copy(corrections=corrections)

    def with_attitude_method(self, method: str) -> "PushbroomModel":
        """The same camera with attitude interpolated by ``"lagrange"`` or ``"slerp"``."""
        return self._copy(attitude=self.attitude.with_method(method))

    def _time_ok(self, t):
        lo, hi = self._t_domain
        span = hi - lo
        return (t >= lo - 0.05 * span) & (t <= hi + 0.05 * span)

    def _pose(self, t, *, params=None):
        """Camera positions (n, 3), velocities (n, 3) and camera-to-body rotations (n, 3, 3) at times t."""
        v = self._params if params is None else params
        p = self.ephemeris.position(t)
        vel = self.ephemeris.velocity(t)
        m = self.attitude.matrix(t)
        if np.any(v != 0):
            dt = (t - self.t_center)[:, None]
            frame = self._orbital_frame(p, vel)
            off = v[0:3][None, :] + v[3:6][None, :] * dt
            p = p + np.einsum("nij,nj->ni", frame, off)
            ang = v[6:9][None, :] + v[9:12][None, :] * dt
            m = m @ euler_matrix(ang)
        return p, vel, m

    @staticmethod
    def _orbital_frame(p, vel):
        """Columns: in-track, cross-track, radial unit vectors (CSM's frame), shape (n, 3, 3)."""
        r = p / np.linalg.norm(p, axis=1, keepdims=True)
        c = np.cross(p, vel)
        c /= np.linalg.norm(c, axis=1, keepdims=True)
        i = np.cross(c, r)
        return np.stack([i, c, r], axis=2)

    # -- image to ground -------------------------------------------------------------------------------------------

    def rays(self, col, row, *, params=None):
        """Camera positions and unit ray directions (body-fixed) of image points, and the exposure times."""
        t = self.timing.time(row)
        p, vel, m = self._pose(t, params=params)
        d = np.einsum("nij,nj->ni", m, self.camera.look(col))
        if self.corrections.aberration:
            d = corr_mod.unaberrate(d, corr_mod.inertial_velocity(self.corrections, p, vel))
        return p, d, t

    def _image_to_ground(self, col, row, h, params=None):
        with np.errstate(all="ignore"):
            p, d, t = self.rays(col, row, params=params)
            x, status = _intersect(self.ellipsoid, p, d, h)
            status[(status == 0) & ~self._time_ok(t)] = Status.OUTSIDE_DOMAIN
            lon, lat, _ = self.ellipsoid.ecef_to_geodetic(x[:, 0], x[:, 1], x[:, 2])
            c = self.corrections
            if c.refraction:
                shift = corr_mod.refraction_shift(c, self.ellipsoid, lon, lat, h, p)
                xt = x + shift
                lon, lat, _ = self.ellipsoid.ecef_to_geodetic(xt[:, 0], xt[:, 1], xt[:, 2])
            if c.light_time:
                lon = lon + corr_mod.light_time_dlon_deg(c, x, p)
            lon = (lon + 180.0) % 360.0 - 180.0
            bad = ~(np.isfinite(lon) & np.isfinite(lat))
            status[(status == 0) & bad] = Status.OUTSIDE_DOMAIN
        return lon, lat, status

    # -- ground to image -------------------------------------------------------------------------------------------

    def _apparent_ground(self, lon, lat, h, xyz, p):
        """Where the straight-line model must look for ground points, given camera positions p (corrections).

        The exact inverse of the corrections in :meth:`_image_to_ground`: there the straight-line point ``X0`` is
        moved by refraction, then its longitude shifted by the light time of ``|X0 - p|``; here both are undone,
        with ``X0`` found by fixed-point iterations (each gains about six orders of magnitude).
        """
        c = self.corrections
        if not (c.refraction or c.light_time):
            return xyz
        x0 = xyz
        for _ in range(3):
            lo = lon - corr_mod.light_time_dlon_deg(c, x0, p) if c.light_time else lon
            g = np.stack(self.ellipsoid.geodetic_to_ecef(lo, lat, h), axis=1)
            if c.refraction:
                l2, b2, _ = self.ellipsoid.ecef_to_geodetic(x0[:, 0], x0[:, 1], x0[:, 2])
                g = g - corr_mod.refraction_shift(c, self.ellipsoid, l2, b2, h, p)
            x0 = g
        return x0

    def _camera_vectors(self, t, lon, lat, h, xyz, params=None):
        """Look vectors, in the camera frame, of ground points seen at times ``t`` (the corrections applied)."""
        p, vel, m = self._pose(t, params=params)
        g = self._apparent_ground(lon, lat, h, xyz, p)
        look = g - p
        if self.corrections.aberration:
            look = corr_mod.aberrate(look, corr_mod.inertial_velocity(self.corrections, p, vel))
        return np.einsum("nji,nj->ni", m, look)

    def _detector(self, row, lon, lat, h, xyz, params=None):
        """(col, along-track offset in lines, in_front) of ground points if exposed at ``row``."""
        t = self.timing.time(row)
        v = self._camera_vectors(t, lon, lat, h, xyz, params)
        col, line = self.camera.project(v)
        return col, line, self.camera.in_front(v), t

    def _initial_rows(self, xyz):
        """Initial row guesses from a projective fit of the model (built once, lazily)."""
        if self._approx is None:
            self._approx = self._fit_projective()
        if self._approx is False:
            return np.full(xyz.shape[0], 0.5 * self.height)
        u = self._approx
        x, y, z = xyz[:, 0] - u[7], xyz[:, 1] - u[8], xyz[:, 2] - u[9]
        num = u[0] + u[1] * x + u[2] * y + u[3] * z
        den = 1.0 + u[4] * x + u[5] * y + u[6] * z
        row = np.where(den != 0, num / np.where(den != 0, den, 1.0), 0.5 * self.height)
        return np.clip(np.nan_to_num(row, nan=0.5 * self.height), -0.5 * self.height, 1.5 * self.height)

    def _fit_projective(self):
        lo, hi = self._height_range
        f = np.linspace(0.0, 1.0, 7)
        C, R = np.meshgrid(f * self.width, f * self.height)
        C, R = C.ravel(), R.ravel()
        pts, rows = [], []
        for h in (lo, hi):
            lon, lat, st = self._image_to_ground(C, R, np.full(C.shape, h), params=np.zeros(len(PARAMETER_NAMES)))
            ok = st == 0
            x, y, z = self.ellipsoid.geodetic_to_ecef(lon[ok], lat[ok], h)
            pts.append(np.stack([x, y, z], axis=1))
            rows.append(R[ok])
        xyz = np.concatenate(pts)
        row = np.concatenate(rows)
        if row.size < 10:
            return False
        c0 = xyz.mean(axis=0)
        x = xyz - c0
        A = np.column_stack([np.ones(row.size), x, -row[:, None] * x])
        sol, *_ = np.linalg.lstsq(A, row, rcond=None)
        return np.concatenate([sol, c0])

    def _ground_to_image(self, lon, lat, h, params=None):
        with np.errstate(all="ignore"):
            return self._g2i(lon, lat, h, params)

    def _g2i(self, lon, lat, h, params):
        n = lon.size
        xyz = np.stack(self.ellipsoid.geodetic_to_ecef(lon, lat, h), axis=1)
        status = np.zeros(n, dtype=np.int8)
        r1 = self._initial_rows(xyz)
        r0 = r1 - 0.25
        _, f0, _, _ = self._detector(r0, lon, lat, h, xyz, params)
        _, f1, _, _ = self._detector(r1, lon, lat, h, xyz, params)
        done = np.zeros(n, dtype=bool)
        tol = self.tol_px
        for _ in range(30):
            act = np.flatnonzero(~done)
            if act.size == 0:
                break
            d = f1[act] - f0[act]
            good = np.isfinite(d) & (d != 0)
            r2 = np.where(good, r1[act] - f1[act] * (r1[act] - r0[act]) / np.where(good, d, 1.0), np.nan)
            # Keep steps sane: at most half an image per iteration.
            step = np.clip(r2 - r1[act], -0.5 * self.height - 10, 0.5 * self.height + 10)
            r2 = r1[act] + step
            _, f2, _, _ = self._detector(r2, lon[act], lat[act], h[act], xyz[act], params)
            r0[act], f0[act] = r1[act], f1[act]
            r1[act], f1[act] = r2, f2
            conv = np.abs(f2) < tol
            lost = ~np.isfinite(f2) | ~np.isfinite(r2)
            done[act[conv | lost]] = True
        bad = ~(np.abs(f1) < tol) | ~np.isfinite(r1)
        if bad.any():
            self._bracket(np.flatnonzero(bad), r1, f1, lon, lat, h, xyz, params)
        row = r1
        col, f, front, t = self._detector(row, lon, lat, h, xyz, params)
        status[~(np.abs(f) < max(1e3 * tol, 1e-6))] = Status.NO_CONVERGENCE
        status[(status == 0) & ~front] = Status.BEHIND_SENSOR
        status[(status == 0) & ~self._time_ok(t)] = Status.OUTSIDE_DOMAIN
        return col, row, status

    def _bracket(self, idx, r1, f1, lon, lat, h, xyz, params):
        """Find a sign change of the along-track offset on a coarse row grid, then refine by regula falsi."""
        grid = np.linspace(-0.25 * self.height, 1.25 * self.height, 65)
        m = idx.size
        vals = np.empty((m, grid.size))
        for k, g in enumerate(grid):
            _, fk, front, _ = self._detector(np.full(m, g), lon[idx], lat[idx], h[idx], xyz[idx], params)
            vals[:, k] = np.where(front, fk, np.nan)
        sgn = np.sign(vals)
        change = (sgn[:, :-1] * sgn[:, 1:]) <= 0
        change &= np.isfinite(vals[:, :-1]) & np.isfinite(vals[:, 1:])
        has = change.any(axis=1)
        k = np.argmax(change, axis=1)
        a, b = grid[k], grid[k + 1]
        fa, fb = vals[np.arange(m), k], vals[np.arange(m), k + 1]
        for _ in range(60):
            den = fb - fa
            c = np.where(den != 0, b - fb * (b - a) / np.where(den != 0, den, 1.0), 0.5 * (a + b))
            c = np.where((c <= np.minimum(a, b)) | (c >= np.maximum(a, b)), 0.5 * (a + b), c)
            _, fc, _, _ = self._detector(c, lon[idx], lat[idx], h[idx], xyz[idx], params)
            left = np.sign(fc) == np.sign(fa)
            a, fa = np.where(left, c, a), np.where(left, fc, fa)
            b, fb = np.where(left, b, c), np.where(left, fb, fc)
            # Illinois modification keeps regula falsi from stalling.
            fb = np.where(left, fb * 0.5, fb)
            fa = np.where(left, fa, fa * 0.5)
            if np.all(~has | (np.abs(fc) < self.tol_px)):
                break
        r1[idx] = np.where(has, c, np.nan)
        f1[idx] = np.where(has, fc, np.nan)

    # -- adjustment ------------------------------------------------------------------------------------------------

    def _parameter_scales(self):
        if self._scales is None:
            try:
                gsd = self.gsd_m(height_m=0.5 * sum(self._height_range))
                lon, lat = self.image_to_ground(0.5 * self.width, 0.5 * self.height, 0.5 * sum(self._height_range))
                g = np.array(self.ellipsoid.geodetic_to_ecef(lon, lat, 0.5 * sum(self._height_range)))
                p, _, _ = self._pose(np.array([self.t_center]))
                fh = float(np.linalg.norm(p[0] - g))
            except Exception:
                gsd, fh = 1.0, 1e6
            half = 0.5 * abs(float(self.timing.time(self.height) - self.timing.time(0.0))) or 1.0
            ang = gsd / fh
            self._scales = np.array([gsd] * 3 + [gsd / half] * 3 + [ang] * 3 + [ang / half] * 3)
        return self._scales

    def parameters(self):
        units = ["m"] * 3 + ["m/s"] * 3 + ["rad"] * 3 + ["rad/s"] * 3
        s = self._parameter_scales()
        return tuple(Parameter(n, float(v), u, float(sc)) for n, v, u, sc in zip(PARAMETER_NAMES, self._params, units, s))

    def with_parameters(self, values):
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if values.size != len(PARAMETER_NAMES) or not np.all(np.isfinite(values)):
            raise ConfigError(f"expected {len(PARAMETER_NAMES)} finite parameter values, got {values.size}")
        return self._copy(parameter_values=values)

    def derivatives(self, lon, lat, h):
        """Projections and their derivatives, by the implicit-function theorem on the scan-plane condition.

        At the solution row ``r`` the along-track offset ``F(r, g, p)`` is zero and the column is ``G(r, g, p)``
        (``g`` ground coordinates, ``p`` parameters). Central differences of F and G at fixed rows (no iteration)
        give ``dr/dx = -F_x / F_r`` and ``dcol/dx = G_x + G_r dr/dx`` for every ground coordinate and parameter:
        about 32 projections at known rows instead of 30 full ground-to-image solutions.
        """
        b = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (lon, lat, h)))
        lon, lat, h = (np.ascontiguousarray(a).reshape(-1) for a in b)
        col, row = self.ground_to_image(lon, lat, h)
        n = lon.size
        params = self.parameters()
        d_ground = np.full((n, 2, 3), np.nan)
        d_params = np.full((n, 2, len(params)), np.nan)
        ok = np.isfinite(col) & np.isfinite(row)
        if ok.any():
            lo, la, hh, r = lon[ok], lat[ok], h[ok], row[ok]
            v0 = self._params

            def gf(rr, g, pv):
                xyz = np.stack(self.ellipsoid.geodetic_to_ecef(*g), axis=1)
                with np.errstate(all="ignore"):
                    c, f, _, _ = self._detector(rr, g[0], g[1], g[2], xyz, pv)
                return c, f

            g0 = [lo, la, hh]
            e = 1e-3
            cp, fp = gf(r + e, g0, v0)
            cm, fm = gf(r - e, g0, v0)
            g_r, f_r = (cp - cm) / (2 * e), (fp - fm) / (2 * e)

            def chain(dg, df):
                dr = -df / f_r
                return dg + g_r * dr, dr

            for k, step in enumerate((1e-7, 1e-7, 1e-3)):
                gp = list(g0)
                gm = list(g0)
                gp[k] = gp[k] + step
                gm[k] = gm[k] - step
                cp, fp = gf(r, gp, v0)
                cm, fm = gf(r, gm, v0)
                dc, dr = chain((cp - cm) / (2 * step), (fp - fm) / (2 * step))
                d_ground[ok, 0, k], d_ground[ok, 1, k] = dc, dr
            for k, prm in enumerate(params):
                step = 1e-3 * prm.scale
                vp, vm = v0.copy(), v0.copy()
                vp[k] += step
                vm[k] -= step
                cp, fp = gf(r, g0, vp)
                cm, fm = gf(r, g0, vm)
                dc, dr = chain((cp - cm) / (2 * step), (fp - fm) / (2 * step))
                d_params[ok, 0, k], d_params[ok, 1, k] = dc, dr
        return Derivatives(col, row, d_params, d_ground)

    # -- description -----------------------------------------------------------------------------------------------

    def describe(self):
        d = super().describe()
        d.update({
            "camera": type(self.camera).__name__,
            "attitude_interpolation": self.attitude.method,
            "corrections": self.corrections.to_dict(),
            "line_time_s": [float(self.timing.time(0.5)), float(self.timing.time(self.height - 0.5))],
        })
        d.update({k: v for k, v in self.metadata.items() if isinstance(v, (str, int, float))})
        return d
