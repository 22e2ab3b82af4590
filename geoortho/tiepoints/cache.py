"""A folder of image features keyed by the image's content and the detector's options.

``FeatureCache(folder)`` stores one ``<key>.npz`` per image (keypoint positions and descriptors), where the key is a
BLAKE2 hash of the pixel values (NaN mask included), the feature method, the keypoint budget, a format version and
the versions of geoortho and OpenCV that detected them. So a rerun, or a batch resumed after an interruption, reads
the features back instead of detecting them again, and a changed image, option or detector never reuses stale ones.
Files are written to a temporary name and renamed: two runs sharing the folder at once, or an interrupted write,
never leave a partial file under a key.

The key is the pixels, not the file: two images whose pixels are the same (a copy under another name, the same
pixels in another compression) share one entry, and that is right, because detection sees nothing but the pixels
and the options (not the path, the sensor model or the other images of the block). The same values in another
dtype are another key (the cheap, conservative choice; the CLI reads every image as float64, so it never arises there).

The CLI keeps the cache in ``OUTDIR/.cache/features`` (``geoortho adjust IMAGE... -o OUTDIR``).
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

from .features import Features

#: Bumped whenever detection or the file's layout changes between releases (a new geoortho or OpenCV version is a
#: miss by itself).
FORMAT_VERSION = 1


def _detector_versions() -> str:
    import cv2

    from .. import __version__

    return f"geoortho {__version__}|opencv {cv2.__version__}"


def image_key(image, *, method: str, max_features: int) -> str:
    """Hex key of an image's pixels (any dtype; NaN = no data), the detector options and the detector's versions."""
    a = np.ascontiguousarray(image)
    h = hashlib.blake2b(digest_size=20)
    h.update(f"v{FORMAT_VERSION}|{_detector_versions()}|{method}|{int(max_features)}|{a.dtype.str}|{a.shape}".encode())
    h.update(a.view(np.uint8).reshape(-1))
    return h.hexdigest()


class FeatureCache:
    """Features on disk, one ``.npz`` per key (see the module docstring).

    Attributes
    ----------
    folder : str
    hits, misses : int
        Reads that found a file, and those that did not (for reports and tests).
    """

    def __init__(self, folder):
        self.folder = os.fspath(folder)
        self.hits = 0
        self.misses = 0

    def path(self, key: str) -> str:
        return os.path.join(self.folder, f"{key}.npz")

    def load(self, key: str) -> Features | None:
        """The features stored under ``key``, or None (a missing or unreadable file is a miss)."""
        try:
            with np.load(self.path(key), allow_pickle=False) as z:
                f = Features(z["xy"].astype(np.float64), z["descriptors"], str(z["method"]))
        except (OSError, KeyError, ValueError):
            self.misses += 1
            return None
        self.hits += 1
        return f

    def save(self, key: str, features: Features) -> None:
        from ..atomic import atomic_output, ordinary_mode

        with atomic_output(self.path(key), mode=ordinary_mode()) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, xy=features.xy, descriptors=features.descriptors, method=np.array(features.method))
