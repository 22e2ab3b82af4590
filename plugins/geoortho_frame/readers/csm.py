"""USGS CSM frame image support data (ISD JSON, ``name_model = USGS_ASTRO_FRAME_SENSOR_MODEL``).

What the reader takes from the ISD (the conventions of usgscsm's frame model and ALE):

* the body: ``radii`` (semimajor, semiminor, ``unit`` km or m) becomes the model's ellipsoid;
* the sensor position (``instrument_position``, ``unit``, in J2000 axes centred on the target, as ALE writes it) and
  orientation: quaternions are ``(w, x, y, z)``; ``instrument_pointing`` rotates J2000 to the sensor frame and
  ``body_rotation`` J2000 to the body-fixed frame, so the body-fixed position is ``R_body @ position`` and
  sensor-to-body is ``R_body @ R_pointing.T``; the sensor looks along its +z axis (for the synthetic ISDs the body
  rotation is the identity, and these values reproduce usgscsm's test values);
* the interior: focal length (mm), focal plane (mm) to detector ``line = l0 + l1 x + l2 y + detector_center.line``,
  ``sample = s0 + s1 x + s2 y + detector_center.sample``, less ``starting_detector_*`` and divided by the summing.
  CSM image coordinates put the centre of the first pixel at (0.5, 0.5) like GDAL (``sample`` is the column). A
  mirrored focal-plane mapping gives a negative ``fy_px``;
* distortion: ``radtan`` (k1, k2, p1, p2, k3 on focal-length-normalized coordinates) becomes OpenCV/Brown;
  ``radial`` and ``transverse`` are accepted when they are the identity. A transverse polynomial whose linear part is
  singular (as in usgscsm's ``simpleFramerISD.json``) cannot be inverted; usgscsm then leaves points undistorted,
  and so does this reader (noted in the metadata);
* ``reference_height`` (min, max, ``unit``) becomes the height range.

Only single-epoch frames are read (one position and one pointing; no ``jitter``); rays that miss the body are
``MISSED_TERRAIN`` here where CSM returns an "off body" point.
"""

from __future__ import annotations

import json
import os

import numpy as np

from geoortho.body import Ellipsoid
from geoortho.errors import ConfigError, InputFileError, ModelFormatError
from geoortho.plugins import file_head

from ..camera import Camera, NoDistortion, OpenCVDistortion
from ..model import FrameModel
from ..pose import Pose, quaternion_to_matrix

NAME_MODEL = "USGS_ASTRO_FRAME_SENSOR_MODEL"


def looks_like_csm_frame(path) -> bool:
    head = file_head(path, 2048, suffixes=(".json", ".isd"))
    return head is not None and NAME_MODEL.encode() in head


def _unit(v, unit, path, field):
    u = str(unit or "m").lower()
    if u not in ("m", "km"):
        raise ModelFormatError(f"unit must be 'm' or 'km', got {unit!r}", path=path, field=field)
    return np.asarray(v, dtype=np.float64) * (1000.0 if u == "km" else 1.0)


def _single(block, key, n, path, field):
    try:
        arr = np.asarray(block[key], dtype=np.float64)
    except KeyError:
        raise ModelFormatError(f"missing {key!r}", path=path, field=field) from None
    except (TypeError, ValueError):
        raise ModelFormatError(f"{key} must be numbers", path=path, field=f"{field}.{key}") from None
    arr = arr.reshape(-1, n) if arr.size % n == 0 and arr.size else None
    if arr is None:
        raise ModelFormatError(f"{key} must be a list of {n}-vectors", path=path, field=f"{field}.{key}")
    if arr.shape[0] != 1:
        raise ModelFormatError(f"only single-epoch frames are supported ({arr.shape[0]} {key})", path=path,
                               field=f"{field}.{key}")
    return arr[0]


def _distortion(isd, path):
    od = isd.get("optical_distortion") or {}
    if not od:
        return NoDistortion(), None
    if len(od) != 1:
        raise ModelFormatError(f"expected one distortion model, got {sorted(od)}", path=path,
                               field="optical_distortion")
    kind, body = next(iter(od.items()))
    if kind == "radtan":
        c = list(np.asarray(body.get("coefficients", []), dtype=np.float64)) + [0.0] * 5
        return OpenCVDistortion(k1=c[0], k2=c[1], p1=c[2], p2=c[3], k3=c[4]), None
    if kind == "radial":
        c = np.asarray(body.get("coefficients", []), dtype=np.float64)
        if np.any(c != 0):
            raise ModelFormatError("non-zero CSM radial distortion is not supported", path=path,
                                   field="optical_distortion.radial")
        return NoDistortion(), None
    if kind == "transverse":
        x = np.asarray(body.get("x", []), dtype=np.float64)
        y = np.asarray(body.get("y", []), dtype=np.float64)
        if x.size != 10 or y.size != 10:
            raise ModelFormatError("transverse distortion needs 10 x and 10 y coefficients", path=path,
                                   field="optical_distortion.transverse")
        ident_x = np.zeros(10)
        ident_x[1] = 1.0
        ident_y = np.zeros(10)
        ident_y[2] = 1.0
        if np.array_equal(x, ident_x) and np.array_equal(y, ident_y):
            return NoDistortion(), None
        lin = np.array([[x[1], x[2]], [y[1], y[2]]])
        if x[0] == 0 and y[0] == 0 and not np.any(x[3:]) and not np.any(y[3:]) and abs(np.linalg.det(lin)) < 1e-6:
            return NoDistortion(), ("transverse distortion with a singular linear part: left undistorted, as "
                                    "usgscsm's removeDistortion does")
        raise ModelFormatError("general transverse distortion is not supported", path=path,
                               field="optical_distortion.transverse")
    raise ModelFormatError(f"distortion model {kind!r} is not supported", path=path, field="optical_distortion")


def _rq2(m):
    """m (2x2) = K P with K = [[fx, s], [0, fy]] (fx > 0) and P a rotation; returns fx, s, fy, P."""
    c, d = m[1]
    fy = float(np.hypot(c, d))
    th = float(np.arctan2(c, d))
    ct, st = np.cos(th), np.sin(th)
    fx = m[0, 0] * ct - m[0, 1] * st
    s = m[0, 0] * st + m[0, 1] * ct
    if fx < 0:
        fy, th, fx, s = -fy, th + np.pi, -fx, -s
    p = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    return float(fx), float(s), float(fy), p


def read_csm_isd(path) -> FrameModel:
    """A frame model from a USGS CSM frame ISD (see the module docstring)."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise InputFileError("ISD file not found", path=p)
    try:
        with open(p, encoding="utf-8") as f:
            isd = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFormatError(f"not valid JSON ({exc})", path=p) from None
    if isd.get("name_model") != NAME_MODEL:
        raise ModelFormatError(f"expected name_model {NAME_MODEL}, got {isd.get('name_model')!r}", path=p,
                               field="name_model")
    field = "radii"
    try:
        radii = isd["radii"]
        a = float(_unit(radii["semimajor"], radii.get("unit"), p, field))
        b = float(_unit(radii["semiminor"], radii.get("unit"), p, field))
        ell = Ellipsoid(f"{isd.get('name_target', 'body')} ({a:g} m, {b:g} m)", a, b)
        field = "instrument_position"
        ip = isd["instrument_position"]
        centre = _unit(_single(ip, "positions", 3, p, field), ip.get("unit"), p, field)
        field = "instrument_pointing"
        q_inst = _single(isd["instrument_pointing"], "quaternions", 4, p, field)
        field = "body_rotation"
        br = isd.get("body_rotation")
        q_body = _single(br, "quaternions", 4, p, field) if br else np.array([1.0, 0.0, 0.0, 0.0])
        r_body = quaternion_to_matrix(*q_body)
        r_s2b = r_body @ quaternion_to_matrix(*q_inst).T
        centre = r_body @ centre  # ALE writes positions in J2000 (reference frame 1), relative to the target
        field = "focal_length_model"
        f_mm = float(isd["focal_length_model"]["focal_length"])
        field = "focal2pixel_lines"
        tl = np.asarray(isd["focal2pixel_lines"], dtype=np.float64).reshape(3)
        field = "focal2pixel_samples"
        ts = np.asarray(isd["focal2pixel_samples"], dtype=np.float64).reshape(3)
        field = "detector_center"
        ccd_l = float(isd["detector_center"]["line"])
        ccd_s = float(isd["detector_center"]["sample"])
        field = "image_samples"
        width = int(isd["image_samples"])
        field = "image_lines"
        height = int(isd["image_lines"])
        start_l = float(isd.get("starting_detector_line", 0.0))
        start_s = float(isd.get("starting_detector_sample", 0.0))
        sum_l = float(isd.get("detector_line_summing", 1.0))
        sum_s = float(isd.get("detector_sample_summing", 1.0))
        field = "reference_height"
        rh = isd.get("reference_height")
        hr = None
        if rh:
            hr = tuple(float(v) for v in _unit([rh["minheight"], rh["maxheight"]], rh.get("unit"), p, field))
    except KeyError as exc:
        raise ModelFormatError(f"missing {exc.args[0]!r}", path=p, field=field) from None
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(f"bad value ({exc})", path=p, field=field) from None
    except ConfigError as exc:
        raise ModelFormatError(exc.message, path=p, field=field) from None
    if not (f_mm > 0 and sum_l > 0 and sum_s > 0):
        raise ModelFormatError("focal length and summing must be positive", path=p, field="focal_length_model")
    jit = isd.get("jitter") or {}
    if any(np.any(np.asarray(jit.get(k, []), dtype=np.float64) != 0)
           for k in ("lineJitterCoefficients", "sampleJitterCoefficients")):
        raise ModelFormatError("jitter (a rolling-shutter correction) is not supported", path=p, field="jitter")
    dist, note = _distortion(isd, p)
    # pixel offsets = M @ (x_mm, y_mm) + c; write M = K2 P and rotate the camera axes by P
    m = np.array([[ts[1], ts[2]], [tl[1], tl[2]]]) / np.array([[sum_s], [sum_l]])
    if abs(np.linalg.det(m)) < 1e-15:
        raise ModelFormatError("the focal plane to pixel mapping is singular", path=p, field="focal2pixel_lines")
    fx, skew, fy, prot = _rq2(m)
    if abs(skew) < 1e-12 * fx:
        skew = 0.0  # rounding of the 90-degree rotations
    prot[np.abs(prot) < 1e-15] = 0.0
    if not np.allclose(prot, np.eye(2)) and not isinstance(dist, NoDistortion):
        raise ModelFormatError("a rotated focal plane with distortion is not supported", path=p,
                               field="focal2pixel_lines")
    cx = (ts[0] + ccd_s - start_s) / sum_s
    cy = (tl[0] + ccd_l - start_l) / sum_l
    q3 = np.eye(3)
    q3[:2, :2] = prot
    try:
        camera = Camera(width, height, fx * f_mm, fy * f_mm, cx, cy, skew * f_mm, dist)
        pose = Pose.from_ecef(centre, q3 @ r_s2b.T)
    except ConfigError as exc:
        raise ModelFormatError(exc.message, path=p) from None
    meta = {"reader": "usgscsm-isd", "name_sensor": isd.get("name_sensor"), "name_platform": isd.get("name_platform")}
    if note:
        meta["note"] = note
    return FrameModel(camera, pose, ellipsoid=ell, height_range_m=hr, source=p, metadata=meta)
