"""Click options shared by every command that opens a bus session."""

from __future__ import annotations

import click

mode_option = click.option(
    "--mode",
    type=click.Choice(["peer", "client"]),
    default="peer",
    show_default=True,
    help="Zenoh session mode (client: through a router).",
)
