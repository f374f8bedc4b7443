"""End-to-end cost of a 12-megapixel photo against a 1-megapixel one (head crop).

Writes the section between ``<!-- phone-photos -->`` markers of ``docs/hair_region.md``::

    .venv/bin/python benchmarks/phone_photos.py

The photos are made from the astronaut (scikit-image's sample): the portrait placed in a
4:3 frame (a blurred, mirrored surround) at 4000x3000 (12 MP) and 1155x866 (1 MP).  The
pipeline uses a small CHS database (two procedural hairstyles, as the tests do) and 1,000
strands, so that the image stages dominate.  "before" is the same pipeline with the head
crop disabled (``pipeline.WORK_SIDE`` raised above the photo), measured in the same run.
Wall seconds, best of ``--repeats``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from _docs import publish_table  # noqa: E402
from _timing import best_time_and_result  # noqa: E402

BEGIN, END = "<!-- phone-photos -->", "<!-- /phone-photos -->"
DOC = ROOT / "docs" / "hair_region.md"


def framed_photo(width: int, height: int) -> np.ndarray:
    """The astronaut in a 4:3 photo of ``width`` x ``height`` pixels."""
    from skimage import data

    portrait = data.astronaut()
    side = height
    face = cv2.resize(portrait, (side, side), interpolation=cv2.INTER_CUBIC if side > 512
                      else cv2.INTER_AREA)
    surround = cv2.GaussianBlur(cv2.resize(portrait[:, ::-1], (width, height)), (0, 0),
                                max(2.0, width / 200))
    out = surround.copy()
    left = (width - side) // 2
    out[:, left:left + side] = face
    return out


def small_pipeline():
    from conftest import _gravity_hsd

    from struct2hair.chs import build_chs_database
    from struct2hair.head import standard_head
    from struct2hair.pipeline import Pipeline

    head = standard_head(n_roots=1000)
    chs = build_chs_database(
        [("short", _gravity_hsd(head, 300, seed=1, front_length=0.06, back_length=0.12).strokes),
         ("long", _gravity_hsd(head, 300, seed=2, front_length=0.1, back_length=0.3).strokes)],
        k=25, m=50, seed=0, progress=False)
    return Pipeline(head=head, chs=chs, options={"n_strands": 1000, "n_strokes": 20})


def main(argv=None) -> int:
    import struct2hair.pipeline as pl
    from struct2hair.evaluation import mask_iou

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    pipeline = small_pipeline()
    photos = {"1 MP (1155x866)": framed_photo(1155, 866),
              "12 MP (4000x3000)": framed_photo(4000, 3000)}
    rows, results = [], {}
    for name, photo in photos.items():
        seconds, result = best_time_and_result(lambda p=photo: pipeline.run(p), args.repeats)
        results[name] = result
        rows.append((name, "head crop", seconds, result.timings))
    saved = pl.WORK_SIDE
    pl.WORK_SIDE = 10 ** 6
    try:
        seconds, before = best_time_and_result(
            lambda: pipeline.run(photos["12 MP (4000x3000)"]), 1)
    finally:
        pl.WORK_SIDE = saved
    rows.append(("12 MP (4000x3000)", "before (whole photo)", seconds, before.timings))
    base = rows[0][2]
    lines = ["| photo | path | total s | × 1 MP | landmarks | hair_region | orientation |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for name, path, secs, tim in rows:
        lines.append(f"| {name} | {path} | {secs:.2f} | {secs / base:.2f} | "
                     f"{tim['landmarks']:.2f} | {tim['hair_region']:.2f} | "
                     f"{tim['orientation']:.2f} |")
    iou = mask_iou(results["12 MP (4000x3000)"].region.mask, before.region.mask)
    lines.append("")
    lines.append(f"Hair mask of the 12 MP photo, head crop against whole photo: IoU {iou:.3f}.")
    publish_table(lines, DOC, BEGIN, END, write=not args.no_write, new_page="# Hair region\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
