"""Stereo: epipolar rectification of frame pairs (the first part of issue 18; see docs/stereo.md).

Pure functions on arrays and sensor models:

* :func:`rectify_pair` (:mod:`~.pair`): a pair rectified, **calibrated** from the two frame models
  (:mod:`~.calibrated`; lens distortion removed in the same resampling) or **uncalibrated** from tie points through the
  fundamental matrix and the least-distorting rectifying homographies (:mod:`~.rect_family`, from Loop and Zhang's
  and Hartley's pairs, :mod:`~.uncalibrated`), with its report;
* :mod:`~.central`: what a frame model's rays say through the sensor-model contract (centre, pinhole approximation);
* :mod:`~.ties`: tie points from the images alone (SIFT, RANSAC, NCC refinement);
* :mod:`~.measures`: distortion measures and the residual vertical disparity;
* :mod:`~.sgm`: dense matching of a rectified pair (census, semi-global aggregation, sub-pixel, left-right check) and
  :func:`~.sgm.refine_lk`; :mod:`~.dsm`: triangulation through the sensor models and the gridded DSM;
* :func:`fused_dsm`, :func:`select_pairs` (:mod:`~.fusion`): two or more images, pairs chosen from the models,
  matched and fused into one DSM; :mod:`~.ranges`: disparity ranges predicted from a DEM, SGM in tiles on them;
* :func:`epipolar_tiles`, :func:`satellite_dsm` (:mod:`~.satellite`, :mod:`~.epipolar_tiles`): satellite pairs
  (pushbroom, RPC) in tiles with local affine epipolar geometry and a per-tile pointing correction.

    from geoortho.stereo import rectify_pair
    pair = rectify_pair(img1, img2, model1, model2, method="calibrated")
    pair.images, pair.valid, pair.transforms, pair.report["vertical_disparity"]
"""

from .calibrated import CalibratedRectification, RectificationError, calibrated_rectification
from .central import CentralCamera, NotCentralError, central_camera
from .dsm import GriddedDSM, grid_points, points_from_disparity, triangulate
from .measures import distortion_measures, vertical_disparity
from .epipolar_tiles import EpipolarError, EpipolarTile
from .rect_family import hartley, minimax_rectification
from .fusion import PairChoice, fused_dsm, select_pairs
from .pair import METHODS, RectifiedPair, rectify_pair
from .pipeline import pair_points, stereo_dsm
from .ranges import dem_disparity_blocks, tiled_sgm
from .satellite import epipolar_tiles, satellite_dsm
from .sgm import Disparity, refine_lk, sgm
from .ties import PairTies, pair_tie_points
from .uncalibrated import UncalibratedRectification, fundamental_matrix, loop_zhang

__all__ = [
    "METHODS", "CalibratedRectification", "CentralCamera", "Disparity", "EpipolarError", "EpipolarTile", "GriddedDSM",
    "NotCentralError", "PairChoice", "PairTies", "dem_disparity_blocks", "epipolar_tiles", "fused_dsm", "pair_points",
    "satellite_dsm", "select_pairs", "stereo_dsm", "tiled_sgm",
    "RectificationError", "RectifiedPair", "UncalibratedRectification", "calibrated_rectification",
    "central_camera", "distortion_measures", "fundamental_matrix", "grid_points", "loop_zhang", "pair_tie_points",
    "hartley", "minimax_rectification", "points_from_disparity", "rectify_pair", "refine_lk", "sgm", "triangulate", "vertical_disparity",
]
