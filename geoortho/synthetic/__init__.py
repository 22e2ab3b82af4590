"""Synthetic scenes with known truth: terrain, true orthophoto, cameras, rendered images, control points, files.

A deterministic (seeded) world generator for tests, benchmarks and the demo::

    from geoortho.synthetic import SceneConfig, make_scene, write_scene
    scene = make_scene(SceneConfig(seed=1, n_images=6, buildings=True))
    write_scene(scene, "out/scene")     # dsm.tif, truth_ortho.tif, images/*.tif + *.camera.json, gcp.csv, ...

Modules: :mod:`~.terrain` (DTM, DSM with buildings, an in-memory surface), :mod:`~.texture` (the true orthophoto),
:mod:`~.camera` (an exact pinhole in ECEF), :mod:`~.block` (drone block, satellite camera and its fitted RPC),
:mod:`~.render` (ray casting through any sensor model), :mod:`~.points` (control and check points and their
observations), :mod:`~.compare` (misregistration against the truth by phase correlation), :mod:`~.scene` (all of it,
and the files); for tests and benchmarks: :mod:`~.perturb` (perturbed starting cameras for an adjustment) and
:mod:`~.stereo_scenes` (the small multi-pair stereo scenes).
"""

from .block import camera_pose, drone_block, satellite_camera, satellite_rpc
from .camera import CameraSpec, PinholeModel
from .compare import Misregistration, misregistration, truth_on_grid
from .points import GroundPoints, Observation, ground_points, observe
from .render import Radiometry, RayBundle, Rendered, intersect_rays, render, visible
from .scene import Scene, SceneConfig, frame_model, make_scene, write_scene
from .terrain import Building, RasterSurface, Terrain, TerrainSpec, make_terrain
from .texture import Ortho, truth_ortho

__all__ = [
    "Building", "CameraSpec", "GroundPoints", "Misregistration", "Observation", "Ortho", "PinholeModel",
    "Radiometry", "RasterSurface", "RayBundle", "Rendered", "Scene", "SceneConfig", "Terrain", "TerrainSpec",
    "camera_pose", "drone_block", "frame_model", "ground_points", "intersect_rays", "make_scene", "make_terrain",
    "misregistration", "observe", "render", "satellite_camera", "satellite_rpc", "truth_on_grid", "truth_ortho",
    "visible", "write_scene",
]
