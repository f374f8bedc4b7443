"""Automatic hair region on synthetic renders of the library's hairstyles (tuning set).

Writes the section between ``<!-- hair-region-synthetic -->`` markers of
``docs/hair_region.md``::

    .venv/bin/python benchmarks/hair_region_synthetic.py [--no-write]

Seven families (receding hairline, bald sides, short, bob, long wavy, curly, fringe) in
four colours (brown, blonde, grey, red), each rendered at 384 px with a painted face, the
head turned by 0, 20 or -25 degrees and one of three backgrounds (light grey-blue, dark,
cream), cycled so that every family meets several.  The truth is the rendered hair region
(``eval_set.hair_region_mask``).  Four more cases are *dressed* (``eval_set.draw_jacket``:
a dark jacket of about the hair's colour beside the jaw, a light shirt, stubble): the
clothes the colour classification took for hair; their table gives the jacket's pixels
in the mask too, and their mean is kept apart from the 28 bare renders'.  "Before" is
the colour classification alone
(``hair_region(..., refine=False)``), "after" the default, in the same run.  This is the
set the refinement's constants were tuned on (with the HairNet masks and the HairStep
photos by eye); the real hand-masked photos of ``benchmarks/hair_region_real.py`` are not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _docs import write_section  # noqa: E402

from struct2hair.errors import Struct2HairError  # noqa: E402
from struct2hair.evaluation import mask_iou  # noqa: E402
from struct2hair.hair_region import hair_region  # noqa: E402

BEGIN, END = "<!-- hair-region-synthetic -->", "<!-- /hair-region-synthetic -->"
DOC = ROOT / "docs" / "hair_region.md"
FAMILIES = ("receding", "bald_sides", "short_straight", "bob", "long_wavy", "curly", "fringe")
COLOURS = {"brown": "#5c3d26", "blonde": "#d9b373", "grey": "#b3b3b3", "red": "#99331a"}
YAWS = (0.0, 20.0, -25.0)
BACKGROUNDS = ((190, 200, 210), (40, 45, 50), (230, 225, 215))


def cases():
    """(family, colour, yaw, image, truth) for every case, deterministic."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head, size, k = standard_head(), 384, 0
    for family in FAMILIES:
        strands, _ = generate_hairstyle(family, head, seed=5, n_strands=3000)
        for name, colour in COLOURS.items():
            k += 1
            yaw = YAWS[k % 3]
            camera = eval_camera(size, yaw_deg=yaw)
            image = render_strands(strands, camera.P, size, head=head, seed=k,
                                   background=np.array(BACKGROUNDS[k % 3], np.uint8),
                                   face_features=True, hair_color=colour)
            truth = hair_region_mask(render_ground_truth(strands, camera.P, size,
                                                         head=head).mask)
            yield family, name, yaw, image, truth


#: (family, colour, yaw, beard) of the dressed cases: long dark hair over the jacket, a
#: short-haired dark head with a full beard and the collar up beside it, and two more.
DRESSED = (("long_wavy", "#2a1c14", 0.0, (0.08, 0.35, 0.6)),
           ("short_straight", "#2a1c14", 0.0, (0.15, 0.2, 0.8)),
           ("shoulder_length", "#5c3d26", 20.0, (0.08, 0.35, 0.6)),
           ("very_long", "#d9b373", -25.0, (0.0, 1.0, 0.0)))


def dressed_cases():
    """(family, colour, yaw, image, truth, jacket) of the dressed cases, deterministic."""
    from struct2hair.eval_set import draw_jacket, eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head, size = standard_head(), 384
    for k, (family, colour, yaw, beard) in enumerate(DRESSED):
        strands, _ = generate_hairstyle(family, head, seed=5, n_strands=3000)
        camera = eval_camera(size, yaw_deg=yaw)
        image = render_strands(strands, camera.P, size, head=head, seed=3,
                               background=np.array(BACKGROUNDS[0], np.uint8),
                               face_features=True, hair_color=colour)
        truth = hair_region_mask(render_ground_truth(strands, camera.P, size,
                                                     head=head).mask)
        dressed, jacket = draw_jacket(image, truth, camera.project(head.landmarks), seed=k,
                                      beard=beard)
        yield family, colour, yaw, dressed, truth, jacket


def region_mask(image, refine: bool) -> np.ndarray:
    try:
        return hair_region(image, refine=refine).mask
    except Struct2HairError:
        return np.zeros(image.shape[:2], bool)


def score(image, truth, refine: bool) -> float:
    return mask_iou(region_mask(image, refine), truth)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    rows = []
    for family, colour, yaw, image, truth in cases():
        before, after = score(image, truth, False), score(image, truth, True)
        rows.append((family, colour, yaw, before, after))
        print(f"{family:14s} {colour:6s} yaw {yaw:+4.0f}  before {before:.3f}  after {after:.3f}",
              flush=True)
    lines = ["| family | " + " | ".join(f"{c} before / after" for c in COLOURS) + " |",
             "|---|" + "---:|" * len(COLOURS)]
    for family in FAMILIES:
        cells = [f"{b:.2f} / {a:.2f}" for f, _, _, b, a in rows if f == family]
        lines.append(f"| {family} | " + " | ".join(cells) + " |")
    b = np.array([r[3] for r in rows])
    a = np.array([r[4] for r in rows])
    lines.append(f"| **mean of {len(rows)}** (min) | **{b.mean():.3f}** ({b.min():.2f}) → "
                 f"**{a.mean():.3f}** ({a.min():.2f}) | | | |")
    lines += ["", "| dressed case | IoU before / after | jacket px in the mask before / after |",
              "|---|---:|---:|"]
    dressed = []
    for family, colour, yaw, image, truth, jacket in dressed_cases():
        b, a = region_mask(image, False), region_mask(image, True)
        dressed.append((mask_iou(b, truth), mask_iou(a, truth)))
        name = f"{family} {colour} yaw {yaw:+.0f}"
        print(f"dressed {name}  before {dressed[-1][0]:.3f}  after {dressed[-1][1]:.3f}  "
              f"jacket {int((b & jacket).sum())} / {int((a & jacket).sum())} of "
              f"{int(jacket.sum())}", flush=True)
        lines.append(f"| {name} | {dressed[-1][0]:.2f} / {dressed[-1][1]:.2f} | "
                     f"{int((b & jacket).sum()):,} / {int((a & jacket).sum()):,} of "
                     f"{int(jacket.sum()):,} |")
    d = np.array(dressed)
    lines.append(f"| **mean of {len(d)}** | **{d[:, 0].mean():.3f}** / "
                 f"**{d[:, 1].mean():.3f}** | |")
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        write_section(DOC, BEGIN, END, table, new_page="# Hair region\n")
        print(f"wrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
