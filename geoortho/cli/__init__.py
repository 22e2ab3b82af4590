"""The ``geoortho`` command line.

Each command lives in its own module ``geoortho/cli/cmd_<name>.py`` exposing ``command``; plugins add more through the
``register_commands`` hook. User errors (:class:`geoortho.errors.GeoorthoError`) end the program with one line on
standard error and exit code 2, without a traceback.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import click

from ..errors import GeoorthoError
from ..plugins import load_plugins


class _LazyGroup(click.Group):
    """A group whose built-in commands are imported only when used (``--help`` imports them all)."""

    def __init__(self, *args, lazy: dict[str, str], **kwargs):
        super().__init__(*args, **kwargs)
        self._lazy = lazy

    def list_commands(self, ctx):
        return sorted(set(self.commands) | set(self._lazy))

    def get_command(self, ctx, name):
        if name not in self.commands and name in self._lazy:
            module = importlib.import_module(self._lazy[name])
            self.add_command(module.command, name)
        return self.commands.get(name)


def _builtin_commands() -> dict[str, str]:
    """Command name -> module, for every ``cmd_<name>.py`` here (underscores in names become hyphens)."""
    return {info.name[4:].replace("_", "-"): f"{__name__}.{info.name}"
            for info in pkgutil.iter_modules(__path__) if info.name.startswith("cmd_")}


def build_cli(registry=None) -> click.Group:
    """The top-level command group, with built-in and plugin commands."""
    registry = registry or load_plugins()

    @click.group(cls=_LazyGroup, lazy=_builtin_commands(),
                 context_settings={"help_option_names": ["-h", "--help"]})
    @click.version_option(package_name="geoortho")
    @click.pass_context
    def cli(ctx):
        """geoortho: orthophotos and orthomosaics from aerial, drone and satellite images."""
        ctx.obj = registry

    for impl in registry.pm.hook.register_commands.get_hookimpls():
        try:
            impl.function(cli=cli)
        except Exception as exc:  # a plugin's broken command must not take the CLI down
            for p in registry.plugins:
                if p.name == registry.pm.get_name(impl.plugin):
                    p.error = f"register_commands: {type(exc).__name__}: {exc}"
    return cli


def fail(message: str, code: int = 2):
    """Print one error line and exit."""
    click.echo(f"geoortho: error: {message}", err=True)
    sys.exit(code)


def script_main():
    """The ``geoortho`` console script: :func:`main`, then a fast exit.

    Every output is closed and renamed by the time a command returns, so the interpreter's teardown (freeing every
    module and object, 50-90 ms after a large ortho) is skipped: atexit handlers run, the standard streams are
    flushed, and the process ends with ``os._exit``. In-process callers use :func:`main`.
    """
    import atexit
    import os

    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say
            pass
    os._exit(code)


def main(argv=None):
    """Entry point of the ``geoortho`` script (see :func:`script_main`)."""
    import rasterio.errors

    try:
        cli = build_cli()
        rv = cli.main(args=argv, prog_name="geoortho", standalone_mode=False)
    except GeoorthoError as exc:
        fail(exc.one_line())
    except rasterio.errors.RasterioError as exc:
        fail(" ".join(str(exc).split()))
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        fail("aborted", 1)
    except KeyboardInterrupt:
        fail("interrupted", 130)
    except BrokenPipeError:
        sys.exit(0)
    sys.exit(rv if isinstance(rv, int) else 0)
