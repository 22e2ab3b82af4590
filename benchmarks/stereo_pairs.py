"""The batch DSM stage's pair choice on the test block: the fused DSM against the truth for several choices.

    .venv/bin/python benchmarks/stereo_pairs.py [--variants default,bh0.12,cap3] [--json OUT.json]

The block of ``tests/test_batch_stereo.py`` (``SceneConfig(seed=5, n_images=4, width=240, height=180)``: two strips
of two images, GSD 0.2 m; along-strip pairs have base/height 0.095, cross-strip ones 0.17-0.19), run as that
test runs it (adjusted with its GCPs, its terrain a constant height, ``dsm: {enabled: true}``), once per variant:

* ``default``: ``dsm.max_pairs_per_image: 2``, ``dsm.min_base_to_height: 0.05``;
* ``bh0.12``: ``dsm.min_base_to_height: 0.12`` (the along-strip pairs refused);
* ``cap3``: ``dsm.max_pairs_per_image: 3`` (every pair);
* ``fill0.12``, ``cap3+fill0.12``: those pairs, the ones under base/height 0.12 only filling the cells the others
  leave without a height (``dsm.fill_base_to_height: 0.12``);
* ``ncc``, ``pyramid``: the default choice with ``dsm.cost: ncc`` / ``dsm.ranges: pyramid``.

Printed per variant: the pairs used (with base/height), the DSM stage's summed task seconds, and the fused DSM
against the true DSM on the open ground (cells over 2 m from a building) with a height: median, p90 and median
signed |dh|, and completeness over the ground some pair of the block sees (every pair's coverage, so the variants
are compared on the same cells) and over the ground the variant's own pairs see (as the test measures it).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

VARIANTS = {"default": {}, "bh0.12": {"min_base_to_height": 0.12}, "cap3": {"max_pairs_per_image": 3},
            "fill0.12": {"fill_base_to_height": 0.12},
            "cap3+fill0.12": {"max_pairs_per_image": 3, "fill_base_to_height": 0.12},
            "ncc": {"cost": "ncc"}, "pyramid": {"ranges": "pyramid"}}


def _job(sc, paths, folder: Path, dsm: dict) -> Path:
    import yaml

    job = {"images": [str(p) for p in paths["images"].values()],
           "terrain": {"height_m": round(float(np.median(sc.terrain.dtm)), 1)}, "output": {"res": sc.config.gsd_m},
           "adjust": {"enabled": True, "gps_sigma_m": None}, "control": {"gcp": str(paths["gcp_list"])},
           "dsm": {"enabled": True, **dsm}, "ortho": {"occlusion": "mask"}, "mosaic": {"enabled": False},
           "cluster": {"workers": 2}}
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "job.yaml").write_text(yaml.safe_dump(job))
    return folder / "job.yaml"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="default,bh0.12,cap3")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    import rasterio

    import geoortho
    from geoortho.batch import load_job, run
    from geoortho.crs import as_crs
    from geoortho.grid import GeoGrid
    from geoortho.stereo.fusion import select_pairs
    from geoortho.synthetic.scene import SceneConfig, make_scene, write_scene
    from geoortho.synthetic.stereo_tour import dsm_against_truth, pair_coverage

    print(f"load average at the start: {os.getloadavg()}")
    sc = make_scene(SceneConfig(seed=5, n_images=4, width=240, height=180, supersample=1, workers=1, n_check=16,
                                n_gcp=8))
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        paths = write_scene(sc, Path(tmp) / "scene")
        reg = geoortho.load_plugins()
        models = {Path(p).stem: reg.open_sensor(str(p)) for p in paths["images"].values()}
        ms = list(models.values())
        every = [(ms[c.i], ms[c.j]) for c in select_pairs(ms, float(np.median(sc.terrain.dtm)),
                                                          max_pairs_per_image=3) if c.selected]
        for name in args.variants.split(","):
            out = Path(tmp) / name
            r = run(load_job(_job(sc, paths, out, VARIANTS[name])), out / "out")
            rep = json.loads((out / "out" / "report" / "report.json").read_text())
            d = rep["stages"]["dsm"]
            with rasterio.open(out / "out" / "dsm" / "dsm.tif") as ds:
                h = ds.read(1).astype(float)
                grid = GeoGrid(as_crs(ds.crs), ds.transform, (ds.height, ds.width))
            own = [tuple(models[Path(i).stem] for i in v["images"]) for k, v in r.results.items()
                   if k.startswith("dsm-IMG")]
            fig = dsm_against_truth(h, grid, sc.terrain, covered=pair_coverage(grid, sc.terrain, every))
            fig_own = dsm_against_truth(h, grid, sc.terrain, covered=pair_coverage(grid, sc.terrain, own))
            chosen = [f"{'+'.join(Path(x).stem for x in c['images'])} ({c['base_to_height']:.3f})"
                      for c in d["choice"]["pairs"] if c["selected"]]
            row = {"variant": name, "pairs": chosen, "dsm_s": rep["seconds"].get("dsm"), **fig,
                   "completeness_own_pairs": fig_own["completeness"]}
            results.append(row)
            print(f"{name}: pairs {', '.join(chosen)}; dsm stage {row['dsm_s']:.1f} s (summed); open ground: median "
                  f"{fig['median_abs_dh_m']:.3f} m, p90 {fig['p90_abs_dh_m']:.3f} m, median dh "
                  f"{fig['median_dh_m']:+.3f} m, completeness {fig['completeness']:.1%} of the ground the block's "
                  f"pairs see ({fig_own['completeness']:.1%} of its own pairs')", flush=True)
    print(f"load average at the end: {os.getloadavg()}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
