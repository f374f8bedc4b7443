"""What several CLI area modules share: option aliases, a check and the ``register`` step.

An option used by more than one command is declared once here as an ``Annotated`` alias
(typer copies an option's info for each command that uses it), so that its flag, type and
help read the same everywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer

PortraitArg = Annotated[Path, typer.Argument(help="Portrait photo (JPEG, PNG, WebP).")]
TrimapFile = Annotated[Path | None, typer.Option(
    "--trimap", help="Hair trimap (0 background, 255 hair, grey unknown).")]
MaskFile = Annotated[Path | None, typer.Option(
    "--mask", help="Hair mask or alpha matte (grey or RGBA), instead of a trimap.")]
HeadDir = Annotated[Path | None, typer.Option(
    "--head", help="Head folder (see `struct2hair head`; default: the standard head).")]
Seed = Annotated[int, typer.Option("--seed", help="Seed of every random choice.")]


def option(kind, *flags: str, help: str, **settings):
    """A command's option in one line: ``Annotated[kind, typer.Option(*flags, ...)]``.

    Parameters
    ----------
    kind : type
        The option's type (``float | None``, ``bool``, ...).
    *flags : str
        Its flags (``"--cut"``).
    help : str
        Its help line.
    **settings
        Anything else :func:`typer.Option` takes (``min=1``, ...).

    Returns
    -------
    typing.Annotated
        The annotation to give the command's parameter.

    Examples
    --------
    >>> Cut = option(float | None, "--cut", help="Keep this fraction.")
    >>> Cut.__metadata__[0].param_decls
    ('--cut',)
    """
    return Annotated[kind, typer.Option(*flags, help=help, **settings)]


def refuse_trimap_and_mask(trimap, mask) -> None:
    """Raise :class:`~struct2hair.errors.InputError` when both region inputs are given.

    Parameters
    ----------
    trimap, mask : object or None
        The values of ``--trimap`` and ``--mask``.
    """
    if trimap is not None and mask is not None:
        from ..errors import InputError

        raise InputError("give either --trimap or --mask, not both")


def command_group(app: typer.Typer, name: str, help: str) -> typer.Typer:
    """A group of sub-commands, ``struct2hair NAME COMMAND``, added to ``app``.

    Parameters
    ----------
    app : typer.Typer
        The main app.
    name : str
        The group's command name.
    help : str
        Its help line.

    Returns
    -------
    typer.Typer
        The group, to register its commands on (it shows its help when run bare).
    """
    group = typer.Typer(help=help, no_args_is_help=True)
    app.add_typer(group, name=name)
    return group


def registrar(*steps: Callable[[typer.Typer], None]) -> Callable[[typer.Typer], None]:
    """The ``register(app)`` of an area module: runs each of its ``_register_*`` steps.

    Parameters
    ----------
    *steps : callable
        ``step(app)`` adds some of the area's commands to the main app.

    Returns
    -------
    callable
        ``register(app)``, which :mod:`struct2hair.cli` calls for every area module.
    """
    def register(app: typer.Typer) -> None:
        for step in steps:
            step(app)

    register.__doc__ = "Add this area's commands to the main app."
    return register
