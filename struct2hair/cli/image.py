"""CLI commands of the image area: ``relief`` (bas-relief) and ``sketch``.

Every command is a module-level function; :data:`COMMANDS` lists them for
struct2hair/cli/__init__.py to register.
"""

from __future__ import annotations

import typer

from ._options import MaskFile, PortraitArg, TrimapFile, option, refuse_trimap_and_mask


def relief_command(
    portrait: PortraitArg,
    out: option(str, "--out", "-o",
                help="Output mesh: .stl, .obj or .glb (a shaded .png is written "
                     "beside it)."),
    trimap: TrimapFile = None,
    mask: MaskFile = None,
    filter_name: option(str, "--filter",
                        help="Pre-processing filter: gabor, steerable, dog or sobel.") = "gabor",
    depth: option(float, "--depth", help="Relief depth in millimetres.") = 4.0,
    base: option(float, "--base", help="Back plate thickness in millimetres.") = 2.0,
    width_mm: option(float, "--width",
                     help="Width of the hair region's bounding box, in millimetres.") = 100.0,
    dome: option(float, "--dome",
                 help="Share of the depth given to a rounded base (0 to 1).") = 0.5,
    compression: option(str, "--compression",
                        help="Gradient compression: attenuation, log, none.") = "attenuation",
    max_side: option(int, "--max-side",
                     help="Working resolution (long side, pixels) of the relief.") = 640,
) -> None:
    """Carve a bas-relief of the hair (thesis §6.3): filter, unsharp mask, compress the
    gradient, solve the Poisson equation, and write a printable solid."""
    from pathlib import Path

    import numpy as np
    from PIL import Image
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ..errors import InputError
    from ..hair_region import hair_region
    from ..image_io import load_mask, load_portrait, load_trimap
    from ..orientation import METHODS
    from ..relief import COMPRESSIONS, bas_relief, relief_mesh, shade_relief

    out_path = Path(out)
    if out_path.suffix.lower() not in (".stl", ".obj", ".glb"):
        raise InputError(f"--out must end in .stl, .obj or .glb, got {out_path.name!r}")
    if filter_name not in METHODS:
        raise InputError(f"--filter must be one of {', '.join(METHODS)}, got {filter_name!r}")
    if compression not in COMPRESSIONS:
        raise InputError(f"--compression must be one of {', '.join(COMPRESSIONS)}, "
                         f"got {compression!r}")
    if not (1.0 <= width_mm <= 5000.0):
        raise InputError(f"--width must be between 1 and 5000 mm, got {width_mm}")
    refuse_trimap_and_mask(trimap, mask)

    stages = ["load", "hair region", "filter + Poisson", "mesh", "write"]
    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  transient=True) as progress:
        task = progress.add_task(stages[0], total=len(stages))
        image = load_portrait(portrait)
        tri = load_trimap(trimap, image.shape) if trimap is not None else None
        msk = load_mask(mask, image.shape) if mask is not None else None
        progress.update(task, advance=1, description=stages[1])
        region = hair_region(image, trimap=tri, mask=msk)
        progress.update(task, advance=1, description=stages[2])
        # Work (and mesh) at most at max_side pixels: a 12-Mpixel photo would
        # otherwise give tens of millions of triangles.
        scale = min(1.0, max_side / max(image.shape[:2]))
        hair = region.mask
        if scale < 1.0:
            import cv2

            size = (max(1, round(image.shape[1] * scale)),
                    max(1, round(image.shape[0] * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            hair = cv2.resize(region.alpha, size, interpolation=cv2.INTER_AREA) >= 0.5
        height = bas_relief(image, hair, filter_name, depth=depth, dome=dome,
                            compression=compression, max_side=max_side)
        progress.update(task, advance=1, description=stages[3])
        rows, cols = np.flatnonzero(hair.any(axis=1)), np.flatnonzero(hair.any(axis=0))
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        pixel_size = width_mm / max(1, c1 - c0)
        crop = np.s_[max(0, r0 - 1):r1 + 1, max(0, c0 - 1):c1 + 1]
        mesh = relief_mesh(height[crop], hair[crop], pixel_size=pixel_size, base=base)
        progress.update(task, advance=1, description=stages[4])
        out_path.parent.mkdir(parents=True, exist_ok=True)
        mesh.export(out_path)
        shaded = shade_relief(height[crop] / pixel_size, hair[crop])
        png_path = out_path.with_suffix(".png")
        Image.fromarray(shaded).save(png_path)
        progress.update(task, advance=1)
    typer.echo(f"wrote {out_path}: {len(mesh.faces)} triangles, "
               f"{mesh.extents[0]:.1f} x {mesh.extents[1]:.1f} x {mesh.extents[2]:.1f} mm, "
               f"watertight={mesh.is_watertight}; preview {png_path}")


def sketch_command(
    portrait: PortraitArg,
    out: option(str, "--out", "-o", help="Output directory (created)."),
    trimap: TrimapFile = None,
    mask: MaskFile = None,
    strokes: option(int, "--strokes", help="Number of sketch strokes (clusters), 1-1000.") = 50,
    seed: option(int, "--seed", help="Seed of the clustering.") = 0,
    method: option(str, "--method",
                   help="Orientation filter: gabor, steerable, dog, sobel.") = "gabor",
    include_strands: option(bool, "--include-strands",
                            help="Also store the traced and connected strands in "
                                 "sketch.json.") = False,
) -> None:
    """Extract the 2D hair sketch of a portrait (thesis chapter 4).

    Writes sketch.json (strokes as pixel polylines, root first), orientation.npy
    (H x W float32 radians in [0, pi), NaN outside the hair), confidence.npy and the
    pictures orientation.png, confidence.png, traced.png and sketch.png.
    """
    from pathlib import Path

    import cv2
    import numpy as np
    from tqdm import tqdm

    from .. import sketch as sk
    from ..errors import InputError
    from ..orientation import orientation_to_rgb

    refuse_trimap_and_mask(trimap, mask)
    if not 1 <= strokes <= 1000:
        raise InputError(f"--strokes must be between 1 and 1000, got {strokes}")
    out_dir = Path(out)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir} exists and is not a directory")
    steps = list(sk.SKETCH_STEPS) + ["writing"]
    # disable=None: no bar when stderr is not a terminal (pipes, logs, tests)
    with tqdm(total=len(steps), desc="sketch", unit="step", leave=False,
              disable=None) as bar:
        done = {"n": 0}

        def progress(step: str, fraction: float) -> None:
            target = min(int(round(fraction * len(sk.SKETCH_STEPS))), len(sk.SKETCH_STEPS))
            bar.update(target - done["n"])
            done["n"] = target
            bar.set_postfix_str(step)

        result = sk.sketch_pipeline(portrait, trimap=trimap, mask=mask, n_strokes=strokes,
                                    seed=seed, method=method, progress=progress)
        bar.set_postfix_str("writing")
        out_dir.mkdir(parents=True, exist_ok=True)
        fld, image = result.field, result.image
        result.sketch.params["timings_s"] = {k: round(v, 4)
                                             for k, v in result.timings.items()}
        result.sketch.save(out_dir / "sketch.json", include_strands=include_strands)
        np.save(out_dir / "orientation.npy", fld.theta.astype(np.float32))
        np.save(out_dir / "confidence.npy", fld.confidence.astype(np.float32))
        headwear = getattr(result.region, "headwear", None)
        pictures = {
            "orientation.png": orientation_to_rgb(fld.theta, fld.confidence),
            "confidence.png": sk.confidence_to_rgb(fld.confidence, fld.mask),
            "traced.png": sk.draw_strands(image, result.sketch.traced, excluded=headwear),
            "sketch.png": sk.draw_strands(image, result.sketch.strokes, mark_roots=True,
                                          thickness=2, excluded=headwear),
        }
        for name, rgb in pictures.items():
            cv2.imwrite(str(out_dir / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        bar.update(1)
    s = result.sketch
    total = sum(result.timings.values())
    typer.echo(f"wrote {out_dir}: {len(s.strokes)} strokes from {len(s.connected)} "
               f"connected / {len(s.traced)} traced strands in {total:.2f} s "
               + " ".join(f"{k}={v:.2f}" for k, v in result.timings.items()))


#: The commands of this area, by name.
COMMANDS = {"relief": relief_command, "sketch": sketch_command}
