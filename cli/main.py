"""The `archipel` command group: one module per command, imported when used, so `archipel ctl`
(often run next to busy islands) does not pay for matplotlib and the optimiser core."""

from __future__ import annotations

import importlib

import click

from archipel import __version__
from archipel.cli.errors import Group

COMMANDS: dict[str, str] = {
    "solve": "archipel.cli.solve:solve",
    "evaluate": "archipel.cli.evaluate:evaluate",
    "plans": "archipel.cli.plans:plans",
    "run": "archipel.cli.run:run",
    "coordinator": "archipel.cli.coordinator:coordinator",
    "island": "archipel.cli.island:island",
    "ctl": "archipel.cli.ctl:ctl",
    "record": "archipel.cli.record:record",
    "replay": "archipel.cli.replay:replay",
    "experiment": "archipel.cli.experiment:experiment",
    "router": "archipel.cli.router:router",
    "scenarios": "archipel.cli.scenarios:scenarios",
    "view": "archipel.cli.view:view",
}
CONTEXT = {"help_option_names": ["-h", "--help"], "show_default": True, "max_content_width": 100}


class LazyGroup(Group):
    """A group whose subcommands live in modules imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *COMMANDS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in COMMANDS and cmd_name not in self.commands:
            module, attr = COMMANDS[cmd_name].split(":")
            self.add_command(getattr(importlib.import_module(module), attr), cmd_name)
        return super().get_command(ctx, cmd_name)


@click.group(cls=LazyGroup, context_settings=CONTEXT)
@click.version_option(__version__, "-V", "--version", prog_name="archipel")
def main() -> None:
    """archipel: a distributed island-model many-objective optimiser.

    Optimise a scenario on one island (solve) or on island processes that trade migrants
    over Zenoh (run; or coordinator + island on several machines), watch and steer a run
    (ctl), record and re-execute it (record, replay) and run the paper's experiments
    (experiment). SCENARIO is a built-in name (see `archipel scenarios`) or a TOML file.

    \b
    Examples:
      archipel solve paper --generations 200
      archipel run contested --islands 4
      archipel COMMAND --help
    """
