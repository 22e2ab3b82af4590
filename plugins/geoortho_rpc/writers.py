"""Writing RPCs: GeoTIFF ``RPC`` tags (through rasterio) and text sidecars (``_RPC.TXT`` style or ``.RPB``).

Files are created atomically (:func:`geoortho.atomic.atomic_output`: a temporary file in the same directory, then
:func:`os.replace`), so a failure never leaves a half-written output.
"""

from __future__ import annotations

import os

import numpy as np

from dataclasses import replace as _replace

from geoortho.atomic import atomic_output, output_set, write_json
from geoortho.errors import InputFileError
from geoortho.rpc import RPC


def _rasterio_rpc(rpc: RPC):
    from rasterio.rpc import RPC as RioRPC

    return RioRPC(
        height_off=rpc.height_off, height_scale=rpc.height_scale, lat_off=rpc.lat_off, lat_scale=rpc.lat_scale,
        line_den_coeff=rpc.line_den.tolist(), line_num_coeff=rpc.line_num.tolist(), line_off=rpc.line_off,
        line_scale=rpc.line_scale, long_off=rpc.lon_off, long_scale=rpc.lon_scale,
        samp_den_coeff=rpc.samp_den.tolist(), samp_num_coeff=rpc.samp_num.tolist(), samp_off=rpc.samp_off,
        samp_scale=rpc.samp_scale, err_bias=rpc.err_bias, err_rand=rpc.err_rand)


def _check_folder(path: str) -> None:
    if not os.path.isdir(os.path.dirname(os.path.abspath(path))):
        raise InputFileError("the output directory does not exist", path=path)


def write_rpc_tags(path, rpc: RPC, *, size=None, replace: bool = False) -> str:
    """Write an RPC as GDAL ``RPC`` metadata (GeoTIFF RPC tags).

    Parameters
    ----------
    path : str or os.PathLike
        An existing raster is updated in place (its tags only). A new path is created atomically as a
        georeference-free, sparse (blockless, so a few kilobytes) one-band Byte GeoTIFF of ``size`` pixels.
    rpc : geoortho.rpc.RPC
    size : (int, int), optional
        ``(width, height)`` of a new file; defaults to twice the RPC's sample and line offsets.
    replace : bool
        Replace an existing file (atomically) with a new georeference-free TIFF instead of updating its tags.

    Returns
    -------
    str
        The path written.
    """
    import rasterio

    from geoortho.raster import ungeoreferenced_ok

    p = os.fspath(path)
    if os.path.exists(p) and not replace:
        try:
            with rasterio.open(p, "r+") as dst:
                dst.update_tags(ns="RPC", **_gdal_tags(rpc))
        except (rasterio.errors.RasterioError, TypeError) as exc:  # rasterio raises TypeError for an unknown format
            raise InputFileError(f"cannot update the RPC tags: not a raster GDAL can update "
                                 f"({' '.join(str(exc).split())})", path=p) from None
        return p
    if size is None:
        size = (max(1, int(round(2 * (rpc.samp_off + 0.5)))), max(1, int(round(2 * (rpc.line_off + 0.5)))))
    width, height = (int(v) for v in size)
    _check_folder(p)
    profile = dict(driver="GTiff", width=width, height=height, count=1, dtype="uint8", tiled=True,
                   blockxsize=256, blockysize=256, sparse_ok=True, compress="deflate")
    # The file is deliberately without a geotransform: its RPC is its georeference.
    with atomic_output(p, mkdir=False) as tmp, ungeoreferenced_ok():
        with rasterio.Env(CPL_LOG="OFF"), rasterio.open(tmp, "w", **profile) as dst:
            dst.rpcs = _rasterio_rpc(rpc)
            dst.update_tags(ns="RPC", **_gdal_tags(rpc))
    return p



def write_rpc_crop(src, dst, col0: int, row0: int, cols: int, rows: int) -> str:
    """Write a window of an RPC image as a GeoTIFF whose RPCs are the source's moved to the window's pixels.

    Parameters
    ----------
    src : str or os.PathLike
        A raster with RPCs (GDAL's ``RPC`` metadata).
    dst : str or os.PathLike
        The crop, written atomically: the window's pixels, every band, the source's data type and the RPCs with
        ``SAMP_OFF - col0`` and ``LINE_OFF - row0``, so a ground point is at ``(col - col0, row - row0)`` in the crop
        when it is at ``(col, row)`` in the source (GDAL's pixel convention in both).
    col0, row0 : int
        The window's first column and row in the source; ``cols`` x ``rows`` pixels.

    Returns
    -------
    str
        The path written.
    """
    import rasterio
    from rasterio.windows import Window

    from geoortho.raster import open_ungeoreferenced

    s = os.fspath(src)
    with open_ungeoreferenced(s) as ds:
        data = ds.read(window=Window(col0, row0, cols, rows))
        rpc = ds.rpcs
    if rpc is None:
        raise InputFileError("the image has no RPCs to crop with", path=s)
    rpc.samp_off -= col0
    rpc.line_off -= row0
    p = os.fspath(dst)
    _check_folder(p)
    with atomic_output(p, mkdir=False) as tmp:
        with rasterio.open(tmp, "w", rpcs=rpc, driver="GTiff", width=cols, height=rows, count=data.shape[0],
                           dtype=data.dtype.name) as out:
            out.write(data)
    return p

def _gdal_tags(rpc: RPC) -> dict:
    d = rpc.to_dict()
    if rpc.err_bias is None:
        d.pop("ERR_BIAS", None)
    if rpc.err_rand is None:
        d.pop("ERR_RAND", None)
    return d


def rpc_txt_text(rpc: RPC) -> str:
    """The RPC as ``_RPC.TXT`` lines (``KEY: value``, coefficients numbered 1 to 20), full float precision."""
    d = rpc.to_dict()
    lines = []
    for key in ("LINE_OFF", "SAMP_OFF", "LAT_OFF", "LONG_OFF", "HEIGHT_OFF", "LINE_SCALE", "SAMP_SCALE",
                "LAT_SCALE", "LONG_SCALE", "HEIGHT_SCALE"):
        lines.append(f"{key}: {d[key]}")
    for key in ("LINE_NUM_COEFF", "LINE_DEN_COEFF", "SAMP_NUM_COEFF", "SAMP_DEN_COEFF"):
        for i, v in enumerate(d[key].split(), 1):
            lines.append(f"{key}_{i}: {v}")
    return "\n".join(lines) + "\n"


def rpb_text(rpc: RPC) -> str:
    """The RPC as a DigitalGlobe ``.RPB`` file."""
    def lst(v):
        return "(\n" + ",\n".join(f"\t\t\t{float(x)!r}" for x in np.asarray(v)) + ")"

    bias = -1.0 if rpc.err_bias is None else rpc.err_bias
    rand = -1.0 if rpc.err_rand is None else rpc.err_rand
    return (
        'satId = "UNKNOWN";\nbandId = "P";\nSpecId = "RPC00B";\nBEGIN_GROUP = IMAGE\n'
        f"\terrBias = {bias!r};\n\terrRand = {rand!r};\n"
        f"\tlineOffset = {rpc.line_off!r};\n\tsampOffset = {rpc.samp_off!r};\n"
        f"\tlatOffset = {rpc.lat_off!r};\n\tlongOffset = {rpc.lon_off!r};\n\theightOffset = {rpc.height_off!r};\n"
        f"\tlineScale = {rpc.line_scale!r};\n\tsampScale = {rpc.samp_scale!r};\n"
        f"\tlatScale = {rpc.lat_scale!r};\n\tlongScale = {rpc.lon_scale!r};\n\theightScale = {rpc.height_scale!r};\n"
        f"\tlineNumCoef = {lst(rpc.line_num)};\n\tlineDenCoef = {lst(rpc.line_den)};\n"
        f"\tsampNumCoef = {lst(rpc.samp_num)};\n\tsampDenCoef = {lst(rpc.samp_den)};\n"
        "END_GROUP = IMAGE\nEND;\n"
    )


def write_rpc_sidecar(path, rpc: RPC) -> str:
    """Write an RPC text file atomically: ``.RPB`` format when ``path`` ends in ``.rpb``, else ``_RPC.TXT`` format.

    GDAL picks these up next to an image named ``<image>.RPB`` or ``<image>_RPC.TXT``.
    """
    p = os.fspath(path)
    text = rpb_text(rpc) if p.lower().endswith(".rpb") else rpc_txt_text(rpc)
    _check_folder(p)
    with atomic_output(p, mkdir=False) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
    return p


def write_segmented_rpc(path, model, *, rpb: bool = False, **extra) -> list[str]:
    """Write a :class:`geoortho_rpc.segments.SegmentedRPCModel` as its JSON index (atomically).

    Parameters
    ----------
    path : str or os.PathLike
        The index, conventionally ``OUT.json``.
    model : geoortho_rpc.segments.SegmentedRPCModel
    rpb : bool
        Also write one DigitalGlobe ``.RPB`` per segment next to the index, ``<OUT stem>.seg<k>.RPB``, with its line
        offset relative to the segment's first row (as DigitalGlobe's tiles: the RPB of an image cut from that
        row). The index names them (``"rpb"``). The index and its ``.RPB`` files replace earlier ones together, or
        none does (:func:`geoortho.atomic.output_set`).
    **extra
        Top-level provenance entries of the index (``source``, ``sensor``).

    Returns
    -------
    list of str
        The files written, the index last.
    """
    p = os.fspath(path)
    _check_folder(p)
    written = []
    names = None
    with output_set():
        if rpb:
            for k, seg in enumerate(model.segments):
                name = segment_rpb_paths(p, len(model.segments))[k]
                tile = _replace(seg.rpc, line_off=seg.rpc.line_off - seg.rows[0])
                written.append(write_rpc_sidecar(name, tile))
            names = [os.path.basename(n) for n in written]
        write_json(p, model.to_index(rpb_files=names, **extra))
    written.append(p)
    return written


def segment_rpb_paths(path, n_segments: int) -> list[str]:
    """The ``.RPB`` files :func:`write_segmented_rpc` writes beside the index ``path`` (``<stem>.seg<k>.RPB``)."""
    stem = os.path.splitext(os.fspath(path))[0]
    width = max(2, len(str(n_segments - 1)))
    return [f"{stem}.seg{k:0{width}d}.RPB" for k in range(n_segments)]
