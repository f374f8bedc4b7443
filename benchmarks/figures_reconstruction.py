"""README pictures: package-sample portraits reconstructed by both methods.

Writes ``docs/images/reconstruction_<name>.png``: the portrait, then the fitted method's
front and side views, then the thesis method's, each in the hair colour estimated from the
photo (or the error a user would get, in words). Only images that installed packages
ship are used (skimage's astronaut, matplotlib's grace_hopper), so anyone can regenerate
them::

    .venv/bin/python benchmarks/figures_reconstruction.py
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import cv2
import matplotlib
import numpy as np
from PIL import Image, ImageDraw
from skimage import data

from struct2hair.errors import Struct2HairError
from struct2hair.pipeline import Pipeline
from struct2hair.render import DEFAULT_HAIR_RGB, front_side_preview

OUT = Path(__file__).resolve().parents[1] / "docs" / "images"
SIZE = 384


def _portraits() -> dict[str, np.ndarray]:
    hopper = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    return {"astronaut": data.astronaut(),
            "grace_hopper": np.asarray(Image.open(hopper).convert("RGB"))}


def _labelled(image: np.ndarray, text: str) -> np.ndarray:
    picture = Image.fromarray(image)
    ImageDraw.Draw(picture).text((8, 6), text, fill=(20, 20, 20))
    return np.asarray(picture)


def figure(name: str, portrait: np.ndarray, pipe: Pipeline) -> Path:
    h, w = portrait.shape[:2]
    scale = SIZE / h
    panels = [_labelled(cv2.resize(portrait, (int(round(w * scale)), SIZE),
                                   interpolation=cv2.INTER_AREA), "portrait")]
    for method in ("fitted", "thesis"):
        try:
            result = pipe.run(portrait, options={"method": method})
        except Struct2HairError as exc:  # shown, not hidden: what a user would get
            blank = np.full((SIZE, 2 * SIZE, 3), 235, np.uint8)
            text = textwrap.fill(f"{method}: error[{exc.code}] {exc.message}", 90)
            panels.append(_labelled(blank, text))
            continue
        views = front_side_preview(result.strands, pipe.head, size=SIZE,
                                   hair_color=result.hair_color or DEFAULT_HAIR_RGB)
        panels.append(_labelled(views, f"{method}: front | side ({result.hair_color}, "
                                       f"{len(result.strands)} strands)"))
    path = OUT / f"reconstruction_{name}.png"
    Image.fromarray(np.concatenate(panels, axis=1)).save(path, optimize=True)
    return path


def main() -> None:
    pipe = Pipeline()
    for name, portrait in _portraits().items():
        print(figure(name, portrait, pipe))


if __name__ == "__main__":
    main()
