"""What several CLI area modules share: option aliases, a check and the :class:`Group` table.

An option used by more than one command is declared once here as an ``Annotated`` alias
(typer copies an option's info for each command that uses it), so that its flag, type and
help read the same everywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, NamedTuple

import typer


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


PortraitArg = Annotated[Path, typer.Argument(help="Portrait photo (JPEG, PNG, WebP).")]
TrimapFile = option(Path | None, "--trimap",
                    help="Hair trimap (0 background, 255 hair, grey unknown).")
MaskFile = option(Path | None, "--mask",
                  help="Hair mask or alpha matte (grey or RGBA), instead of a trimap.")
HeadDir = option(Path | None, "--head",
                 help="Head folder (see `struct2hair head`; default: the standard head).")
Seed = option(int, "--seed", help="Seed of every random choice.")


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


class Group(NamedTuple):
    """A group of sub-commands, ``struct2hair NAME COMMAND``, as an area module declares it.

    Attributes
    ----------
    help : str
        The group's help line (it shows its help when run bare).
    commands : dict of str to callable
        Each sub-command's name and its module-level command function.
    """

    help: str
    commands: dict[str, Callable[..., None]]
