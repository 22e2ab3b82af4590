"""The CLI as a user meets it: real subprocesses, exit codes, one-line errors."""

import subprocess
import sys

import numpy as np
import pytest
import rasterio

from conftest import need


def run(args, stdin=""):
    # the console script's own entry point (main, then a fast exit)
    return subprocess.run([sys.executable, "-c", "from geoortho.cli import script_main; script_main()", *args],
                          input=stdin, capture_output=True, text=True)


def assert_one_line_error(r, *fragments):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    err = r.stderr.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    for f in fragments:
        assert f in err, err


def test_the_console_script_flushes_and_exits_with_the_command_s_code(tmp_path):
    import shutil
    from pathlib import Path

    exe = Path(sys.executable).with_name("geoortho")
    exe = str(exe) if exe.exists() else shutil.which("geoortho")
    if exe is None:
        pytest.skip("the geoortho console script is not installed")
    out = tmp_path / "plugins.txt"
    with open(out, "w") as f:  # stdout to a file: flushed before the fast exit
        r = subprocess.run([exe, "plugins"], stdout=f, stderr=subprocess.PIPE, text=True)
    assert r.returncode == 0 and "rpc" in out.read_text()
    r = subprocess.run([exe, "info", str(tmp_path / "missing.tif")], capture_output=True, text=True)
    assert r.returncode == 2 and "missing.tif" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([exe, "info"], capture_output=True, text=True)  # click's usage error
    assert r.returncode == 2 and "Missing argument" in r.stderr


def test_help_lists_commands():
    r = run(["--help"])
    assert r.returncode == 0
    for name in ("transform", "plugins", "info"):
        assert name in r.stdout


def test_transform_image_to_ground_and_back(data_dir):
    img = need(data_dir / "pleiades-reunion-pair" / "img_01.tif")
    r = run(["transform", str(img)], "0 0 1295\n512 512 1295\n")
    assert r.returncode == 0, r.stderr
    rows = [[float(v) for v in line.split()] for line in r.stdout.splitlines()]
    assert rows[0][:2] == [pytest.approx(55.648189, abs=1e-6), pytest.approx(-21.229634, abs=1e-6)]
    # full precision: shortest repr that round-trips
    assert len(r.stdout.split()[0].split(".")[1]) >= 12
    back = run(["transform", "-i", str(img)], r.stdout)
    cr = [[float(v) for v in line.split()] for line in back.stdout.splitlines()]
    np.testing.assert_allclose(np.array(cr)[:, :2], [[0, 0], [512, 512]], atol=1e-8)


def test_transform_with_dem_and_height(data_dir):
    img = need(data_dir / "pleiades-reunion-pair" / "img_01.tif")
    dsm = need(data_dir / "pleiades-reunion-pair" / "dsm_s2p.tif")
    r = run(["transform", str(img), "--dem", str(dsm), "--dem-vertical", "ellipsoid"], "300 300\n")
    assert r.returncode == 0, r.stderr
    lon, lat, h = (float(v) for v in r.stdout.split())
    assert h == 0.0  # as gdaltransform's RPC_DEM: the height above the DEM, printed back
    from geoortho.dem import DEM
    hd = float(DEM(dsm, vertical="ellipsoid").heights([lon], [lat])[0][0])
    assert 2270 < hd < 2377
    r2 = run(["transform", str(img), "--height", repr(hd)], "300 300\n")
    lon2, lat2, _ = (float(v) for v in r2.stdout.split())
    assert abs(lon2 - lon) < 1e-7 and abs(lat2 - lat) < 1e-7
    # ground to image with heights from the DEM
    r3 = run(["transform", "-i", str(img), "--dem", str(dsm), "--dem-vertical", "ellipsoid"], f"{lon!r} {lat!r}\n")
    c, rr, _ = (float(v) for v in r3.stdout.split())
    assert abs(c - 300) < 1e-3 and abs(rr - 300) < 1e-3


def test_user_errors_exit_2_with_one_line(tmp_path, data_dir):
    assert_one_line_error(run(["transform", str(tmp_path / "missing.tif")], "1 2 3\n"), "missing.tif", "not found")
    plain = tmp_path / "plain.tif"
    with rasterio.open(plain, "w", driver="GTiff", width=4, height=4, count=1, dtype="uint8",
                       crs="EPSG:32633", transform=rasterio.transform.from_origin(0, 4, 1, 1)) as dst:
        dst.write(np.zeros((4, 4), np.uint8), 1)
    assert_one_line_error(run(["transform", str(plain)], "1 2 3\n"), "plain.tif", "no sensor plugin recognizes")
    img = need(data_dir / "pleiades-reunion-pair" / "img_01.tif")
    dsm = need(data_dir / "pleiades-reunion-pair" / "dsm_s2p.tif")
    assert_one_line_error(run(["transform", str(img), "--dem", str(dsm)], "1 2\n"), "dsm_s2p.tif", "--dem-vertical")
    assert_one_line_error(run(["transform", str(img)], "1 2\n"), "no height")
    assert_one_line_error(run(["transform", str(img)], "1 two 3\n"), "line 1", "expected numbers")
    bad = tmp_path / "bad_RPC.TXT"
    bad.write_text((data_dir / "rpc-files" / "rpc_IKONOS.txt").read_text().replace("LINE_OFF", "LINE_OFX"))
    assert_one_line_error(run(["transform", str(bad)], "1 2 3\n"), "bad_RPC.TXT", "LINE_OFF")
    assert_one_line_error(run(["transform", str(img), "--dem", str(tmp_path / "nodem.tif"),
                               "--dem-vertical", "ellipsoid"], "1 2\n"), "nodem.tif")


def test_failed_points_print_nan_and_reason(data_dir):
    img = need(data_dir / "pleiades-reunion-pair" / "img_01.tif")
    r = run(["transform", "-i", str(img)], "0 0 0\n55.65 -21.23 1295\n")
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert lines[0].startswith("nan nan") and not lines[1].startswith("nan")
    assert "point 1" in r.stderr and "outside" in r.stderr


def test_info(data_dir):
    img = need(data_dir / "pleiades-reunion-pair" / "img_01.tif")
    r = run(["info", str(img)])
    assert r.returncode == 0, r.stderr
    import json

    d = json.loads(r.stdout)
    assert d["model"] == "rpc" and d["width"] == 1024 and 0.3 < d["gsd_m"] < 1.0
    assert d["footprint_lonlat"][0] == d["footprint_lonlat"][-1]


def test_the_boundary_turns_errors_into_one_line_and_an_exit_code(capsys):
    import errno
    import signal
    import warnings

    from geoortho import temporaries
    from geoortho.cli.boundary import outcome, run
    from geoortho.errors import CancelledError, InputFileError

    def invoke(exc):
        def f():
            with warnings.catch_warnings():
                warnings.simplefilter("default")
                np.log(np.zeros(1))  # numpy's RuntimeWarning: held back, not shown before the error line
                warnings.warn("an ordinary warning")
            raise exc
        return f

    tmp = f"/data/.o.tif{temporaries.MARKER}123-0123abcd.tif"
    cases = [
        (InputFileError("bad field", path="in.tif", field="X"), 2, "in.tif: X: bad field"),
        (OSError(errno.ENOSPC, "No space left on device", tmp), 2, "/data/o.tif: No space left on device"),
        (PermissionError(errno.EACCES, "Permission denied", "/ro/a.json"), 2, "/ro/a.json: Permission denied"),
        (CancelledError(signal.SIGTERM), 143, "cancelled by SIGTERM"),
        (CancelledError(signal.SIGINT), 130, "interrupted by SIGINT"),
        (KeyboardInterrupt(), 130, "interrupted"),
        (ZeroDivisionError("boom"), 1, "internal error: ZeroDivisionError: boom (a bug: rerun with --debug"),
    ]
    for exc, code, text in cases:
        assert run(invoke(exc), debug=False) == code
        err = capsys.readouterr().err
        assert err.splitlines() == [f"geoortho: error: {err.split('error: ', 1)[1].strip()}"], err
        assert text in err and "Traceback" not in err and "RuntimeWarning" not in err
    assert outcome(BrokenPipeError())[0] == 0
    # with --debug: the traceback and the held warnings, then the line
    assert run(invoke(InputFileError("bad", path="in.tif")), debug=True) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "RuntimeWarning" in err and err.splitlines()[-1] == "geoortho: error: in.tif: bad"


@pytest.mark.parametrize("signum", ["SIGINT", "SIGTERM"])
def test_an_error_raised_while_a_signal_unwinds_the_command_is_the_signal_s(capsys, signum):
    """A signal raises its cancellation at any bytecode; what the unwinding raises then (a Condition.wait cut
    between its release and re-acquire: "RuntimeError: release unlocked lock", as an adjust run once ended on
    SIGINT) is the signal's outcome, not an internal error."""
    import os
    import signal
    import threading

    from geoortho.cli.boundary import run
    from geoortho.errors import CancelledError

    sig = getattr(signal, signum)

    def invoke():
        lock = threading.Lock()
        try:
            os.kill(os.getpid(), sig)
            threading.Event().wait(5)  # the handler raises here
        except CancelledError:
            lock.release()  # what an interrupted re-acquire leaves: a release of an unlocked lock
        return 0

    assert run(invoke, debug=False) == 128 + sig
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"geoortho: error: {'interrupted' if signum == 'SIGINT' else 'cancelled'} "
                                        f"by {signum} (temporaries removed)"], err
    assert "internal error" not in err and "RuntimeError" not in err


def test_warnings_of_a_successful_command_are_shown_after_it(capsys):
    import warnings

    from geoortho.cli.boundary import run

    def ok():
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.warn("twice")
            warnings.warn("twice")
        return 0

    assert run(ok, debug=False) == 0
    assert capsys.readouterr().err == "geoortho: warning: twice\n"


def test_debug_may_stand_anywhere(tmp_path):
    r = run(["info", str(tmp_path / "missing.tif"), "--debug"])
    assert r.returncode == 2 and "Traceback" in r.stderr and r.stderr.strip().endswith("missing.tif: file not found")
    import os

    r = subprocess.run([sys.executable, "-c", "from geoortho.cli import script_main; script_main()", "info",
                        str(tmp_path / "missing.tif")], capture_output=True, text=True,
                       env={**os.environ, "GEOORTHO_DEBUG": "1"})
    assert r.returncode == 2 and "Traceback" in r.stderr
