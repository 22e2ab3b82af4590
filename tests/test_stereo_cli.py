"""``geoortho rectify``: the files it writes, its report, and its one-line errors (exit 2, nothing written)."""

import json
import shutil

import numpy as np
import pytest
import rasterio

from geoortho.cli import main
from geoortho.raster import open_ungeoreferenced


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    from geoortho.synthetic import make_scene, write_scene

    scene = make_scene(n_images=2, width=320, height=240, focal_px=480, workers=1, seed=3, supersample=1,
                       radiometry=False, n_gcp=0, n_check=0)
    out = tmp_path_factory.mktemp("scene")
    write_scene(scene, out)
    images = sorted((out / "images").glob("*.tif"))
    assert len(images) == 2
    return images


def _run(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(["rectify", *map(str, args)])
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_calibrated_writes_the_pair_transforms_and_report(pair, tmp_path, capsys):
    out = tmp_path / "rect"
    code, stdout, err = _run(capsys, *pair, "-o", out)
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([f"{pair[0].stem}_rect.tif", f"{pair[1].stem}_rect.tif", "report.json",
                            "transforms.json"])
    report = json.loads((out / "report.json").read_text())
    vd = report["vertical_disparity"]
    assert report["method"] == "calibrated" and vd["n"] > 200
    assert vd["median_abs_px"] < 0.1 and vd["p95_abs_px"] < 0.5
    assert f"median {vd['median_abs_px']:.3f} px, p95 {vd['p95_abs_px']:.3f} px" in stdout
    tr = json.loads((out / "transforms.json").read_text())
    assert tr["method"] == "calibrated" and len(tr["homographies"]) == 2
    with open_ungeoreferenced(out / f"{pair[0].stem}_rect.tif") as ds, open_ungeoreferenced(pair[0]) as src:
        assert (ds.width, ds.height) == tuple(tr["size"])
        assert ds.count == src.count and ds.dtypes == src.dtypes
        mask = ds.dataset_mask()
        assert 0.5 < (mask > 0).mean() < 1.0  # the rotated image does not fill its frame
        assert np.all(ds.read()[:, mask == 0] == 0)
    # the rectified images agree with each other where a point is seen: the pair's tie points share rows
    # (checked by the report); the transforms map the images' centres inside the frames
    H = np.array(tr["homographies"][0])
    c = H @ [160.0, 120.0, 1.0]
    assert 0 < c[0] / c[2] < tr["size"][0] and 0 < c[1] / c[2] < tr["size"][1]


def test_uncalibrated_prints_opencv_beside(pair, tmp_path, capsys):
    out = tmp_path / "u"
    code, stdout, err = _run(capsys, *pair, "-o", out, "--method", "uncalibrated")
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    assert report["opencv"]["method"] == "cv2.stereoRectifyUncalibrated"
    assert "OpenCV image 2: orthogonality" in stdout
    assert report["vertical_disparity"]["median_abs_px"] < 0.1


def test_existing_outputs_need_overwrite(pair, tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "report.json").write_text("{}")
    code, stdout, err = _run(capsys, *pair, "-o", out)
    assert code == 2 and err.count("\n") == 1 and err.startswith("geoortho: error:") and "report.json" in err
    assert (out / "report.json").read_text() == "{}" and len(list(out.iterdir())) == 1


@pytest.mark.parametrize("case", ["missing", "garbage", "no_model", "one_model", "outdir_is_file"])
def test_bad_inputs_one_line_exit_2(pair, tmp_path, capsys, case):
    a, b = pair
    out = tmp_path / "out"
    args = [a, b, "-o", out]
    if case == "missing":
        args = [a, tmp_path / "nope.tif", "-o", out]
        want = "nope.tif: no such image"
    elif case == "garbage":
        g = tmp_path / "garbage.tif"
        g.write_bytes(b"not a tiff at all" * 10)
        shutil.copy(str(b).replace(".tif", ".camera.json"), tmp_path / "garbage.camera.json")
        args = [a, g, "-o", out]
        want = "garbage"
    elif case == "no_model":
        bare = tmp_path / "bare.tif"
        with open_ungeoreferenced(b) as src:
            data, profile = src.read(), src.profile
        with open_ungeoreferenced(bare, "w", **profile) as dst:
            dst.write(data)
        args = [a, bare, "-o", out]
        want = "bare.tif"
    elif case == "one_model":
        args = [a, b, "-o", out, "--model", str(a).replace(".tif", ".camera.json")]
        want = "--model is given once per image"
    else:
        out.write_text("x")
        want = "not a folder"
    code, stdout, err = _run(capsys, *args)
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("geoortho: error:") and want in err, err
    assert case == "outdir_is_file" or not out.exists()


def test_stereo_writes_a_dsm_near_the_truth(pair, tmp_path, capsys):
    from scipy.ndimage import map_coordinates

    dsm_path, rep = tmp_path / "dsm.tif", tmp_path / "stereo.json"
    with pytest.raises(SystemExit) as exc:
        main(["stereo", str(pair[0]), str(pair[1]), "-o", str(dsm_path), "--report", str(rep)])
    out = capsys.readouterr()
    assert exc.value.code == 0, out.err
    assert out.out.startswith("stereo: ") and "cells with a height" in out.out
    summary = json.loads(rep.read_text())
    assert summary["points"] > 10000
    truth_path = pair[0].parent.parent / "dsm.tif"
    with rasterio.open(dsm_path) as ds, rasterio.open(truth_path) as tr:
        assert ds.count == 3 and ds.descriptions == ("height_ellipsoid_m", "count", "spread_m")
        assert ds.tags()["VERTICAL_REFERENCE"] == "ellipsoid" and ds.crs == tr.crs
        h = ds.read(1)
        rows, cols = np.mgrid[0:ds.height, 0:ds.width]
        t, u = ds.transform, tr.transform  # north-up grids
        x, y = t.c + t.a * (cols.ravel() + 0.5), t.f + t.e * (rows.ravel() + 0.5)
        c, r = (x - u.c) / u.a, (y - u.f) / u.e
        truth = map_coordinates(tr.read(1), [r - 0.5, c - 0.5], order=1, mode="nearest")
    ok = np.isfinite(h.ravel())
    assert ok.mean() > 0.3
    assert np.median(np.abs(h.ravel()[ok] - truth[ok])) < 0.3  # buildings included; GSD 0.2 m, 0.4 m cells


def test_stereo_refuses_an_image_twice(pair, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["stereo", str(pair[0]), str(pair[1]), str(pair[0]), "-o", str(tmp_path / "d.tif")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "an image is given twice" in err
    assert not (tmp_path / "d.tif").exists()


def test_stereo_ncc_cost(pair, tmp_path, capsys):
    """--cost ncc: the NCC matcher (geoortho.stereo.ncc) through the command; its DSM near the truth like
    census's, and not the same DSM."""
    from scipy.ndimage import map_coordinates

    dsm = {}
    for cost in ("census", "ncc"):
        out, rep = tmp_path / f"{cost}.tif", tmp_path / f"{cost}.json"
        with pytest.raises(SystemExit) as exc:
            main(["stereo", str(pair[0]), str(pair[1]), "-o", str(out), "--res", "0.4", "--cost", cost,
                  "--report", str(rep)])
        assert exc.value.code == 0, capsys.readouterr().err
        assert json.loads(rep.read_text())["cost"] == cost
        with rasterio.open(out) as ds, rasterio.open(pair[0].parent.parent / "dsm.tif") as tr:
            h = ds.read(1)
            rows, cols = np.mgrid[0:ds.height, 0:ds.width]
            t, u = ds.transform, tr.transform
            x, y = t.c + t.a * (cols.ravel() + 0.5), t.f + t.e * (rows.ravel() + 0.5)
            truth = map_coordinates(tr.read(1), [(y - u.f) / u.e - 0.5, (x - u.c) / u.a - 0.5], order=1,
                                    mode="nearest").reshape(h.shape)
        ok = np.isfinite(h)
        dsm[cost] = (h, ok.mean(), float(np.median(np.abs(h - truth)[ok])))
    assert dsm["ncc"][1] > 0.3 and dsm["ncc"][2] < 0.3, dsm["ncc"][1:]
    assert abs(dsm["ncc"][2] - dsm["census"][2]) < 0.05  # as good as census
    assert dsm["ncc"][0].shape != dsm["census"][0].shape or not np.array_equal(dsm["ncc"][0], dsm["census"][0],
                                                                             equal_nan=True)


@pytest.mark.parametrize("args, want", [(["--disparity-margin", "-1"], "--disparity-margin must be >= 0 px"),
                                        (["--ranges", "dem"], "--ranges dem needs --dem")])
def test_stereo_matching_options_bad_input(pair, tmp_path, capsys, args, want):
    with pytest.raises(SystemExit) as exc:
        main(["stereo", str(pair[0]), str(pair[1]), "-o", str(tmp_path / "d.tif"), *args])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and err.startswith("geoortho: error:") and want in err, err
    assert not (tmp_path / "d.tif").exists()
