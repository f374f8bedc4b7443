"""Pictures and numbers for docs/volume.md: hair volumes and growth inside them.

1. **Regrowth**: for a few library families, the hairstyle's volume
   (:func:`volume_from_strands`) and 10,000 strands grown in it from the head's roots
   (:func:`grow_strands`); front and side renders of the original and the regrown
   hairstyle, the front / side mask IoU between them and the length error of strands
   grown from the original's own roots.
2. **Volume slices**: occupancy coloured by orientation, mid-sagittal and horizontal.
3. **Fitting a prior to a photo**: the volume of one family (the *prior*) carved to the
   front hair mask of another (the *target*, rendered with its ground-truth orientation
   map), extruded where the mask shows hair the prior lacks, its visible orientation
   constrained to the target's orientation map; strands regrown, then cleaned
   (:func:`clean_strands`).  Front IoU against the target mask before and after.

Usage::

    .venv/bin/python benchmarks/figures_volume.py [--no-write]
"""

from __future__ import annotations

import argparse
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _docs import IMAGES  # noqa: E402

from struct2hair.camera import AffineCamera  # noqa: E402
from struct2hair.cleanup import clean_strands  # noqa: E402
from struct2hair.evaluation import mask_iou  # noqa: E402
from struct2hair.head import standard_head  # noqa: E402
from struct2hair.library import generate_hairstyle  # noqa: E402
from struct2hair.render import render_ground_truth, render_strands, standard_views  # noqa: E402
from struct2hair.volume import (  # noqa: E402
    carve_to_region,
    constrain_orientation,
    extrude_to_region,
    grow_strands,
    volume_from_strands,
)

FAMILIES = ("short_straight", "bob", "long_wavy", "curly", "tied_back")
PAIRS = (("bob", "shoulder_length"), ("short_straight", "side_part"),
         ("long_straight", "bob"))
SIZE = 320


def regrowth(head, views, rows):
    fig, axes = plt.subplots(len(FAMILIES), 4, figsize=(10, 2.6 * len(FAMILIES)))
    roots = head.spread_root_indices(10_000)
    for r, family in enumerate(FAMILIES):
        original, _ = generate_hairstyle(family, head, seed=1, n_strands=4000)
        t0 = time.perf_counter()
        volume = volume_from_strands(original, head)
        t_vol = time.perf_counter() - t0
        t0 = time.perf_counter()
        grown = grow_strands(volume, head, roots)
        t_grow = time.perf_counter() - t0
        same_roots = grow_strands(volume, head, original.roots)
        length_err = np.abs(same_roots.lengths() - original.lengths())
        ious = []
        for view in ("front", "side"):
            a = render_ground_truth(original, views[view], SIZE, head=head).mask
            b = render_ground_truth(grown, views[view], SIZE, head=head).mask
            ious.append(mask_iou(a, b))
        rows.append((family, volume.n_occupied, t_vol, t_grow, ious[0], ious[1],
                     1000 * float(np.median(length_err)), 1000 * float(length_err.mean()),
                     1000 * float(np.median(original.lengths()))))
        panels = [(original, "front"), (original, "side"), (grown, "front"), (grown, "side")]
        for c, (strands, view) in enumerate(panels):
            ax = axes[r, c]
            ax.imshow(render_strands(strands, views[view], SIZE, head=head))
            ax.set_axis_off()
            who = "library" if c < 2 else "grown in its volume"
            ax.set_title(f"{family}: {who}, {view}", fontsize=8)
        if family == "bob":
            slices(volume, head, IMAGES / "volume_slices.png", family)
    fig.tight_layout()
    fig.savefig(IMAGES / "volume_regrowth.png", dpi=80)
    plt.close(fig)


def slices(volume, head, path, family):
    """Mid-sagittal (x = 0) and horizontal (eye height) slices, RGB = orientation."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.6))
    ix = int(round((0.0 - volume.origin[0]) / volume.voxel_size))
    iy = int(round((0.0 - volume.origin[1]) / volume.voxel_size))
    for ax, (name, occ, ori, extent, labels) in zip(axes, [
        ("sagittal slice x = 0 (face to the right)", volume.occupancy[ix],
         volume.orientation[ix],
         [volume.bounds[0, 2], volume.bounds[1, 2], volume.bounds[0, 1], volume.bounds[1, 1]],
         ("z (m)", "y (m)")),
        ("horizontal slice y = 0 (face down)", volume.occupancy[:, iy].T,
         volume.orientation[:, iy].transpose(1, 0, 2),
         [volume.bounds[0, 0], volume.bounds[1, 0], volume.bounds[1, 2], volume.bounds[0, 2]],
         ("x (m)", "z (m)"))], strict=True):
        rgb = np.where(occ[..., None], 0.5 + 0.5 * ori, 1.0)
        ax.imshow(rgb, origin="lower" if "sagittal" in name else "upper", extent=extent,
                  interpolation="nearest")
        ax.set_title(f"{family} volume: {name}", fontsize=9)
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
    # head outline on both slices
    vx = head.vertices
    near = np.abs(vx[:, 0]) < 0.002
    axes[0].plot(vx[near, 2], vx[near, 1], ",", color="0.3")
    near = np.abs(vx[:, 1]) < 0.002
    axes[1].plot(vx[near, 0], vx[near, 2], ",", color="0.3")
    fig.suptitle("occupancy coloured by root-to-tip direction (RGB = 0.5 + 0.5 (x, y, z)); "
                 "grey: head surface", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def fitting(head, views, rows):
    cam = AffineCamera(views["front"])
    fig, axes = plt.subplots(len(PAIRS), 5, figsize=(12.5, 2.7 * len(PAIRS)))
    roots = head.spread_root_indices(10_000)
    for r, (prior_family, target_family) in enumerate(PAIRS):
        prior, _ = generate_hairstyle(prior_family, head, seed=2, n_strands=4000)
        target, _ = generate_hairstyle(target_family, head, seed=3, n_strands=4000)
        gt = render_ground_truth(target, views["front"], SIZE, head=head)
        volume = volume_from_strands(prior, head)
        before = grow_strands(volume, head, roots)
        t0 = time.perf_counter()
        fitted = carve_to_region(volume, cam, gt.mask, head=head)
        fitted = extrude_to_region(fitted, cam, gt.mask, head)
        conf = gt.mask.astype(np.float32)
        fitted = constrain_orientation(fitted, cam, gt.orientation, conf, gt.mask, head=head)
        after = grow_strands(fitted, head, roots)
        cleaned, report = clean_strands(after, head, camera=cam, region_mask=gt.mask)
        t_fit = time.perf_counter() - t0
        iou = []
        for strands in (before, after, cleaned):
            iou.append(mask_iou(render_ground_truth(strands, views["front"], SIZE,
                                                    head=head).mask, gt.mask))
        side_gt = render_ground_truth(target, views["side"], SIZE, head=head).mask
        side = mask_iou(render_ground_truth(cleaned, views["side"], SIZE, head=head).mask,
                        side_gt)
        removed = {k: v for k, v in report.items() if v and k not in ("input", "output")}
        rows.append((prior_family, target_family, iou[0], iou[1], iou[2], side, t_fit,
                     removed))
        panels = [(render_strands(target, views["front"], SIZE, head=head), "target (photo)"),
                  (render_strands(before, views["front"], SIZE, head=head),
                   f"prior {prior_family} regrown"),
                  (render_strands(cleaned, views["front"], SIZE, head=head),
                   "carved + extruded + constrained"),
                  (render_strands(cleaned, views["side"], SIZE, head=head), "same, side"),
                  (render_strands(target, views["side"], SIZE, head=head), "target, side")]
        for c, (img, title) in enumerate(panels):
            axes[r, c].imshow(img)
            axes[r, c].set_axis_off()
            axes[r, c].set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(IMAGES / "volume_fitting.png", dpi=80)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print the tables only")
    args = parser.parse_args()
    head = standard_head()
    bounds = np.concatenate([head.vertices, head.vertices * [1.6, 1.0, 1.6]
                             + [0, -0.25, 0]])
    views = standard_views(bounds, SIZE)
    grow_strands(volume_from_strands(generate_hairstyle("bob", head, seed=0,
                                                        n_strands=300)[0], head),
                 head, np.arange(10))                                # compile kernels
    regrow_rows, fit_rows = [], []
    regrowth(head, views, regrow_rows)
    fitting(head, views, fit_rows)
    print("| family | voxels | volume (s) | 10k growth (s) | front IoU | side IoU "
          "| median / mean length error (mm) | median length (mm) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for f, n, tv, tg, fi, si, le, lm, ml in regrow_rows:
        print(f"| {f} | {n:,} | {tv:.2f} | {tg:.2f} | {fi:.2f} | {si:.2f} | {le:.1f} / "
              f"{lm:.1f} | {ml:.0f} |")
    print()
    print("| prior | target | front IoU prior | grown in fitted volume | after clean-up "
          "| side IoU | fit + grow + clean (s) | clean-up removed/trimmed |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for p, t, b, a, c, s, tf, removed in fit_rows:
        print(f"| {p} | {t} | {b:.2f} | {a:.2f} | {c:.2f} | {s:.2f} | {tf:.2f} | {removed} |")
    if not args.no_write:
        print("pictures in docs/images/volume_*.png")


if __name__ == "__main__":
    main()
