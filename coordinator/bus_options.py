"""Click options shared by every command that opens a bus session."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import click

from archipel.shared.bus.session import ZENOH_CONFIG_ENV

mode_option = click.option(
    "--mode",
    type=click.Choice(["peer", "client"]),
    default="peer",
    show_default=True,
    help="Zenoh session mode (client: through a router).",
)


def _set_zenoh_config(ctx: click.Context, param: click.Parameter, value: Path | None) -> Any:
    """Export the file for this process's sessions and the island processes it spawns."""
    if value is not None:
        os.environ[ZENOH_CONFIG_ENV] = str(value.resolve())
    return value


zenoh_config_option = click.option(
    "--zenoh-config",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    expose_value=False,
    callback=_set_zenoh_config,
    is_eager=True,
    envvar=ZENOH_CONFIG_ENV,
    help="A zenoh JSON5 config file to start every session from (TLS, user/password, "
    "access control; see deploy/); the command line still sets mode and endpoints.",
)
