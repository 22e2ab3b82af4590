"""``geoortho plugins``: list plugins, their versions and origins, sensor models and hooks, and broken ones."""

from __future__ import annotations

import json

import click


@click.command("plugins")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
@click.pass_obj
def command(registry, as_json):
    """List every plugin: version, origin, sensor models, hooks, errors of broken ones, and what was not taken."""
    rows = []
    for p in registry.plugins:
        state = "disabled" if p.disabled else ("broken" if p.error else "ok")
        rows.append({
            "name": p.name, "version": p.version, "module": p.module, "origin": p.origin, "state": state,
            "sensor_models": p.sensor_models, "hooks": p.hooks, "error": p.error,
            "warnings": list(p.warnings),
        })
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    if not rows:
        click.echo("no plugins")
        return
    for r in rows:
        models = ", ".join(r["sensor_models"]) or "-"
        click.echo(f"{r['name']} {r['version'] or '?'} [{r['state']}]  models: {models}")
        click.echo(f"    from {r['origin']}")
        if r["hooks"]:
            click.echo(f"    hooks: {', '.join(r['hooks'])}")
        if r["error"]:
            click.echo(f"    error: {r['error']}")
        for w in r["warnings"]:
            click.echo(f"    warning: {w}")
