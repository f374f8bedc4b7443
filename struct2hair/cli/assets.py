"""Game-ready asset commands: ``cards`` (hair cards with LODs as one ``.glb``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._options import HeadDir, option


def cards_command(
    hair: Annotated[Path, typer.Argument(
        help="Hair file to make cards from: .data .hair .glb .obj .usda .usdc")],
    out: option(Path, "--out", help="Output .glb."),
    cards: option(int, "--cards",
                  help="Cards at the finest level of detail (coarser levels: 3/8 and "
                       "3/20 of it).") = 400,
    lods: option(int, "--lods", help="Levels of detail (1 to 4).") = 3,
    color: option(str | None, "--color",
                  help="sRGB hair colour '#rrggbb' (default: brown).") = None,
    head_dir: HeadDir = None,
    with_head: option(bool, "--with-head/--no-head",
                      help="Include the head mesh in the .glb.") = False,
    texture: option(int, "--texture", help="Atlas size, pixels.") = 512,
    seed: option(int, "--seed", help="Seed of the clustering.") = 0,
) -> None:
    """Hair cards (textured, alpha-tested ribbons with levels of detail) as one .glb."""
    from ..cards import build_cards, write_cards
    from ..errors import InputError
    from ..formats import read_strands
    from ..head import load_head, standard_head

    if not 1 <= lods <= 4:
        raise InputError(f"--lods must be 1 to 4, got {lods}")
    counts = [max(1, round(cards * f)) for f in (1.0, 0.375, 0.15, 0.06)[:lods]]
    strands = read_strands(hair)
    head = load_head(head_dir) if head_dir is not None else standard_head()
    result = build_cards(strands, head, lod_cards=counts, color=color, texture_size=texture,
                         seed=seed)
    write_cards(out, result, head=head if with_head else None)
    levels = ", ".join(f"LOD{i} {lv.n_cards} cards / {lv.n_triangles} triangles"
                       for i, lv in enumerate(result.levels))
    typer.echo(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB): {levels}; "
               f"texture {texture}x{texture}")


#: The commands of this area, by name.
COMMANDS = {"cards": cards_command}
