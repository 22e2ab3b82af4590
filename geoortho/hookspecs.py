"""The hooks a geoortho plugin can implement (the one list; ``docs/plugins.md`` walks through each).

A plugin is a module, package or object named by an entry point in the ``geoortho`` group::

    [project.entry-points.geoortho]
    mysensor = "geoortho_mysensor"            # a module, or "geoortho_mysensor.plugin:hooks" (any object)

whose functions are decorated with :data:`geoortho.hookimpl`. The core calls every hook through pluggy
(``registry.pm.hook.<name>(...)``), so an implementation takes only the arguments it names and new hook arguments
never break old plugins. A decorated function whose name is not one of these hooks (a misspelling) makes its plugin
"broken" in ``geoortho plugins``, as does a plugin that implements none of them.

What a plugin's *models* do for the adjustment (adjustable parameter groups, interior orientation, default priors)
is part of the :class:`geoortho.sensor.SensorModel` contract, not a hook: the core asks the model itself.
"""

from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("geoortho")
hookimpl = pluggy.HookimplMarker("geoortho")


@hookspec
def register_sensor_models(register):
    """Register sensor-model kinds.

    Call ``register(name, factory, *, sniff, description="")`` once per kind, where

    * ``name`` is a short unique name ("rpc", "frame"), used by ``--sensor NAME``;
    * ``factory(path, **options)`` returns a :class:`geoortho.sensor.SensorModel` read from a file, raising a
      :class:`geoortho.errors.SensorModelError` subclass (never returning ``None``) when it cannot;
    * ``sniff(path)`` returns True when the file looks like one of this kind's (cheaply: read a header, not the
      whole file); it must not raise for files of other kinds.

    Every plugin's implementation is called; results are not combined (the registry collects the calls).
    """


@hookspec
def model_files(image):
    """Files beside an image that hold its sensor model (sidecar discovery).

    ``image`` is the path of an image. Return a list of existing paths (usually one, such as ``DIR/NAME.xyz.json``
    for ``DIR/NAME.tif``), or an empty list. The registry opens such a file (through the plugin whose ``sniff``
    recognizes it) in preference to the image itself, and the model's pixels stay the image's. Each plugin knows its
    own file names; the core knows none. Every implementation is called and the lists are concatenated.
    """


@hookspec(firstresult=True)
def write_sensor_model(model, stem, image, options):
    """Write a (typically adjusted) sensor model in the plugin's own format, for ``geoortho adjust -o OUTDIR``.

    Return ``None`` when ``model`` is not one of this plugin's (the next plugin is asked). Otherwise write the model
    to files whose names begin with ``stem`` (a path without extension, e.g. ``OUTDIR/img_01``; add your own suffix,
    ``OUTDIR/img_01.xyz.json``) and return the list of paths written, the one to give to ``--model`` first. The file
    must open again through this plugin's factory to an equal model (adjusted values as its new nominal ones), and
    the ``model_files`` hook should find it beside an image named like ``stem``. ``image`` is the path of the model's
    image (for a relative link inside the file, or None); ``options`` is a dict of writer options the user gave by
    name (unknown ones are ignored, e.g. ``{"rpc_format": "tif"}``). Write atomically
    (:func:`geoortho.atomic.atomic_output`). The first implementation returning a list wins; a model no plugin
    writes gets a generic ``stem.parameters.json``.
    """


@hookspec(firstresult=True)
def sensor_model_from(description):
    """Build a sensor model from a plugin-neutral description (used by :mod:`geoortho.synthetic` and programs).

    ``description`` is a dict with a ``"type"``; return a :class:`geoortho.sensor.SensorModel`, or ``None`` when the
    type is not yours. Types the core uses:

    * ``"pinhole"``: ``width``, ``height`` (pixels), ``fx_px``, ``fy_px``, ``cx_px``, ``cy_px`` (GDAL convention),
      ``centre_ecef`` (3 metres), ``rotation`` (3 x 3, body-fixed axes to camera axes x right, y down, z forward),
      optional ``source`` and ``metadata``;
    * ``"rpc"``: ``rpc`` (a :class:`geoortho.rpc.RPC`), ``width``, ``height``, optional ``source``.

    The first implementation returning a model wins.
    """


@hookspec
def register_commands(cli):
    """Add commands to the ``geoortho`` command line.

    ``cli`` is the top-level :class:`click.Group`; call ``cli.add_command(command)``. A command receives the plugin
    registry as its click context object (``@click.pass_obj``). Every implementation is called; one that raises is
    reported as broken and the other commands stay. A name already taken (a built-in command, or an earlier plugin's)
    is not replaced: the command is left out with a :class:`~geoortho.errors.PluginWarning`.
    """
