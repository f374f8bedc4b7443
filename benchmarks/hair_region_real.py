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

It also draws where the default region is wrong, one tile per photo (the photo beside it
with the region's hair that the mask has in green, spill in red, missed hair in blue), to
``build/results/hair_region_real_sheet.png``: outside the repository (``build/`` is
ignored), because the photos may not be redistributed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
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
SHEET = ROOT / "build" / "results" / "hair_region_real_sheet.png"
#: Overlay colours (RGB) of the sheet: hair both agree on, spill, missed hair.
AGREED, SPILL, MISSED = (0, 200, 0), (255, 0, 0), (0, 80, 255)
TILE_HEIGHT = 320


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


def score(image: np.ndarray, reference: np.ndarray, refine: bool
          ) -> tuple[float, float, str, np.ndarray | None]:
    """IoU against ``reference``, seconds, note, and the region's mask (None on failure)."""
    start = time.perf_counter()
    found = None
    try:
        region = hair_region(image, refine=refine)
        found = region.mask
        iou, note = mask_iou(found, reference), ""
        if region.warnings:
            note = region.warnings[0].split(":")[0]
    except Struct2HairError as exc:
        iou, note = 0.0, exc.code
    return iou, time.perf_counter() - start, note, found


def error_overlay(image: np.ndarray, reference: np.ndarray, found: np.ndarray | None,
                  alpha: float = 0.45) -> np.ndarray:
    """``image`` (H, W, 3) uint8 tinted where ``found`` and ``reference`` (H, W) bool agree
    on hair (:data:`AGREED`), where only ``found`` is hair (:data:`SPILL`) and where only
    ``reference`` is (:data:`MISSED`); ``found`` None (the region failed) is no hair."""
    found = np.zeros_like(reference) if found is None else found
    tint = np.zeros(image.shape, np.float32)
    for where, colour in ((found & reference, AGREED), (found & ~reference, SPILL),
                          (~found & reference, MISSED)):
        tint[where] = colour
    weight = alpha * (found | reference)[..., None]
    return (image * (1.0 - weight) + tint * weight).astype(np.uint8)


def _tile(image, overlay, title: str) -> np.ndarray:
    """Photo | overlay, ``TILE_HEIGHT`` pixels tall, ``title`` drawn over the photo."""
    h, w = image.shape[:2]
    size = (max(1, round(w * TILE_HEIGHT / h)), TILE_HEIGHT)
    pair = np.concatenate([cv2.resize(image, size, interpolation=cv2.INTER_AREA),
                           cv2.resize(overlay, size, interpolation=cv2.INTER_AREA)], axis=1)
    cv2.putText(pair, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 0), 1,
                cv2.LINE_AA)
    return pair


def write_sheet(tiles: list[np.ndarray], path: Path, columns: int = 2) -> None:
    """``tiles`` (RGB, one height) in rows of ``columns``, padded white, as a PNG."""
    width = max(t.shape[1] for t in tiles)
    padded = [np.pad(t, ((0, 0), (0, width - t.shape[1]), (0, 0)), constant_values=255)
              for t in tiles]
    padded += [np.full_like(padded[0], 255)] * (-len(padded) % columns)
    rows = [np.concatenate(padded[i:i + columns], axis=1)
            for i in range(0, len(padded), columns)]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # ../shared beside the repository (a worktree one level deeper also finds it).
    default = next((p for p in (ROOT.parent / "shared" / "portraits",
                                ROOT.parents[1] / "shared" / "portraits") if p.is_dir()),
                   ROOT.parent / "shared" / "portraits")
    parser.add_argument("--portraits", type=Path, default=default)
    parser.add_argument("--no-write", action="store_true", help="print only")
    parser.add_argument("--sheet", type=Path, default=SHEET,
                        help="the overlays' picture (default build/results/...)")
    args = parser.parse_args(argv)
    pairs = photo_pairs(args.portraits) if args.portraits.is_dir() else []
    if not pairs:
        print(f"skipped: no masked photos under {args.portraits}")
        return 0
    rows, tiles = [], []
    for group, name, photo, mask in pairs:
        image = load_portrait(photo)
        reference = load_mask(mask, image.shape) >= 0.5
        before = score(image, reference, refine=False)[:3]
        *after, found = score(image, reference, refine=True)
        rows.append((group, name, before, after))
        tiles.append(_tile(image, error_overlay(image, reference, found),
                           f"{group}/{name} IoU {after[0]:.3f} {after[2]}"))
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
    write_sheet(tiles, args.sheet)
    print(f"overlays (green: hair both agree on, red: spill, blue: missed): {args.sheet}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
