"""The batch job's DSM stage (geoortho.batch.stereo): images -> adjust -> DSM -> true orthos -> mosaic, on the
synthetic block, against its true DSM; the journal's resume and rerun semantics for the new stage; the job file's
``dsm`` section (schema, init, errors by key, dry run)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio

pytest.importorskip("distributed")

from geoortho.batch import JobError, load_job, run, starter_job  # noqa: E402
from geoortho.batch.stereo import EXTRAPOLATED, HOLE_FILLED, MEASURED, fill_holes  # noqa: E402
from conftest import write_job  # noqa: E402


@pytest.fixture(scope="module")
def scene(batch_block):
    """The batch tests' synthetic block (tests/conftest.py)."""
    return batch_block


def _job(scene, folder: Path, **over) -> Path:
    """A job whose terrain is only a rough constant height (the block's median ground): the DSM stage gives the
    orthos their terrain."""
    sc, paths, _ = scene
    job = {"images": [str(Path(p)) for p in paths["images"].values()],
           "terrain": {"height_m": round(float(np.median(sc.terrain.dtm)), 1)},
           "output": {"res": sc.config.gsd_m},
           "adjust": {"enabled": True, "gps_sigma_m": None},
           "control": {"gcp": str(paths["gcp_list"])},
           "dsm": {"enabled": True},
           "ortho": {"occlusion": "mask", "quality": True},
           "mosaic": {"blend": "feather"},
           "cluster": {"workers": 2}}
    return write_job(folder, job, **over)


# --- the pure parts ------------------------------------------------------------------------------------------------

def test_holes_are_filled_from_their_lower_side_and_outside_by_the_trend():
    yy, xx = np.mgrid[0:40, 0:40].astype(float)
    ground = 100 + 0.1 * xx + 0.05 * yy
    h = ground.copy()
    h[10:20, 10:20] += 8.0  # a roof
    h[12:20, 20:24] = np.nan  # the street beside it, seen by one view only
    h[:, 34:] = np.nan  # ground no pair sees
    filled, code = fill_holes(h)
    assert np.isfinite(filled).all()
    assert (code[12:20, 20:24] == HOLE_FILLED).all() and (code[:, 34:] == EXTRAPOLATED).all()
    assert (code[np.isfinite(h)] == MEASURED).all() and (filled[np.isfinite(h)] == h[np.isfinite(h)]).all()
    assert np.abs(filled[12:20, 20:24] - ground[12:20, 20:24]).max() < 1.0  # street, not roof
    assert np.abs(filled[:, 34:] - ground[:, 34:]).max() < 0.5  # the ground's trend, not a flat copy


# --- the job file --------------------------------------------------------------------------------------------------

def test_dsm_section_in_the_starter_file(scene, tmp_path):
    _, paths, _ = scene
    text = starter_job(tmp_path / "job.yaml", list(paths["images"].values()), height_m=760)
    section = text[text.index("\ndsm:"):text.index("\northo:")]
    for key in ("enabled: false", "pairs: auto", "max_pairs_per_image: 2", "res: null", "ortho_terrain: true"):
        assert f"  {key}" in section, key
    assert "# " in section
    (tmp_path / "job.yaml").write_text(text)
    assert load_job(tmp_path / "job.yaml").settings["dsm"]["enabled"] is False


def test_bad_pairs_are_named_by_key(scene, tmp_path):
    _, paths, _ = scene
    p = _job(scene, tmp_path, dsm={"pairs": [["IMG_000", "nothing.tif"], ["IMG_001.tif", "IMG_001"]], "res": -1})
    with pytest.raises(JobError) as e:
        load_job(p)
    lines = e.value.errors
    assert any(ln.startswith("dsm.res: ") for ln in lines), lines
    p = _job(scene, tmp_path, dsm={"pairs": [["IMG_000", "nothing.tif"], ["IMG_001.tif", "IMG_001"]]})
    with pytest.raises(JobError) as e:
        load_job(p)
    assert e.value.errors == ["dsm.pairs.0.1: 'nothing.tif' names no image of the job",
                              "dsm.pairs.1: a pair of the same image (IMG_001.tif)"]


def test_auto_pairs_are_the_stereo_command_s(scene, tmp_path):
    """dsm.pairs: auto chooses what geoortho stereo chooses for the same models (fusion.select_pairs)."""
    import geoortho
    from geoortho.stereo.fusion import select_pairs

    _, paths, _ = scene
    r = run(load_job(_job(scene, tmp_path)), tmp_path / "o", dry_run=True)
    names = [t["name"] for t in r.outputs["tasks"] if t["stage"] == "dsm" and t["name"] != "fusion"]
    models = [geoortho.open_sensor(str(p)) for p in paths["images"].values()]
    h = load_job(_job(scene, tmp_path)).settings["terrain"]["height_m"]
    want = [f"IMG_{c.i:03d}__IMG_{c.j:03d}" for c in select_pairs(models, h) if c.selected]
    assert names == want and len(names) >= 2


def test_dry_run_shows_the_dsm_stage(scene, tmp_path):
    p = _job(scene, tmp_path, dsm={"pairs": [["IMG_000", "IMG_001"], ["IMG_002.tif", "IMG_003"]]})
    r = run(load_job(p), tmp_path / "o", dry_run=True)
    tasks = r.outputs["tasks"]
    stages = [t["stage"] for t in tasks]
    assert stages[:4] == ["adjust", "dsm", "dsm", "dsm"] and stages[4] == "ortho"
    assert [t["name"] for t in tasks[1:4]] == ["IMG_000__IMG_001", "IMG_002__IMG_003", "fusion"]
    fusion = tasks[3]["key"]
    assert all(fusion in t["deps"] for t in tasks if t["stage"] == "ortho")
    assert not (tmp_path / "o").exists()


def _pair_tasks(job_path, outdir):
    from geoortho.batch.graph import build_graph
    from geoortho.batch.plan import make_plan

    job = load_job(job_path)
    return [t for t in build_graph(job, make_plan(job), outdir, version="test") if t.func == "dsm_pair"]


def test_pair_tasks_take_the_job_s_dem_ranges(scene, tmp_path):
    """A job whose terrain names a DEM gives its pair tasks the DEM-predicted disparity ranges (ranges: auto); the
    pair task run with what the graph gave it matches per block over the DEM's ranges (the scene's true DSM here),
    with the job's cost; without a DEM, the tie points' range."""
    from geoortho.batch import stereo

    _, paths, _ = scene
    pairs = {"pairs": [["IMG_000", "IMG_003"]]}
    plain = _pair_tasks(_job(scene, tmp_path / "plain", dsm=pairs), tmp_path / "o1")
    assert plain[0].kwargs["options"]["ranges"] == "full" and plain[0].kwargs["terrain"] is None
    dem = {"dem": str(paths["dsm"]), "dem_vertical": "ellipsoid", "height_m": None}
    with_dem = _pair_tasks(_job(scene, tmp_path / "dem", terrain=dem, dsm={**pairs, "cost": "ncc"}), tmp_path / "o2")
    kw = with_dem[0].kwargs
    assert kw["options"]["ranges"] == "dem" and kw["options"]["cost"] == "ncc" and kw["terrain"]["dem"] == dem["dem"]
    assert with_dem[0].key != plain[0].key
    kw = {**kw, "out": str(tmp_path / "pair.tif")}
    r = stereo.pair_dsm(**kw)
    s = r["summary"]
    assert r["path"] and s["ranges"] == "dem" and s["cost"] == "ncc", s
    assert r["base_to_height"] == pytest.approx(0.169, abs=0.01)  # a cross-strip pair (docs/batch.md)
    assert s["disparity_range"] != s["tie_disparity_range"] and s["cells_with_height"] > 1000, s
    pyramid = _pair_tasks(_job(scene, tmp_path / "pyr", terrain=dem, dsm={**pairs, "ranges": "pyramid"}),
                          tmp_path / "o3")
    assert pyramid[0].kwargs["options"]["ranges"] == "pyramid" and pyramid[0].kwargs["terrain"] is None


def test_fusion_task_s_dsm_has_a_stac_item_and_a_report_section(tmp_path):
    """The fusion task (run on two pair DSMs written here) gives the DSM's STAC item (projection and raster
    extensions, metres on the height band) and the figures of the report's DSM section, which match the layers'
    own statistics; the section shows them, the pairs and a hillshade."""
    import base64

    import cv2

    from geoortho.batch import report, stereo
    from geoortho.grid import GeoGrid
    from geoortho.stereo.dsmfile import write_dsm

    grid = GeoGrid.from_bounds((500000.0, 4000000.0, 500040.0, 4000030.0), 0.5, "EPSG:32630")
    yy, xx = np.mgrid[0:grid.shape[0], 0:grid.shape[1]]
    ground = 100 + 0.02 * xx
    deps = []
    for k, (c0, c1) in enumerate(((0, 60), (20, 80))):
        h = ground.copy()
        h[20:30, 30:40] += 6.0  # a roof both pairs see
        h[:, :c0], h[:, c1:] = np.nan, np.nan
        h[5:8, 5:8] = np.nan  # a hole inside the data
        p = tmp_path / f"pair{k}.tif"
        write_dsm(p, grid, {"height_ellipsoid_m": h, "count": np.where(np.isfinite(h), 3 + k, 0),
                            "spread_m": np.where(np.isfinite(h), 0.05 * (k + 1), np.nan)})
        deps.append({"path": str(p), "images": [f"/x/A{k}.tif", f"/x/B{k}.tif"],
                     "summary": {"ranges": "dem", "cost": "census", "matched_fraction": 0.8, "cells_with_height": 99}})
    deps.append({"path": None, "images": ["/x/C.tif", "/x/D.tif"], "failed": "too few tie points"})
    r = stereo.fuse_dsm(out=str(tmp_path / "dsm.tif"), terrain_out=str(tmp_path / "terrain.tif"), crs="EPSG:32630",
                        res=0.5, bounds=[500000.0, 4000000.0, 500040.0, 4000030.0], options={"agree_m": None},
                        deps=deps)
    with rasterio.open(tmp_path / "dsm.tif") as ds:
        h, count, spread, npairs = (ds.read(b) for b in (1, 2, 3, 4))
        assert ds.units[0] == "metre" and ds.units[2] == "metre"
    ok = np.isfinite(h)
    lay = r["layers"]
    assert lay["cells_with_height"] == ok.sum() and lay["completeness"] == pytest.approx(ok.mean())
    assert lay["count_median_p90"] == pytest.approx([np.median(count[ok]), np.percentile(count[ok], 90)])
    assert lay["spread_m_median_p90"][0] == pytest.approx(np.median(spread[ok]), abs=1e-6)
    assert lay["cells_by_pairs"] == {"1": int((npairs[ok] == 1).sum()), "2": int((npairs[ok] == 2).sum())}
    assert lay["cells_hole_filled"] == 9 and lay["completeness_inside_data"] < 1.0
    assert sorted(r["pairs_used"]) == ["A0.tif + B0.tif", "A1.tif + B1.tif"] and r["failed"]
    # dsm.fill_base_to_height: the short-base pair (here the second) only fills the cells the other has none on
    deps[0]["base_to_height"], deps[1]["base_to_height"] = 0.2, 0.09
    f = stereo.fuse_dsm(out=str(tmp_path / "f.tif"), terrain_out=str(tmp_path / "ft.tif"), crs="EPSG:32630", res=0.5,
                        bounds=[500000.0, 4000000.0, 500040.0, 4000030.0],
                        options={"agree_m": None, "fill_base_to_height": 0.12}, deps=deps)
    assert f["cells_filled"] == 60 * 20 and f["cells_with_height"] == r["cells_with_height"]
    # the STAC item, as the products write it (the catalog links it; the asset a GeoTIFF, not a COG)
    paths = report.stac_items({"dsm": r["dsm"]}, str(tmp_path / "stac"), {"dsm": r["stac"]})
    item = json.loads(Path(paths[1]).read_text())
    assert item["id"] == "dsm" and item["properties"]["title"].startswith("DSM")
    assert item["properties"].get("proj:code") == "EPSG:32630" or item["properties"].get("proj:epsg") == 32630
    assert any("raster" in e for e in item["stac_extensions"])
    bands = item["assets"]["data"]["raster:bands"]
    assert len(bands) == 5 and bands[0]["unit"] == "metre" and bands[0]["nodata"] == "nan"
    assert item["assets"]["data"]["type"] == "image/tiff; application=geotiff"
    section = report._dsm_section(r)
    for part in ("<h2>DSM</h2>", "Pairs used", "A0.tif + B0.tif", "failed: too few tie points",
                 f"{lay['cells_with_height']} of {lay['cells']}", "data:image/png;base64,"):
        assert part in section, part
    png = base64.b64decode(section.split("data:image/png;base64,")[1].split('"')[0])
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape[:2] == h.shape and (img[~ok] == 255).all() and not (img[ok] == 255).all()


# --- a whole job ---------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def finished(scene, tmp_path_factory):
    folder = tmp_path_factory.mktemp("stereo-job")
    p = _job(scene, folder)
    return p, folder / "out", run(load_job(p), folder / "out")


def _dsm(path):
    from geoortho.crs import as_crs
    from geoortho.grid import GeoGrid

    with rasterio.open(path) as ds:
        return ds.read().astype(np.float64), GeoGrid(as_crs(ds.crs), ds.transform, (ds.height, ds.width)), \
            list(ds.descriptions), ds.tags()


@pytest.mark.slow
def test_the_job_makes_a_dsm_matching_the_truth_and_true_orthos_on_it(finished, scene):
    from geoortho.synthetic.stereo_tour import dsm_against_truth, pair_coverage

    sc = scene[0]
    p, out, result = finished
    stages = [k.split("-")[0] for k in result.ran]
    assert stages.count("adjust") == 1 and stages.count("dsm") >= 3 and stages.count("ortho") == 4
    rep = json.loads((out / "report" / "report.json").read_text())
    d = rep["stages"]["dsm"]
    assert d["pairs"] >= 2 and not d["failed"]
    bands, grid, names, tags = _dsm(out / "dsm" / "dsm.tif")
    assert names == ["height_ellipsoid_m", "count", "spread_m", "pairs", "terrain_fill"]
    assert tags["VERTICAL_REFERENCE"] == "ellipsoid"
    import geoortho

    reg = geoortho.load_plugins()
    models = {Path(i).stem: reg.open_sensor(i) for i in scene[1]["images"].values()}
    pairs = [tuple(models[Path(i).stem] for i in r["images"]) for k, r in result.results.items()
             if k.startswith("dsm-IMG")]
    fig = dsm_against_truth(bands[0], grid, sc.terrain, covered=pair_coverage(grid, sc.terrain, pairs))
    # the goal for the synthetic scene is half a GSD (the demo's block meets it: docs/stereo.md); on this small
    # block the pair choice takes both along-strip pairs (base/height 0.095), whose DSMs are off by 0.19-0.33 m, and
    # they alone see a third of the cells: 0.15 m measured (docs/batch.md)
    assert fig["median_abs_dh_m"] < 1.0 * sc.config.gsd_m, fig
    assert fig["p90_abs_dh_m"] < 1.0 and fig["completeness"] > 0.8, fig
    chosen = [c for c in d["choice"]["pairs"] if c["selected"]]
    assert len(chosen) == d["pairs"] and all(0.05 <= c["base_to_height"] <= 1.0 for c in chosen), chosen
    # the products: the DSM's STAC item in the catalog, its section in the report
    assert d["layers"]["cells_with_height"] == int(np.isfinite(bands[0]).sum()) and len(d["pairs_used"]) == d["pairs"]
    cat = json.loads((out / "stac" / "catalog.json").read_text())
    assert len([link for link in cat["links"] if link["rel"] == "item"]) == 6  # 4 orthos, the mosaic, the DSM
    item = json.loads(next((out / "stac").rglob("dsm.json")).read_text())
    assert item["assets"]["data"]["raster:bands"][0]["unit"] == "metre"
    html = (out / "report" / "report.html").read_text()
    assert "<h2>DSM</h2>" in html and "DSM hillshade" in html and "Pairs used" in html
    # the orthos are true orthos on that DSM (terrain.tif), with quality layers the mosaic used
    with rasterio.open(out / "dsm" / "terrain.tif") as t:
        assert t.count == 1 and np.isfinite(t.read(1)).all()
    ortho = sorted((out / "orthophotos").glob("IMG_*.tif"))
    assert len([o for o in ortho if o.name.endswith(".quality.tif")]) == 4
    from geoortho.synthetic import tour
    from geoortho.synthetic.stereo_tour import extrapolated_on

    surface = sc.terrain.surface()
    first = next(o for o in ortho if not o.name.endswith(".quality.tif"))
    far = extrapolated_on(tour._read(first)[2], out / "dsm" / "dsm.tif")  # ground no pair sees: not the DSM's
    m = tour._ortho_against_truth(sc, surface, first.stem, first, 32, far)
    assert m.n >= 5 and m.rms_px < 0.5, m.as_dict()  # 0.35 px measured (the adjusted model and this DSM)
    assert (out / "orthomosaic" / "orthomosaic.tif").is_file()
    seams = next(r for k, r in result.results.items() if k.startswith("seams-") and "quality_layers" in r)
    assert all(q and q.endswith(".quality.tif") for q in seams["quality_layers"])  # a true-ortho mosaic


@pytest.mark.slow
def test_resume_reruns_nothing_and_a_new_dsm_res_only_the_dsm_and_after(finished, scene):
    p, out, result = finished
    again = run(load_job(p), out, resume=True)
    assert not again.ran and len(again.cached) == len(result.ran)
    changed = run(load_job(p, overrides={"dsm": {"res": 0.5}}), out, resume=True)
    ran = sorted({k.split("-")[0] for k in changed.ran})
    assert ran == ["dsm", "mosaic", "ortho", "report", "seams"], ran  # not the adjustment (report: the orthos' STAC)
    with rasterio.open(out / "dsm" / "dsm.tif") as ds:
        assert ds.res == pytest.approx((0.5, 0.5))
    ortho_only = run(load_job(p, overrides={"dsm": {"res": 0.5}, "ortho": {"resampling": "cubic"}}), out,
                     resume=True)
    assert sorted({k.split("-")[0] for k in ortho_only.ran}) == ["mosaic", "ortho", "report", "seams"]  # not the DSM
