"""Evaluation CLI commands: ``render`` and ``eval make`` / ``eval score``.

Each area edits only its own ``_register_*`` helper (see struct2hair/cli/__init__.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add this area's commands to the main app."""
    _register_render(app)
    _register_eval(app)


_RENDER_VIEWS = ("front", "side", "back", "three_quarter", "all")


def _register_render(app: typer.Typer) -> None:
    @app.command("render")
    def render(
        hair: Annotated[Path, typer.Argument(
            help="Hair file: .data .hair .glb .obj .usda .usdc")],
        out: Annotated[Path, typer.Option("--out", "-o", help="Output image (.png, .jpg).")],
        head: Annotated[Path | None, typer.Option(
            "--head", help="Head directory to draw under the hair.")] = None,
        view: Annotated[str, typer.Option(
            "--view", help="front, side, back, three_quarter, or all (a 2x2 grid).")] = "front",
        size: Annotated[int, typer.Option("--size", help="Pixels per view (square).")] = 512,
        line_width: Annotated[float, typer.Option(
            "--line-width", help="Strand width in pixels.")] = 1.0,
    ) -> None:
        """Render a hair file to an image (shaded strands over the shaded head)."""
        import numpy as np
        from PIL import Image
        from tqdm import tqdm

        from .. import formats
        from .. import render as rendering
        from ..errors import InputError

        if view not in _RENDER_VIEWS:
            raise InputError(f"--view must be one of {', '.join(_RENDER_VIEWS)}, got {view!r}")
        if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            raise InputError(f"--out must be a .png or .jpg file, got {out.name!r}")
        strands = formats.read_strands(hair)
        head_mesh = formats.load_head_dir(head) if head is not None else None
        framed = [strands.points]
        if head_mesh is not None:
            framed.append(formats.head_arrays(head_mesh)[0])
        framed = np.concatenate(framed).astype(np.float64)
        if framed.size == 0:
            raise InputError(f"{hair} holds no strands and no --head was given: nothing to draw")
        cameras = rendering.standard_views(framed, size)
        names = ["front", "side", "back", "three_quarter"] if view == "all" else [view]
        images = [rendering.render_strands(strands, cameras[name], size, head=head_mesh,
                                           line_width=line_width)
                  for name in tqdm(names, desc="render", unit="view", disable=len(names) == 1)]
        if len(images) == 4:
            image = np.concatenate([np.concatenate(images[:2], axis=1),
                                    np.concatenate(images[2:], axis=1)], axis=0)
        else:
            image = images[0]
        out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(image).save(out)
        typer.echo(f"wrote {out}: {image.shape[1]}x{image.shape[0]}, "
                   f"{strands.n_strands} strands, view {view}")


def _register_eval(app: typer.Typer) -> None:
    pass
