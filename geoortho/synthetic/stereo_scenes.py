"""The small synthetic scenes multi-pair stereo is measured on, and their truth on a DSM's grid.

``tests/test_stereo_fusion.py`` and ``benchmarks/stereo_fusion.py`` build the same scenes here: a triplet along one
strip, a 2 x 2 block, and a pair with a thin tower too small for the tie points (:func:`with_tower`)::

    scene = stereo_scene(3)                          # make_scene(n_images=3, **STEREO_SCENE)
    images, models, valids = scene_arrays(scene)     # in image-name order
    truth, buildings = truth_on(scene, dsm.grid)     # the true DSM and the building cells on a DSM's grid
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: The scenes' settings (``make_scene`` keywords): 320 x 240 images at a focal length of 480 px, seed 3, one
#: worker, no radiometric differences, no control or check points.
STEREO_SCENE = dict(width=320, height=240, focal_px=480, workers=1, seed=3, supersample=1, radiometry=False,
                    n_gcp=0, n_check=0)

#: The middle of the stereo scenes' block (the synthetic terrain's CRS, metres): every image sees it.
BLOCK_CENTRE_XY = (332_100.0, 7_399_900.0)


def stereo_scene(n_images: int, *, tower: bool = False):
    """``make_scene(n_images=n_images, **STEREO_SCENE)``, with the tower of :func:`with_tower` if ``tower``."""
    from .scene import make_scene

    return make_scene(n_images=n_images, edit_terrain=with_tower if tower else None, **STEREO_SCENE)


def with_tower(terrain, side_m: float = 3.0, tall_m: float = 30.0):
    """``terrain`` with a square tower of ``side_m`` metres, ``tall_m`` metres above the highest ground under it, at
    :data:`BLOCK_CENTRE_XY`; buildings within 2 m of it removed. The tower is the last of ``terrain.buildings``."""
    from .terrain import Building

    x, y = terrain.grid.xy()
    cx, cy = BLOCK_CENTRE_XY
    b = Building(cx - side_m / 2, cy - side_m / 2, cx + side_m / 2, cy + side_m / 2, 0.0, tall_m)
    b = dataclasses.replace(b, roof_h_m=float(terrain.dtm[b.contains(x, y)].max()) + tall_m)
    keep = tuple(o for o in terrain.buildings if not (o.xmin < b.xmax + 2 and o.xmax > b.xmin - 2
                                                      and o.ymin < b.ymax + 2 and o.ymax > b.ymin - 2))
    dsm = terrain.dtm.copy()
    for o in keep + (b,):
        dsm[o.contains(x, y)] = o.roof_h_m
    return dataclasses.replace(terrain, dsm=dsm, buildings=keep + (b,))


def scene_arrays(scene):
    """``(images, models, valids)``: three lists in image-name order."""
    names = sorted(scene.images)
    return ([scene.images[k] for k in names], [scene.models[k] for k in names], [scene.valid[k] for k in names])


def truth_on(scene, grid):
    """The scene's true DSM on ``grid`` (bilinear; a :class:`~geoortho.grid.GeoGrid` in the terrain's CRS) and the
    mask of its cells on a building."""
    from scipy.ndimage import map_coordinates

    x, y = grid.xy()
    r, c = scene.terrain.grid.rowcol(x.ravel(), y.ravel())
    t = map_coordinates(scene.terrain.dsm, [r - 0.5, c - 0.5], order=1, mode="nearest").reshape(grid.shape)
    return t, scene.terrain.building_mask_on(grid)
