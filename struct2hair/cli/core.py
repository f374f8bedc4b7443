"""Core CLI commands: ``head``, ``library build``, ``chs build`` and ``convert``.

Each area edits only its own ``_register_*`` helper (see struct2hair/cli/__init__.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add this area's commands to the main app."""
    _register_convert(app)
    _register_head_library(app)
    _register_chs(app)


def _register_convert(app: typer.Typer) -> None:
    @app.command("convert")
    def convert(
        source: Annotated[Path, typer.Argument(
            help="Input hair file: .data .hair .glb .obj .usda .usdc")],
        target: Annotated[Path, typer.Argument(
            help="Output hair file; its extension picks the format.")],
        head: Annotated[Path | None, typer.Option(
            "--head", help="Head directory to include in .glb / .usd* output.")] = None,
    ) -> None:
        """Convert a hair file between formats (chosen by the file extensions)."""
        from .. import formats

        strands = formats.convert_file(source, target, head_dir=head)
        typer.echo(f"wrote {target}: {strands.n_strands} strands, {strands.n_points} points")


def _register_head_library(app: typer.Typer) -> None:
    pass


def _register_chs(app: typer.Typer) -> None:
    pass
