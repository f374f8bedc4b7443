"""The ``struct2hair`` command line: every pipeline stage runnable and inspectable alone.

Each area registers its commands from its own module (``core``, ``image``,
``reconstruct``, ``evaluate``, ``serve``, ``assets``) so that they stay next to the code they drive.
Errors that are the user's to fix (:class:`~struct2hair.errors.Struct2HairError`) are
printed as ``error[code]: message`` with exit status 2, never as a traceback.
"""

from __future__ import annotations

import sys

import typer

from ..errors import Struct2HairError

__all__ = ["app", "main"]

app = typer.Typer(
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


def _register_all() -> None:
    from . import assets, core, evaluate, image, reconstruct, serve

    for module in (core, image, reconstruct, evaluate, serve, assets):
        module.register(app)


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
