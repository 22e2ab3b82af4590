"""Plugin commands and the built-in ones: a name belongs to whoever takes it first (the built-ins, then the plugins in
load order), whether or not the plugins were loaded before the command was looked up."""

import contextlib
import types

import click
import pytest
from click.testing import CliRunner

import geoortho
from geoortho.cli import build_cli
from geoortho.errors import PluginWarning
from geoortho.plugins import load_plugins


def _plugin(name, *commands):
    @geoortho.hookimpl
    def register_commands(cli):
        for c in commands:
            cli.add_command(c)

    m = types.ModuleType(name)
    m.register_commands = register_commands
    return m


def _command(name, text):
    @click.command(name)
    def cmd():
        click.echo(text)

    return cmd


def test_a_plugin_command_named_like_a_built_in_is_not_added_and_is_reported():
    reg = load_plugins(extra=[_plugin("shadowing", _command("mosaic", "plugin mosaic"), _command("extra", "extra!"))],
                       entry_points=False)
    with pytest.warns(PluginWarning, match="plugin shadowing: command 'mosaic' not added"):
        cli = build_cli(reg)
    r = CliRunner().invoke(cli, ["mosaic", "--help"])
    assert r.exit_code == 0 and "Mosaic ORTHO... into MOSAIC" in r.output and "plugin mosaic" not in r.output
    r = CliRunner().invoke(cli, ["extra"])  # the plugin's other command is there; the plugin is not broken
    assert r.exit_code == 0 and "extra!" in r.output
    info = [p for p in reg.plugins if p.name == "shadowing"][0]
    assert info.ok and len(info.warnings) == 1 and "'mosaic'" in info.warnings[0]
    r = CliRunner().invoke(cli, ["plugins"])
    assert "shadowing ? [ok]" in r.output and "warning: command 'mosaic' not added" in r.output


def test_two_plugins_with_one_command_name_the_first_loaded_keeps_it():
    first, second = _plugin("p_first", _command("hello", "first")), _plugin("p_second", _command("hello", "second"))
    reg = load_plugins(extra=[first, second], entry_points=False)
    with pytest.warns(PluginWarning, match="plugin p_second: command 'hello' not added"):
        cli = build_cli(reg)
    assert "first" in CliRunner().invoke(cli, ["hello"]).output
    assert reg.plugins[0].warnings == [] and "'hello'" in reg.plugins[1].warnings[0]


def _entry_point_plugin(tmp_path, monkeypatch, source):
    pkg = tmp_path / "site"
    (pkg / "cmddist-0.1.dist-info").mkdir(parents=True)
    (pkg / "cmddist-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: cmddist\nVersion: 0.1\n")
    (pkg / "cmddist-0.1.dist-info" / "entry_points.txt").write_text("[geoortho]\ncmdplug = epmod_cmdplug\n")
    (pkg / "epmod_cmdplug.py").write_text(source)
    monkeypatch.syspath_prepend(str(pkg))


SHADOWING = """
import click
import geoortho

@click.command("mosaic")
def fake_mosaic():
    click.echo("plugin mosaic")

@click.command("plugcmd")
def plugcmd():
    click.echo("plugin command")

@geoortho.hookimpl
def register_commands(cli):
    cli.add_command(fake_mosaic)
    cli.add_command(plugcmd)
"""


@pytest.mark.parametrize("first", [[], ["--help"], ["plugcmd"]])
def test_the_built_in_wins_with_deferred_plugins_whatever_loaded_first(tmp_path, monkeypatch, first):
    """With the deferred registry (the console script's), the plugins load when ``--help`` lists the commands, when a
    name is not built in, or not at all: ``mosaic`` is the built-in in every case, and the plugin's own command runs."""
    _entry_point_plugin(tmp_path, monkeypatch, SHADOWING)
    cli = build_cli()
    runner = CliRunner()
    with pytest.warns(PluginWarning) if first else contextlib.nullcontext():
        if first:
            r = runner.invoke(cli, first)
            assert r.exit_code == 0, r.output
            assert "plugcmd" in r.output or "plugin command" in r.output
        r = runner.invoke(cli, ["mosaic", "--help"])
    assert r.exit_code == 0 and "Mosaic ORTHO... into MOSAIC" in r.output and "plugin mosaic" not in r.output

