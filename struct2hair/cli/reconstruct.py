"""CLI commands of the reconstruction area: ``reconstruct`` (portrait to strands) and the
``blend`` / ``edit`` applications.

Every command is a module-level function; :data:`COMMANDS` lists them for
struct2hair/cli/__init__.py to register.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._options import (
    HeadDir,
    MaskFile,
    PortraitArg,
    Seed,
    TrimapFile,
    option,
    refuse_trimap_and_mask,
)

# Options of ``blend`` and ``edit`` (typer copies an option's info for each command).
_OutFiles = option(list[Path], "--out", "-o",
                   help="Output .hsd.json and/or strand file (repeatable).")
_NStrands = option(int, "--strands", help="Strands to grow (1000-100000).")
_PatchSize = option(int, "--patch-size",
                    help="Roots claimed per strand per diffusion round (m).")


def reconstruct_command(
    portrait: PortraitArg,
    out: option(list[Path], "--out", "-o",
                help="Output hair file (.glb .data .hair .obj .usda .usdc); "
                     "repeat for several formats."),
    trimap: TrimapFile = None,
    mask: MaskFile = None,
    camera: option(Path | None, "--camera",
                   help='Camera JSON: "P" (2 rows of 4 numbers) and "image_size" '
                        "(width, height), as written to camera.json; skips face "
                        "landmarks.") = None,
    head: HeadDir = None,
    chs: option(Path | None, "--chs",
                help="CHS database .npz (default: built from the procedural "
                     "library on first use).") = None,
    strands: option(int, "--strands", "-n", help="Strands to grow (1,000-100,000).") = 10_000,
    strokes: option(int, "--strokes", help="Sketch / HSD strokes.") = 50,
    face_index: option(int | None, "--face", help="Face to use, 0 = largest.") = None,
    patch_size: option(int, "--patch-size",
                       help="Roots claimed per strand and diffusion round (m).") = 25,
    fringe_ratio: option(float, "--fringe-ratio",
                         help="Fraction of frontal roots forming a fringe (0: off).") = 0.0,
    fringe_length: option(float, "--fringe-length",
                          help="Length proportion of fringe strands.") = 0.4,
    seed: Seed = 0,
    method: option(str, "--method",
                   help="fitted (a retrieved library hairstyle deformed to the photo) "
                        "or thesis (sketch, HSD lifting, diffusion).") = "fitted",
    preview: option(bool, "--preview/--no-preview",
                    help="Write preview.png beside the first output.") = True,
) -> None:
    """Reconstruct a full-head strand hairstyle from one portrait.

    Writes every --out file, and hsd.json, camera.json and preview.png beside the
    first one.
    """
    from tqdm.auto import tqdm

    from ..camera import AffineCamera
    from ..errors import InputError
    from ..formats import FORMATS, write_strands
    from ..pipeline import Pipeline, PipelineOptions, stages_for

    refuse_trimap_and_mask(trimap, mask)
    for path in out:
        if path.suffix.lower() not in FORMATS:
            raise InputError(f"--out {path}: unknown hair format {path.suffix!r}; use one "
                             f"of {', '.join(FORMATS)}")
    options = PipelineOptions.parse(
        n_strands=strands, n_strokes=strokes, face_index=face_index,
        patch_size=patch_size, fringe_ratio=fringe_ratio, fringe_length=fringe_length,
        seed=seed, formats=[p.suffix.lower() for p in out], method=method)
    # Validate every input before the slow part.
    if not portrait.is_file():
        raise InputError(f"portrait {portrait} does not exist")
    cam = AffineCamera.load(camera) if camera is not None else None
    head_model = chs_db = None
    if head is not None:
        from ..head import load_head

        head_model = load_head(head)
    if chs is not None:
        from ..chs import CHSDatabase

        chs_db = CHSDatabase.load(chs)
    elif options.method == "thesis":
        from ..chs import default_chs_database

        # Built from the procedural library on first use (minutes): show its bars.
        chs_db = default_chs_database(progress=True)
    retrieval = None
    if options.method == "fitted":
        from ..retrieval import default_retrieval_library

        # Built from the procedural library on first use (~20 s): show its bar.
        retrieval = default_retrieval_library(head_model, progress=True)
    pipeline = Pipeline(head=head_model, chs=chs_db, options=options, retrieval=retrieval)
    stages = stages_for(options.method)

    with tqdm(total=100, desc="reconstruct", unit="%", leave=False,
              bar_format="{desc:<24}{percentage:3.0f}%|{bar}| {elapsed}") as bar:
        def progress(stage: str, fraction: float) -> None:
            bar.set_description_str(f"{stage} ({stages.index(stage) + 1}/{len(stages)})")
            bar.n = round(100 * fraction)
            bar.refresh()

        result = pipeline.run(portrait, trimap=trimap, mask=mask, camera=cam,
                              progress=progress)
    for path in out:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_strands(path, result.strands, head=pipeline.head,
                      **_color_kwargs(write_strands, result.hair_color))
        typer.echo(f"wrote {path}")
    folder = out[0].parent
    result.hsd.save(folder / "hsd.json")
    result.camera.save(folder / "camera.json")
    typer.echo(f"wrote {folder / 'hsd.json'} ({len(result.hsd)} strokes), "
               f"{folder / 'camera.json'}")
    if preview:
        _save_preview(folder / "preview.png", result, pipeline.head)
        typer.echo(f"wrote {folder / 'preview.png'}")
    for warning in result.warnings:
        typer.echo(f"warning: {warning}", err=True)
    residual = ("given camera" if result.residual_px is None
                else f"landmark RMS {result.residual_px:.2f} px")
    typer.echo(f"{len(result.strands)} strands, {result.strands.n_points} points; "
               f"{residual}; {result.timings['total']:.1f} s")


def _save_preview(path, result, head) -> None:
    """The portrait beside front and side renders of the hair on the head."""
    import numpy as np
    from PIL import Image

    try:
        from ..formats.color import parse_color
        from ..render import front_side_preview

        colour = getattr(result, "hair_color", None)
        extra = {"hair_color": parse_color(colour, "hair_color")} if colour else {}
        views = front_side_preview(result.strands, head, size=512, **extra)
    except ImportError:  # pragma: no cover - render module not installed
        views = _matplotlib_preview(result.strands, head)
    portrait = Image.fromarray(result.image)
    scale = views.shape[0] / portrait.height
    portrait = portrait.resize((max(1, round(portrait.width * scale)), views.shape[0]),
                               Image.LANCZOS)
    Image.fromarray(np.concatenate([np.asarray(portrait), views], axis=1)).save(path)


def _matplotlib_preview(strands, head):  # pragma: no cover - fallback only
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(10.24, 5.12), dpi=100)
    for ax, (a, b) in zip(axes, ((0, 1), (2, 1)), strict=True):
        for s in strands.subset(slice(None, None, max(1, len(strands) // 3000))):
            ax.plot(s[:, a] * (1 if a != 2 else -1), s[:, b], lw=0.3, color="saddlebrown")
        ax.set_aspect("equal")
        ax.axis("off")
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def _targets(outs: list[Path]) -> tuple[list[Path], list[Path]]:
    """Where ``blend`` and ``edit`` write each ``--out``: ``(hsd_paths, strand_paths)``.

    An ``.hsd.json`` (or ``.json``) gets the HSD; a strand file (``.data .hair .glb .obj
    .usda .usdc``) gets the diffused full head, and the HSD beside it as
    ``<out>.hsd.json``.
    """
    from ..errors import InputError
    from ..formats import FORMATS

    hsd_paths, strand_paths = [], []
    for out in outs:
        name = out.name.lower()
        if name.endswith(".json"):
            hsd_paths.append(out)
        elif out.suffix.lower() in FORMATS or name.endswith(".usd"):
            strand_paths.append(out)
            hsd_paths.append(out.with_name(out.name + ".hsd.json"))
        else:
            raise InputError(f"--out {out}: use an .hsd.json or a strand file "
                             f"({' '.join(FORMATS)})")
    return hsd_paths, strand_paths


def _head(head_dir: Path | None, n_strands: int):
    """The head of ``--head``, else the standard head with ``n_strands`` roots."""
    from ..head import load_head, standard_head

    return load_head(head_dir) if head_dir is not None else standard_head(n_strands)


def _diffuse_and_write(hsd, head, options, hsd_paths, strand_paths, head_dir) -> None:
    """Save ``hsd`` to every HSD path and, when there are strand paths, diffuse it into a
    full head and write that to each (with the head mesh only when ``--head`` was given)."""
    from ..diffusion import diffuse_hairstyle
    from ..formats import write_strands
    from ..progress import tqdm_progress

    for path in hsd_paths:
        hsd.save(path)
        typer.echo(f"wrote {path} ({len(hsd)} strokes)")
    if not strand_paths:
        return
    strands = diffuse_hairstyle(hsd, head, options,
                                progress=tqdm_progress("diffusion", leave=False))
    for path in strand_paths:
        write_strands(path, strands, head=head if head_dir is not None else None)
        typer.echo(f"wrote {path} ({len(strands)} strands)")


def blend_command(
    hsd_files: Annotated[list[Path], typer.Argument(help="HSD files (.hsd.json) to blend.")],
    weights: option(str, "--weights", help="Comma-separated weights, one per HSD, summing to 1."),
    out: _OutFiles,
    strands: _NStrands = 10000,
    head_dir: HeadDir = None,
    patch_size: _PatchSize = 25,
    seed: Seed = 0,
) -> None:
    """Blend hairstyles by their HSDs (thesis §6.1, eq. 6.1) and diffuse the mix."""
    from ..applications import blended_hsd
    from ..diffusion import DiffusionOptions
    from ..errors import InputError
    from ..hsd import HSD

    try:
        gamma = [float(w) for w in weights.split(",")]
    except ValueError:
        raise InputError(f"--weights must be comma-separated numbers, got {weights!r}"
                         ) from None
    hsd_paths, strand_paths = _targets(out)
    hsds = [HSD.load(p) for p in hsd_files]
    options = DiffusionOptions(n_strands=strands, patch_size=patch_size, seed=seed)
    head = _head(head_dir, strands)
    # blend_hsds = blended_hsd + diffusion; split so the diffusion shows progress
    mixed = blended_hsd(hsds, gamma, head, options)
    _diffuse_and_write(mixed, head, options, hsd_paths, strand_paths, head_dir)


def edit_command(
    hsd_file: Annotated[Path, typer.Argument(help="HSD file (.hsd.json) to edit.")],
    out: _OutFiles,
    cut: option(float | None, "--cut",
                help="Keep this fraction of every stroke's length, in (0, 1].") = None,
    extend: option(float | None, "--extend",
                   help="Add this fraction of every stroke's length.") = None,
    curl: option(float | None, "--curl", help="Curl radius, in metres.") = None,
    fringe: option(bool, "--fringe", help="Add a fringe over the forehead.") = False,
    chs_path: option(Path | None, "--chs",
                     help="CHS database (.npz) to draw fringe strokes from.") = None,
    strands: _NStrands = 10000,
    head_dir: HeadDir = None,
    patch_size: _PatchSize = 25,
    seed: Seed = 0,
) -> None:
    """Edit a hairstyle's HSD (cut, extend, curl, fringe; thesis §6.2) and re-diffuse."""
    from ..applications import edit_hsd
    from ..diffusion import DiffusionOptions
    from ..errors import InputError
    from ..hsd import HSD

    if cut is None and extend is None and curl is None and not fringe:
        raise InputError("no edit asked for: give --cut, --extend, --curl or --fringe")
    hsd_paths, strand_paths = _targets(out)
    hsd = HSD.load(hsd_file)
    options = DiffusionOptions(n_strands=strands, patch_size=patch_size, seed=seed)
    needs_head = strand_paths or fringe or extend is not None or curl is not None
    head = _head(head_dir, strands) if needs_head else None
    db = None
    if chs_path is not None:
        from ..chs import CHSDatabase

        db = CHSDatabase.load(chs_path)
    edited = edit_hsd(hsd, cut=cut, extend=extend, curl=curl, fringe=fringe, db=db,
                      head=head, seed=seed)
    if "fringe_ratio" in edited.meta:
        options = DiffusionOptions(**{**options.to_dict(),
                                      "fringe_ratio": edited.meta["fringe_ratio"],
                                      "fringe_length": 1.0})
    _diffuse_and_write(edited, head, options, hsd_paths, strand_paths, head_dir)


def _color_kwargs(writer, color) -> dict:
    """``{"color": color}`` when ``writer`` takes a colour (the writers gain ``color=``
    with the asset-colour work) and a colour is known; else nothing."""
    import inspect

    if color is None:
        return {}
    try:
        params = inspect.signature(writer).parameters
    except (TypeError, ValueError):
        return {}
    return {"color": color} if "color" in params else {}


#: The commands of this area, by name.
COMMANDS = {"reconstruct": reconstruct_command, "blend": blend_command,
            "edit": edit_command}
