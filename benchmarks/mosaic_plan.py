"""The mosaic's plan stage (:func:`geoortho.mosaic.engine.plan`: reading the layers, balance, seams) stage by stage.

    .venv/bin/python benchmarks/mosaic_plan.py --scene synthetic            # the 6-ortho block of benchmarks/mosaic.py
    .venv/bin/python benchmarks/mosaic_plan.py --scene block --work /tmp/b  # the 200-ortho block of benchmarks/batch.py
    .venv/bin/python benchmarks/mosaic_plan.py --orthos 'DIR/*.tif' --dsm DSM

``block`` renders benchmarks/batch.py's 200-image synthetic block and its orthos (a one-worker batch job, a few
minutes) into ``--work`` the first time, and reuses them after: the batch's seams task plans these orthos (feather,
seam blocks of 512 px, a seam grid decimated by 2). Printed: the median over ``--repeat`` runs of each stage's CPU
seconds (this process's, steadier than the wall on a shared machine) and of the plan's wall time, and the load
average. Run it on two revisions to compare them.
"""

from __future__ import annotations

import argparse
import glob
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from geoortho.mosaic import engine  # noqa: E402
from geoortho.mosaic.inputs import open_orthos  # noqa: E402

STAGES = [("read_layers", engine, "read_layers"), ("overlap_samples", engine._balance, "overlap_samples"),
          ("balance.solve", engine._balance, "solve"), ("features", engine._seams, "compute_features"),
          ("seams (cut)", engine._seams, "optimize_labels"), ("dsm + hag", engine, "read_dsm")]


def scene(args):
    if args.orthos:
        return sorted(glob.glob(args.orthos)), args.dsm, {}
    work = Path(args.work or tempfile.mkdtemp(prefix="plan-"))
    if args.scene == "synthetic":
        from geoortho.mosaic.testscene import make_block

        paths = make_block(seed=0).write(work / "synthetic")
        return paths["orthos"], paths["dsm"], {}
    import batch

    orthos = sorted(glob.glob(str(work / "out1" / "orthophotos" / "*.tif")))
    if len(orthos) < 200:
        sc, paths = batch.make_block(work, 200)
        batch.run_job(batch.job_file(work, sc, paths, 1), work / "out1", 1)
        orthos = sorted(glob.glob(str(work / "out1" / "orthophotos" / "*.tif")))
    return orthos, str(work / "scene" / "dsm.tif"), {"blend": "feather", "seam_block": batch.SEAM_BLOCK}


def timed_plan(orthos, dsm, config):
    """One plan: CPU seconds per stage (outer calls only) and the wall time."""
    acc, depth, originals = {}, {}, []
    for label, mod, name in STAGES:
        f = getattr(mod, name)
        originals.append((mod, name, f))

        def wrapper(*a, _f=f, _label=label, **k):
            depth[_label] = depth.get(_label, 0) + 1
            c = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                depth[_label] -= 1
                if depth[_label] == 0:
                    acc[_label] = acc.get(_label, 0.0) + time.process_time() - c
        setattr(mod, name, wrapper)
    try:
        with open_orthos(orthos) as oset:
            c, t = time.process_time(), time.perf_counter()
            engine.plan(oset, config, dsm=dsm)
            acc["plan CPU"], acc["plan wall"] = time.process_time() - c, time.perf_counter() - t
    finally:
        for mod, name, f in originals:
            setattr(mod, name, f)
    return acc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", choices=["synthetic", "block"], default="synthetic")
    ap.add_argument("--work", help="folder for the scene (block: reused when its orthos are there)")
    ap.add_argument("--orthos", help="a glob of orthos to plan instead of a scene")
    ap.add_argument("--dsm")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    orthos, dsm, options = scene(args)
    config = engine.MosaicConfig(**options)
    runs = [timed_plan(orthos, dsm, config) for _ in range(args.repeat)]
    keys = ["plan wall", "plan CPU"] + [s[0] for s in STAGES]
    print(f"{len(orthos)} orthos, median of {args.repeat} runs, seconds (load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}):")
    for k in keys:
        print(f"  {k:16s} {statistics.median(r.get(k, 0.0) for r in runs):7.3f}")


if __name__ == "__main__":
    main()
