"""The batch job's mosaic as Dask tasks (geoortho.batch.tiles): seams once, tile blocks, the assembly.

The tiled mosaic must be the mosaic `geoortho mosaic` makes of the same orthos in one process; a job stopped midway
renders again only the tile blocks that had not finished; a finished job whose tile files are gone reruns nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
import yaml

pytest.importorskip("distributed")

from geoortho.batch import load_job, run  # noqa: E402


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from geoortho.synthetic.scene import SceneConfig, make_scene, write_scene

    sc = make_scene(SceneConfig(seed=7, n_images=4, width=240, height=180, supersample=1, workers=1, n_check=0,
                                n_gcp=0))
    out = tmp_path_factory.mktemp("batch-mosaic-scene")
    return sc, write_scene(sc, out / "scene")


#: small tiles, a small seam grid and small refinement blocks, so the mosaic has several tile blocks and its seams
#: are refined in several tasks
MOSAIC = {"blend": "feather", "tile_size": 96, "max_seam_pixels": 30000, "seam_block": 128}


def _job(scene, folder: Path, **over) -> Path:
    sc, paths = scene
    folder.mkdir(parents=True, exist_ok=True)
    job = {"images": [str(Path(p)) for p in paths["images"].values()],
           "terrain": {"dem": str(paths["dsm"]), "dem_vertical": "ellipsoid", "dsm": str(paths["dsm"])},
           "output": {"res": sc.config.gsd_m}, "mosaic": dict(MOSAIC), "cluster": {"workers": 2}}
    for k, v in over.items():
        job[k] = {**job.get(k, {}), **v} if isinstance(v, dict) else v
    p = folder / "job.yaml"
    p.write_text(yaml.safe_dump(job))
    return p


def _pixels(path) -> dict:
    with rasterio.open(path) as ds:
        return {"data": ds.read(), "mask": ds.read_masks(1), "transform": ds.transform, "crs": ds.crs}


def _same_raster(a, b):
    pa, pb = _pixels(a), _pixels(b)
    assert pa["transform"] == pb["transform"] and pa["crs"] == pb["crs"]
    np.testing.assert_array_equal(pa["data"], pb["data"])
    np.testing.assert_array_equal(pa["mask"], pb["mask"])


class _Stop(Exception):
    pass


@pytest.fixture(scope="module")
def finished(scene, tmp_path_factory):
    """A job stopped (the client interrupted) when two tile blocks have finished, then resumed."""
    folder = tmp_path_factory.mktemp("batch-mosaic-job")
    p = _job(scene, folder)
    seen = []

    def stop_after_two_tiles(e):
        if e["event"] == "task_finished" and e["name"].startswith("tiles-"):
            seen.append(e["name"])
            if len(seen) == 2:
                raise _Stop

    with pytest.raises(_Stop):
        run(load_job(p), folder / "out", progress=stop_after_two_tiles)
    journal = [json.loads(ln) for ln in (folder / "out" / "journal.jsonl").read_text().splitlines()]
    assert set(seen) <= {e["name"] for e in journal}
    events = []
    result = run(load_job(p), folder / "out", resume=True, progress=events.append)
    return p, folder / "out", result, events, journal


def test_tiled_mosaic_equals_the_single_process_mosaic(finished, tmp_path):
    from rio_cogeo.cogeo import cog_validate

    from geoortho.mosaic import mosaic
    from geoortho.mosaic.engine import MosaicConfig

    p, out, result, events, _ = finished
    names = [e["name"] for e in events if e["event"] == "task_finished"]
    assert names.count("seams") == 1 and sum(n.startswith("tiles-") for n in names) >= 4, names
    assert sum(n.startswith("refine-") for n in names) >= 2, names
    seams = next(r for k, r in result.results.items() if k.startswith("seams-seams"))
    assert seams["seam_factor"] > 1 and len(seams["refine"]) >= 2, seams  # the refined path, in several blocks
    orthos = sorted((out / "orthophotos").glob("*.tif"))
    ref = tmp_path / "ref.tif"
    r = mosaic(orthos, ref, blend="feather", dsm=load_job(p).settings["terrain"]["dsm"],
               config=MosaicConfig(tile_size=MOSAIC["tile_size"], max_seam_pixels=MOSAIC["max_seam_pixels"],
                                   seam_block=MOSAIC["seam_block"]))
    made = out / "orthomosaic" / "orthomosaic.tif"
    assert cog_validate(str(made))[0]
    _same_raster(made, ref)
    _same_raster(out / "orthomosaic" / "orthomosaic.index.tif", tmp_path / "ref.index.tif")
    d = r.describe()
    got = json.loads((out / "report" / "report.json").read_text())["stages"]["mosaic"]
    assert got["gain"] == d["gain"] and got["offset"] == d["offset"] and got["seam_factor"] == d["seam_factor"]
    assert got["seam_mismatch_m"] == d["seam_mismatch_m"] and got["seam_visibility"] == d["seam_visibility"]
    from pyogrio.raw import read

    a = read(out / "orthomosaic" / "orthomosaic.seamlines.gpkg")
    b = read(tmp_path / "ref.seamlines.gpkg")
    assert len(a[2]) == len(b[2]) == 4 and list(a[2]) == list(b[2])  # the same polygons (WKB)
    # the tile blocks' files are gone once the mosaic is in place; the seams' plan is kept for a changed blend
    work = out / "orthomosaic" / "work"
    assert not list(work.glob("*.npz")) and (work / "plan.pickle").exists()


def test_a_finished_job_without_its_tile_files_reruns_nothing(finished):
    p, out, result, _, _ = finished
    again = run(load_job(p), out, resume=True)
    assert not again.ran and len(again.cached) == len(result.ran) + len(result.cached)


def test_a_resumed_job_renders_only_the_unfinished_tiles_again(finished):
    p, out, result, events, journal = finished
    done = {e["name"] for e in journal}
    assert "seams" in done and "orthomosaic" not in done
    tiles_done = sum(1 for n in done if n.startswith("tiles-"))
    redone = [k for k in result.ran if k.startswith("mosaic-tiles")]
    reused = [k for k in result.cached if k.startswith("mosaic-tiles")]
    assert tiles_done >= 2 and len(reused) == tiles_done and len(redone) >= 1, (redone, reused)
    assert {k.split("-")[0] for k in result.ran} == {"mosaic"}  # no ortho, not the seams


def test_a_changed_blend_reruns_the_tiles_not_the_seams(finished):
    p, out, result, _, _ = finished  # (last: it changes the finished job's mosaic)
    changed = run(load_job(p, overrides={"mosaic": {"blend": "none"}}), out, resume=True)
    stages = {k.split("-")[0] for k in changed.ran}
    assert stages == {"mosaic"}, stages
    n_tiles = sum(1 for k in [*result.ran, *result.cached] if k.startswith("mosaic-tiles"))
    assert len(changed.ran) == n_tiles + 2  # and their assembly, and the mosaic's result (not the seam measures)


def test_the_refine_tasks_labels_are_the_single_process_refinement(finished):
    """The seams refined in parts (one task per share of blocks) read back as geoortho mosaic's label raster."""
    from geoortho.batch.tiles import BlockLabels, _env, load_plan, mosaic_config
    from geoortho.mosaic import runner
    from geoortho.mosaic.inputs import open_orthos

    p, out, result, _, _ = finished
    refined = [b for k, r in result.results.items() if k.startswith("seams-refine_") for b in r["blocks"]]
    seams = next(r for k, r in result.results.items() if k.startswith("seams-seams"))
    assert len(refined) == len(seams["refine"]) >= 2
    config = mosaic_config(MOSAIC)
    with _env():
        plan, oset, _ = load_plan(seams["plan"], render=False)
        parts = BlockLabels(plan.upsampled, refined).read(0, 0, *oset.grid.shape)
        with open_orthos(sorted((out / "orthophotos").glob("*.tif"))) as ref_set:
            store = runner.refine_seams(ref_set, plan, config, out / "ref.tif")
            try:
                whole = store.read(0, 0, *oset.grid.shape)
            finally:
                store.close()
                Path(store.path).unlink()
    np.testing.assert_array_equal(parts, whole)
    assert (parts != plan.upsampled(0, 0, *oset.grid.shape)).any()  # refined, not the coarse labels


def test_the_seam_layers_read_in_parts_are_the_plans_own(finished, scene, tmp_path):
    """The layer tasks' shares of the orthos on the seam grid, put together, are what engine.plan reads itself, and
    the seams found from them are the plan's own: they do not depend on how many layer tasks there are."""
    from geoortho.batch import tiles
    from geoortho.mosaic import engine
    from geoortho.mosaic.inputs import decimated, open_orthos

    _, out, _, _, _ = finished
    orthos = sorted(str(f) for f in (out / "orthophotos").glob("*.tif"))
    g = tiles.grid(workdir=str(tmp_path), options=MOSAIC, deps=[{"path": f} for f in orthos])
    parts = [tiles.layers(workdir=str(tmp_path), name=f"layers-{k}", part=k, parts=3, options=MOSAIC, deps=[g])
             for k in range(3)]
    got = sorted((ly for r in parts for ly in tiles._load(r["path"])["layers"]), key=lambda ly: ly.index)
    config = tiles.mosaic_config(MOSAIC)
    dsm = str(scene[1]["dsm"])
    with tiles._env(), open_orthos(orthos) as oset:
        factor = engine.seam_factor(oset.grid, config.max_seam_pixels, oset.sources)
        ref = engine.read_layers(oset, decimated(oset.grid, factor), factor, config, engine._output_bands(oset, config))
        whole = engine.plan(oset, config, dsm=dsm)
    assert factor > 1 and [ly.index for ly in got] == [ly.index for ly in ref] == [0, 1, 2, 3]
    for a, b in zip(got, ref):
        assert (a.row_off, a.col_off) == (b.row_off, b.col_off)
        for k in ("data", "valid", "nadir"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    s = tiles.seams(workdir=str(tmp_path / "seams"), dsm=dsm, options=MOSAIC, deps=[g, *parts])
    planned = tiles._load(s["plan"])["plan"]
    np.testing.assert_array_equal(planned.labels, whole.labels)
    np.testing.assert_array_equal(planned.correction.gain, whole.correction.gain)
    np.testing.assert_array_equal(planned.correction.offset, whole.correction.offset)
    assert tiles.layer_tasks(4) == 1 and tiles.layer_tasks(200) == 8 and tiles.layer_tasks(10_000) == 16


def test_a_job_stopped_midway_through_the_seams_refines_only_the_rest(scene, tmp_path):
    p = _job(scene, tmp_path)
    seen = []

    def stop_after_one_refine(e):
        if e["event"] == "task_finished" and e["name"].startswith("refine-"):
            seen.append(e["key"])
            raise _Stop

    with pytest.raises(_Stop):
        run(load_job(p), tmp_path / "out", progress=stop_after_one_refine)
    result = run(load_job(p), tmp_path / "out", resume=True)
    refined = [k for k in result.ran if k.startswith("seams-refine_")]
    assert seen[0] in result.cached and seen[0] not in result.ran and refined, (seen, refined)
    assert not [k for k in result.ran if k.startswith(("ortho-", "seams-seams"))]
    assert not (tmp_path / "out" / "work").exists()  # the cluster's scratch folder removed with the cluster


def test_tiles_no_ortho_is_near_get_no_task():
    """Only the render tiles whose window (halo included) meets an ortho's box are shared among the tile tasks."""
    from geoortho.batch.tiles import block_tiles, covered_tiles
    from geoortho.mosaic.engine import MosaicConfig

    class Boxes:  # two orthos' boxes on a 1000 x 1000 mosaic grid: its top-left and bottom-right corners
        boxes = [(0, 0, 150, 150), (850, 850, 1000, 1000)]

        def overlapping(self, r, c, h, w):
            return [b for b in self.boxes if b[0] < r + h and b[2] > r and b[1] < c + w and b[3] > c]

    config = MosaicConfig(blend="feather", tile_size=200)
    tiles = covered_tiles(Boxes(), (1000, 1000), config)
    halo = config.blend_options.halo_px
    assert (0, 0, 200, 200) in tiles and (800, 800, 200, 200) in tiles and (400, 400, 200, 200) not in tiles
    assert ((200, 0, 200, 200) in tiles) == (halo > 50)  # the halo reaches the first ortho's box from below
    assert 2 <= len(tiles) < 25
    shares = [block_tiles(tiles, k, 3) for k in range(3)]
    assert [t for s in shares for t in s] == tiles
