"""`archipel scenarios`: the built-in scenarios, with their descriptions."""

from __future__ import annotations

import json

import click

from archipel.cli.errors import Command
from archipel.cli.options import flag
from archipel.shared.scenario.catalog import builtin_scenarios


@click.command(cls=Command, short_help="List the built-in scenarios.")
@flag("--json", "as_json", help="Print JSON: name, description and file of each.")
def scenarios(as_json: bool) -> None:
    """List the built-in scenarios: the names every SCENARIO argument accepts besides the
    path of a TOML file.

    \b
    Examples:
      archipel scenarios
      archipel solve paper --generations 100
    """
    found = builtin_scenarios()
    if as_json:
        rows = [{"name": s.name, "description": s.description, "path": str(s.path)} for s in found]
        click.echo(json.dumps(rows, indent=2))
        return
    width = max((len(s.name) for s in found), default=0)
    for s in found:
        click.echo(f"{s.name.ljust(width)}  {s.description}")
