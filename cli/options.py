"""Click options shared by several commands (the bus session, the scenario argument, a user
problem's arguments) and the
option class that shows every default one way. Light: `archipel ctl` imports it."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from archipel.shared.bus.session import ZENOH_CONFIG_ENV

Decorator = Callable[[Callable[..., Any]], Callable[..., Any]]


class Option(click.Option):
    """A click option that shows a written default (``show_default="the scenario's"``) as
    ``[default: the scenario's]``, like a value, rather than in click's parentheses."""

    def get_help_extra(self, ctx: click.Context) -> Any:
        extra = super().get_help_extra(ctx)
        if isinstance(self.show_default, str):
            extra["default"] = self.show_default
        return extra


def option(*decls: str, **kw: Any) -> Decorator:
    """``click.option`` with :class:`Option`."""
    return click.option(*decls, cls=Option, **kw)


def flag(*decls: str, help: str) -> Decorator:  # noqa: A002 - click's name
    """An on/off flag, off unless given (its help says so)."""
    return option(*decls, is_flag=True, show_default="off", help=help)


verbose_option = option("--verbose", "-v", count=True, help="Log more (-v info, -vv debug).")


def quiet_option(help: str = "No progress lines.") -> Decorator:  # noqa: A002 - click's name
    """``--quiet``/``-q``, the same short option on every command that has it."""
    return flag("--quiet", "-q", help=help)


mode_option = option(
    "--mode",
    type=click.Choice(["peer", "client"]),
    default="peer",
    help="Zenoh session mode (client: through a router).",
)


def _set_zenoh_config(ctx: click.Context, param: click.Parameter, value: Path | None) -> Any:
    """Export the file for this process's sessions and the island processes it spawns."""
    if value is not None:
        os.environ[ZENOH_CONFIG_ENV] = str(value.resolve())
    return value


zenoh_config_option = option(
    "--zenoh-config",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    expose_value=False,
    callback=_set_zenoh_config,
    is_eager=True,
    envvar=ZENOH_CONFIG_ENV,
    show_default="none",
    help="A zenoh JSON5 config file to start every session from (TLS, user/password, "
    "access control; see deploy/); the command line still sets mode and endpoints.",
)


secret_file_option = option(
    "--secret-file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    show_default="$ARCHIPEL_SECRET",
    help="The run secret (hex or raw bytes) every message is authenticated with; the same "
    "file for the coordinator, its islands and ctl. Without it: the environment variable "
    "ARCHIPEL_SECRET (hex).",
)

insecure_option = flag(
    "--insecure",
    help="Run a plain (non-TLS) bus without a run secret: anyone who reaches it can send "
    "messages in any member's name (see docs/security.md).",
)


def _scenario(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | None:
    from archipel.shared.scenario.catalog import resolve_scenario

    return None if value is None else resolve_scenario(value)


def scenario_argument(**kw: Any) -> Decorator:
    """The SCENARIO argument: a built-in name (``archipel scenarios``) or a TOML file."""
    metavar = "SCENARIO" if kw.get("required", True) else "[SCENARIO]"
    return click.argument("scenario", metavar=metavar, callback=_scenario, **kw)


def _problem_args(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]) -> dict:
    """KEY=VALUE pairs into a dict, each value parsed as JSON when it parses, else a string."""
    args: dict[str, Any] = {}
    for text in values:
        key, sep, value = text.partition("=")
        if not sep or not key.strip():
            raise click.BadParameter(f"{text!r} is not KEY=VALUE", ctx, param)
        try:
            args[key.strip()] = json.loads(value)
        except ValueError:
            args[key.strip()] = value
    return args


problem_arg_option = option(
    "--problem-arg",
    "problem_args",
    metavar="KEY=VALUE",
    multiple=True,
    callback=_problem_args,
    show_default="none",
    help="An argument of --problem MODULE:ATTR's class or factory (repeatable); VALUE is "
    'read as JSON when it parses (3, 0.5, true, [1,2], "text"), else as a string.',
)
