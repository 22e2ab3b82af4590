"""The COLMAP side of ``benchmarks/block.py``: runs in the pycolmap environment and imports nothing from geoortho.

    PYTHON benchmarks/block_colmap.py IMAGE_DIR OUT MATCHER MAX_FEATURES

``OUT/names.txt``: the images (one name a line). ``OUT/priors.csv`` (optional; ``name,x,y,z`` in a Cartesian frame,
metres): GPS priors written to the database as pose priors after the extraction (the spatial matcher's input where
the images carry no EXIF GPS). ``OUT/observations.csv`` (optional; ``id,name,col,row``, pixels with the first
pixel's centre at (0.5, 0.5), COLMAP's convention and geoortho's): written back as rays of the largest model in
``OUT/rays.json`` (each registered image's projection centre; for each observation on a registered image, its ray's
origin and direction in the model's frame). Prints one JSON line: the stage times, images registered, observations,
reprojection RMS and mean.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path


def _write_priors(db_path: Path, priors_csv: Path) -> int:
    import pycolmap

    priors = {}
    for ln in priors_csv.read_text().splitlines()[1:]:
        name, *xyz = ln.strip().split(",")
        priors[name] = [float(v) for v in xyz]
    db = pycolmap.Database.open(db_path)
    n = 0
    for img in db.read_all_images():
        if img.name in priors:
            db.write_pose_prior(pycolmap.PosePrior(corr_data_id=img.data_id, position=priors[img.name],
                                                   coordinate_system=pycolmap.PosePriorCoordinateSystem.CARTESIAN))
            n += 1
    db.close()
    return n


def _rays(rec, obs_csv: Path) -> dict:
    import numpy as np

    by_name = {img.name: img for img in rec.images.values() if img.has_pose}
    centres = {name: np.asarray(img.projection_center(), float).ravel().tolist() for name, img in by_name.items()}
    rays = []
    for ln in obs_csv.read_text().splitlines()[1:]:
        pid, name, col, row = ln.strip().split(",")
        img = by_name.get(name)
        if img is None:
            continue
        xy = img.camera.cam_from_img(np.array([float(col), float(row)]))
        if xy is None:
            continue
        world_from_cam = np.asarray(img.cam_from_world().inverse().matrix(), float)
        d = world_from_cam[:, :3] @ np.r_[np.asarray(xy, float).ravel(), 1.0]
        rays.append([pid, centres[name], d.tolist()])
    return {"centres": centres, "rays": rays}


def _reprojection(rec) -> dict:
    import numpy as np

    err = []
    for img in rec.images.values():
        if not img.has_pose:
            continue
        for p2 in img.points2D:
            if p2.has_point3D():
                q = img.project_point(rec.points3D[p2.point3D_id].xyz)
                if q is not None:
                    err.append(np.asarray(q) - np.asarray(p2.xy))
    e = np.asarray(err)
    return {"registered": rec.num_reg_images(), "observations": int(e.shape[0]),
            "rms_px": float(np.sqrt(np.mean(np.sum(e * e, axis=1)))),
            "mean_px": float(rec.compute_mean_reprojection_error())}


def colmap_worker(image_dir, out, matcher, max_features):
    import pycolmap

    out = Path(out)
    names = (out / "names.txt").read_text().split()
    db = out / "database.db"
    threads = len(os.sched_getaffinity(0))
    ext = pycolmap.FeatureExtractionOptions()
    ext.num_threads = threads
    ext.sift.max_num_features = int(max_features)
    times = {}
    t = time.perf_counter()
    pycolmap.extract_features(db, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                              extraction_options=ext, device=pycolmap.Device.cpu)
    if (out / "priors.csv").exists():
        times["priors"] = _write_priors(db, out / "priors.csv")
    times["extract_s"] = time.perf_counter() - t
    mo = pycolmap.FeatureMatchingOptions()
    mo.num_threads = threads
    t = time.perf_counter()
    if matcher == "spatial":
        pycolmap.match_spatial(db, matching_options=mo, device=pycolmap.Device.cpu)
    else:
        pycolmap.match_exhaustive(db, matching_options=mo, device=pycolmap.Device.cpu)
    times["match_s"] = time.perf_counter() - t
    dbh = pycolmap.Database.open(db)
    times["pairs"] = int(dbh.num_matched_image_pairs())
    dbh.close()
    print(f"matched: {times}", file=sys.stderr, flush=True)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = threads
    t = time.perf_counter()
    recs = pycolmap.incremental_mapping(db, image_dir, out / "sparse", options=opts)
    times["map_s"] = time.perf_counter() - t
    if not recs:
        print(json.dumps({**times, "registered": 0, "rms_px": None}))
        return
    rec = max(recs.values(), key=lambda r: r.num_reg_images())
    times["models"] = len(recs)
    if (out / "observations.csv").exists():
        (out / "rays.json").write_text(json.dumps(_rays(rec, out / "observations.csv")))
    print(json.dumps({**times, **_reprojection(rec)}))


if __name__ == "__main__":
    colmap_worker(*sys.argv[1:5])
