"""The `archipel` command line: one click group, one module per command."""

from __future__ import annotations

import click

from coordinator.cmd_coordinator import coordinator
from coordinator.cmd_ctl import ctl
from coordinator.cmd_evaluate import evaluate
from coordinator.cmd_island import island
from coordinator.cmd_run import run
from coordinator.cmd_solve import solve


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="archipel")
def main() -> None:
    """archipel: a distributed island-model many-objective optimiser."""


main.add_command(evaluate)
main.add_command(solve)
main.add_command(run)
main.add_command(coordinator)
main.add_command(island)
main.add_command(ctl)

if __name__ == "__main__":
    main()
