"""Push-frame cameras (USGS CSM ``USGS_ASTRO_PUSH_FRAME_SENSOR_MODEL``): a strip of short frames ("framelets").

A push-frame image stacks ``n`` framelets of ``H`` lines each; framelet ``k`` is one frame exposure at
``start + exposure / 2 + k * interframe_delay`` (CSM's ``getImageTime``; with ``framelet_order_reversed`` the
framelets are stored last first). Inside a framelet, image line ``row - k * H`` is detector line ``row - k * H``
(``H`` minus it when ``framelets_flipped``), plus half the ISD's ``num_lines_overlap`` (lines removed at each
framelet's top and bottom; the image then has ``n * (framelet_height - overlap)`` lines).

Image to ground follows the detector pixel's ray at its framelet's time. Ground to image projects the point into
every framelet (a loop over framelets, vectorized over points) and keeps the first framelet whose line range holds
it; a point seen by none gets ``Status.OUTSIDE_DOMAIN``. Everything else (ephemeris, attitude, focal plane,
ellipsoid, corrections, parameters) is :class:`~geoortho_pushbroom.model.PushbroomModel`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geoortho.errors import ModelFormatError
from geoortho.sensor import SensorModel, Status

from . import corrections as corr_mod
from .model import PushbroomModel


@dataclass(frozen=True)
class Framelets:
    """Timing and line layout of push-frame framelets (times in seconds on the ephemeris' time origin)."""

    start_time: float
    exposure_s: float
    delay_s: float
    height_lines: int
    count: int
    flipped: bool = False
    order_reversed: bool = False
    overlap_lines: int = 0
    removed_lines: int = 0

    def __post_init__(self):
        if self.height_lines <= 0 or self.count <= 0:
            raise ModelFormatError("push frame: framelet height and count must be positive")
        if self.overlap_lines % 2:
            raise ModelFormatError("push frame: the number of overlapping lines must be even")
        if not (np.isfinite(self.delay_s) and self.delay_s > 0):
            raise ModelFormatError("push frame: interframe delay must be positive")

    def index(self, row):
        return np.clip(np.floor(np.asarray(row, dtype=np.float64) / self.height_lines), 0, self.count - 1)

    def time_of_framelet(self, k):
        k = np.asarray(k, dtype=np.float64)
        if self.order_reversed:
            k = self.count - 1 - k
        return self.start_time + 0.5 * self.exposure_s + k * self.delay_s

    def time(self, row):
        return self.time_of_framelet(self.index(row))

    def detector_line(self, row):
        """Line on the detector of image rows (CSM's ``frameletLine``)."""
        row = np.asarray(row, dtype=np.float64)
        fl = row - self.index(row) * self.height_lines
        if self.flipped:
            fl = self.height_lines - fl
        return fl + 0.5 * self.overlap_lines

    def image_line(self, k, det_line):
        """Image row of a detector line in framelet ``k`` (the inverse of :meth:`detector_line`)."""
        fl = det_line - 0.5 * self.overlap_lines
        if self.flipped:
            fl = self.height_lines - fl
        return k * self.height_lines + fl, fl

    def to_dict(self):
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def framelets_from_isd(isd: dict, center: float, path=None) -> Framelets:
    try:
        fh = int(isd["framelet_height"])
        n_lines = int(isd["image_lines"])
        overlap = int(isd.get("num_lines_overlap", 0))
        summing = float(isd.get("detector_line_summing", 1.0))
        reduced = fh - overlap
        count = n_lines // fh
        return Framelets(float(isd["starting_ephemeris_time"]) - center, float(isd["exposure_duration"]),
                         float(isd["interframe_delay"]), int(reduced / summing), count,
                         bool(isd.get("framelets_flipped", False)), bool(isd.get("framelet_order_reversed", False)),
                         overlap, n_lines - count * reduced)
    except KeyError as exc:
        raise ModelFormatError("missing field", path=path, field=str(exc.args[0])) from None
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(f"malformed push-frame timing ({exc})", path=path) from None


class PushFrameModel(PushbroomModel):
    """A push-frame camera (see the module docstring); ``framing`` replaces the line-scan ``timing``."""

    name = "pushbroom"

    def __init__(self, *, framing: Framelets | None = None, timing: Framelets | None = None, **kw):
        framing = framing if framing is not None else timing
        if not isinstance(framing, Framelets):
            raise ModelFormatError("a push-frame model needs its framelet layout")
        self.framing = framing
        super().__init__(timing=framing, **kw)

    def rays(self, col, row, *, params=None):
        t = self.framing.time(row)
        p, vel, m = self._pose(t, params=params)
        d = np.einsum("nij,nj->ni", m, self.camera.look(col, self.framing.detector_line(row)))
        if self.corrections.aberration:
            d = corr_mod.unaberrate(d, corr_mod.inertial_velocity(self.corrections, p, vel))
        return p, d, t

    def _g2i(self, lon, lat, h, params):
        n = lon.size
        xyz = np.stack(self.ellipsoid.geodetic_to_ecef(lon, lat, h), axis=1)
        best_col = np.full(n, np.nan)
        best_row = np.full(n, np.nan)
        best_miss = np.full(n, np.inf)
        front_any = np.zeros(n, dtype=bool)
        t_best = np.full(n, np.nan)
        H = self.framing.height_lines
        for k in range(self.framing.count):
            t = np.full(n, float(self.framing.time_of_framelet(k)))
            v = self._camera_vectors(t, lon, lat, h, xyz, params)
            col, det_line = self.camera.project(v)
            row, fl = self.framing.image_line(k, det_line)
            front = self.camera.in_front(v)
            miss = np.abs(fl - np.clip(fl, 0.0, H))
            better = front & (miss < best_miss)
            best_col = np.where(better, col, best_col)
            best_row = np.where(better, row, best_row)
            t_best = np.where(better, t, t_best)
            best_miss = np.where(better, miss, best_miss)
            front_any |= front
        status = np.zeros(n, dtype=np.int8)
        status[~front_any] = Status.BEHIND_SENSOR
        status[(status == 0) & ~(best_miss <= 1.0)] = Status.OUTSIDE_DOMAIN
        status[(status == 0) & ~self._time_ok(t_best)] = Status.OUTSIDE_DOMAIN
        return best_col, best_row, status

    def derivatives(self, lon, lat, h):
        """Central differences of the projection (the base class's), as framelets have no scan-plane condition."""
        return SensorModel.derivatives(self, lon, lat, h)

    def describe(self):
        d = super().describe()
        d["framelets"] = self.framing.to_dict()
        return d
