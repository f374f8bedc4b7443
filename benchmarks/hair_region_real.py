"""Automatic hair region against hand-painted hair masks of real photos.

Writes the section between ``<!-- hair-region-real -->`` markers of ``docs/hair_region.md``::

    .venv/bin/python benchmarks/hair_region_real.py [--portraits DIR]

``DIR`` (default ``../shared/portraits`` beside the repository) holds ``masked/NAME.png|jpg``
with ``NAME_hair.png`` (0/255 hand masks: CelebAMask-HQ, Figaro-1k, MaskGAN) and
``hairnet/N.png`` with ``N_seg.png``.  Without it the script says so and exits 0: the photos
are research-only and never copied into the repository; nothing here is fitted to them.

Every photo is scored twice in the same run: "before" is the colour classification alone
(``hair_region(..., refine=False)``, the automatic region before the refinement), "after"
the default (headwear left out, bare forehead, GrabCut).  IoU of ``region.mask`` (matte
α ≥ 0.5) against the mask; seconds are wall time of one call.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _docs import publish_table  # noqa: E402

from struct2hair.errors import Struct2HairError  # noqa: E402
from struct2hair.evaluation import mask_iou  # noqa: E402
from struct2hair.hair_region import hair_region  # noqa: E402
from struct2hair.image_io import load_mask, load_portrait  # noqa: E402

BEGIN, END = "<!-- hair-region-real -->", "<!-- /hair-region-real -->"
DOC = ROOT / "docs" / "hair_region.md"


def photo_pairs(root: Path) -> list[tuple[str, str, Path, Path]]:
    """(set, name, photo, mask) for every masked photo under ``root``."""
    pairs = []
    for mask in sorted((root / "masked").glob("*_hair.png")):
        stem = mask.name[: -len("_hair.png")]
        photos = [p for p in mask.parent.glob(stem + ".*") if p.suffix in (".png", ".jpg")]
        if photos:
            pairs.append(("masked", stem, photos[0], mask))
    for mask in sorted((root / "hairnet").glob("*_seg.png")):
        photo = mask.with_name(mask.name.replace("_seg", ""))
        if photo.exists():
            pairs.append(("hairnet", photo.stem, photo, mask))
    return pairs


def score(photo: Path, mask: Path, refine: bool) -> tuple[float, float, str]:
    image = load_portrait(photo)
    reference = load_mask(mask, image.shape) >= 0.5
    start = time.perf_counter()
    try:
        region = hair_region(image, refine=refine)
        iou, note = mask_iou(region.mask, reference), ""
        if region.warnings:
            note = region.warnings[0].split(":")[0]
    except Struct2HairError as exc:
        iou, note = 0.0, exc.code
    return iou, time.perf_counter() - start, note


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # ../shared beside the repository (a worktree one level deeper also finds it).
    default = next((p for p in (ROOT.parent / "shared" / "portraits",
                                ROOT.parents[1] / "shared" / "portraits") if p.is_dir()),
                   ROOT.parent / "shared" / "portraits")
    parser.add_argument("--portraits", type=Path, default=default)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    pairs = photo_pairs(args.portraits) if args.portraits.is_dir() else []
    if not pairs:
        print(f"skipped: no masked photos under {args.portraits}")
        return 0
    rows = []
    for group, name, photo, mask in pairs:
        before = score(photo, mask, refine=False)
        after = score(photo, mask, refine=True)
        rows.append((group, name, before, after))
        print(f"{group:8s} {name:24s} before {before[0]:.3f} ({before[1]:.1f} s)  "
              f"after {after[0]:.3f} ({after[1]:.1f} s) {after[2]}", flush=True)
    lines = ["| set | photo | IoU before | IoU after | s before | s after | note |",
             "|---|---|---:|---:|---:|---:|---|"]
    for group, name, b, a in rows:
        lines.append(f"| {group} | {name} | {b[0]:.3f} | {a[0]:.3f} | {b[1]:.1f} | {a[1]:.1f} "
                     f"| {a[2]} |")
    for group in ("masked", "hairnet"):
        sel = [r for r in rows if r[0] == group]
        if sel:
            b = np.array([r[2][0] for r in sel])
            a = np.array([r[3][0] for r in sel])
            lines.append(f"| **{group}** | mean of {len(sel)} (min) | **{b.mean():.3f}** "
                         f"({b.min():.2f}) | **{a.mean():.3f}** ({a.min():.2f}) | | | |")
    publish_table(lines, DOC, BEGIN, END, write=not args.no_write, new_page="# Hair region\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
