"""Faults a user's machine throws at a run: read-only and unwritable folders, full disks, SIGTERM/SIGINT mid-run,
kill -9 then a rerun. Each asserts the exit code, one error line naming the output, no corrupt, partial or
temporary file left, and earlier outputs byte-identical.

The commands run as real subprocesses on a small synthetic block (made once per module, about 10 s). Mounting
tmpfs folders (read-only, or a few MB to fill) and dropping to another user need root: those tests skip otherwise.
"""

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import rasterio

from geoortho.temporaries import MARKER

IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
CLI = [sys.executable, "-c", "from geoortho.cli import script_main; script_main()"]


def cli(*args, **kw):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, **kw)


def one_error_line(r, code, *fragments):
    err = r.stderr.strip()
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("geoortho: error: "), err
    for f in fragments:
        assert str(f) in err, err


def snapshot(folder) -> dict:
    """Every file below ``folder`` (temporaries included) and its SHA-256."""
    out = {}
    for p in sorted(Path(folder).rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def temporaries_in(folder):
    return [p.name for p in Path(folder).rglob("*") if MARKER in p.name]


def reads_whole(path):
    with rasterio.open(path) as ds:
        ds.read()
        for i in range(len(ds.overviews(1))):
            with rasterio.open(path, overview_level=i) as ov:
                ov.read()


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    """A 3-image synthetic block, orthos of it, and an earlier run of ortho, mosaic and adjust (their outputs)."""
    from geoortho import orthorectify
    from geoortho.mosaic import mosaic
    from geoortho.synthetic import make_scene, write_scene

    root = Path(tempfile.mkdtemp(prefix="geoortho-faults-"))  # world-readable: one test runs as another user
    os.chmod(root, 0o755)
    scene = make_scene(seed=3, n_images=3, width=160, height=120, supersample=1, workers=1, n_gcp=4, n_check=8)
    paths = write_scene(scene, root / "scene")
    images = [str(p) for p in paths["images"].values()]
    dsm = str(paths["dsm"])
    orthos = []
    for i, img in enumerate(images):
        o = root / "orthos" / f"o{i}.tif"
        o.parent.mkdir(exist_ok=True)
        orthorectify(img, o, dem=dsm, dem_vertical="ellipsoid", resolution_m=0.05)
        orthos.append(str(o))
    earlier = root / "earlier"
    earlier.mkdir()
    orthorectify(images[0], earlier / "ortho.tif", dem=dsm, dem_vertical="ellipsoid", resolution_m=0.1)
    mosaic(orthos, earlier / "m.tif", quality=False)
    r = cli("adjust", *images, "--dem", dsm, "--dem-vertical", "ellipsoid", "-o", earlier / "adj", "--json")
    assert r.returncode == 0, r.stderr
    for p in root.rglob("*"):
        os.chmod(p, 0o755 if p.is_dir() else 0o644)
    yield {"root": root, "images": images, "dsm": dsm, "orthos": orthos, "earlier": earlier,
           "check": str(paths["check_csv"]), "crs": scene.config.crs}
    shutil.rmtree(root, ignore_errors=True)


def command(block, kind, out):
    """The command line of a run of ``kind`` writing to ``out`` (a file, or adjust's folder)."""
    b = block
    terrain = ["--dem", b["dsm"], "--dem-vertical", "ellipsoid"]
    if kind == "ortho":
        return ["ortho", b["images"][0], "-o", out, *terrain, "--res", "0.015", "--threads", "1", "-q", "--of",
                "GTiff", "--compress", "none"]
    if kind == "mosaic":
        return ["mosaic", *b["orthos"], "-o", out, "--no-quality", "--tile-size", "256", "-q"]
    if kind == "adjust":
        return ["adjust", *b["images"], *terrain, "-o", out, "--max-features", "8000"]
    if kind == "accuracy":
        return ["accuracy", "--checkpoints", b["check"], "--measured", b["check"], "--crs", b["crs"], "--gsd", "0.2",
                "--report", out]
    if kind == "rpc":
        return ["rpc", "fit", b["images"][0], "-o", out]
    if kind == "footprints":
        return ["frame-footprints", *b["images"], "--height", "0", "-o", out]
    raise AssertionError(kind)


OUT_NAME = {"ortho": "ortho.tif", "mosaic": "m.tif", "adjust": "adj", "accuracy": "r.html", "rpc": "img.RPB",
            "footprints": "f.png"}


@pytest.fixture
def tmpfs(tmp_path):
    """``mount(size=..., ro=...)``: a tmpfs at a fresh folder, unmounted at the end (root only)."""
    if not IS_ROOT:
        pytest.skip("mounting a tmpfs needs root")
    mounted = []

    def mount(size="4m", ro=False):
        d = tmp_path / f"mnt{len(mounted)}"
        d.mkdir()
        opts = f"size={size}" + (",ro" if ro else "")
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(d)], capture_output=True, text=True)
        if r.returncode:
            pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
        mounted.append(d)
        return d

    yield mount
    for d in mounted:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


@pytest.mark.parametrize("kind", ["ortho", "mosaic", "adjust", "accuracy", "rpc", "footprints"])
def test_read_only_folder(block, tmpfs, kind):
    ro = tmpfs("1m", ro=True)
    out = ro / OUT_NAME[kind]
    r = cli(*command(block, kind, out))
    one_error_line(r, 2, "Read-only file system", out)
    assert os.listdir(ro) == []


def test_folder_without_write_permission(block):
    if not IS_ROOT or shutil.which("setpriv") is None:
        pytest.skip("root ignores permission bits: the test runs the command as 'nobody' through setpriv (root)")
    locked = block["root"] / "locked"
    locked.mkdir(exist_ok=True)
    os.chmod(locked, 0o555)
    as_nobody = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]
    for kind in ("ortho", "accuracy"):
        out = locked / OUT_NAME[kind]
        r = subprocess.run(as_nobody + CLI + [str(a) for a in command(block, kind, out)], capture_output=True,
                           text=True, env={**os.environ, "HOME": "/tmp"})
        one_error_line(r, 2, "Permission denied", out)
    assert os.listdir(locked) == []


def test_full_disk(block, tmpfs, tmp_path):
    # an ortho whose pixels fit but whose overviews do not: GDAL's error while building them used to be lost, and
    # the file renamed unread (exit 0, a file GDAL cannot open)
    plain = tmp_path / "plain.tif"
    r = cli(*command(block, "ortho", plain), "--no-overviews")
    assert r.returncode == 0, r.stderr
    disk = tmpfs(f"{plain.stat().st_size // 1024 + 96}k")
    (disk / "keep.txt").write_text("an earlier file")
    out = disk / "ortho.tif"
    r = cli(*command(block, "ortho", out))
    one_error_line(r, 2, "No space left on device", out)
    assert snapshot(disk) == {"keep.txt": hashlib.sha256(b"an earlier file").hexdigest()}
    # the default COG, and the mosaic's three outputs, on a disk too small for them; a small report on a disk with
    # no room at all
    small = tmpfs("1m")
    args = command(block, "ortho", small / "ortho.tif")
    r = cli(*args[:args.index("--of")])
    one_error_line(r, 2, "No space left on device", small / "ortho.tif")
    # the mosaic's outputs need more room than the disk has (its intermediate is in memory: the outputs alone count)
    need = sum(f.stat().st_size for f in block["earlier"].glob("m.*"))
    small = tmpfs(f"{max(64, need // 2 // 1024)}k")
    r = cli(*command(block, "mosaic", small / "m.tif"))
    one_error_line(r, 2, "No space left on device", small / "m.")
    assert os.listdir(small) == []
    full = tmpfs("1m")
    with open(full / "filler", "wb") as f:
        try:
            f.write(b"\0" * (2 << 20))
        except OSError:
            pass
    r = cli(*command(block, "accuracy", full / "r.html"))
    one_error_line(r, 2, "No space left on device", full / "r.html")
    assert sorted(os.listdir(disk)) == ["keep.txt"] and sorted(os.listdir(full)) == ["filler"]


class _Run:
    """A CLI subprocess whose standard error is read line by line as it comes."""

    def __init__(self, args):
        import threading

        # A signal ignored at exec stays ignored in the child, and the CLI keeps an inherited SIGINT ignore (nohup's
        # and a background job's meaning): where pytest itself runs with SIGINT ignored (started with `&` from a
        # script), the child is given the default disposition, as it has when the suite runs in the foreground.
        ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        if ignored:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            self.proc = subprocess.Popen(CLI + [str(a) for a in args], stdout=subprocess.DEVNULL,
                                         stderr=subprocess.PIPE, text=True)
        finally:
            if ignored:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
        self.lines = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stderr), daemon=True)
        self._reader.start()

    def wait_until(self, cond, timeout=60.0):
        t0 = time.monotonic()
        while not cond():
            if self.proc.poll() is not None:
                raise AssertionError(f"the run ended ({self.proc.returncode}) before the signal: {self.lines}")
            if time.monotonic() - t0 > timeout:
                self.proc.kill()
                raise AssertionError("the run never reached the point to signal")
            time.sleep(0.02)

    def finish(self, timeout=30.0):
        self.proc.wait(timeout=timeout)
        self._reader.join(timeout=5)
        self.proc.stderr.close()
        return self.proc.returncode, [ln.rstrip("\n") for ln in self.lines]


def _earlier_copy(block, kind, folder):
    """The earlier run's outputs of ``kind`` copied into ``folder``; returns the output path."""
    src = block["earlier"]
    if kind == "adjust":
        shutil.copytree(src / "adj", folder / "adj")
    else:
        stem = OUT_NAME[kind].rsplit(".", 1)[0]
        for p in src.iterdir():
            if p.name.startswith(stem + "."):
                shutil.copy2(p, folder / p.name)
    return folder / OUT_NAME[kind]


def _earlier(block, kind):
    if kind == "adjust":
        return {f"adj/{k}": v for k, v in snapshot(block["earlier"] / "adj").items()}
    stem = OUT_NAME[kind].rsplit(".", 1)[0] + "."
    return {k: v for k, v in snapshot(block["earlier"]).items() if k.startswith(stem)}


def _mid_run(block, kind, folder):
    """Start ``kind`` over its earlier outputs in ``folder``; return the run once it is mid-run: a temporary
    appeared (ortho, mosaic), or the tie points are matched and the solve is on (adjust: its files are written
    in a blink at the end)."""
    out = _earlier_copy(block, kind, folder)
    run = _Run(command(block, kind, out) + ["--overwrite"])
    if kind == "adjust":
        run.wait_until(lambda: any(ln.startswith("tie points:") for ln in run.lines))
    else:
        run.wait_until(lambda: temporaries_in(folder))
    return run, out


@pytest.mark.parametrize("kind", ["ortho", "mosaic", "adjust"])
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_mid_run(block, tmp_path, kind, signum):
    run, out = _mid_run(block, kind, tmp_path)
    run.proc.send_signal(signum)
    code, lines = run.finish()
    name = signal.Signals(signum).name
    assert code == 128 + signum, (code, lines)
    errors = [ln for ln in lines if ln.startswith("geoortho: error:")]
    assert errors == [lines[-1]] and f"by {name} (temporaries removed)" in errors[0], lines
    assert not any("Traceback" in ln for ln in lines), lines
    assert temporaries_in(tmp_path) == []
    after, earlier = snapshot(tmp_path), _earlier(block, kind)
    # adjust keeps the features it finished extracting (whole, atomically written cache entries a rerun reuses)
    added = {k: v for k, v in after.items() if k not in earlier}
    assert all(k.startswith("adj/.cache/features/") and k.endswith(".npz") for k in added), added
    for k in added:
        with np.load(tmp_path / k) as cached:
            assert len(cached.files) > 0
    assert {k: v for k, v in after.items() if k in earlier} == earlier  # the earlier outputs, byte for byte


@pytest.mark.parametrize("kind", ["ortho", "mosaic"])
def test_kill_9_then_rerun(block, tmp_path, kind):
    run, out = _mid_run(block, kind, tmp_path)
    run.proc.kill()
    run.finish()
    earlier = _earlier(block, kind)
    left = temporaries_in(tmp_path)
    assert left  # what kill -9 leaves: stale temporaries, the outputs untouched
    assert {k: v for k, v in snapshot(tmp_path).items() if MARKER not in k} == earlier
    r = cli("clean", tmp_path, "--dry-run")
    assert r.returncode == 0 and sorted(ln.split("/")[-1] for ln in r.stdout.splitlines()) == sorted(left)
    assert temporaries_in(tmp_path) == left
    r = cli(*command(block, kind, out), "--overwrite")
    assert r.returncode == 0, r.stderr
    assert temporaries_in(tmp_path) == []  # the rerun removed the stale temporaries of its outputs
    reads_whole(out)
    assert cli("clean", tmp_path).stdout == ""


def test_clean_removes_only_stale_temporaries(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".a.tif{MARKER}{dead.pid}-0123abcd.tif"
    live = tmp_path / f".b.tif{MARKER}{os.getpid()}-0123abcd.tif"
    (tmp_path / "sub").mkdir()
    deep = tmp_path / "sub" / f".c.json{MARKER}{dead.pid}-89abcdef.json"
    for p in (stale, live, deep):
        p.write_text("x")
    r = cli("clean", tmp_path)
    assert r.returncode == 0 and r.stdout.split() == ["removed", str(stale)]
    assert live.exists() and deep.exists()
    r = cli("clean", tmp_path, "-r")
    assert r.returncode == 0 and r.stdout.split() == ["removed", str(deep)]
    one_error_line(cli("clean", tmp_path / "absent"), 2, "absent")


def test_outputs_have_ordinary_permissions(block, tmp_path):
    def umask_027():
        os.umask(0o027)

    runs = [("ortho", tmp_path / "o.tif"), ("mosaic", tmp_path / "m.tif"), ("accuracy", tmp_path / "r.html"),
            ("rpc", tmp_path / "r.RPB"), ("footprints", tmp_path / "f.png")]
    for kind, out in runs:
        args = command(block, kind, out)
        if kind == "ortho":
            args = args[:args.index("--res")] + ["--res", "0.1"]  # the default COG
        r = subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, preexec_fn=umask_027)
        assert r.returncode == 0, (kind, r.stderr)
    r = subprocess.run(CLI + [str(a) for a in command(block, "adjust", tmp_path / "adj")], capture_output=True,
                       text=True, preexec_fn=umask_027)
    assert r.returncode == 0, r.stderr
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) >= 12
    modes = {str(p.relative_to(tmp_path)): oct(p.stat().st_mode & 0o777) for p in files}
    assert set(modes.values()) == {oct(0o640)}, modes
