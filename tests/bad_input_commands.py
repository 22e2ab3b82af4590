"""The bad-input catalogue, part 2: grids, mosaics, points, options of every command, inputs as outputs
(tests/test_bad_inputs.py).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from bad_input_cases import GARBAGE, case

# -- ortho grids and options ------------------------------------------------------------------------------------

def _ortho(ctx, *extra, model=None):
    return ["ortho", model or ctx.img, "-o", ctx.out(), "--height", 750, *extra]


ORTHO_OPTIONS = {
    "res_too_fine": (("--res", "1e-5"), ("--res", "2^31")),
    "res_negative": (("--res", "-1"), ("res",)),
    "res_zero": (("--res", "0"), ("res",)),
    "res_nan": (("--res", "nan"), ("res",)),
    "res_inf": (("--res", "inf"), ("res",)),
    "res_not_a_number": (("--res", "fine"), ("--res",)),
    "bounds_away": (("--bounds", "0", "0", "10", "10"), ("--bounds", "footprint")),
    "bounds_inverted": (("--bounds", "332110", "7399910", "332090", "7399890"), ("bounds",)),
    "bounds_infinite": (("--bounds", "-inf", "-inf", "inf", "inf"), ("bounds",)),
    "bounds_three_values": (("--bounds", "1", "2", "3"), ("--bounds",)),
    "crs_nonsense": (("--crs", "EPSG:NOPE"), ("EPSG:NOPE",)),
    "crs_unknown_code": (("--crs", "EPSG:999999"), ("999999",)),
    "geographic_res_too_fine": (("--crs", "EPSG:4326", "--res", "1e-10"), ("--res", "2^31")),
    "tile_size_100": (("--tile-size", "100"), ("tile",)),
    "tile_size_negative": (("--tile-size", "-16"), ("tile",)),
    "max_error_negative": (("--max-error-px", "-1"), ("max_error_px",)),
    "max_error_nan": (("--max-error-px", "nan"), ("max_error_px",)),
    "threads_zero": (("--threads", "0"), ("threads",)),
    "work_size_odd": (("--work-size", "700"), ("work_size",)),
    "resampling_unknown": (("-r", "bicubic"), ("bicubic",)),
    "nodata_below_uint8": (("--nodata", "-1"), ("nodata",)),
    "nodata_above_uint8": (("--nodata", "300"), ("nodata",)),
    "output_format_unknown": (("--of", "PNG"), ("PNG",)),
    "creation_option_not_key_value": (("--co", "COMPRESS"), ("--co",)),
    "unknown_option": (("--no-such-option",), ("--no-such-option",)),
    "dem_holes_unknown": (("--dem-holes", "fill"), ("fill",)),
    "sensor_unknown": (("--sensor", "lidar"), ("lidar",)),
}

for _name, (_extra, _words) in ORTHO_OPTIONS.items():
    case(f"ortho-{_name}", _words)(lambda ctx, extra=_extra: _ortho(ctx, *extra))


@case("ortho-no_terrain", ("--dem",))
def _(ctx):
    return ["ortho", ctx.img, "-o", ctx.out()]


@case("ortho-output_folder_missing", ("nodir",))
def _(ctx):
    return ["ortho", ctx.img, "-o", ctx.w / "nodir" / "o.tif", "--height", 750]


@case("ortho-image_missing", ("nothere.tif", "not found"))
def _(ctx):
    return _ortho(ctx, model=ctx.w / "nothere.tif")


@case("ortho-image_without_a_model", ("plain.tif",))
def _(ctx):
    p = ctx.w / "plain.tif"
    shutil.copy(ctx.b / "o0.tif", p)
    return _ortho(ctx, model=p)


@case("ortho-dem_holes_error_with_a_dem_away", ("far_dem.tif",))
def _(ctx):
    return ["ortho", ctx.img, "-o", ctx.out(), "--dem", ctx.b / "far_dem.tif", "--dem-vertical", "ellipsoid",
            "--dem-holes", "error"]


@case("ortho-bounds_outside_the_dem", ("far_dem.tif", "does not overlap the bounds"))
def _(ctx):
    return ["ortho", ctx.img, "-o", ctx.out(), "--dem", ctx.b / "far_dem.tif", "--dem-vertical", "ellipsoid",
            "--bounds", "332090", "7399890", "332100", "7399900"]


# -- mosaic -----------------------------------------------------------------------------------------------------

def _mosaic(ctx, *extra, orthos=None):
    orthos = orthos or [ctx.b / "o0.tif", ctx.b / "o1.tif"]
    return ["mosaic", *orthos, "-o", ctx.out("m.tif"), *extra]


MOSAIC_CASES = {
    "same_ortho_twice": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.b / "o0.tif"]), ("o0.tif", "twice")),
    "same_ortho_through_a_link": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", _link(c, c.b / "o0.tif")]),
                                  ("link.tif", "twice")),
    "orthos_100_km_apart": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.b / "o_far.tif"]), ("overlaps none",)),
    "res_too_fine": (lambda c: _mosaic(c, "--res", "1e-5"), ("--res", "2^31")),
    "res_negative": (lambda c: _mosaic(c, "--res", "-2"), ("resolution",)),
    "res_overflowing": (lambda c: _mosaic(c, "--res", "1e-300"), ("--res",)),
    "crs_nonsense": (lambda c: _mosaic(c, "--crs", "EPSG:NOPE"), ("EPSG:NOPE",)),
    "ortho_missing": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.w / "gone.tif"]), ("gone.tif",)),
    "ortho_empty": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.write("e.tif", b"")]), ("e.tif",)),
    "ortho_garbage": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.write("g.tif", GARBAGE)]), ("g.tif",)),
    "ortho_truncated": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.write(
        "t.tif", (c.b / "o1.tif").read_bytes()[:2000])]), ("t.tif",)),
    "ortho_pixels_truncated": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.write(
        "t2.tif", (c.b / "o1.tif").read_bytes()[:len((c.b / "o1.tif").read_bytes()) // 2])]),
        ("t2.tif", "cannot read pixels", "IReadBlock failed")),
    "ortho_without_crs": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.b / "nocrs.tif"]), ("nocrs.tif", "crs")),
    "band_counts_differ": (lambda c: _mosaic(c, orthos=[c.b / "o0.tif", c.b / "o_1band.tif"]),
                           ("o_1band.tif", "bands")),
    "seamlines_missing": (lambda c: _mosaic(c, "--seamlines", c.w / "none.gpkg"), ("none.gpkg",)),
    "seamlines_garbage": (lambda c: _mosaic(c, "--seamlines", c.write("s.gpkg", GARBAGE)), ("s.gpkg",)),
    "model_count_differs": (lambda c: _mosaic(c, "--model", c.img), ("--model",)),
    "model_missing": (lambda c: _mosaic(c, "--model", c.w / "m1.tif", "--model", c.img), ("m1.tif",)),
    "blend_unknown": (lambda c: _mosaic(c, "--blend", "average"), ("average",)),
    "balance_unknown": (lambda c: _mosaic(c, "--balance", "histogram"), ("histogram",)),
    "seams_unknown": (lambda c: _mosaic(c, "--seams", "voronoi"), ("voronoi",)),
    "levels_not_a_number": (lambda c: _mosaic(c, "--levels", "many"), ("--levels",)),
    "no_orthos": (lambda c: ["mosaic", "-o", c.out("m.tif")], ("ORTHO",)),
    "output_folder_missing": (lambda c: ["mosaic", c.b / "o0.tif", c.b / "o1.tif", "-o", c.w / "no" / "m.tif"],
                              ("no",)),
    "output_is_an_input": (lambda c: ["mosaic", c.b / "o0.tif", c.b / "o1.tif", "-o", c.b / "o1.tif"],
                           ("o1.tif",)),
}


def _link(ctx, target):
    p = ctx.w / "link.tif"
    p.symlink_to(target)
    return p


for _name, (_fn, _words) in MOSAIC_CASES.items():
    case(f"mosaic-{_name}", _words)(_fn)


# -- transform's standard input -----------------------------------------------------------------------------------

TRANSFORM_STDIN = {
    "not_numbers": ("1 two 3\n", ("line 1", "numbers")),
    "four_numbers": ("1 2 3 4\n", ("line 1", "2 or 3")),
    "one_number": ("5\n", ("line 1",)),
    "second_line_bad": ("1 2 0\n1 2 x\n", ("line 2",)),
    "no_height": ("1 2\n", ("no height",)),
}
for _name, (_stdin, _words) in TRANSFORM_STDIN.items():
    case(f"transform-{_name}", _words)(lambda ctx, stdin=_stdin: (["transform", ctx.sat], stdin))
    case(f"transform_i-{_name}", _words)(lambda ctx, stdin=_stdin: (["transform", "-i", ctx.sat], stdin))


@case("transform-model_missing_argument", ("MODEL",))
def _(ctx):
    return ["transform"]


@case("transform-dem_vertical_without_dem", ("--dem-vertical",))
def _(ctx):
    return (["transform", ctx.sat, "--dem-vertical", "ellipsoid"], "1 1 0\n")


# -- info, plugins --------------------------------------------------------------------------------------------

@case("info-a_folder", ("s",))
def _(ctx):
    return ["info", ctx.s]


@case("info-a_png_of_text", ("x.png",))
def _(ctx):
    return ["info", ctx.write("x.png", "not an image")]


@case("info-not_a_jpeg_through_the_frame_plugin", ("x.jpg", "GPSLatitude"))
def _(ctx):  # exifread's own "File format not recognized." line must not reach standard error
    return ["info", ctx.write("x.jpg", "not a jpeg at all"), "--sensor", "frame"]


@case("info-ambiguous_sensor_name", ("nosuch",))
def _(ctx):
    return ["info", ctx.sat, "--sensor", "nosuch"]


@case("plugins-unexpected_argument", ("extra",))
def _(ctx):
    return ["plugins", "extra"]


@case("plugins-unknown_option", ("--yaml",))
def _(ctx):
    return ["plugins", "--yaml"]


@case("unknown_command", ("orthorectify",))
def _(ctx):
    return ["orthorectify", ctx.img]


# -- rpc fit / show -----------------------------------------------------------------------------------------------

RPC_CASES = {
    "fit-heights_reversed": (lambda c: ["rpc", "fit", c.sat, "-o", c.out("f.tif"), "--heights", 10, 5],
                             ("--heights",)),
    "fit-heights_nan": (lambda c: ["rpc", "fit", c.sat, "-o", c.out("f.tif"), "--heights", "nan", 5],
                        ("--heights",)),
    "fit-output_extension_unknown": (lambda c: ["rpc", "fit", c.sat, "-o", c.out("f.png")], ("f.png",)),
    "fit-output_folder_missing": (lambda c: ["rpc", "fit", c.sat, "-o", c.w / "no" / "f.tif"], ("no",)),
    "fit-update_a_text_file": (lambda c: ["rpc", "fit", c.sat, "-o", c.write("t.txt", "text"), "--update"],
                               ("t.txt",)),
    "fit-update_a_missing_raster": (lambda c: ["rpc", "fit", c.sat, "-o", c.w / "none.tif", "--update"],
                                    ("none.tif",)),
    "fit-update_garbage": (lambda c: ["rpc", "fit", c.sat, "-o", c.write("g.tif", GARBAGE), "--update"],
                           ("g.tif",)),
    "fit-segments_zero": (lambda c: ["rpc", "fit", c.sat, "-o", c.out("f.json"), "--segments", 0],
                          ("segments",)),
    "fit-max_error_negative": (lambda c: ["rpc", "fit", c.sat, "-o", c.out("f.json"), "--max-error-px", -1],
                               ("max",)),
    "fit-no_output": (lambda c: ["rpc", "fit", c.sat], ("--output",)),
    "show-an_image_without_rpc": (lambda c: ["rpc", "show", c.b / "o0.tif"], ("o0.tif",)),
    "show-missing": (lambda c: ["rpc", "show", c.w / "no.txt"], ("no.txt",)),
    "unknown_subcommand": (lambda c: ["rpc", "draw", c.sat], ("draw",)),
}
for _name, (_fn, _words) in RPC_CASES.items():
    case(f"rpc-{_name}", _words)(_fn)


# -- accuracy and accuracy coreg ----------------------------------------------------------------------------------

def _acc(ctx, cp=None, ms=None, *extra):
    cp = cp or ctx.s / "check.csv"
    ms = ms or ctx.s / "check.csv"
    if "--report" not in extra:
        extra = ("--report", ctx.w / "r.html", *extra)
    return ["accuracy", "--checkpoints", cp, "--measured", ms, "--gsd", "0.2", "--crs", "EPSG:32723", *extra]


def _cp(ctx, text, name="cp.csv"):
    return ctx.write(name, text)


_HDR = "id,x,y,z\n"
_ROW = "P1,332090.0,7399899.0,750.0\n"
POINT_DEFECTS = {
    "missing": (lambda c: c.w / "cp.csv", ("cp.csv",)),
    "empty": (lambda c: _cp(c, ""), ("cp.csv", "empty")),
    "header_only": (lambda c: _cp(c, _HDR), ("cp.csv", "no points")),
    "column_missing": (lambda c: _cp(c, "id,y,z\nP1,1,2\n"), ("cp.csv", "x")),
    "not_a_number": (lambda c: _cp(c, _HDR + "P1,332090,north,750\n"), ("cp.csv", "y")),
    "nan": (lambda c: _cp(c, _HDR + "P1,nan,7399899,750\n"), ("cp.csv", "x")),
    "coordinate_1e308": (lambda c: _cp(c, _HDR + "P1,1e308,7399899,750\n" + _ROW.replace("P1", "P2")),
                         ("cp.csv",)),
    "duplicate_id": (lambda c: _cp(c, _HDR + _ROW + _ROW), ("cp.csv", "P1")),
    "empty_id": (lambda c: _cp(c, _HDR + ",1,2,3\n"), ("cp.csv", "id")),
    "binary": (lambda c: _cp(c, GARBAGE, name="cp.csv"), ("cp.csv",)),
    "unknown_extension": (lambda c: _cp(c, _HDR + _ROW, name="cp.xlsx"), ("cp.xlsx",)),
    "geojson_garbage": (lambda c: _cp(c, "{not json", name="cp.geojson"), ("cp.geojson",)),
    "geojson_not_points": (lambda c: _cp(c, json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "id": "a", "properties": {}, "geometry": {"type": "LineString",
                                                                       "coordinates": [[0, 0], [1, 1]]}}]}),
        name="cp.geojson"), ("cp.geojson", "Point")),
    "geojson_infinite": (lambda c: _cp(c, '{"type": "FeatureCollection", "features": [{"type": "Feature", "id": '
                                          '"a", "properties": {}, "geometry": {"type": "Point", "coordinates": '
                                          '[Infinity, 1, 2]}}]}', name="cp.geojson"), ("cp.geojson",)),
    "gpkg_garbage": (lambda c: _cp(c, GARBAGE, name="cp.gpkg"), ("cp.gpkg",)),
}
for _name, (_fn, _words) in POINT_DEFECTS.items():
    case(f"accuracy-checkpoints_{_name}", _words)(lambda c, fn=_fn: _acc(c, cp=fn(c)))
    case(f"accuracy-measured_{_name}", _words)(lambda c, fn=_fn: _acc(c, ms=fn(c)))

ACCURACY_OPTIONS = {
    "gsd_negative": (("--gsd", "-1"), ("gsd",)),
    "gsd_missing_value": (("--gsd",), ("--gsd",)),
    "class_zero": (("--class-cm", "0"), ("class",)),
    "crs_nonsense": (("--crs", "EPSG:NOPE"), ("EPSG:NOPE",)),
    "report_folder_missing": (("--report", "/nonexistent/dir/r.html"), ("dir",)),
}
for _name, (_extra, _words) in ACCURACY_OPTIONS.items():
    def _make(c, extra=_extra):
        return _acc(c, None, None, *[e.format(w=c.w, cp=c.s / "check.csv") for e in extra])
    case(f"accuracy-{_name}", _words)(_make)


@case("accuracy-no_common_ids", ("id",))
def _(ctx):
    return _acc(ctx, ms=_cp(ctx, _HDR + "Q1,332090,7399899,750\nQ2,332091,7399898,751\n", name="ms.csv"))


@case("accuracy-point_that_cannot_be_in_the_utm_zone", ("cp.geojson",))
def _(ctx):
    cp = {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:4326"}}, "features": [
        {"type": "Feature", "id": f"P{k}", "properties": {}, "geometry": {"type": "Point", "coordinates": [lon, lat]}}
        for k, lon, lat in ((1, -46.64, -91.0), (2, -46.64, -23.5))]}
    return _acc(ctx, cp=_cp(ctx, json.dumps(cp), name="cp.geojson"),
                ms=_cp(ctx, _HDR + "P1,332090,7399899,750\nP2,332091,7399898,751\n", name="ms.csv"))


def _coreg(ctx, a=None, b=None, *extra):
    return ["accuracy", "coreg", a or ctx.b / "o0.tif", b or ctx.b / "o0.tif", *extra]


COREG_CASES = {
    "a_missing": (lambda c: _coreg(c, a=c.w / "a.tif"), ("a.tif",)),
    "b_garbage": (lambda c: _coreg(c, b=c.write("b.tif", GARBAGE)), ("b.tif",)),
    "different_grids": (lambda c: _coreg(c, b=c.b / "o1.tif"), ("o1.tif", "grid")),
    "band_zero": (lambda c: _coreg(c, None, None, "--band", 0), ("band",)),
    "band_too_high": (lambda c: _coreg(c, None, None, "--band", 9), ("band",)),
    "window_negative": (lambda c: _coreg(c, None, None, "--window", -8), ("window",)),
    "min_valid_above_one": (lambda c: _coreg(c, None, None, "--min-valid", 2), ("min_valid",)),
    "max_shift_negative": (lambda c: _coreg(c, None, None, "--max-shift-px", -1), ("max",)),
    "json_is_an_input": (lambda c: _coreg(c, None, None, "--json", c.b / "o0.tif"), ("o0.tif",)),
}
for _name, (_fn, _words) in COREG_CASES.items():
    case(f"coreg-{_name}", _words)(_fn)


# -- adjust -------------------------------------------------------------------------------------------------------

def _adjust(ctx, *extra, images=None):
    images = images or [ctx.s / "images" / "IMG_000.tif", ctx.s / "images" / "IMG_001.tif"]
    return ["adjust", *images, "-o", ctx.w / "adj", "--height", 750, *extra]


ADJUST_CASES = {
    "image_missing": (lambda c: _adjust(c, images=[c.img, c.w / "IMG_9.tif"]), ("IMG_9.tif",)),
    "image_garbage": (lambda c: _adjust(c, images=[c.img, c.write("g.tif", GARBAGE)]), ("g.tif",)),
    "gcp_missing": (lambda c: _adjust(c, "--gcp", c.w / "gcp.txt"), ("gcp.txt",)),
    "gcp_garbage": (lambda c: _adjust(c, "--gcp", c.write("gcp.txt", GARBAGE)), ("gcp.txt",)),
    "gcp_empty": (lambda c: _adjust(c, "--gcp", c.write("gcp.txt", "")), ("gcp.txt",)),
    "gcp_bad_row": (lambda c: _adjust(c, "--gcp", c.write("gcp.txt", "EPSG:32723\n1 2 three 4 5 IMG_000.tif G\n")),
                    ("gcp.txt",)),
    "gcp_crs_nonsense": (lambda c: _adjust(c, "--gcp", c.write("gcp.txt", "EPSG:NOPE\n1 2 3 4 5 IMG_000.tif G\n")),
                         ("gcp.txt",)),
    "checkpoints_missing": (lambda c: _adjust(c, "--checkpoints", c.w / "chk.txt"), ("chk.txt",)),
    "gcp_sigma_nonsense": (lambda c: _adjust(c, "--gcp", c.s / "gcp_list.txt", "--gcp-sigma", "tight"),
                           ("gcp-sigma",)),
    "intrinsics_unknown": (lambda c: _adjust(c, "--intrinsics", "all"), ("all",)),
    "features_unknown": (lambda c: _adjust(c, "--features", "surf"), ("surf",)),
    "max_features_too_few": (lambda c: _adjust(c, "--max-features", 2), ("--max-features",)),
    "outdir_is_a_file": (lambda c: ["adjust", c.img, c.s / "images" / "IMG_001.tif", "-o", c.s / "check.csv",
                                    "--height", 750], ("check.csv",)),
    "bal_missing": (lambda c: ["adjust", "--bal", c.w / "p.txt"], ("p.txt",)),
    "bal_garbage": (lambda c: ["adjust", "--bal", c.write("p.txt", "3 2 x\n")], ("p.txt",)),
    "bal_truncated": (lambda c: ["adjust", "--bal", c.write("p.txt", "2 3 4\n0 0 1.0 2.0\n")], ("p.txt",)),
    "bal_empty": (lambda c: ["adjust", "--bal", c.write("p.txt", "")], ("p.txt",)),
    "no_images": (lambda c: ["adjust", "-o", c.w / "adj"], ()),
}
for _name, (_fn, _words) in ADJUST_CASES.items():
    case(f"adjust-{_name}", _words)(_fn)


# -- synth, demo, frame-export, frame-footprints -----------------------------------------------------------------

GENERATOR_CASES = {
    "synth-images_zero": (lambda c: ["synth", c.w / "s", "--images", 0], ("--images",)),
    "synth-size_zero": (lambda c: ["synth", c.w / "s", "--size", 0, 0], ("size",)),
    "synth-gsd_zero": (lambda c: ["synth", c.w / "s", "--gsd", 0], ("--gsd",)),
    "synth-seed_text": (lambda c: ["synth", c.w / "s", "--seed", "abc"], ("--seed",)),
    "synth-outdir_is_a_file": (lambda c: ["synth", c.s / "check.csv"], ("check.csv",)),
    "synth-no_outdir": (lambda c: ["synth"], ("OUTDIR",)),
    "demo-images_zero": (lambda c: ["demo", c.w / "d", "--images", 0], ("--images",)),
    "demo-outdir_is_a_file": (lambda c: ["demo", c.s / "check.csv"], ("check.csv",)),
    "demo-size_text": (lambda c: ["demo", c.w / "d", "--size", "big", "small"], ("--size",)),
    "frame_export-reconstruction_missing": (lambda c: ["frame-export", c.img, "-o", c.w, "--reconstruction",
                                                       c.w / "rec.json"], ("rec.json",)),
    "frame_export-reconstruction_garbage": (lambda c: ["frame-export", c.img, "-o", c.w, "--reconstruction",
                                                       c.write("rec.json", "[{")], ("rec.json",)),
    "frame_export-ext_without_int": (lambda c: ["frame-export", c.img, "-o", c.w, "--ext-param",
                                                c.write("ext.geojson", "{}")], ("int",)),
    "frame_export-int_param_garbage": (lambda c: ["frame-export", c.img, "-o", c.w, "--int-param",
                                                  c.write("int.yaml", "cam: [1, 2"), "--ext-param",
                                                  c.write("ext.geojson", "{}")], ("int.yaml",)),
    "frame_export-image_missing": (lambda c: ["frame-export", c.w / "none.jpg"], ("none.jpg",)),
    "frame_export-image_not_an_image": (lambda c: ["frame-export", c.write("x.jpg", "hello")], ("x.jpg",)),
    "frame_export-outdir_is_a_file": (lambda c: ["frame-export", c.img, "-o", c.s / "check.csv"],
                                      ("check.csv",)),
    "frame_footprints-camera_missing": (lambda c: ["frame-footprints", c.w / "c.camera.json", "-o",
                                                   c.out("f.png"), "--height", 750], ("c.camera.json",)),
    "frame_footprints-camera_garbage": (lambda c: ["frame-footprints", c.write("c.camera.json", GARBAGE), "-o",
                                                   c.out("f.png"), "--height", 750], ("c.camera.json",)),
    "frame_footprints-no_output": (lambda c: ["frame-footprints", c.img, "--height", 750], ("--output",)),
    "frame_footprints-height_text": (lambda c: ["frame-footprints", c.img, "-o", c.out("f.png"), "--height", "low"],
                                     ("--height",)),
    "frame_footprints-output_folder_missing": (lambda c: ["frame-footprints", c.img, "-o", c.w / "no" / "f.png",
                                                          "--height", 750], ("no",)),
}
for _name, (_fn, _words) in GENERATOR_CASES.items():
    case(_name, _words)(_fn)


# -- inputs as outputs (on copies in the case's own folder) ----------------------------------------------------

def _copy(ctx, src, name=None):
    _needs_output_refusal()
    p = ctx.w / (name or Path(src).name)
    shutil.copy(src, p)
    return p


def _needs_output_refusal():
    """These cases need the refusal of existing outputs and of inputs given as outputs (``--overwrite``)."""
    import click

    from geoortho.cli import build_cli

    cli = build_cli()
    ortho = cli.get_command(click.Context(cli), "ortho")
    if not any("--overwrite" in p.opts for p in ortho.params):
        pytest.skip("outputs that are inputs are refused with --overwrite's arrival (issue 12, infrastructure)")


@case("ortho-output_is_the_image", ("IMG_000.tif",))
def _(ctx):
    img = _copy(ctx, ctx.img)
    _copy(ctx, ctx.s / "images" / "IMG_000.camera.json")
    return ["ortho", img, "-o", img, "--height", 750]


@case("ortho-output_is_the_dem", ("dsm.tif",))
def _(ctx):
    dem = _copy(ctx, ctx.dsm)
    return ["ortho", ctx.img, "-o", dem, "--dem", dem, "--dem-vertical", "ellipsoid"]


@case("rpc-fit-output_is_the_model", ("SAT_000.tif",))
def _(ctx):
    sat = _copy(ctx, ctx.sat)
    return ["rpc", "fit", sat, "-o", sat]


@case("accuracy-report_is_the_measured_file", ("ms.csv",))
def _(ctx):
    ms = _copy(ctx, ctx.s / "check.csv", "ms.csv")
    return _acc(ctx, None, ms, "--report", ms)


@case("accuracy-report_and_json_one_file", ("r.html",))
def _(ctx):
    _needs_output_refusal()
    return _acc(ctx, None, None, "--report", ctx.w / "r.html", "--json", ctx.w / "r.html")
