"""Evaluation CLI commands: ``render`` and ``eval make`` / ``eval score``.

Every command is a module-level function; :data:`COMMANDS` and :data:`GROUPS` list them
for struct2hair/cli/__init__.py to register.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._options import Group, HeadDir, Seed, option

_RENDER_VIEWS = ("front", "side", "back", "three_quarter", "all")


def render_command(
    hair: Annotated[Path, typer.Argument(
        help="Hair file: .data .hair .glb .obj .usda .usdc")],
    out: option(Path, "--out", "-o", help="Output image (.png, .jpg)."),
    head: option(Path | None, "--head", help="Head directory to draw under the hair.") = None,
    view: option(str, "--view",
                 help="front, side, back, three_quarter, or all (a 2x2 grid).") = "front",
    size: option(int, "--size", help="Pixels per view (square).") = 512,
    line_width: option(float, "--line-width", help="Strand width in pixels.") = 1.0,
) -> None:
    """Render a hair file to an image (shaded strands over the shaded head).

    The head is the one of --head, else the one stored in a .glb / .usd* file.
    """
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
    head_mesh = formats.load_head_dir(head) if head is not None else None
    ext = hair.suffix.lower()
    if ext == ".glb" or ext.startswith(".usd"):  # draw the head stored in the file
        reader = formats.read_glb if ext == ".glb" else formats.read_usd
        if not hair.is_file():
            raise FileNotFoundError(2, "No such file", str(hair))
        strands, stored_head = reader(hair, return_head=True)
        head_mesh = head_mesh if head_mesh is not None else stored_head
    else:
        strands = formats.read_strands(hair)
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


def eval_make_command(
    out: option(Path, "--out", "-o", help="Folder to write the set into."),
    count: option(int, "--count", "-n", help="Number of cases.") = 12,
    seed: Seed = 0,
    size: option(int, "--size", help="Portrait size in pixels.") = 512,
    strands: option(int, "--strands", help="Strands per ground-truth hairstyle.") = 4000,
    head: HeadDir = None,
) -> None:
    """Render held-out library hairstyles as portraits with exact ground truth."""
    from ..eval_set import make_eval_set
    from ..head import load_head

    index = make_eval_set(out, count=count, seed=seed, size=size, n_strands=strands,
                          head=load_head(head) if head else None)
    typer.echo(f"wrote {len(index)} cases to {out}")


def eval_score_command(
    pred: option(Path, "--pred", help="Predicted hair file."),
    camera: option(Path, "--camera", help="camera.json of the portrait."),
    gt: option(Path | None, "--gt", help="Ground-truth hair file.") = None,
    portrait: option(Path | None, "--portrait",
                     help="Real portrait (2D scores only, with --trimap).") = None,
    trimap: option(Path | None, "--trimap", help="Trimap of --portrait.") = None,
    size: option(int | None, "--size",
                 help="Render size (default: the camera's image size).") = None,
    head: HeadDir = None,
) -> None:
    """Print JSON scores: mask IoU, HairSale, Chamfer, point F1, strand-length error."""
    import json

    from .. import eval_set
    from ..camera import AffineCamera
    from ..errors import InputError
    from ..formats import read_strands
    from ..head import load_head

    head_obj = load_head(head) if head else None
    if gt is not None:
        result = eval_set.score_files(gt, pred, camera, size=size, head=head_obj)
    elif portrait is not None and trimap is not None:
        from ..image_io import load_portrait, load_trimap

        image = load_portrait(portrait)
        result = eval_set.score_portrait_2d(
            image, load_trimap(trimap, image.shape[:2]), read_strands(pred),
            AffineCamera.from_json(camera.read_text()), head=head_obj, kind="trimap")
    else:
        raise InputError("give --gt (synthetic case) or --portrait with --trimap (real)")
    typer.echo(json.dumps(result, indent=1))


#: The top-level command of this area, by name.
COMMANDS = {"render": render_command}

#: Its command group: ``struct2hair eval make/score``.
GROUPS = {"eval": Group("Evaluation: synthetic portraits with ground truth, and scores.",
                        {"make": eval_make_command, "score": eval_score_command})}
