"""CLI commands of the image area: ``relief`` (bas-relief) and ``sketch``."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this area's commands to the main app."""
    _register_relief(app)
    _register_sketch(app)


def _register_relief(app: typer.Typer) -> None:
    """The ``relief`` command (owned by the image_a area)."""


def _register_sketch(app: typer.Typer) -> None:
    """The ``sketch`` command (owned by the sketch area)."""

    # Annotations are plain builtins (str, int): this module's header is shared, and typer
    # resolves annotation strings in the module's globals.
    @app.command("sketch")
    def sketch(
        portrait: str = typer.Argument(..., help="Portrait image (JPEG, PNG, WebP)."),
        out: str = typer.Option(..., "--out", "-o", help="Output directory (created)."),
        trimap: str | None = typer.Option(
            None, "--trimap", help="Hair trimap: 0 background, 255 hair, grey unknown."),
        mask: str | None = typer.Option(
            None, "--mask", help="Hair mask or alpha (grey or RGBA), instead of a trimap."),
        strokes: int = typer.Option(50, "--strokes", min=1, max=500,
                                    help="Number of sketch strokes (clusters)."),
        seed: int = typer.Option(0, "--seed", help="Seed of the clustering."),
        method: str = typer.Option("gabor", "--method",
                                   help="Orientation filter: gabor, steerable, dog, sobel."),
        include_strands: bool = typer.Option(
            False, "--include-strands",
            help="Also store the traced and connected strands in sketch.json."),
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

        if trimap is not None and mask is not None:
            raise InputError("give --trimap or --mask, not both")
        out_dir = Path(out)
        if out_dir.exists() and not out_dir.is_dir():
            raise InputError(f"--out {out_dir} exists and is not a directory")
        steps = list(sk.SKETCH_STEPS) + ["writing"]
        with tqdm(total=len(steps), desc="sketch", unit="step", leave=False) as bar:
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
            pictures = {
                "orientation.png": orientation_to_rgb(fld.theta, fld.confidence),
                "confidence.png": sk.confidence_to_rgb(fld.confidence, fld.mask),
                "traced.png": sk.draw_strands(image, result.sketch.traced),
                "sketch.png": sk.draw_strands(image, result.sketch.strokes, mark_roots=True,
                                              thickness=2),
            }
            for name, rgb in pictures.items():
                cv2.imwrite(str(out_dir / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            bar.update(1)
        s = result.sketch
        total = sum(result.timings.values())
        typer.echo(f"wrote {out_dir}: {len(s.strokes)} strokes from {len(s.connected)} "
                   f"connected / {len(s.traced)} traced strands in {total:.2f} s "
                   + " ".join(f"{k}={v:.2f}" for k, v in result.timings.items()))
