"""Loading plugins: ``load_plugins()`` builds a fresh registry every time (there is no module-global manager).

Plugins come from the ``geoortho`` entry-point group (the built-in sensor plugins load this way too), from the
``GEOORTHO_PLUGINS`` environment variable (comma-separated module names, for plugins that are importable but not
installed), and from the ``extra`` argument. ``GEOORTHO_DISABLE_PLUGINS`` (comma-separated plugin names, or ``all``
for every entry-point plugin) disables plugins. A plugin that fails to import or register is recorded with its error
and reported by ``geoortho plugins``; it does not stop the others.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import os
import traceback
from dataclasses import dataclass, field
from typing import Callable

import pluggy

from . import hookspecs
from .errors import AmbiguousModelError, InputFileError, PluginError, UnsupportedModelError

ENTRY_POINT_GROUP = "geoortho"
ENV_DISABLE = "GEOORTHO_DISABLE_PLUGINS"
ENV_EXTRA = "GEOORTHO_PLUGINS"


@dataclass(frozen=True)
class SensorModelKind:
    """A registered kind of sensor model."""

    name: str
    factory: Callable
    sniff: Callable
    plugin: str
    description: str = ""


@dataclass
class PluginInfo:
    """What ``geoortho plugins`` shows about one plugin."""

    name: str
    module: str
    origin: str
    version: str | None = None
    sensor_models: list[str] = field(default_factory=list)
    error: str | None = None
    disabled: bool = False

    @property
    def ok(self) -> bool:
        return self.error is None and not self.disabled


class Registry:
    """Plugins and what they registered. Build one with :func:`load_plugins`."""

    def __init__(self):
        self.pm = pluggy.PluginManager("geoortho")
        self.pm.add_hookspecs(hookspecs)
        self.plugins: list[PluginInfo] = []
        self.sensor_models: dict[str, SensorModelKind] = {}

    # -- queries ---------------------------------------------------------------------------------------------------

    def broken(self) -> list[PluginInfo]:
        return [p for p in self.plugins if p.error is not None]

    def sensor_kind(self, name: str) -> SensorModelKind:
        try:
            return self.sensor_models[name]
        except KeyError:
            known = ", ".join(sorted(self.sensor_models)) or "none"
            raise UnsupportedModelError(f"no sensor model named {name!r} (registered: {known})") from None

    def sniff(self, path) -> list[str]:
        """Names of the sensor-model kinds whose sniffer recognizes ``path``."""
        found = []
        for kind in self.sensor_models.values():
            try:
                if kind.sniff(path):
                    found.append(kind.name)
            except Exception:  # a sniffer must not raise; one that does simply does not recognize the file
                continue
        return found

    def open_sensor(self, path, *, sensor: str | None = None, **options):
        """Open a sensor model from a file, choosing the plugin by sniffing (or by ``sensor`` name)."""
        p = os.fspath(path)
        if not os.path.exists(p):
            raise InputFileError("file not found", path=p)
        if sensor is not None:
            return self.sensor_kind(sensor).factory(p, **options)
        names = self.sniff(p)
        if not names:
            known = ", ".join(sorted(self.sensor_models)) or "none"
            raise UnsupportedModelError(f"no sensor plugin recognizes this file (registered: {known})", path=p)
        if len(names) > 1:
            raise AmbiguousModelError(
                f"several sensor models recognize this file ({', '.join(names)}); choose one with --sensor NAME",
                path=p,
            )
        return self.sensor_models[names[0]].factory(p, **options)

    # -- loading ---------------------------------------------------------------------------------------------------

    def _add_module(self, name: str, module_name: str, origin: str, version: str | None, obj=None):
        info = PluginInfo(name=name, module=module_name, origin=origin, version=version)
        self.plugins.append(info)
        try:
            module = obj if obj is not None else importlib.import_module(module_name)
            if version is None:
                info.version = getattr(module, "__version__", None)
            self.pm.register(module, name=name)
        except Exception as exc:
            info.error = _describe(exc)
            return
        self._register_sensors(info, module)

    def _register_sensors(self, info: PluginInfo, module):
        impls = [i for i in self.pm.hook.register_sensor_models.get_hookimpls() if i.plugin is module]
        added: list[SensorModelKind] = []

        def register(name, factory, *, sniff, description=""):
            if not isinstance(name, str) or not name:
                raise PluginError(f"sensor model name must be a non-empty string, got {name!r}")
            if name in self.sensor_models or any(k.name == name for k in added):
                raise PluginError(f"sensor model {name!r} is already registered")
            if not callable(factory) or not callable(sniff):
                raise PluginError(f"sensor model {name!r}: factory and sniff must be callables")
            added.append(SensorModelKind(name, factory, sniff, info.name, description))

        try:
            for impl in impls:
                impl.function(register=register)
        except Exception as exc:
            info.error = _describe(exc)
            self.pm.unregister(module)
            return
        for kind in added:
            self.sensor_models[kind.name] = kind
            info.sensor_models.append(kind.name)


def file_head(path, size: int = 4096, *, suffixes: tuple[str, ...] = ()) -> bytes | None:
    """The first ``size`` bytes of a regular file, for a plugin's ``sniff``; None when there is none to read.

    None when ``path`` is not a regular file, cannot be read, or (with ``suffixes``) does not end in one of them
    (case-insensitive). Never raises, as a sniff function must not.
    """
    try:
        p = os.fspath(path)
        if suffixes and not p.lower().endswith(tuple(x.lower() for x in suffixes)):
            return None
        if not os.path.isfile(p):
            return None
        with open(p, "rb") as f:
            return f.read(size)
    except (OSError, TypeError, ValueError):
        return None


def _describe(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" ({tb[-1].filename}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _split(value: str | None) -> list[str]:
    return [v.strip() for v in (value or "").split(",") if v.strip()]


def load_plugins(*, extra=(), disable=None, entry_points: bool = True) -> Registry:
    """Build a registry of plugins.

    Parameters
    ----------
    extra : iterable
        More plugins: module names, or module objects (as a test registers a plugin it defines).
    disable : iterable of str, optional
        Plugin names to skip; defaults to ``GEOORTHO_DISABLE_PLUGINS`` (``all`` disables every entry-point plugin).
    entry_points : bool
        Load the ``geoortho`` entry-point group.
    """
    reg = Registry()
    disabled = set(_split(os.environ.get(ENV_DISABLE))) if disable is None else set(disable)
    if entry_points:
        for ep in sorted(md.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = getattr(ep, "dist", None)
            version = dist.version if dist is not None else None
            origin = f"entry point {ep.value!r}" + (f" of {dist.metadata['Name']}" if dist is not None else "")
            if ep.name in disabled or "all" in disabled:
                reg.plugins.append(PluginInfo(ep.name, ep.value, origin, version, disabled=True))
                continue
            reg._add_module(ep.name, ep.value, origin, version)
    for item in list(_split(os.environ.get(ENV_EXTRA))) + list(extra):
        if isinstance(item, str):
            if item in disabled:
                reg.plugins.append(PluginInfo(item, item, f"{ENV_EXTRA} or extra", None, disabled=True))
                continue
            reg._add_module(item, item, f"{ENV_EXTRA} or extra", None)
        else:
            name = getattr(item, "__name__", repr(item))
            reg._add_module(name, name, "registered in process", getattr(item, "__version__", None), obj=item)
    return reg


def open_sensor(path, *, sensor: str | None = None, registry: Registry | None = None, **options):
    """Open a sensor model from a file with the plugin that recognizes it (see :meth:`Registry.open_sensor`)."""
    return (registry or load_plugins()).open_sensor(path, sensor=sensor, **options)
