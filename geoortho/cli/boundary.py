"""The one place where a command's failures become a one-line message and an exit code.

=====  ==================================================================================================
code   when
=====  ==================================================================================================
0      success
1      a check the command makes failed (``accuracy``: a class not met; ``demo``: figures off their marks),
       or an internal error (a bug: the line says so; ``--debug`` shows the traceback)
2      bad input or an output that cannot be written (:class:`~geoortho.errors.GeoorthoError`, ``OSError``,
       GDAL errors): ``geoortho: error: PATH: reason``; click's usage errors
130    interrupted (SIGINT, Ctrl-C), after the temporaries are removed
143    terminated (SIGTERM), after the temporaries are removed
=====  ==================================================================================================

Warnings (numpy's ``RuntimeWarning`` included) and Python log records are held back while a command runs: shown
as ``geoortho: warning: ...`` lines after a success, dropped after an error so the error line stands alone.
``--debug`` (anywhere on the command line) or ``GEOORTHO_DEBUG=1`` shows tracebacks and everything held back.
Commands never catch and print errors themselves: they raise.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import traceback
import warnings

import click

from .. import temporaries
from ..errors import CancelledError, GeoorthoError

#: Seconds the main thread has to unwind after SIGINT/SIGTERM before the watchdog removes the temporaries and exits
#: (the main thread may be inside a long GDAL call, where Python cannot raise).
GRACE_S = 3.0
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def debug_enabled(argv: list) -> bool:
    """Whether tracebacks are asked for; removes ``--debug`` from ``argv`` (it may stand anywhere)."""
    found = "--debug" in argv
    while "--debug" in argv:
        argv.remove("--debug")
    return found or os.environ.get("GEOORTHO_DEBUG", "").strip().lower() not in ("", "0", "false", "no")


def _one_line(text) -> str:
    return temporaries.shown(" ".join(str(text).split()))


def describe(exc: BaseException) -> str:
    """The one-line message of an error (path first, then the reason)."""
    if isinstance(exc, GeoorthoError):
        return _one_line(exc.one_line())
    text = _one_line(exc)
    if "previous exception" in text and (exc.__cause__ or exc.__context__):  # rasterio's "Write failed. See ..."
        text = f"{text.split('.')[0]}: {_one_line(exc.__cause__ or exc.__context__)}"
    if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:
        name = temporaries.output_for(exc.filename) or os.fspath(exc.filename)
        if exc.filename2 is not None:
            name = f"{name} -> {temporaries.output_for(exc.filename2) or os.fspath(exc.filename2)}"
        return _one_line(f"{name}: {exc.strerror}")
    return text


def outcome(exc: BaseException) -> tuple[int, str | None]:
    """Exit code and error line for an exception leaving a command."""
    import rasterio._err
    import rasterio.errors

    if isinstance(exc, CancelledError):
        what = "interrupted" if exc.signum == signal.SIGINT else "cancelled"
        return 128 + exc.signum, f"{what} by {signal.Signals(exc.signum).name} (temporaries removed)"
    if isinstance(exc, KeyboardInterrupt):
        return 130, "interrupted (SIGINT; temporaries removed)"
    if isinstance(exc, BrokenPipeError):
        return 0, None
    if isinstance(exc, (GeoorthoError, OSError, rasterio.errors.RasterioError, rasterio._err.CPLE_BaseError)):
        return 2, describe(exc)
    if isinstance(exc, MemoryError):
        return 2, f"out of memory ({describe(exc) or 'MemoryError'})"
    return 1, f"internal error: {type(exc).__name__}: {describe(exc)} (a bug: rerun with --debug and report it)"


class _Held(logging.Handler):
    """Log records held back until the command ends."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)


@contextlib.contextmanager
def held_messages(debug: bool):
    """Hold warnings and log records (see the module docstring); yields a function that prints them."""
    held = _Held()
    root = logging.getLogger()
    root.addHandler(held)
    try:
        with warnings.catch_warnings(record=True) as caught:  # keeps the filters; only showing is deferred
            def show():
                seen = set()
                for w in caught:
                    line = f"{w.category.__name__}: {w.message}" if debug else _one_line(w.message)
                    if line not in seen:
                        seen.add(line)
                        click.echo(f"geoortho: warning: {line}", err=True)
                for r in held.records:
                    click.echo(f"geoortho: warning: {_one_line(r.getMessage())}", err=True)
            yield show
    finally:
        root.removeHandler(held)


class _Watchdog:
    """SIGINT/SIGTERM: raise in the main thread; if it has not unwound within :data:`GRACE_S`, clean up and exit."""

    def __init__(self):
        self.done = threading.Event()
        self.fired = None

    def handler(self, signum, frame):
        if self.fired is not None:
            return  # a second signal while unwinding: the first one's cleanup goes on
        self.fired = signum
        threading.Thread(target=self._deadline, args=(signum,), daemon=True, name="geoortho-cancel").start()
        raise CancelledError(signum)  # not KeyboardInterrupt: click would turn that into "Aborted!"

    def _deadline(self, signum):
        if not self.done.wait(GRACE_S):
            temporaries.remove_live()
            try:
                sys.stderr.write(f"geoortho: error: cancelled by {signal.Signals(signum).name} "
                                 "(temporaries removed)\n")
                sys.stderr.flush()
            finally:
                os._exit(128 + signum)


@contextlib.contextmanager
def signal_handlers():
    """SIGINT and SIGTERM cancel the command (from the main thread only; elsewhere nothing is installed).

    A signal the process was started ignoring (``nohup``, a background job of a script) stays ignored.
    """
    if threading.current_thread() is not threading.main_thread():
        yield None
        return
    dog = _Watchdog()
    old = {s: signal.signal(s, dog.handler) for s in _SIGNALS if signal.getsignal(s) is not signal.SIG_IGN}
    try:
        yield dog
    finally:
        dog.done.set()
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def c_stderr_held(enabled: bool):
    """Hold what C libraries (libtiff, GDAL) write straight to file descriptor 2; Python's own stderr still shows.

    Yields a function returning the held text. For the console script only (it swaps ``sys.stderr``).
    """
    import tempfile

    if not enabled:
        yield lambda: ""
        return
    try:
        sys.stderr.flush()
        held = tempfile.TemporaryFile()
        saved = os.dup(2)
        os.dup2(held.fileno(), 2)
        python_err = sys.stderr
        sys.stderr = os.fdopen(os.dup(saved), "w", buffering=1, errors="backslashreplace")
    except OSError:  # no temporary folder: C libraries' lines go out as they come
        yield lambda: ""
        return

    def text():
        held.seek(0)
        return held.read().decode("utf-8", "replace")

    try:
        yield text
    finally:
        try:
            sys.stderr.flush()
        finally:
            sys.stderr.close()
            sys.stderr = python_err
            os.dup2(saved, 2)
            os.close(saved)


def run(invoke, *, debug: bool) -> int:
    """Run ``invoke()`` (returns an exit code) inside the boundary; returns the exit code."""
    with signal_handlers() as dog, held_messages(debug) as show:
        try:
            code = invoke()
        except SystemExit as exc:  # a command's own exit code (demo: 1 when a figure misses its mark)
            code = exc.code
        except BaseException as exc:  # noqa: BLE001 - this is the boundary
            temporaries.remove_live()
            # once a signal fired, whatever unwinding from it raised is its outcome: raised at any bytecode, the
            # cancellation can leave a lock half-released (threading's Condition.wait re-acquiring: "RuntimeError:
            # release unlocked lock"), an error about the interruption, not a bug
            fired = getattr(dog, "fired", None)
            code, line = outcome(exc if fired is None or isinstance(exc, CancelledError) else CancelledError(fired))
            if debug:
                show()
                traceback.print_exception(exc, file=sys.stderr)
            if line:
                click.echo(f"geoortho: error: {line}", err=True)
            return code
        show()
        if code is None:
            return 0
        if not isinstance(code, int):
            click.echo(code, err=True)
            return 1
        return code
