"""Starting cameras for an adjustment of a synthetic scene: the true cameras with their poses perturbed.

The tests and the benchmarks that adjust a rendered scene (``tests/test_bundle_scene.py``, ``benchmarks/block_scenes.py``)
start from the same perturbed cameras; this is the one place they are made. The check points those runs grade
against are the scene's own ``check_control.csv`` (:func:`~geoortho.synthetic.scene.write_scene`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np


def perturbed_cameras(images: dict, folder, *, seed: int = 3, shift_m: float = 0.5, tilt_deg: float = 0.3,
                      registry=None) -> list[str]:
    """Copy a scene's images into ``folder``, each with a camera file whose pose is perturbed.

    Parameters
    ----------
    images : dict
        Image name -> path of a rendered image with its true ``NAME.camera.json`` beside it (``write_scene``'s
        ``paths["images"]``).
    folder : str or path
        An existing folder; ``NAME.tif`` and ``NAME.camera.json`` are written into it.
    seed : int
        The perturbations' random generator seed; images are taken in name order.
    shift_m, tilt_deg : float
        Each camera centre moves by up to ``shift_m`` metres along each local east, north and up axis, and its
        omega, phi, kappa by up to ``tilt_deg`` degrees (uniformly distributed): the first six adjustable parameters
        of a frame model.
    registry : geoortho.plugins.PluginRegistry, optional
        The plugins that open and write the camera files (default: :func:`geoortho.plugins.load_plugins`).

    Returns
    -------
    list of str
        The copied images' paths, in name order.
    """
    if registry is None:
        from ..plugins import load_plugins

        registry = load_plugins()
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    out = []
    for name, path in sorted(images.items()):
        dst = folder / f"{name}.tif"
        shutil.copy(path, dst)
        model = registry.open_model_file(str(path).replace(".tif", ".camera.json"))
        d = np.r_[rng.uniform(-shift_m, shift_m, 3), np.radians(rng.uniform(-tilt_deg, tilt_deg, 3))]
        registry.write_model(model.with_parameters(d), folder / name, image=dst)
        out.append(str(dst))
    return out
