"""Options shared by several commands: terrain and vertical datum, where the sensor model comes from (``--model``,
``--models``), and the names every command spells the same (``--res``, ``-r/--resampling``, ``--threads``,
``--co KEY=VALUE``; GDAL's or rio's names where they exist)."""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import click


def require_folder(path) -> None:
    """An output folder: absent (it is made) or a folder; else InputFileError (checked before the work)."""
    import os

    from ..errors import InputFileError

    p = os.fspath(path)
    if os.path.exists(p) and not os.path.isdir(p):
        raise InputFileError("the output folder exists and is not a folder", path=p)


def terrain_options(f):
    """``--height H | --dem DEM [--dem-vertical ellipsoid|geoid] [--geoid-grid GRID] [--dem-resampling ...]``."""

    @click.option("--height", "height_m", type=float, default=None,
                  help="Constant terrain height in metres above the ellipsoid.")
    @click.option("--dem", "dem_paths", multiple=True, type=click.Path(dir_okay=False),
                  help="DEM raster (repeat for several; the first with a valid height wins).")
    @click.option("--dem-vertical", type=click.Choice(["ellipsoid", "geoid"]), default=None,
                  help="What the DEM's heights are relative to, when its CRS does not say.")
    @click.option("--geoid-grid", type=click.Path(dir_okay=False), default=None,
                  help="PROJ geoid grid (e.g. egm96_5.tif) to convert geoid-based DEM heights.")
    @click.option("--dem-resampling", type=click.Choice(["bilinear", "nearest", "cubic"]), default="bilinear",
                  show_default=True, help="Interpolation between DEM posts.")
    @functools.wraps(f)
    def wrapper(*args, height_m, dem_paths, dem_vertical, geoid_grid, dem_resampling, **kwargs):
        terrain = None
        if dem_paths or height_m is not None:
            from ..dem import open_dem  # rasterio and pyproj only for a command given terrain

            terrain = open_dem(list(dem_paths) or None, height_m=height_m, vertical=dem_vertical,
                               geoid_grid=geoid_grid, resampling=dem_resampling)
        elif dem_vertical or geoid_grid:
            raise click.UsageError("--dem-vertical and --geoid-grid need --dem")
        return f(*args, terrain=terrain, **kwargs)

    return wrapper


# --- one name per concept across commands (GDAL's or rio's where they exist) -----------------------------------------

class AliasedOption(click.Option):
    """An option whose old spellings still parse but are left out of ``--help`` (deprecated aliases).

    ``click.option("--threads", "--workers", cls=AliasedOption, old_spellings=("--workers",))``: both spellings set
    the same parameter; the help line shows ``--threads`` only. The old spellings are kept for one release
    (listed in the README's conventions).
    """

    def __init__(self, *args, old_spellings=(), **kwargs):
        super().__init__(*args, **kwargs)
        self.old_spellings = tuple(old_spellings)

    def get_help_record(self, ctx):
        shown = [o for o in self.opts if o not in self.old_spellings]
        saved, self.opts = self.opts, shown
        try:
            return super().get_help_record(ctx)
        finally:
            self.opts = saved


def progress_option(f):
    """``--progress text|json``: a percentage line (the default), or one JSON object a line on standard error,
    ``{"event": "progress", "fraction": F, "done": N, "total": M}`` (the shape ``geoortho batch --progress json``
    uses), for a program driving geoortho (the QGIS provider)."""
    return click.option("--progress", "progress_format", type=click.Choice(["text", "json"]), default="text",
                        show_default=True, help="Progress on standard error: a percentage line, or one JSON "
                                                "object a line ({\"event\": \"progress\", \"fraction\": F}).")(f)


def _parse_creation_options(ctx, param, values):
    out = {}
    for v in values or ():
        key, sep, value = v.partition("=")
        key = key.strip()
        if not sep or not key or not value.strip() or not key.replace("_", "").isalnum():
            raise click.BadParameter(f"{v!r} is not KEY=VALUE (a GDAL creation option, e.g. COMPRESS=ZSTD)")
        out[key.upper()] = value.strip()
    return out


def creation_options(f):
    """``--co KEY=VALUE`` (repeatable): GDAL creation options of the written raster, as ``gdal_translate -co``."""
    return click.option("--co", "creation_options", multiple=True, metavar="KEY=VALUE",
                        callback=_parse_creation_options,
                        help="GDAL creation option of the output (repeatable), e.g. --co COMPRESS=ZSTD "
                             "--co LEVEL=9; overrides the defaults.")(f)


def threads_option(f):
    """``--threads N`` (as rio): threads of the command's own work (``--workers`` is a deprecated alias)."""
    return click.option("--threads", "--workers", "threads", cls=AliasedOption, old_spellings=("--workers",),
                        type=click.IntRange(min=1), default=None,
                        help="Threads (default: the number of CPUs).")(f)


def res_option(help_text: str):
    """``--res R`` (as gdalwarp -tr / rio --res): output pixel size in CRS units (``--resolution`` deprecated)."""
    return click.option("--res", "--resolution", "resolution_m", cls=AliasedOption, old_spellings=("--resolution",),
                        type=float, default=None, help=help_text)


def resampling_option(choices, default="bilinear"):
    """``-r/--resampling`` (as gdalwarp -r / rio --resampling): the image resampling kernel."""
    return click.option("-r", "--resampling", type=click.Choice(list(choices)), default=default,
                        show_default=True, help="Resampling kernel of the image.")


@dataclass(frozen=True)
class ModelChoice:
    """Where a command takes an image's sensor model from: ``--model FILE``, ``--models MANIFEST``, or the image."""

    model_file: str | None = None
    manifest_path: str | None = None

    def manifest(self):
        from ..bundle.manifest import find_manifest, read_manifest

        if self.manifest_path is not None:
            return read_manifest(self.manifest_path)
        return find_manifest(self.model_file) if self.model_file is not None else None

    def open(self, registry, image, *, sensor=None):
        """The model of ``image``; a model file kept apart from the pixels takes the image's size when it states
        none (an RPC text file)."""
        if self.manifest_path is not None:
            model = self.manifest().open_model(image, registry=registry)
        elif self.model_file is not None:
            model = registry.open_for_image(image, model=self.model_file, sensor=sensor)
        else:
            return registry.open_sensor(image, sensor=sensor)
        size = _raster_size(image)
        return model if size is None else model.with_image_size(*size)

    def model_file_of(self, image):
        """The model file the model of ``image`` comes from (``--model``, or the manifest's entry), else ``image``."""
        if self.manifest_path is not None:
            return self.manifest().model_path(image)
        return self.model_file if self.model_file is not None else image

    def default_terrain(self):
        """``(terrain, description)`` the adjustment's manifest offers, or ``(None, None)``."""
        m = self.manifest()
        if m is None or not m.ortho_terrain:
            return None, None
        return m.open_terrain(), f"{m.describe_terrain()}, from {m.path}"


def _raster_size(path):
    import warnings

    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(path) as ds:
                return ds.width, ds.height
    except (RasterioIOError, OSError):
        return None


def model_options(f):
    """``--model FILE | --models MANIFEST``: the image's sensor model kept apart from its pixels."""

    @click.option("--model", "model_file", type=click.Path(dir_okay=False), default=None,
                  help="The image's sensor model from FILE (any plugin's, e.g. OUTDIR/NAME.camera.json or "
                       "OUTDIR/NAME_RPC.TXT written by 'adjust -o'); the pixels still come from the image.")
    @click.option("--models", "manifest_path", type=click.Path(), default=None,
                  help="An adjustment's OUTDIR/models.json (or OUTDIR): the image's adjusted model, and the "
                       "adjustment's terrain when neither --dem nor --height is given.")
    @functools.wraps(f)
    def wrapper(*args, model_file, manifest_path, **kwargs):
        if model_file is not None and manifest_path is not None:
            raise click.UsageError("give --model FILE or --models MANIFEST, not both")
        return f(*args, models=ModelChoice(model_file, manifest_path), **kwargs)

    return wrapper


def overwrite_option(f):
    """``--overwrite``: the one flag (rio's) without which no command replaces an existing output."""
    return click.option("--overwrite", is_flag=True,
                        help="Replace existing outputs. Without it an existing output is an error (exit 2) and "
                             "nothing is written; an output that is one of the inputs is refused either way.")(f)


def check_outputs(outputs=(), *, inputs=(), overwrite: bool = False, folder=None,
                  model_sidecars: bool = True) -> None:
    """The check every writing command makes before any work (:func:`geoortho.atomic.check_outputs`).

    ``outputs`` are files, ``folder`` an output folder (refused when not empty unless ``overwrite``); ``inputs`` may
    hold paths, DEMs and sensor models, whose files (the DEM's, the geoid grid, model sidecars unless
    ``model_sidecars`` is false) count as inputs.
    """
    from .. import atomic

    ctx = click.get_current_context(silent=True)
    registry = getattr(ctx, "obj", None) if ctx is not None else None  # the plugins name their model sidecars
    registry = registry if hasattr(registry, "model_files") else None
    if folder is not None:
        atomic.check_folder(folder, inputs=inputs, overwrite=overwrite, model_sidecars=model_sidecars,
                            registry=registry)
    atomic.check_outputs(outputs, inputs=inputs, overwrite=overwrite, model_sidecars=model_sidecars,
                         registry=registry)
