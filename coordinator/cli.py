"""The `archipel` command line: one click group, one module per command.

Commands are imported when used, so `archipel ctl` (often run next to busy islands) does not
pay for matplotlib and the optimiser core.
"""

from __future__ import annotations

import importlib

import click

COMMANDS: dict[str, str] = {
    "solve": "archipel.coordinator.cmd_solve:solve",
    "evaluate": "archipel.coordinator.cmd_evaluate:evaluate",
    "run": "archipel.coordinator.cmd_run:run",
    "coordinator": "archipel.coordinator.cmd_coordinator:coordinator",
    "island": "archipel.coordinator.cmd_island:island",
    "ctl": "archipel.coordinator.cmd_ctl:ctl",
    "record": "archipel.coordinator.cmd_record:record",
    "replay": "archipel.coordinator.cmd_replay:replay",
    "experiment": "archipel.coordinator.cmd_experiment:experiment",
    "router": "archipel.coordinator.cmd_router:router",
}


class LazyGroup(click.Group):
    """A click group whose subcommands live in modules imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *COMMANDS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in COMMANDS and cmd_name not in self.commands:
            module, attr = COMMANDS[cmd_name].split(":")
            self.add_command(getattr(importlib.import_module(module), attr), cmd_name)
        return super().get_command(ctx, cmd_name)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="archipel")
def main() -> None:
    """archipel: a distributed island-model many-objective optimiser."""


if __name__ == "__main__":
    main()
