"""geoortho's own pushbroom JSON: the whole model, every convention explicit, read and written losslessly.

Layout (version 1; units in the key names where they are not obvious; see ``docs/pushbroom.md``)::

    {
      "geoortho_pushbroom": 1,
      "width": 5000, "height": 11264,                    # columns, rows
      "ellipsoid": {"name": "...", "a_m": ..., "b_m": ...},
      "height_range_m": [-1000, 1000],                   # ellipsoidal heights
      "timing": {"rows": [...], "times": [...], "periods": [...], "offset": 0.5},
      "ephemeris": {"t0": ..., "dt": ..., "order": 8, "positions": [[x, y, z], ...], "velocities": [...]},
      "attitude": {"t0": ..., "dt": ..., "method": "lagrange", "order": 8,
                   "quaternions_wxyz": [[w, x, y, z], ...], "mount": [[...], [...], [...]]},
      "camera": {"kind": "focal_plane", ...} or {"kind": "look_angles", "columns": [...], "tan_x": [...], ...},
      "corrections": {"aberration": false, "light_time": false, "refraction": false, ...},
      "parameters": [12 numbers],
      "metadata": {...}
    }

Times are seconds from any origin shared by timing, ephemeris and attitude; positions are metres in the body-fixed
frame of the ellipsoid; quaternions are scalar first and rotate platform-frame vectors into the body-fixed frame
(``mount`` rotates camera-frame vectors into the platform frame). Row and column numbers follow GDAL (the centre of
the first pixel is 0.5). Writing is atomic (a temporary file in the same directory, then ``os.replace``).
"""

from __future__ import annotations

import json
import os

import numpy as np

from geoortho.atomic import atomic_output
from geoortho.body import WGS84, Ellipsoid
from geoortho.plugins import file_head
from geoortho.errors import ConfigError, InputFileError, ModelFormatError

from .camera import camera_from_dict
from .corrections import Corrections
from .model import Attitude, Ephemeris, LineTiming, PushbroomModel

KEY = "geoortho_pushbroom"
VERSION = 1


def looks_like_geoortho_json(path) -> bool:
    head = file_head(path)
    return head is not None and head.lstrip()[:1] == b"{" and f'"{KEY}"'.encode() in head


def model_to_dict(model: PushbroomModel) -> dict:
    e = model.ellipsoid
    return {
        KEY: VERSION,
        "width": model.width, "height": model.height,
        "ellipsoid": {"name": e.name, "a_m": e.a_m, "b_m": e.b_m, "epsg": e.epsg},
        "height_range_m": list(model.height_range_m()),
        "timing": model.timing.to_dict(),
        "ephemeris": model.ephemeris.to_dict(),
        "attitude": model.attitude.to_dict(),
        "camera": model.camera.to_dict(),
        "corrections": model.corrections.to_dict(),
        "parameters": [p.value for p in model.parameters()],
        "metadata": {k: v for k, v in model.metadata.items() if isinstance(v, (str, int, float, bool))},
    }


def model_from_dict(d: dict, *, path=None, attitude_method=None, corrections=None) -> PushbroomModel:
    if not isinstance(d, dict) or d.get(KEY) != VERSION:
        raise ModelFormatError(f"expected {KEY!r}: {VERSION}", path=path, field=KEY)
    try:
        el = d.get("ellipsoid")
        if el is None or (el.get("epsg") == 4979):
            ell = WGS84
        else:
            ell = Ellipsoid(str(el.get("name", "body")), float(el["a_m"]), float(el["b_m"]), el.get("epsg"))
        t = d["timing"]
        timing = LineTiming(t["rows"], t["times"], t["periods"], float(t.get("offset", 0.0)))
        e = d["ephemeris"]
        eph = Ephemeris(float(e["t0"]), float(e["dt"]), e["positions"], e.get("velocities"), int(e.get("order", 8)))
        a = d["attitude"]
        att = Attitude(float(a["t0"]), float(a["dt"]), a["quaternions_wxyz"], attitude_method or a.get("method", "lagrange"),
                       int(a.get("order", 8)), a.get("mount"))
        cam = camera_from_dict(d["camera"], path=path)
        corr = corrections if corrections is not None else Corrections.from_dict(d.get("corrections"))
        return PushbroomModel(width=int(d["width"]), height=int(d["height"]), timing=timing, ephemeris=eph,
                              attitude=att, camera=cam, ellipsoid=ell,
                              height_range_m=tuple(d.get("height_range_m", (-500.0, 9000.0))), corrections=corr,
                              parameter_values=d.get("parameters"), source=None if path is None else str(path),
                              metadata=d.get("metadata"))
    except KeyError as exc:
        raise ModelFormatError("missing field", path=path, field=str(exc.args[0])) from None
    except ConfigError as exc:
        raise ModelFormatError(exc.message, path=path) from None
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(f"malformed value ({exc})", path=path) from None


def open_geoortho_json(path, **options) -> PushbroomModel:
    p = os.fspath(path)
    try:
        with open(p, encoding="utf-8") as f:
            d = json.load(f)
    except FileNotFoundError:
        raise InputFileError("file not found", path=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"cannot read ({exc})", path=p) from None
    except json.JSONDecodeError as exc:
        raise ModelFormatError(f"not valid JSON (line {exc.lineno}: {exc.msg})", path=p) from None
    return model_from_dict(d, path=p, **options)


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def write_geoortho_json(model: PushbroomModel, path) -> None:
    """Write a model as geoortho pushbroom JSON, atomically."""
    p = os.fspath(path)
    text = json.dumps(_jsonable(model_to_dict(model)), indent=1)
    with atomic_output(p, mkdir=False) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
