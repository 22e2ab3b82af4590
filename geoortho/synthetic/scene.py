"""A whole synthetic scene with known truth, in memory and as real files the CLI can run on.

:func:`make_scene` builds it (terrain, true orthophoto, a drone block of frame cameras, rendered images, control and
check points with their observations); :func:`write_scene` writes it to a folder:

=========================  ==========================================================================================
``dsm.tif``, ``dtm.tif``   float32 GeoTIFF heights in the scene's UTM CRS, **ellipsoidal** (WGS 84); the vertical
                           reference is stated in the tags (``VERTICAL_REFERENCE=ellipsoid``): open them with
                           ``--dem-vertical ellipsoid`` / ``DEM(path, vertical="ellipsoid")``.
``truth_ortho.tif``        float32 true orthophoto (reflectance 0..1), same CRS, finer than the images' GSD.
``images/NAME.tif``        rendered images (uint8, not georeferenced) with ``images/NAME.camera.json`` beside each:
                           the frame plugin's camera file (written by its writer hook, found by its
                           ``model_files`` hook), so ``geoortho ortho images/NAME.tif`` just works.
``gcp.csv``, ``check.csv`` true point coordinates, ``id,x,y,z`` (scene CRS, ellipsoidal z); the CRS in ``gcp.prj``,
                           ``check.prj`` (WKT sidecars, read by ``geoortho accuracy`` and GDAL's CSV driver).
``gcp_list.txt``           ODM's ground control file (CRS line, then ``x y z col row image id``), control points only.
``observations.csv``       every image observation: ``id,kind,image,col,row`` (GDAL pixel convention, noise added).
``satellite/SAT_000.tif``  with ``satellite=True``: a satellite view (uint8) with GDAL RPC tags, the RPC fitted to a
                           far off-nadir camera; ``geoortho ortho`` opens it through the RPC plugin.
``scene.json``             the manifest: configuration, CRS, vertical reference, true cameras, radiometry, buildings.
=========================  ==========================================================================================

Every file is written to a temporary name in its folder and renamed, so an interrupted run leaves no partial file.
"""

from __future__ import annotations

import dataclasses
import json
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio

from ..atomic import atomic_output, check_folder
from ..body import WGS84
from ..errors import ConfigError, InputFileError
from ..raster import open_ungeoreferenced
from .block import block_extent, drone_block
from .camera import CameraSpec, PinholeModel
from .points import GroundPoints, Observation, ground_points, observe
from .render import Radiometry, render
from .terrain import Terrain, TerrainSpec, make_terrain, DEFAULT_CRS
from .texture import Ortho, truth_ortho

VERTICAL_TAGS = {
    "VERTICAL_REFERENCE": "ellipsoid",
    "VERTICAL_DATUM": "WGS 84 ellipsoid (EPSG:4979 ellipsoidal height), metres",
}


@dataclass(frozen=True)
class SceneConfig:
    """What scene to make (all lengths in metres, angles in degrees).

    Attributes
    ----------
    seed : int
        Everything follows from it: same seed, same files.
    n_images, width, height : int
        Frames in the drone block and their size in pixels.
    gsd_m, focal_px : float
        Ground sample distance and focal length (the flying height is their product).
    forward_overlap, side_overlap : float
    tilt_sigma_deg : float
        Standard deviation of the random pitch and roll.
    buildings : bool
        Sharp-walled buildings on the DSM (else the DSM is the bare-earth DTM).
    n_buildings : int, optional
        Default: one per 1600 square metres of terrain.
    dsm_resolution_m : float
        DSM post spacing.
    truth_resolution_m : float, optional
        True orthophoto pixel size (default: half the GSD).
    supersample : int
        Sub-pixel rays per pixel along each axis when rendering.
    radiometry : bool
        Vary gain, offset and vignetting from image to image (seeded), for mosaicking to balance.
    noise_sigma : float
        Image noise (reflectance units).
    n_gcp, n_check : int
        Ground control and check points.
    observation_noise_px : float
        Standard deviation of the noise added to point observations.
    crs : str
        Projected CRS of the scene (UTM; the default zone is in the southern and western hemispheres).
    centre_xy : (float, float)
        Block centre in ``crs``.
    ground_h_m : float
        Mean ground height above the ellipsoid.
    workers : int
        Processes for rendering.
    satellite : bool
        Also render a satellite image of the scene through an RPC fitted to a far off-nadir camera
        (:func:`geoortho.synthetic.block.satellite_rpc`), written with GDAL RPC tags.
    satellite_gsd_m, satellite_off_nadir_deg : float
    """

    seed: int = 0
    n_images: int = 6
    width: int = 400
    height: int = 300
    gsd_m: float = 0.2
    focal_px: float = 600.0
    forward_overlap: float = 0.7
    side_overlap: float = 0.6
    tilt_sigma_deg: float = 1.5
    buildings: bool = True
    n_buildings: int | None = None
    dsm_resolution_m: float = 0.25
    truth_resolution_m: float | None = None
    supersample: int = 2
    radiometry: bool = True
    noise_sigma: float = 0.0
    n_gcp: int = 8
    n_check: int = 30
    observation_noise_px: float = 0.3
    crs: str = DEFAULT_CRS
    centre_xy: tuple[float, float] = (332_100.0, 7_399_900.0)
    ground_h_m: float = 760.0
    workers: int = 2
    satellite: bool = False
    satellite_gsd_m: float = 0.5
    satellite_off_nadir_deg: float = 15.0

    def __post_init__(self):
        if self.n_images < 1:
            raise ConfigError(f"the block needs at least one image, got {self.n_images}", field="n_images")
        if self.width < 16 or self.height < 16:
            raise ConfigError(f"images must be at least 16 x 16 px, got {self.width} x {self.height}",
                              field="width/height")
        if not (self.gsd_m > 0 and self.focal_px > 0 and self.dsm_resolution_m > 0):
            raise ConfigError("gsd_m, focal_px and dsm_resolution_m must be positive", field="gsd_m")
        if self.supersample < 1:
            raise ConfigError(f"supersample must be >= 1, got {self.supersample}", field="supersample")


@dataclass
class Scene:
    """A scene in memory. ``models`` are the frame plugin's models (or the synthetic pinhole when the plugin is not
    installed); ``truth_models`` the exact pinholes they were made from; ``seen_h_m`` per image the highest surface
    height each pixel saw (for occlusion masks)."""

    config: SceneConfig
    terrain: Terrain
    truth: Ortho
    cameras: list[CameraSpec]
    models: dict
    images: dict
    valid: dict
    radiometry: dict
    gcps: GroundPoints
    checks: GroundPoints
    observations: list[Observation] = field(default_factory=list)
    seen_h_m: dict = field(default_factory=dict)
    satellite: dict | None = None

    @property
    def truth_models(self) -> dict:
        return {c.name: PinholeModel(c) for c in self.cameras}


def frame_model(spec: CameraSpec, *, registry=None):
    """The frame-camera sensor model of a camera spec, built by the plugin that builds ``"pinhole"`` models (the
    ``sensor_model_from`` hook; the frame plugin), or the synthetic pinhole when no plugin does."""
    from ..errors import UnsupportedModelError
    from ..plugins import load_plugins

    reg = registry or load_plugins()
    try:
        return reg.model_from({"type": "pinhole", "width": spec.width, "height": spec.height,
                               "fx_px": spec.focal_px, "fy_px": spec.focal_px, "cx_px": spec.cx, "cy_px": spec.cy,
                               "centre_ecef": spec.centre_ecef, "rotation": spec.rotation, "source": spec.name,
                               "metadata": {"synthetic": True, "yaw_deg": spec.yaw_deg, "pitch_deg": spec.pitch_deg,
                                            "roll_deg": spec.roll_deg}})
    except UnsupportedModelError:  # pragma: no cover - the frame plugin ships with geoortho
        return PinholeModel(spec)


def _radiometry(cfg: SceneConfig, k: int) -> Radiometry:
    if not cfg.radiometry:
        return Radiometry(noise_sigma=cfg.noise_sigma, seed=cfg.seed * 1000 + k)
    rng = np.random.default_rng([cfg.seed, 8, k])
    return Radiometry(gain=float(rng.uniform(0.8, 1.2)), offset=float(rng.uniform(-0.05, 0.05)),
                      vignetting=float(rng.uniform(0.1, 0.3)), noise_sigma=cfg.noise_sigma,
                      seed=cfg.seed * 1000 + k)


def scene_terrain_spec(cfg: SceneConfig, cameras) -> TerrainSpec:
    """A terrain covering every footprint of the block with a margin, aligned to whole metres."""
    relief = 12.0
    x0, y0, x1, y1 = block_extent(cameras, cfg.crs, (cfg.ground_h_m - relief, cfg.ground_h_m + relief))
    m = 6.0
    x0, y0 = math.floor(x0 - m), math.floor(y0 - m)
    x1, y1 = math.ceil(x1 + m), math.ceil(y1 + m)
    n = cfg.n_buildings if cfg.n_buildings is not None else int(round((x1 - x0) * (y1 - y0) / 1600.0))
    return TerrainSpec(crs=cfg.crs, origin_xy=(float(x0), float(y1)), size_m=(float(x1 - x0), float(y1 - y0)),
                       resolution_m=cfg.dsm_resolution_m, base_h_m=cfg.ground_h_m,
                       n_buildings=n if cfg.buildings else 0, seed=cfg.seed)


_SHARED = {}


def _init_worker(surface, truth):
    _SHARED["surface"], _SHARED["truth"] = surface, truth


def _render_one(args):
    model, rad, s = args
    r = render(model, _SHARED["surface"], _SHARED["truth"], supersample=s, radiometry=rad)
    return r.image, r.valid, r.top_h_m


def make_scene(config: SceneConfig | None = None, *, progress=None, edit_terrain=None, **overrides) -> Scene:
    """Build a scene in memory (keyword arguments override fields of ``config``).

    Parameters
    ----------
    progress : callable, optional
        ``progress(stage, done, total)`` as images are rendered.
    edit_terrain : callable, optional
        ``edit_terrain(terrain) -> Terrain``: applied to the generated terrain before anything is rendered on it
        (a test's own building: :func:`geoortho.synthetic.stereo_scenes.with_tower`). Not recorded in the config.
    """
    cfg = dataclasses.replace(config or SceneConfig(), **overrides)
    cameras = drone_block(cfg.centre_xy, cfg.crs, cfg.ground_h_m, n_images=cfg.n_images, width=cfg.width,
                          height=cfg.height, gsd_m=cfg.gsd_m, focal_px=cfg.focal_px,
                          forward_overlap=cfg.forward_overlap, side_overlap=cfg.side_overlap,
                          tilt_sigma_deg=cfg.tilt_sigma_deg, seed=cfg.seed)
    terrain = make_terrain(scene_terrain_spec(cfg, cameras))
    if edit_terrain is not None:
        terrain = edit_terrain(terrain)
    truth = truth_ortho(terrain, resolution_m=cfg.truth_resolution_m or cfg.gsd_m / 2)
    surface = terrain.surface()
    from ..plugins import load_plugins

    registry = load_plugins()
    models = {c.name: frame_model(c, registry=registry) for c in cameras}
    rads = {c.name: _radiometry(cfg, k) for k, c in enumerate(cameras)}
    jobs = [(models[c.name], rads[c.name], cfg.supersample) for c in cameras]
    images, valid, seen = {}, {}, {}
    if progress:
        progress("render", 0, len(jobs))
    if cfg.workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        with ProcessPoolExecutor(min(cfg.workers, len(jobs)), mp_context=mp.get_context("fork"),
                                 initializer=_init_worker, initargs=(surface, truth)) as pool:
            for k, (img, ok, top) in enumerate(pool.map(_render_one, jobs)):
                images[cameras[k].name], valid[cameras[k].name], seen[cameras[k].name] = img, ok, top
                if progress:
                    progress("render", k + 1, len(jobs))
    else:
        _init_worker(surface, truth)
        for k, job in enumerate(jobs):
            images[cameras[k].name], valid[cameras[k].name], seen[cameras[k].name] = _render_one(job)
            if progress:
                progress("render", k + 1, len(jobs))
    # Points inside the block's common area: the middle of the terrain.
    xmin, ymin, xmax, ymax = terrain.grid.bounds
    mx, my = 0.15 * (xmax - xmin), 0.15 * (ymax - ymin)
    region = (xmin + mx, ymin + my, xmax - mx, ymax - my)
    gcps = ground_points(terrain, cfg.n_gcp, seed=cfg.seed, prefix="GCP", kind="gcp", region=region)
    checks = ground_points(terrain, cfg.n_check, seed=cfg.seed, prefix="CHK", kind="check", region=region,
                           min_spacing_m=3.0, wall_clearance_m=4.5)
    obs = []
    for pts in (gcps, checks):
        if len(pts):
            obs += observe(pts, models, surface, noise_px=cfg.observation_noise_px,
                           seed=cfg.seed + (0 if pts.kind == "gcp" else 1))
    sat = _satellite(cfg, terrain, surface, truth) if cfg.satellite else None
    return Scene(cfg, terrain, truth, cameras, models, images, valid, rads, gcps, checks, obs, seen, sat)


def _satellite(cfg: SceneConfig, terrain: Terrain, surface, truth: Ortho) -> dict:
    """A satellite view of the scene through an RPC fitted to a far off-nadir frame camera."""
    from .block import satellite_camera, satellite_rpc

    x0, y0, x1, y1 = terrain.grid.bounds
    size = int(0.8 * min(x1 - x0, y1 - y0) / cfg.satellite_gsd_m)
    spec = satellite_camera((0.5 * (x0 + x1), 0.5 * (y0 + y1)), cfg.crs, cfg.ground_h_m, width=size, height=size,
                            gsd_m=cfg.satellite_gsd_m, off_nadir_deg=cfg.satellite_off_nadir_deg)
    lo, hi = float(terrain.dsm.min()), float(terrain.dsm.max())
    model, report = satellite_rpc(spec, (lo - 50.0, hi + 50.0))
    # Enough sub-pixel rays that each covers about one truth pixel (the satellite's pixels are larger).
    s = max(cfg.supersample, int(math.ceil(cfg.satellite_gsd_m / truth.grid.resolution[0] - 1e-9)))
    r = render(model, surface, truth, supersample=s,
               radiometry=Radiometry(noise_sigma=cfg.noise_sigma, seed=cfg.seed))
    return {"spec": spec, "model": model, "truth_model": PinholeModel(spec, height_range_m=(lo - 50.0, hi + 50.0)),
            "image": r.image, "valid": r.valid, "seen_h_m": r.top_h_m, "fit": report.as_dict()}


# -- writing -------------------------------------------------------------------------------------------------------


def _atomic(path: Path, write):
    """Call ``write(tmp_path)`` and rename the result (mode 0644) to ``path``, creating its folder if needed."""
    with atomic_output(path, mode=0o644) as tmp:
        write(tmp)
    return path


def _rasterio_rpc(rpc):
    from rasterio.rpc import RPC as RioRPC

    return RioRPC(height_off=rpc.height_off, height_scale=rpc.height_scale, lat_off=rpc.lat_off,
                  lat_scale=rpc.lat_scale, line_den_coeff=list(rpc.line_den), line_num_coeff=list(rpc.line_num),
                  line_off=rpc.line_off, line_scale=rpc.line_scale, long_off=rpc.lon_off, long_scale=rpc.lon_scale,
                  samp_den_coeff=list(rpc.samp_den), samp_num_coeff=list(rpc.samp_num), samp_off=rpc.samp_off,
                  samp_scale=rpc.samp_scale, err_bias=rpc.err_bias, err_rand=rpc.err_rand)


def _write_raster(path: Path, data: np.ndarray, grid, *, dtype, nodata=None, tags=None, units=None, rpc=None):
    data = np.asarray(data)
    if data.ndim == 2:
        data = data[None]
    profile = dict(driver="GTiff", width=data.shape[2], height=data.shape[1], count=data.shape[0], dtype=dtype,
                   tiled=True, blockxsize=256, blockysize=256, compress="deflate")
    if grid is not None:
        profile.update(crs=rasterio.crs.CRS.from_wkt(grid.crs.to_wkt()), transform=grid.transform)
    if nodata is not None:
        profile["nodata"] = nodata

    def write(tmp):
        with open_ungeoreferenced(tmp, "w", **profile) as dst:  # frame images have no georeference, by design
            if rpc is not None:  # GDAL RPC tags: the image's georeference
                dst.rpcs = _rasterio_rpc(rpc)
                dst.update_tags(ns="RPC", **{k: v for k, v in rpc.to_dict().items() if v is not None})
            dst.write(data.astype(dtype))
            if tags:
                dst.update_tags(**tags)
            if units:
                for b in range(1, data.shape[0] + 1):
                    dst.set_band_unit(b, units)

    return _atomic(path, write)


def _write_text(path: Path, text: str):
    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    return _atomic(path, write)


def points_csv(points: GroundPoints) -> str:
    lines = ["id,x,y,z"]
    lines += [f"{i},{x:.4f},{y:.4f},{z:.4f}" for i, x, y, z in zip(points.ids, points.x, points.y, points.z)]
    return "\n".join(lines) + "\n"


def gcp_list_txt(points: GroundPoints, observations, crs: str, image_ext: str = ".tif") -> str:
    """ODM's ``gcp_list.txt``: the CRS on the first line, then ``geo_x geo_y geo_z im_x im_y image_name gcp_name``.
    Pixel coordinates are in GDAL's convention (the top-left image corner is (0, 0))."""
    by_id = {i: (x, y, z) for i, x, y, z in zip(points.ids, points.x, points.y, points.z)}
    lines = [crs]
    for o in observations:
        if o.point_id in by_id:
            x, y, z = by_id[o.point_id]
            lines.append(f"{x:.4f} {y:.4f} {z:.4f} {o.col:.3f} {o.row:.3f} {o.image}{image_ext} {o.point_id}")
    return "\n".join(lines) + "\n"


def check_control_csv(scene: Scene, crs: str) -> str:
    """The check points with their image observations, in the control CSV that ``adjust --checkpoints`` reads."""
    pts = scene.checks
    where = {i: (x, y, z) for i, x, y, z in zip(pts.ids, pts.x, pts.y, pts.z)}
    rows = [f"# crs: {crs}", "id,x,y,z,image,col,row,kind"]
    rows += [f"{o.point_id},{where[o.point_id][0]:.4f},{where[o.point_id][1]:.4f},{where[o.point_id][2]:.4f},"
             f"{o.image}.tif,{o.col:.4f},{o.row:.4f},check" for o in scene.observations if o.point_id in where]
    return "\n".join(rows) + "\n"


def write_scene(scene: Scene, outdir, *, overwrite: bool = False) -> dict:
    """Write a scene's files into ``outdir`` (created if needed). Returns a dict of the paths written.

    A folder that is not empty is refused (:class:`~geoortho.errors.OutputError`) unless ``overwrite``.
    """
    out = Path(outdir)
    if out.exists() and not out.is_dir():
        raise InputFileError("the output exists and is not a folder", path=out)
    check_folder(out, overwrite=overwrite)
    out.mkdir(parents=True, exist_ok=True)
    cfg, ter = scene.config, scene.terrain
    paths = {}
    paths["dsm"] = _write_raster(out / "dsm.tif", ter.dsm, ter.grid, dtype="float32", tags=VERTICAL_TAGS,
                                 units="metre")
    paths["dtm"] = _write_raster(out / "dtm.tif", ter.dtm, ter.grid, dtype="float32", tags=VERTICAL_TAGS,
                                 units="metre")
    paths["truth_ortho"] = _write_raster(out / "truth_ortho.tif", scene.truth.values, scene.truth.grid,
                                         dtype="float32", tags={"CONTENT": "true orthophoto, reflectance 0..1"})
    images = {}
    from ..plugins import load_plugins

    registry = load_plugins()
    for c in scene.cameras:
        ip = _write_raster(out / "images" / f"{c.name}.tif", scene.images[c.name], None, dtype="uint8", nodata=0,
                           tags={"SYNTHETIC": "geoortho.synthetic", "SEED": str(cfg.seed)})
        images[c.name] = str(ip)
        if not isinstance(scene.models[c.name], PinholeModel):  # the model's plugin writes its file beside the image
            registry.write_model(scene.models[c.name], out / "images" / c.name, image=ip)
    paths["images"] = images
    if scene.satellite is not None:
        sat = scene.satellite
        sp = _write_raster(out / "satellite" / f"{sat['spec'].name}.tif", sat["image"], None, dtype="uint8",
                           nodata=0, tags={"SYNTHETIC": "geoortho.synthetic", "SEED": str(cfg.seed)},
                           rpc=sat["model"].rpc)
        paths["satellite"] = str(sp)
    paths["gcp_csv"] = _write_text(out / "gcp.csv", points_csv(scene.gcps))
    paths["check_csv"] = _write_text(out / "check.csv", points_csv(scene.checks))
    from ..accuracy.pointfiles import prj_text

    for name in ("gcp", "check"):  # the CRS of each CSV, in the sidecar GDAL's CSV driver and `accuracy` read
        paths[f"{name}_prj"] = _write_text(out / f"{name}.prj", prj_text(cfg.crs))
    gcp_obs = [o for o in scene.observations if o.point_id in set(scene.gcps.ids)]
    paths["gcp_list"] = _write_text(out / "gcp_list.txt", gcp_list_txt(scene.gcps, gcp_obs, cfg.crs))
    kinds = {**{i: "gcp" for i in scene.gcps.ids}, **{i: "check" for i in scene.checks.ids}}
    obs_lines = ["id,kind,image,col,row"] + [f"{o.point_id},{kinds[o.point_id]},{o.image},{o.col:.4f},{o.row:.4f}"
                                             for o in scene.observations]
    paths["observations"] = _write_text(out / "observations.csv", "\n".join(obs_lines) + "\n")
    paths["check_control"] = _write_text(out / "check_control.csv", check_control_csv(scene, cfg.crs))
    manifest = {
        "format": "geoortho-synthetic-scene",
        "version": 1,
        "config": dataclasses.asdict(cfg),
        "crs": cfg.crs,
        "vertical_reference": "ellipsoid (WGS 84); open the DSM with --dem-vertical ellipsoid",
        "pixel_convention": "gdal: the top-left image corner is (0, 0), the first pixel's centre (0.5, 0.5)",
        "terrain": {"origin_xy": list(ter.spec.origin_xy), "size_m": list(ter.spec.size_m),
                    "resolution_m": ter.spec.resolution_m, "shape": list(ter.grid.shape),
                    "height_range_m": [float(np.min(ter.dsm)), float(np.max(ter.dsm))]},
        "truth_ortho": {"resolution_m": float(scene.truth.grid.resolution[0]), "shape": list(scene.truth.grid.shape)},
        "buildings": [dataclasses.asdict(b) for b in ter.buildings],
        "cameras": [dataclasses.asdict(c) for c in scene.cameras],
        "radiometry": {k: dataclasses.asdict(v) for k, v in scene.radiometry.items()},
        "satellite": None if scene.satellite is None else {
            "camera": dataclasses.asdict(scene.satellite["spec"]), "rpc_fit_px": scene.satellite["fit"]},
        "files": {k: (str(v) if not isinstance(v, dict) else v) for k, v in paths.items()},
        "ellipsoid": {"name": WGS84.name, "a_m": WGS84.a_m, "b_m": WGS84.b_m},
    }
    paths["manifest"] = _write_text(out / "scene.json", json.dumps(manifest, indent=2) + "\n")
    return paths
