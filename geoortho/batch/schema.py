"""The batch job file: its JSON Schema, with every key's default and meaning.

One schema serves three uses: validating a job before any work (:mod:`geoortho.batch.job`), writing a starter job
file with every key and its default, commented (``geoortho batch init``), and the published schema
(``docs/batch-job.schema.json``, kept equal to :data:`SCHEMA` by a test). Paths in a job file are relative to the job
file's folder; heights are metres; resolutions are in the output CRS's units (metres, or degrees for a geographic CRS).
"""

from __future__ import annotations

import json

_PATH = {"type": ["string", "null"]}
_NUM = {"type": ["number", "null"]}


def _obj(description: str, properties: dict, required=()) -> dict:
    return {"type": "object", "description": description, "additionalProperties": False,
            "properties": properties, **({"required": list(required)} if required else {})}


def _key(schema: dict, default, description: str) -> dict:
    return {**schema, "default": default, "description": description}


SCHEMA: dict = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://geoortho.example/batch-job.schema.json",
    "title": "geoortho batch job",
    **_obj("A whole block, from images to an orthomosaic and its accuracy report.", {
        "version": _key({"const": 1}, 1, "Job file format version."),
        "images": _key({"type": "array", "items": {"type": "string"}, "minItems": 1}, [],
                       "Images: paths or glob patterns (sorted, duplicates refused)."),
        "sensor": _key({"type": ["string", "null"]}, None,
                       "Sensor-model plugin, when several recognize the images (rpc, frame, pushbroom, ...)."),
        "models": _key({"type": ["string", "null"]}, None,
                       "Where each image's model is: null (the plugins find it from the image or its sidecar), a "
                       "folder holding NAME.<ext> model files, or a models.json manifest (as `adjust` writes)."),
        "terrain": _obj("Terrain for the adjustment and the orthos: one of dem or height_m.", {
            "dem": _key({"type": ["string", "null", "array"], "items": {"type": "string"}}, None,
                        "DEM raster(s); the first with a valid height wins."),
            "dem_vertical": _key({"enum": ["ellipsoid", "geoid", None]}, None,
                                 "What the DEM's heights are relative to, when its CRS does not say."),
            "geoid_grid": _key(_PATH, None, "PROJ geoid grid (e.g. egm96_5.tif) for geoid-based DEMs."),
            "height_m": _key(_NUM, None, "Constant terrain height in metres above the ellipsoid."),
            "dsm": _key(_PATH, None, "A DSM for the mosaic's seams (any vertical datum), so seams avoid buildings."),
        }),
        "control": _obj("Ground control and independent check points.", {
            "gcp": _key(_PATH, None, "GCPs (ODM gcp_list.txt or CSV with image observations)."),
            "checkpoints": _key(_PATH, None, "Check points held out of the adjustment (same formats)."),
            "crs": _key({"type": "string"}, "EPSG:4979", "CRS of CSV control files."),
            "gcp_sigma_m": _key({"type": "array", "items": {"type": ["number", "null"], "exclusiveMinimum": 0},
                                 "minItems": 3, "maxItems": 3}, [0.05, 0.05, 0.1],
                                "GCP ground sigmas east, north, up (metres); null: no prior on that axis (an "
                                "unknown height: [0.5, 0.5, null] is horizontal control)."),
            "hold_out": _key({"type": "array", "items": {"type": "string"}, "uniqueItems": True}, [],
                             "Ids of points of the gcp file held out of the adjustment and graded as check points "
                             "(the others stay GCPs)."),
            "pixel_scale": _key({"type": "number", "exclusiveMinimum": 0}, 1.0,
                                "Factor from the ODM control files' image coordinates to the images' pixels (0.5 "
                                "when the points were marked on images twice as large)."),
        }),
        "output": _obj("The output grid.", {
            "crs": _key({"type": "string"}, "utm", "'utm' (zone of the block) or anything PROJ reads."),
            "res": _key({"type": ["number", "null"], "exclusiveMinimum": 0}, None,
                        "Pixel size in CRS units (default: the finest image GSD, rounded)."),
        }),
        "adjust": _obj("Bundle adjustment of the block (tie points, GCPs, GPS priors).", {
            "enabled": _key({"type": "boolean"}, False, "Adjust the block before the orthos."),
            "intrinsics": _key({"enum": ["none", "per_image", "shared"]}, "none",
                               "Frame-camera self-calibration."),
            "gps_sigma_m": _key({"type": ["array", "null"], "items": {"type": "number", "exclusiveMinimum": 0},
                                 "minItems": 3, "maxItems": 3}, [5.0, 5.0, 10.0],
                                "Frame GPS prior sigmas east, north, up (metres); null: no prior."),
            "rpc_adjustment": _key({"enum": ["none", "shift", "shift_drift", "affine"]}, "shift",
                                   "RPC bias compensation."),
            "max_pairs_per_image": _key({"type": ["integer", "null"], "minimum": 1}, None,
                                        "Cap on matched pairs per image (default: the tie-point stage's)."),
        }),
        "dsm": _obj("A DSM from the job's own images (stereo pairs), after the adjustment; the orthos' terrain.", {
            "enabled": _key({"type": "boolean"}, False,
                            "Make the DSM (one task per pair, then their fusion) before the orthos."),
            "pairs": _key({"oneOf": [{"const": "auto"},
                                     {"type": "array", "minItems": 1,
                                      "items": {"type": "array", "items": {"type": "string"}, "minItems": 2,
                                                "maxItems": 2}}]}, "auto",
                          "auto (chosen from the footprints) or a list of pairs of images (paths or names)."),
            "max_pairs_per_image": _key({"type": "integer", "minimum": 1}, 2,
                                        "auto: at most this many pairs per image (chosen as `geoortho stereo` "
                                        "chooses them: by the ground each adds times its base/height)."),
            "min_overlap": _key({"type": "number", "minimum": 0, "exclusiveMaximum": 1}, 0.3,
                                "auto: the least overlap of a pair (the share of an image the other sees)."),
            "min_base_to_height": _key({"type": "number", "minimum": 0, "exclusiveMaximum": 1}, 0.05,
                                       "auto: the least base-to-height ratio of a pair (raising it leaves out "
                                       "short-base pairs, and the ground only they see)."),
            "fill_base_to_height": _key({"type": ["number", "null"], "minimum": 0}, None,
                                        "Fusion: pairs whose base-to-height ratio is below this only fill the cells "
                                        "no longer-base pair has a height on (null: every pair fused alike)."),
            "res": _key({"type": ["number", "null"], "exclusiveMinimum": 0}, None,
                        "DSM cell size in the output CRS's units (default: twice the output pixel size)."),
            "refine": _key({"type": "boolean"}, True, "Sub-pixel refinement of the disparities (refine_lk)."),
            "agree_m": _key({"type": ["number", "null"], "exclusiveMinimum": 0}, None,
                            "Fusion: pairs within this of a cell's median agree (default: twice the cell size)."),
            "disparity_margin_px": _key({"type": "integer", "minimum": 0}, 12,
                                        "Frame pairs: widening of the tie points' disparity range on each side "
                                        "(roofs above every tie point are matched within it)."),
            "ranges": _key({"enum": ["auto", "full", "dem", "pyramid"]}, "auto",
                           "The pairs' disparity ranges (as `geoortho stereo --ranges`): auto is dem when "
                           "terrain.dem names a DEM, else full (the tie points' range); dem: per block from the "
                           "terrain (a DEM or height_m); pyramid: per block from a coarser level of the pair."),
            "dem_margin_m": _key({"type": "number", "minimum": 0}, 5.0,
                                 "ranges dem: the terrain's heights widened by this (metres, each side)."),
            "pyramid_factor": _key({"enum": [2, 4]}, 4, "ranges pyramid: the coarse level's reduction."),
            "cost": _key({"enum": ["census", "ncc"]}, "census",
                         "Matching cost: census 7 x 7, or zero-mean NCC 7 x 7 (as `geoortho stereo --cost`)."),
            "ortho_terrain": _key({"type": "boolean"}, True,
                                  "The orthos (and the seams) use the DSM, holes filled, as their terrain (with "
                                  "ortho.occlusion: mask, true orthos); false: the DSM is a product only."),
        }),
        "ortho": _obj("Orthorectification of each image.", {
            "resampling": _key({"enum": ["nearest", "bilinear", "cubic", "lanczos"]}, "bilinear",
                               "Image resampling kernel."),
            "max_error_px": _key({"type": "number", "minimum": 0}, 0.01,
                                 "Bound on the geometric error (source pixels); 0 = exact."),
            "dem_holes": _key({"enum": ["mask", "error"]}, "mask", "Pixels without a DEM height."),
            "occlusion": _key({"enum": ["none", "mask"]}, "none",
                              "mask: ground hidden from the sensor behind the DSM is masked (a true ortho; the "
                              "mosaic fills it from other images)."),
            "quality": _key({"type": "boolean"}, False,
                            "Write the quality layers beside each ortho (orthos/NAME.quality.tif: occlusion flag, "
                            "view angle, GSD, error), which the mosaic uses (a true-ortho mosaic)."),
            "threads": _key({"type": ["integer", "null"], "minimum": 1}, None,
                            "Threads per ortho task (default: the worker's share of the cores)."),
        }),
        "mosaic": _obj("Seamline mosaic of the orthos.", {
            "enabled": _key({"type": "boolean"}, True, "Mosaic the orthos."),
            "blend": _key({"enum": ["none", "feather", "multiband"]}, "multiband", "Blending near seams."),
            "balance": _key({"enum": ["none", "gain"]}, "gain", "Radiometric balancing."),
            "seams": _key({"enum": ["cut", "nadir"]}, "cut", "Graph-cut seams or the most-nadir partition."),
            "quality_layers": _key({"enum": ["auto", "none"]}, "auto",
                                   "auto: use the orthos' quality layers when they have them (seams prefer visible, "
                                   "near-nadir images; ground no image sees gets index code 254)."),
            "tile_size": _key({"type": "integer", "minimum": 16}, 512,
                              "Render tile size (mosaic pixels); the tiles are the mosaic's Dask tasks (in blocks "
                              "of several beyond 256 tasks)."),
            "max_seam_pixels": _key({"type": "integer", "minimum": 1024}, 4_000_000,
                                    "Size cap of the seam grid (memory of the seams task); above it the seams are "
                                    "found on a decimated grid and refined at full resolution block by block."),
            "seam_block": _key({"type": "integer", "minimum": 64}, 1024,
                               "Side (mosaic pixels) of the blocks in which seams found on a decimated seam grid "
                               "are refined, each block a Dask task (geoortho mosaic's seam_block: the same "
                               "value gives the same mosaic)."),
        }),
        "accuracy": _obj("ASPRS accuracy of the product at the check points.", {
            "enabled": _key({"type": "boolean"}, True, "Assess when check points are given."),
            "class_cm": _key({"type": ["number", "null"], "exclusiveMinimum": 0}, None,
                             "Edition 2 horizontal class asked for (RMSE_H, cm)."),
            "survey_rmse_h_cm": _key(_NUM, None, "The check points' own survey accuracy (RMSE_H, cm)."),
            "horizontal_only": _key({"type": "boolean"}, False,
                                    "The check points' heights are unknown (placeholders): grade their horizontal "
                                    "errors only (the ASPRS horizontal figures; no vertical ones)."),
            "mark_tolerance_m": _key({"type": ["number", "null"], "exclusiveMinimum": 0}, None,
                                     "Horizontal-only check points: a mark farther than this (metres) from the "
                                     "median of its point's marks is flagged (a blunder test; the figures are "
                                     "given with and without the flagged marks); null: 50 ground pixels."),
        }),
        "cluster": _obj("Where the tasks run (Dask distributed).", {
            "scheduler": _key({"type": ["string", "null"]}, None,
                              "A scheduler address (tls://host:8786); null starts a LocalCluster on 127.0.0.1."),
            "workers": _key({"type": ["integer", "null"], "minimum": 1}, None,
                            "LocalCluster worker processes (default: one per two cores, at least one)."),
            "security": _obj("Dask TLS security for a remote scheduler (paths to PEM files).", {
                "ca_file": _key(_PATH, None, "CA certificate."),
                "cert": _key(_PATH, None, "Client certificate."),
                "key": _key(_PATH, None, "Client private key."),
            }),
            "retries": _key({"type": "integer", "minimum": 0}, 2,
                            "Retries of a task after a transient failure (never for bad input)."),
        }),
    }, required=["images"]),
}


def defaults(schema: dict = SCHEMA) -> dict:
    """The job with every key at its default (sections as nested dicts)."""
    out = {}
    for name, sub in schema["properties"].items():
        out[name] = defaults(sub) if sub.get("type") == "object" else sub.get("default")
    return out


def schema_json() -> str:
    """The schema as published in ``docs/batch-job.schema.json``."""
    return json.dumps(SCHEMA, indent=2) + "\n"
