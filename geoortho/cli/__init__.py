"""The ``geoortho`` command line.

Each command lives in its own module ``geoortho/cli/cmd_<name>.py`` exposing ``command``, imported only when that
command runs (``geoortho --help`` imports them all); plugins add more through the ``register_commands`` hook, loaded
only when a command needs the registry or a name is not built in. A command name belongs to whoever takes it first:
the built-in commands, then the plugins in the order they load; a plugin command named like one already there is not
added (:class:`~geoortho.errors.PluginWarning`, and ``geoortho plugins`` shows it), so ``geoortho mosaic`` always
runs the built-in, whether or not the plugins were loaded (as GDAL keeps its built-in drivers over plugins of the same
name). Errors end the program with one line on standard error and the exit codes of
:mod:`geoortho.cli.boundary` (2 for bad input and unwritable outputs, 130/143 for SIGINT/SIGTERM), without a
traceback unless ``--debug`` (or ``GEOORTHO_DEBUG=1``) is given.
"""

from __future__ import annotations

import importlib
import os
import sys

import click

from .. import __version__


class _LazyGroup(click.Group):
    """A group whose built-in commands are imported only when used (``--help`` imports them all), and whose
    plugins (with a :class:`_DeferredRegistry`) load when a command asks for them or a name is not built in.

    ``add_command`` (what a plugin's ``register_commands`` calls, directly or through ``@cli.command``) refuses a
    name a built-in command or an earlier plugin holds: the name is appended to ``refused`` and the group is left as
    it was (the registry reports it: :meth:`geoortho.plugins.Registry.add_commands`).
    """

    def __init__(self, *args, lazy: dict[str, str], deferred=None, **kwargs):
        super().__init__(*args, **kwargs)
        self._lazy = lazy
        self._deferred = deferred
        self.refused: list[str] = []

    def add_command(self, cmd, name=None):
        name = name or cmd.name
        if name in self._lazy or name in self.commands:
            self.refused.append(name)
            return
        super().add_command(cmd, name)

    def list_commands(self, ctx):
        if self._deferred is not None:
            self._deferred.get()
        return sorted(set(self.commands) | set(self._lazy))

    def get_command(self, ctx, name):
        if name not in self.commands and name in self._lazy:
            module = importlib.import_module(self._lazy[name])
            super().add_command(module.command, name)
        elif name not in self.commands and self._deferred is not None:
            self._deferred.get()
        return self.commands.get(name)


class _DeferredRegistry:
    """The plugin registry, loaded (and the plugins' commands added to ``group``) on first use: a built-in command
    that never asks for it, such as ``mosaic`` without ``--model``, starts without importing any plugin."""

    def __init__(self):
        self._registry = None
        self.group = None

    def get(self):
        if self._registry is None:
            from ..plugins import load_plugins  # pluggy and the entry-point scan only now

            self._registry = load_plugins()
            if self.group is not None:
                self._registry.add_commands(self.group)
        return self._registry

    def __getattr__(self, name):
        if name.startswith("__") or name in ("_registry", "group"):  # copy/pickle probes, a half-built proxy
            raise AttributeError(name)
        return getattr(self.get(), name)


def _builtin_commands() -> dict[str, str]:
    """Command name -> module, for every ``cmd_<name>.py`` here (underscores in names become hyphens)."""
    names = {n[:-3] for d in __path__ for n in os.listdir(d) if n.startswith("cmd_") and n.endswith(".py")}
    return {n[4:].replace("_", "-"): f"{__name__}.{n}" for n in names}


def build_cli(registry=None) -> click.Group:
    """The top-level command group, with built-in and plugin commands (without ``registry``, the plugins load when
    first needed: :class:`_DeferredRegistry`)."""
    deferred = _DeferredRegistry() if registry is None else None
    registry = deferred if registry is None else registry

    @click.group(cls=_LazyGroup, lazy=_builtin_commands(), deferred=deferred,
                 context_settings={"help_option_names": ["-h", "--help"]})
    @click.version_option(__version__, package_name="geoortho")  # not importlib.metadata's (20 ms): tested equal
    @click.option("--debug", is_flag=True, expose_value=False,
                  help="Show tracebacks and held-back warnings (also GEOORTHO_DEBUG=1; may stand anywhere).")
    @click.pass_context
    def cli(ctx):
        """geoortho: orthophotos and orthomosaics from aerial, drone and satellite images.

        Exit codes: 0 success, 1 a check failed, 2 bad input or an output that cannot be written, 130 SIGINT,
        143 SIGTERM. Outputs are written to temporaries and verified before they replace anything.
        """
        ctx.obj = registry

    if deferred is None:
        registry.add_commands(cli)  # plugins' commands (register_commands), each plugin on its own
    else:
        deferred.group = cli
    return cli


def fail(message: str, code: int = 2):
    """Print one error line and exit (for callers outside a command; commands raise instead)."""
    click.echo(f"geoortho: error: {message}", err=True)
    sys.exit(code)


def script_main():
    """The ``geoortho`` console script: :func:`main`, then a fast exit.

    What C libraries write straight to the standard error (libtiff's "No space left on device" lines) is held
    back and shown only after a success (or with ``--debug``), so an error stays one line. Every output is closed
    and renamed by the time a command returns, so the interpreter's teardown (freeing every module and object,
    50-90 ms after a large ortho) is skipped: atexit handlers run, the standard streams are flushed, and the process
    ends with ``os._exit``. In-process callers use :func:`main`.
    """
    import atexit
    import os

    from .. import temporaries
    from .boundary import c_stderr_held, debug_enabled

    argv = sys.argv[1:]
    debug = debug_enabled(argv)
    with c_stderr_held(not debug) as held:
        code = _run(argv, debug)
        if code in (0, 1) and held():
            sys.stderr.write(held())
    temporaries.remove_live()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say
            pass
    os._exit(code)


def _invoke(argv) -> int:
    try:
        rv = build_cli().main(args=argv, prog_name="geoortho", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Abort as exc:
        if isinstance(exc.__context__, KeyboardInterrupt):  # Ctrl-C before our handler was in place
            raise exc.__context__ from None
        click.echo("geoortho: error: aborted", err=True)
        return 1
    return rv if isinstance(rv, int) else 0


def _run(argv, debug: bool) -> int:
    from .boundary import run

    return run(lambda: _invoke(argv), debug=debug)


def main(argv=None):
    """Entry point of the ``geoortho`` command (see :func:`script_main` and :mod:`geoortho.cli.boundary`): runs
    the command and exits with its code (0, 1, 2, 130 or 143)."""
    from .boundary import debug_enabled

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = debug_enabled(argv)
    sys.exit(_run(argv, debug))
