"""geoortho's built-in RPC sensor plugin (rational polynomial cameras).

It registers the ``rpc`` sensor model for images with RPC tags (GeoTIFF, NITF, or a sidecar GDAL finds) and for RPC
files: ``.RPB``, ``_RPC.TXT`` (IKONOS, GeoEye, SkySat), ``KEY=VALUE`` text, Airbus DIMAP v2 XML, DigitalGlobe XML
(its RPB part) and rpcm / Sat-NeRF JSON. It also registers ``rpc_segments``: geoortho's segmented-RPC index
(``"format": "geoortho-segmented-rpc"``, one RPC per segment of rows, see :mod:`geoortho.rpc_segments`). It loads through the ``geoortho`` entry-point group, exactly as a
third-party plugin does.
"""

from __future__ import annotations

import os

import geoortho

from .model import RPCModel
from .readers import is_probably_raster, read_rpc, read_segmented_index, sniff_format
from .writers import write_rpc_sidecar, write_rpc_tags, write_segmented_rpc

__version__ = "0.2.0"
__all__ = ["RPCModel", "open_rpc", "open_segmented_rpc", "read_rpc", "segments_sidecar", "sniff", "sniff_format",
           "sniff_segmented", "write_rpc_sidecar", "write_rpc_tags", "write_segmented_rpc"]

#: An image ``NAME.EXT`` finds its segmented-RPC index in ``NAME.rpcseg.json`` (as a frame image its camera in
#: ``NAME.camera.json``), so ``geoortho ortho NAME.EXT`` reads the pixels and the index together.
SEGMENTS_SIDECAR_SUFFIX = ".rpcseg.json"


def sniff(path) -> bool:
    """True for rasters with RPC metadata and for RPC files of a supported format (never raises)."""
    return sniff_format(path) not in (None, "segmented_json")


def segments_sidecar(image_path) -> str:
    """The segmented-RPC index paired with an image: ``NAME.EXT`` -> ``NAME.rpcseg.json``."""
    return os.path.splitext(os.fspath(image_path))[0] + SEGMENTS_SIDECAR_SUFFIX


def sniff_segmented(path) -> bool:
    """True for a geoortho segmented-RPC index, valid or not, and for an image with a ``NAME.rpcseg.json`` index
    (never raises)."""
    try:
        p = os.fspath(path)
        if is_probably_raster(p):
            return os.path.isfile(segments_sidecar(p)) and sniff_format(segments_sidecar(p)) == "segmented_json"
        return sniff_format(p) == "segmented_json"
    except Exception:
        return False


def open_segmented_rpc(path, **options):
    """Read a segmented-RPC index (or an image's ``NAME.rpcseg.json``) as a
    :class:`geoortho.rpc_segments.SegmentedRPCModel`.

    ``options`` go to the model (``domain_margin``). Errors name the file and the field
    (``out.json: segments[3].rpc.LINE_OFF: missing RPC field``). Opened through an image, the model's ``source``
    is the image (where orthorectification reads the pixels).
    """
    from geoortho.rpc_segments import SegmentedRPCModel

    p = os.fspath(path)
    index = segments_sidecar(p) if is_probably_raster(p) else p
    model = SegmentedRPCModel.from_index(read_segmented_index(index), path=index, **options)
    model.source = p
    return model


def open_rpc(path, *, adjustment: str = "affine", **options) -> RPCModel:
    """Read an RPC model from a raster's RPC metadata or an RPC file (any format of :mod:`geoortho_rpc.readers`).

    Parameters
    ----------
    path : str or os.PathLike
    adjustment : {'none', 'shift', 'shift_drift', 'affine'}
        Bias-compensation parameter set (see :class:`RPCModel`).
    **options
        Passed to :class:`RPCModel` (``bias``, ``domain_margin``, ``width``, ``height``).
    """
    p = os.fspath(path)
    rpc, size = read_rpc(p)
    if size is not None:
        options.setdefault("width", size[0])
        options.setdefault("height", size[1])
    return RPCModel(rpc, adjustment=adjustment, source=p, **options)


@geoortho.hookimpl
def register_sensor_models(register):
    register("rpc", open_rpc, sniff=sniff, description="Rational polynomial camera (RPC00B)")
    register("rpc_segments", open_segmented_rpc, sniff=sniff_segmented,
             description="One RPC per along-track segment of rows (geoortho segmented-RPC index JSON)")
