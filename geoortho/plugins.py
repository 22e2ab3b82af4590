"""Loading plugins: ``load_plugins()`` builds a fresh registry every time (there is no module-global manager).

Plugins come from the ``geoortho`` entry-point group (the built-in sensor plugins load this way too; an entry point
names a module, ``pkg.mod``, or any object, ``pkg.mod:obj``, and is loaded with ``EntryPoint.load()``), from the
``GEOORTHO_PLUGINS`` environment variable (comma-separated module names, for plugins that are importable but not
installed), and from the ``extra`` argument. ``GEOORTHO_DISABLE_PLUGINS`` (comma-separated plugin names, or ``all``
for every entry-point plugin) disables plugins. A plugin that fails to import or register, that defines a decorated
function which is not a geoortho hook (a misspelling), or that implements no hook at all, is recorded with its error
and reported by ``geoortho plugins``; it does not stop the others.

Every hook is called through pluggy (``pm.hook.<name>``; per plugin through ``pm.subset_hook_caller`` where one
plugin's failure must not hide the others'), and ``pm.check_pending()`` validates the registry once loaded.
"""

from __future__ import annotations

import importlib
import importlib.metadata as md
import json
import os
import sys
import traceback
import warnings
from dataclasses import dataclass, field
from typing import Callable

import pluggy

from . import hookspecs
from .errors import AmbiguousModelError, InputFileError, PluginError, PluginWarning, UnsupportedModelError

ENTRY_POINT_GROUP = "geoortho"
ENV_DISABLE = "GEOORTHO_DISABLE_PLUGINS"
ENV_EXTRA = "GEOORTHO_PLUGINS"
#: The names of the hooks a plugin may implement (see :mod:`geoortho.hookspecs`).
HOOKS = tuple(sorted(n for n, f in vars(hookspecs).items() if callable(f) and hasattr(f, "geoortho_spec")))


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
    hooks: list[str] = field(default_factory=list)
    error: str | None = None
    disabled: bool = False
    #: What the plugin registered that was not taken, in words (a command named like a built-in or an earlier
    #: plugin's command); the plugin itself works.
    warnings: list[str] = field(default_factory=list)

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

    def model_files(self, image) -> list[str]:
        """The files beside ``image`` that plugins say hold its model (the ``model_files`` hook), existing ones."""
        p = os.fspath(image)
        out: list[str] = []
        for found in self.pm.hook.model_files(image=p):
            for f in found or ():
                f = os.fspath(f)
                if f not in out and os.path.normpath(f) != os.path.normpath(p) and os.path.isfile(f):
                    out.append(f)
        return out

    def open_sensor(self, path, *, sensor: str | None = None, **options):
        """Open a sensor model from a file, choosing the plugin by sniffing (or by ``sensor`` name).

        A file that a plugin names as the model of ``path`` (the ``model_files`` hook, e.g. ``NAME.camera.json``
        beside ``NAME.tif``) is opened in preference to ``path`` itself, and the model's ``source`` (where its pixels
        are) stays ``path``. With ``sensor``, only such files of that kind count, else ``path`` is opened with it.
        """
        p = os.fspath(path)
        if not os.path.exists(p):
            raise InputFileError("file not found", path=p)
        found = [(f, self.sniff(f)) for f in self.model_files(p)]
        found = [(f, names) for f, names in found if names and (sensor is None or sensor in names)]
        if len(found) > 1:
            raise AmbiguousModelError(
                f"several model files beside this image ({', '.join(os.path.basename(f) for f, _ in found)}); "
                "choose one with --model FILE or --sensor NAME", path=p)
        if found:
            model = self.open_model_file(found[0][0], sensor=sensor, **options)
            model.source = p
            return model
        return self.open_model_file(p, sensor=sensor, **options)

    def open_model_file(self, path, *, sensor: str | None = None, **options):
        """Open ``path`` itself as a model file (no sidecar discovery): by sniffing, or with ``sensor``."""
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

    def open_for_image(self, image, *, model=None, sensor: str | None = None, **options):
        """The model of ``image``: from ``model`` (a model file kept apart from the pixels) when given, else as
        :meth:`open_sensor` finds it. The model's ``source`` is ``image`` (its pixels)."""
        if model is None:
            return self.open_sensor(image, sensor=sensor, **options)
        m = self.open_model_file(model, sensor=sensor, **options)
        m.source = os.fspath(image)
        return m

    def write_model(self, model, stem, *, image=None, options=None) -> list[str]:
        """Write ``model`` in its plugin's format (the ``write_sensor_model`` hook) to files named ``stem...``.

        Returns the paths written, the model file first. A model no plugin writes gets ``stem.parameters.json`` (its
        description and parameter values; not a model file any plugin opens).
        """
        stem = os.fspath(stem)
        written = self.pm.hook.write_sensor_model(model=model, stem=stem, image=None if image is None else
                                                  os.fspath(image), options=dict(options or {}))
        if written is None:
            return [_write_parameters(model, stem + ".parameters.json")]
        if isinstance(written, (str, os.PathLike)) or not all(isinstance(w, (str, os.PathLike)) for w in written):
            raise PluginError(f"write_sensor_model must return a list of paths, got {written!r}")
        return [os.fspath(w) for w in written]

    def model_from(self, description: dict):
        """A sensor model built by a plugin from a plugin-neutral description (the ``sensor_model_from`` hook)."""
        model = self.pm.hook.sensor_model_from(description=description)
        if model is None:
            raise UnsupportedModelError(f"no plugin builds a sensor model from a {description.get('type')!r} "
                                        "description")
        return model

    def add_commands(self, cli) -> None:
        """Let every plugin add its commands to ``cli`` (``register_commands``); a failing plugin is marked broken.

        A command name belongs to whoever takes it first (``geoortho``'s group refuses the others and lists them in
        its ``refused``): a plugin's command named like a built-in or an earlier plugin's is not added, the plugin
        gets a note in :attr:`PluginInfo.warnings` and a :class:`~geoortho.errors.PluginWarning` is issued.
        """
        refused = getattr(cli, "refused", None)
        for info, plugin in self._loaded():
            before = len(refused) if refused is not None else 0
            try:
                self._only(plugin, "register_commands")(cli=cli)
            except Exception as exc:  # a plugin's broken command must not take the CLI down
                info.error = f"register_commands: {_describe(exc)}"
            for name in (refused or [])[before:]:
                note = (f"command {name!r} not added: the name is taken by a built-in command or an earlier plugin "
                        "(rename the plugin's command)")
                info.warnings.append(note)
                warnings.warn(f"plugin {info.name}: {note}", PluginWarning, stacklevel=2)

    # -- loading ---------------------------------------------------------------------------------------------------

    def _loaded(self):
        for info in self.plugins:
            plugin = self.pm.get_plugin(info.name)
            if plugin is not None and info.error is None:
                yield info, plugin

    def _only(self, plugin, hook: str):
        """A caller of ``hook`` that calls only ``plugin``'s implementation."""
        others = [p for p in self.pm.get_plugins() if p is not plugin]
        return self.pm.subset_hook_caller(hook, remove_plugins=others)

    def _add(self, name: str, label: str, origin: str, version: str | None, load: Callable):
        info = PluginInfo(name=name, module=label, origin=origin, version=version)
        self.plugins.append(info)
        try:
            plugin = load()
            if version is None:
                info.version = _version_of(plugin)
            self.pm.register(plugin, name=name)
        except Exception as exc:
            info.error = _describe(exc)
            return
        problem = self._check_hooks(info, plugin)
        if problem is None:
            problem = self._register_sensors(info, plugin)
        if problem is not None:
            info.error = problem
            self.pm.unregister(plugin)

    def _check_hooks(self, info: PluginInfo, plugin) -> str | None:
        callers = self.pm.get_hookcallers(plugin) or []
        unknown = sorted(c.name for c in callers if not c.has_spec())
        info.hooks = sorted(c.name for c in callers if c.has_spec())
        if unknown:
            return (f"PluginError: defines {', '.join(unknown)}, which is not a geoortho hook "
                    f"(hooks: {', '.join(HOOKS)})")
        if not info.hooks:
            return (f"PluginError: implements no geoortho hook (decorate functions named {', '.join(HOOKS)} "
                    "with @geoortho.hookimpl)")
        return None

    def _register_sensors(self, info: PluginInfo, plugin) -> str | None:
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
            self._only(plugin, "register_sensor_models")(register=register)
        except Exception as exc:
            return _describe(exc)
        for kind in added:
            self.sensor_models[kind.name] = kind
            info.sensor_models.append(kind.name)
        return None


def _write_parameters(model, path) -> str:
    from .atomic import atomic_output

    obj = {"model": model.describe(), "parameters": {p.name: p.value for p in model.parameters()}}
    with atomic_output(path, mkdir=False) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(obj, f, indent=1, default=str)
            f.write("\n")
    return path


def _version_of(plugin) -> str | None:
    """A plugin's ``__version__``, or its module's when the plugin is an object (``pkg.mod:obj``)."""
    v = getattr(plugin, "__version__", None)
    if v is None:
        v = getattr(sys.modules.get(getattr(plugin, "__module__", None) or ""), "__version__", None)
    return v if isinstance(v, str) else None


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
        More plugins: module names, or objects (a module a test defines, an instance with hook methods).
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
            reg._add(ep.name, ep.value, origin, version, ep.load)
    for item in list(_split(os.environ.get(ENV_EXTRA))) + list(extra):
        if isinstance(item, str):
            if item in disabled:
                reg.plugins.append(PluginInfo(item, item, f"{ENV_EXTRA} or extra", None, disabled=True))
                continue
            reg._add(item, item, f"{ENV_EXTRA} or extra", None, lambda item=item: importlib.import_module(item))
        else:
            name = getattr(item, "__name__", None) or type(item).__name__
            reg._add(name, name, "registered in process", getattr(item, "__version__", None),
                     lambda item=item: item)
    reg.pm.check_pending()  # every remaining implementation has a spec (broken plugins were unregistered)
    return reg


def open_sensor(path, *, sensor: str | None = None, registry: Registry | None = None, **options):
    """Open a sensor model from a file with the plugin that recognizes it (see :meth:`Registry.open_sensor`)."""
    return (registry or load_plugins()).open_sensor(path, sensor=sensor, **options)
