"""The ``struct2hair`` command line: every pipeline stage runnable and inspectable alone.

Each area declares its commands in its own module (``core``, ``image``, ``reconstruct``,
``evaluate``, ``assets``) so that they stay next to the code they drive: module-level command
functions, listed once in the module's ``COMMANDS`` table (name to function) and, for
``struct2hair NAME COMMAND`` groups, its ``GROUPS`` table; this module registers both.
Other packages add commands through the :data:`PLUGIN_GROUP` entry-point group (the service's
``serve`` and the worker's ``worker``, declared in ``pyproject.toml``); each is imported only
when its command runs (or help lists it), so the library never imports them.
Errors that are the user's to fix (:class:`~struct2hair.errors.Struct2HairError`) are
printed as ``error[code]: message`` with exit status 2, never as a traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import Any

import typer
from typer.core import TyperGroup

from ..errors import Struct2HairError

__all__ = ["PLUGIN_GROUP", "app", "main"]

#: Entry-point group through which installed packages add commands; each entry names a
#: one-command ``typer.Typer`` app, and the entry's name is the command's name.
PLUGIN_GROUP = "struct2hair.cli"


def _plugins() -> dict[str, EntryPoint]:
    return {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP)}


class _PluginGroup(TyperGroup):
    """The root group: built-in commands plus the :data:`PLUGIN_GROUP` ones, loaded lazily."""

    def list_commands(self, ctx: typer.Context) -> list[str]:
        own = super().list_commands(ctx)
        return own + sorted(set(_plugins()) - set(own))

    def get_command(self, ctx: typer.Context, cmd_name: str) -> Any:
        command = super().get_command(ctx, cmd_name)
        if command is None and (entry := _plugins().get(cmd_name)) is not None:
            command = typer.main.get_command(entry.load())
            command.name = cmd_name
        return command


app = typer.Typer(
    cls=_PluginGroup,
    name="struct2hair",
    help="Struct2Hair: a full-head 3D strand hairstyle from one portrait.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """Struct2Hair: a full-head 3D strand hairstyle from one portrait."""


@app.command()
def version() -> None:
    """Print the installed version."""
    from .. import __version__

    typer.echo(__version__)


def _add_commands(target: typer.Typer, commands: dict[str, Callable[..., None]]) -> None:
    for name, command in commands.items():
        target.command(name)(command)


def _register_all() -> None:
    """Add every area module's ``COMMANDS`` and, where it has groups, its ``GROUPS``."""
    from . import assets, core, evaluate, image, reconstruct

    for module in (core, image, reconstruct, evaluate, assets):
        _add_commands(app, module.COMMANDS)
        for name, group in getattr(module, "GROUPS", {}).items():
            sub_app = typer.Typer(help=group.help, no_args_is_help=True)
            _add_commands(sub_app, group.commands)
            app.add_typer(sub_app, name=name)


_register_all()


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status instead of raising ``SystemExit``."""
    try:
        app(args=argv, standalone_mode=False)
    except Struct2HairError as exc:
        typer.echo(f"error[{exc.code}]: {exc.message}", err=True)
        return 2
    except FileNotFoundError as exc:
        typer.echo(f"error[not_found]: {exc.filename or exc}: no such file", err=True)
        return 2
    except (typer.Abort, KeyboardInterrupt):
        typer.echo("aborted", err=True)
        return 130
    except typer.Exit as exc:
        return exc.exit_code
    except Exception as exc:
        # Usage errors (bad option values...) come from typer's bundled click.
        show = getattr(exc, "show", None)
        if callable(show) and hasattr(exc, "exit_code"):
            show()
            return int(exc.exit_code)
        raise
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
