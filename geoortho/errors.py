"""The tree of geoortho's errors and warnings.

Every failure that a user can cause (a missing file, a malformed model, a DEM that does not cover the area, an
undeclared vertical datum) raises a subclass of :class:`GeoorthoError`. The CLI turns these into one line on standard
error and exit code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class GeoorthoError(Exception):
    """Base of every error geoortho raises on purpose.

    Parameters
    ----------
    message : str
        What went wrong and what was expected.
    path : str or os.PathLike, optional
        The file the problem is in; it leads the one-line message.
    field : str, optional
        The field, tag or key in that file.
    """

    def __init__(self, message: str, *, path=None, field: str | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.field = field
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """The message as one line: ``path: field: message``."""
        parts = [p for p in (self.path, self.field) if p]
        text = " ".join(str(self.message).split())
        return ": ".join(parts + [text])


class InputFileError(GeoorthoError):
    """A file is missing, unreadable, or not of the kind expected."""


class SensorModelError(GeoorthoError):
    """A sensor model cannot be built or used."""


class ModelFormatError(SensorModelError):
    """A sensor model file is malformed: a field is missing or has a value out of range."""


class UnsupportedModelError(SensorModelError):
    """No plugin recognizes a file, or the file is of a kind no plugin supports."""


class AmbiguousModelError(SensorModelError):
    """More than one plugin recognizes a file and none was chosen."""


class DomainError(SensorModelError):
    """Points lie outside a model's validity domain (raised only when the caller asks for errors instead of NaN)."""


class ConvergenceError(SensorModelError):
    """An iterative solution did not converge."""


class OutputError(GeoorthoError):
    """An output cannot be written: a full disk, a read-only folder, an existing file without ``overwrite``, an
    output that is one of the inputs, a written file that does not read back."""


class CancelledError(BaseException):
    """A run was cancelled by a signal (SIGTERM; SIGINT raises :class:`KeyboardInterrupt`).

    A :class:`BaseException`, like :class:`KeyboardInterrupt`, so ``except Exception`` does not swallow it.
    """

    def __init__(self, signum: int):
        import signal

        self.signum = int(signum)
        super().__init__(f"cancelled by {signal.Signals(self.signum).name}")


class DEMError(GeoorthoError):
    """A DEM cannot be read or sampled."""


class DEMCoverageError(DEMError):
    """A DEM does not cover the points asked for, or has holes where heights are needed."""


class VerticalDatumError(DEMError):
    """A height's vertical reference is unknown, ambiguous, or cannot be converted."""


class CRSError(GeoorthoError):
    """A coordinate reference system is invalid or cannot be used."""


class PluginError(GeoorthoError):
    """A plugin is broken or misused."""


class ConfigError(GeoorthoError):
    """A configuration value is invalid."""


class GeoorthoWarning(UserWarning):
    """Base of geoortho's warnings."""


class FitWarning(GeoorthoWarning):
    """A fit is possible but poorly supported by its data (too few points, ill-conditioned)."""


class PluginWarning(GeoorthoWarning):
    """A plugin works but part of what it registered was not taken (a command named like a built-in one)."""
