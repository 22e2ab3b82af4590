"""Reading and validating a batch job file, before any work.

Every problem is found at once and reported one line per error, each naming the job file and the key
(``job.yaml: ortho.max_error_px: -1 is less than the minimum of 0``). Paths are resolved relative to the job file's
folder (``~`` and ``$VARIABLES`` expanded) and globs are expanded here, so the rest of the batch engine sees absolute
paths only.
"""

from __future__ import annotations

import copy
import glob
import os
from dataclasses import dataclass

import yaml

from ..errors import ConfigError
from .schema import SCHEMA, defaults


class JobError(ConfigError):
    """A job file with one or more errors (``errors``: one line each, naming the key)."""

    def __init__(self, path, errors: list[str]):
        self.errors = list(errors)
        super().__init__(f"{len(self.errors)} error(s): " + "; ".join(self.errors), path=path)

    def lines(self) -> list[str]:
        return [f"{self.path}: {e}" for e in self.errors]


@dataclass(frozen=True)
class Job:
    """A validated job: ``settings`` is the job file merged over the defaults, with absolute paths."""

    path: str
    folder: str
    settings: dict
    images: tuple

    def section(self, name: str) -> dict:
        return self.settings[name]


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _key_of(error) -> str:
    return ".".join(str(p) for p in error.absolute_path) or "(top level)"


def _schema_errors(raw: dict) -> list[str]:
    import jsonschema

    validator = jsonschema.Draft202012Validator(SCHEMA)
    out = []
    for e in sorted(validator.iter_errors(raw), key=lambda e: list(map(str, e.absolute_path))):
        if e.validator == "additionalProperties":
            extra = sorted(set(e.instance) - set(e.schema.get("properties", {})))
            where = _key_of(e)
            out += [f"{(where + '.') if where != '(top level)' else ''}{k}: unknown key" for k in extra]
        else:
            out.append(f"{_key_of(e)}: {e.message}")
    return out


def _resolve(folder: str, p):
    if p is None:
        return None
    if isinstance(p, list):
        return [_resolve(folder, q) for q in p]
    return os.path.normpath(os.path.join(folder, os.path.expanduser(os.path.expandvars(p))))


_PATH_KEYS = (("models",), ("terrain", "dem"), ("terrain", "geoid_grid"), ("terrain", "dsm"), ("control", "gcp"),
              ("control", "checkpoints"), ("cluster", "security", "ca_file"), ("cluster", "security", "cert"),
              ("cluster", "security", "key"))


def _get(d: dict, keys):
    for k in keys:
        d = d.get(k) if isinstance(d, dict) else None
    return d


def _set(d: dict, keys, value):
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value


def _expand_images(folder: str, patterns, errors: list) -> tuple:
    found: list[str] = []
    for i, pat in enumerate(patterns):
        full = _resolve(folder, pat)
        hits = sorted(glob.glob(full)) if glob.has_magic(full) else ([full] if os.path.isfile(full) else [])
        if not hits:
            errors.append(f"images.{i}: {pat!r} matches no file")
        found += [h for h in hits if os.path.isfile(h)]
    seen, dupes = set(), []
    for f in found:
        real = os.path.realpath(f)
        (dupes.append(f) if real in seen else seen.add(real))
    if dupes:
        errors.append(f"images: the same image is named more than once ({os.path.basename(dupes[0])})")
    return tuple(found)


def _hold_out_errors(control: dict) -> list[str]:
    """``control.hold_out`` names points of ``control.gcp``."""
    if not control["hold_out"]:
        return []
    if not control["gcp"]:
        return ["control.hold_out: needs control.gcp (the file the points are held out of)"]
    if not os.path.exists(control["gcp"]):
        return []  # said already
    from ..bundle.control import read_control
    from ..errors import GeoorthoError

    try:
        ids = set(read_control(control["gcp"], crs=control["crs"]).ids)
    except GeoorthoError as exc:
        return [f"control.gcp: {exc.one_line()}"]
    unknown = [i for i in control["hold_out"] if i not in ids]
    if unknown:
        return [f"control.hold_out: {', '.join(unknown)} not in {os.path.basename(control['gcp'])} (its points: "
                f"{', '.join(sorted(ids))})"]
    return []


def _semantic_errors(s: dict, images: tuple, folder: str = "") -> list[str]:
    from .stereo import job_errors as dsm_errors

    out = dsm_errors(s, folder, images)
    for keys in _PATH_KEYS:
        v = _get(s, keys)
        for p in (v if isinstance(v, list) else [v]):
            if p is not None and not os.path.exists(p):
                out.append(f"{'.'.join(keys)}: {p} does not exist")
    t = s["terrain"]
    if t["dem"] is not None and t["height_m"] is not None:
        out.append("terrain: give dem or height_m, not both")
    if t["dem"] is None and t["height_m"] is None:
        out.append("terrain: give terrain.dem or terrain.height_m (metres above the ellipsoid)")
    if t["dem"] is None and (t["dem_vertical"] or t["geoid_grid"]):
        out.append("terrain.dem_vertical: needs terrain.dem")
    c = s["control"]
    if (c["checkpoints"] or c["hold_out"]) and not s["adjust"]["enabled"] and s["accuracy"]["enabled"]:
        out.append("accuracy: check points are measured through the adjusted block: enable adjust "
                   "(or set accuracy.enabled: false)")
    out += _hold_out_errors(c)
    sec = s["cluster"]["security"]
    if s["cluster"]["scheduler"] and str(s["cluster"]["scheduler"]).startswith("tls://") and not all(sec.values()):
        out.append("cluster.security: a tls:// scheduler needs ca_file, cert and key")
    if s["mosaic"]["enabled"] and len(images) < 1:
        out.append("images: nothing to mosaic")
    return out


def load_job(path, overrides: dict | None = None) -> Job:
    """Read, merge over the defaults, resolve and validate a job file; raise :class:`JobError` listing every error."""
    path = os.path.abspath(os.fspath(path))
    try:
        with open(path, encoding="utf-8") as f:
            raw = yaml.safe_load(f)
    except FileNotFoundError:
        raise JobError(path, ["the job file does not exist"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise JobError(path, [f"cannot read the job file ({exc})"]) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        raise JobError(path, [f"{where}not valid YAML ({getattr(exc, 'problem', None) or exc})"]) from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise JobError(path, ["(top level): a job file is a mapping of keys (images:, terrain:, ...)"])
    raw = _merge(raw, overrides or {})
    errors = _schema_errors(raw)
    folder = os.path.dirname(path)
    if errors:
        pats = raw.get("images")
        if isinstance(pats, list) and all(isinstance(p, str) for p in pats):
            _expand_images(folder, pats, errors)
        raise JobError(path, errors)
    settings = _merge(defaults(), raw)
    for keys in _PATH_KEYS:
        _set(settings, keys, _resolve(folder, _get(settings, keys)))
    images = _expand_images(folder, settings["images"], errors)
    settings["images"] = list(images)
    errors += _semantic_errors(settings, images, folder)
    if errors:
        raise JobError(path, errors)
    return Job(path=path, folder=folder, settings=settings, images=images)
