"""The scenes of ``benchmarks/block.py``: the Toledo block, the synthetic blocks (flat textured ground, or the rendered
scene), and the check points of the synthetic blocks, computed one way for both tools (``benchmarks/checkpoints.py``):
each tool's rays of the check points' true image observations (geoortho: through its adjusted models; COLMAP: through
its largest model, aligned to the GPS priors by a similarity), intersected, against the known truth.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))   # checkpoints.py
DATA = Path(os.environ.get("GEOORTHO_TEST_DATA") or next(
    (p for p in (ROOT.parent / "shared" / "data", ROOT.parent.parent / "shared" / "data") if p.is_dir()),
    ROOT.parent / "shared" / "data"))          # the repository's sibling, or a worktree's (/work/wt/NAME)

# -- scenes ---------------------------------------------------------------------------------------------------------

def toledo(n_images=None):
    folder = DATA / "toledo-dji" / "images"
    paths = sorted(folder.glob("DJI_*.JPG"))
    if not paths:
        raise SystemExit(f"the Toledo block is not at {folder} (set GEOORTHO_TEST_DATA)")
    return paths[:n_images] if n_images else paths


def synthetic_block(n: int, work: Path):
    """A rendered synthetic block of ``n`` 400 x 300 images (cached in ``work``), cameras perturbed by 0.5 m and 0.3
    degrees, with its GCP file and a check-point file; ``(images, extra CLI arguments)``."""
    sys.path.insert(0, str(ROOT))
    from geoortho.synthetic import SceneConfig, make_scene, write_scene
    from geoortho.synthetic.perturb import perturbed_cameras

    folder = work / f"synthetic-{n}"
    done = folder / "ready.json"
    if not done.exists():
        shutil.rmtree(folder, ignore_errors=True)
        sc = make_scene(SceneConfig(seed=1, n_images=n, width=400, height=300, supersample=1,
                                    workers=len(os.sched_getaffinity(0)), n_check=40, n_gcp=12,
                                    truth_resolution_m=0.2))
        paths = write_scene(sc, folder / "scene")
        start = folder / "start"
        start.mkdir()
        images = perturbed_cameras(paths["images"], start)
        shutil.copy(paths["check_control"], folder / "checks.csv")
        done.write_text(json.dumps({"images": images, "dsm": str(paths["dsm"]), "gcp": str(paths["gcp_list"])}))
    d = json.loads(done.read_text())
    extra = ["--dem", d["dsm"], "--dem-vertical", "ellipsoid", "--gcp", d["gcp"], "--gcp-sigma", "0.02,0.02",
             "--gcp-sigma-px", "0.3", "--checkpoints", str(folder / "checks.csv"), "--gps-sigma", "1,1,1",
             "--tie-sigma", "0.5"]
    return [Path(p) for p in d["images"]], extra


def flat_block(n: int, work: Path):
    """``n`` frames of 400 x 300 px (geoortho.synthetic.drone_block: strips, 70 % / 60 % overlap, GSD 0.2 m, tilts of
    1.5 degrees) over a flat textured ground, one remap per image (seconds for 400 images, where rendering a full
    scene with relief takes most of an hour on a loaded machine); cameras perturbed by 0.5 m and 0.3 degrees; 12 GCPs
    and 40 check points observed with 0.1 px of noise. ``(images, extra CLI arguments)``."""
    import cv2
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from geoortho.bundle import LocalFrame
    from geoortho.crs import transform_xy
    from geoortho.synthetic import drone_block, frame_model
    from geoortho_frame.readers import write_camera_json

    folder = work / f"flat-{n}"
    done = folder / "ready-v2.json"                  # v2: with truth.json (the check points' ENU truth, GPS priors)
    h, crs = 100.0, "EPSG:32617"
    if not done.exists():
        shutil.rmtree(folder, ignore_errors=True)
        (folder / "images").mkdir(parents=True)
        rng = np.random.default_rng(n)
        specs = drone_block((500_000.0, 4_600_000.0), crs, h, n_images=n, width=400, height=300, gsd_m=0.2,
                            focal_px=400.0, seed=1)
        truth = [frame_model(sp) for sp in specs]
        lon0, lat0 = truth[len(truth) // 2].image_to_ground(200.0, 150.0, h)
        lf = LocalFrame(float(lon0), float(lat0), h)
        corners = np.vstack([lf.from_geodetic(*m.image_to_ground(np.array([0.0, 400, 400, 0]),
                                                                  np.array([0.0, 0, 300, 300]), h), np.full(4, h))
                             for m in truth])
        res = 0.2
        x0, y1 = corners[:, 0].min() - 5, corners[:, 1].max() + 5
        shape = (int((y1 - corners[:, 1].min() + 5) / res) + 1, int((corners[:, 0].max() + 5 - x0) / res) + 1)
        tex = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 1.5)
        tex += 0.6 * cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 5.0)
        tex = (tex - tex.min()) / np.ptp(tex) * 255
        images, priors, points = [], {}, {}
        from scipy.ndimage import map_coordinates

        step = 8.0                                           # the ground under a node every 8 px, bilinear between
        nc, nr = np.meshgrid(np.arange(0, 400 + step, step) + 0.5, np.arange(0, 300 + step, step) + 0.5)
        fine = np.mgrid[0:300, 0:400].astype(np.float64) / step
        for sp, m in zip(specs, truth):
            enu = lf.from_geodetic(*m.image_to_ground(nc.ravel(), nr.ravel(), h), np.full(nc.size, h))
            mx = map_coordinates(((enu[:, 0] - x0) / res - 0.5).reshape(nc.shape), fine, order=1).astype(np.float32)
            my = map_coordinates(((y1 - enu[:, 1]) / res - 0.5).reshape(nc.shape), fine, order=1).astype(np.float32)
            img = np.clip(cv2.remap(tex, mx, my, cv2.INTER_LINEAR), 0, 255).astype(np.uint8)
            path = folder / "images" / f"{sp.name}.tif"
            cv2.imwrite(str(path), img)                               # a plain TIFF (no georeferencing)
            d = np.r_[rng.uniform(-0.5, 0.5, 3), np.radians(rng.uniform(-0.3, 0.3, 3))]
            start = m.with_parameters(d).nominal()
            write_camera_json(start, folder / "images" / f"{sp.name}.camera.json", image=path.name)
            images.append(str(path))
            priors[path.name] = lf.from_geodetic(*(np.atleast_1d(v) for v in start.centre_geodetic))[0].tolist()
        lo, hi = corners[:, :2].min(axis=0) + 20, corners[:, :2].max(axis=0) - 20
        for kind, count in (("gcp", 12), ("check", 40)):
            enu = np.column_stack([rng.uniform(lo[0], hi[0], count), rng.uniform(lo[1], hi[1], count),
                                   np.zeros(count)])                                 # the frame's origin is at h
            lon, lat, hh = lf.to_geodetic(enu)
            points.update({f"{kind[0].upper()}{k}": enu[k].tolist() for k in range(count)})
            x, y = transform_xy("EPSG:4326", crs, lon, lat)
            rows = [f"# crs: {crs}", "id,x,y,z,image,col,row,kind"]
            for k in range(count):
                for sp, m in zip(specs, truth):
                    c, r = m.ground_to_image(lon[k:k + 1], lat[k:k + 1], hh[k:k + 1])
                    if np.isfinite(c[0]) and 5 < c[0] < 395 and 5 < r[0] < 295:
                        c, r = c[0] + rng.normal(0, 0.1), r[0] + rng.normal(0, 0.1)
                        rows.append(f"{kind[0].upper()}{k},{x[k]:.4f},{y[k]:.4f},{hh[k]:.4f},{sp.name}.tif,"
                                    f"{c:.3f},{r:.3f},{kind}")
            (folder / f"{kind}.csv").write_text("\n".join(rows) + "\n")
        (folder / "truth.json").write_text(json.dumps({"frame": [float(lon0), float(lat0), h], "priors": priors,
                                                       "points": points}))
        done.write_text(json.dumps({"images": images}))
    images = json.loads(done.read_text())["images"]
    extra = ["--height", str(h), "--gcp", str(folder / "gcp.csv"), "--gcp-sigma", "0.02,0.02", "--gcp-sigma-px",
             "0.3", "--checkpoints", str(folder / "check.csv"), "--gps-sigma", "1,1,1", "--tie-sigma", "0.5"]
    return [Path(p) for p in images], extra


# -- check points of the synthetic blocks: one code path for both tools (benchmarks/checkpoints.py) --------------------

def _observations(folder: Path) -> list:
    """``(id, image name, col, row)`` of the GCPs and check points (the block's gcp.csv and check.csv)."""
    obs = []
    for kind in ("gcp", "check"):
        for ln in (folder / f"{kind}.csv").read_text().splitlines()[2:]:
            pid, _, _, _, image, col, row, _ = ln.strip().split(",")
            obs.append((pid, image, float(col), float(row)))
    return obs


def colmap_inputs(folder: Path) -> dict:
    """COLMAP's extra inputs on a synthetic block: the GPS priors (the starting camera centres geoortho gets with
    ``--gps-sigma``, ENU metres) and the GCP and check-point observations to return as rays."""
    truth = json.loads((folder / "truth.json").read_text())
    pri = "".join(f"{k},{x:.4f},{y:.4f},{z:.4f}\n" for k, (x, y, z) in truth["priors"].items())
    obs = "".join(f"{pid},{name},{c:.4f},{r:.4f}\n" for pid, name, c, r in _observations(folder))
    return {"priors.csv": "name,x,y,z\n" + pri, "observations.csv": "id,name,col,row\n" + obs}


def geoortho_rays(outdir: Path, images, folder: Path) -> list:
    """The observations' rays through geoortho's adjusted models (``OUTDIR/models.json``), in the block's ENU frame:
    each pixel located at two heights 30 m either side of the ground."""
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from geoortho.bundle import LocalFrame
    from geoortho.bundle.manifest import read_manifest

    lon0, lat0, h0 = json.loads((folder / "truth.json").read_text())["frame"]
    lf = LocalFrame(lon0, lat0, h0)
    man = read_manifest(outdir / "models.json")
    by_name = {Path(p).name: p for p in images}
    obs = _observations(folder)
    rays = []
    for name in sorted({o[1] for o in obs}):
        sel = [o for o in obs if o[1] == name]
        model = man.open_model(by_name[name])
        col, row = np.array([o[2] for o in sel]), np.array([o[3] for o in sel])
        ends = [lf.from_geodetic(*model.image_to_ground(col, row, np.full(col.size, hh)), np.full(col.size, hh))
                for hh in (h0 + 30.0, h0 - 30.0)]
        rays += [(o[0], ends[0][k], ends[1][k] - ends[0][k]) for k, o in enumerate(sel)]
    return rays


def geoortho_check(images, folder: Path):
    """``after`` for :func:`run_geoortho`: the check-point errors of the adjusted models."""
    from checkpoints import georeferenced_check

    truth = json.loads((folder / "truth.json").read_text())
    return lambda outdir: georeferenced_check(geoortho_rays(outdir, images, folder), truth)


def colmap_check(row: dict, folder: Path) -> dict:
    """COLMAP's largest model aligned to the GPS priors by a similarity (Umeyama), its check points intersected."""
    from checkpoints import aligned_check

    rays = Path(row.get("out", "")) / "rays.json"
    if "error" in row or not rays.exists():
        return row
    return {**row, **aligned_check(json.loads(rays.read_text()), json.loads((folder / "truth.json").read_text()))}
