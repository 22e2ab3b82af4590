import inspect
import sys
import types

import click
import pytest
from click.testing import CliRunner

import geoortho
from geoortho import hookspecs
from geoortho.cli import build_cli
from geoortho.errors import AmbiguousModelError, InputFileError, UnsupportedModelError
from geoortho.plugins import load_plugins


def _module(name, **attrs):
    m = types.ModuleType(name)
    m.__dict__.update(attrs)
    return m


def test_every_hookspec_is_documented():
    specs = [f for n, f in inspect.getmembers(hookspecs, inspect.isfunction) if hasattr(f, "geoortho_spec")]
    assert {f.__name__ for f in specs} >= {"register_sensor_models", "register_commands"}
    for f in specs:
        assert f.__doc__ and len(f.__doc__.strip()) > 40, f"hook {f.__name__} is undocumented"


def test_builtin_rpc_plugin_comes_from_entry_point():
    reg = load_plugins()
    rpc = [p for p in reg.plugins if p.name == "rpc"][0]
    assert rpc.ok and "entry point" in rpc.origin and rpc.version
    assert reg.sensor_models["rpc"].plugin == "rpc"


def test_each_call_builds_a_new_registry():
    assert load_plugins() is not load_plugins()
    assert load_plugins().pm is not load_plugins().pm


def test_broken_import_is_reported_not_fatal():
    reg = load_plugins(extra=["geoortho_no_such_module_xyz"])
    broken = reg.broken()
    assert [p.name for p in broken] == ["geoortho_no_such_module_xyz"]
    assert "ModuleNotFoundError" in broken[0].error
    assert "rpc" in reg.sensor_models


def test_broken_registration_is_reported_not_fatal():
    @geoortho.hookimpl
    def register_sensor_models(register):
        register("half", lambda p: None, sniff=lambda p: False)
        raise RuntimeError("boom")

    reg = load_plugins(extra=[_module("badplugin", register_sensor_models=register_sensor_models)])
    bad = [p for p in reg.plugins if p.name == "badplugin"][0]
    assert "RuntimeError: boom" in bad.error
    assert "half" not in reg.sensor_models  # nothing half-registered
    assert "rpc" in reg.sensor_models


def test_duplicate_sensor_name_is_an_error_of_the_second_plugin():
    @geoortho.hookimpl
    def register_sensor_models(register):
        register("rpc", lambda p: None, sniff=lambda p: False)

    reg = load_plugins(extra=[_module("dupe", register_sensor_models=register_sensor_models)])
    dupe = [p for p in reg.plugins if p.name == "dupe"][0]
    assert "already registered" in dupe.error
    assert reg.sensor_models["rpc"].plugin == "rpc"


def test_disable_by_environment(monkeypatch):
    monkeypatch.setenv("GEOORTHO_DISABLE_PLUGINS", "rpc")
    reg = load_plugins()
    assert "rpc" not in reg.sensor_models
    assert [p for p in reg.plugins if p.name == "rpc"][0].disabled
    monkeypatch.setenv("GEOORTHO_DISABLE_PLUGINS", "all")
    assert not load_plugins().sensor_models


def test_extra_plugins_from_environment(monkeypatch):
    @geoortho.hookimpl
    def register_sensor_models(register):
        register("envmodel", lambda p: "model", sniff=lambda p: False)

    monkeypatch.setitem(sys.modules, "envplugin_mod", _module("envplugin_mod", register_sensor_models=register_sensor_models))
    monkeypatch.setenv("GEOORTHO_PLUGINS", "envplugin_mod")
    assert "envmodel" in load_plugins().sensor_models


def test_open_sensor_errors(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        geoortho.open_sensor(tmp_path / "missing.tif")
    f = tmp_path / "notes.txt"
    f.write_text("hello")
    with pytest.raises(UnsupportedModelError, match="no sensor plugin recognizes"):
        geoortho.open_sensor(f)


def test_ambiguous_file_needs_sensor(tmp_path):
    @geoortho.hookimpl
    def register_sensor_models(register):
        register("a", lambda p: "A", sniff=lambda p: True)
        register("b", lambda p: "B", sniff=lambda p: True)

    reg = load_plugins(extra=[_module("ab", register_sensor_models=register_sensor_models)], entry_points=False)
    f = tmp_path / "x.dat"
    f.write_text("x")
    with pytest.raises(AmbiguousModelError, match="--sensor"):
        reg.open_sensor(f)
    assert reg.open_sensor(f, sensor="b") == "B"


def test_plugin_commands_are_added_and_plugins_lists_broken():
    @click.command("hello")
    def hello():
        click.echo("hi from plugin")

    @geoortho.hookimpl
    def register_commands(cli):
        cli.add_command(hello)

    reg = load_plugins(extra=[_module("cmdplugin", register_commands=register_commands), "geoortho_missing_abc"])
    cli = build_cli(reg)
    r = CliRunner().invoke(cli, ["hello"])
    assert r.exit_code == 0 and "hi from plugin" in r.output
    r = CliRunner().invoke(cli, ["plugins"])
    assert r.exit_code == 0
    assert "geoortho_missing_abc" in r.output and "[broken]" in r.output and "ModuleNotFoundError" in r.output
    assert "rpc" in r.output and "models: rpc" in r.output


def test_file_head_for_sniff_functions(tmp_path):
    from geoortho.plugins import file_head

    f = tmp_path / "cam.JSON"
    f.write_bytes(b'{"a": 1}' + b" " * 5000)
    assert file_head(f) == (b'{"a": 1}' + b" " * 5000)[:4096]
    assert file_head(f, 3) == b'{"a'
    assert file_head(f, suffixes=(".json",)) is not None  # suffixes are case-insensitive
    assert file_head(f, suffixes=(".xml",)) is None
    assert file_head(tmp_path) is None and file_head(tmp_path / "missing.json") is None and file_head(None) is None
