"""Before/after pictures of the hard portrait cases (docs/images/portraits_hard_cases.png).

    .venv/bin/python benchmarks/figures_portraits.py

Only package samples and synthetic renders (nothing from ../shared): a head rolled by 45°,
a 36 px face in a 1024 px picture, a hat drawn over a synthetic bob, a shaved synthetic
head and a blonde synthetic portrait.  "before" is what the code before this work did
(dlib alone, the colour classification alone, the default brown), "after" the default.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

OUT = ROOT / "docs" / "images" / "portraits_hard_cases.png"
PANEL = 300


def _panel(image, title: str) -> np.ndarray:
    h, w = image.shape[:2]
    scale = PANEL / max(h, w)
    small = cv2.resize(image, (max(1, int(w * scale)), max(1, int(h * scale))),
                       interpolation=cv2.INTER_AREA)
    out = np.full((PANEL + 28, PANEL, 3), 255, np.uint8)
    out[28 + (PANEL - small.shape[0]) // 2:28 + (PANEL - small.shape[0]) // 2 + small.shape[0],
        (PANEL - small.shape[1]) // 2:(PANEL - small.shape[1]) // 2 + small.shape[1]] = small
    cv2.putText(out, title, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def _landmarks(image, pts, colour=(0, 255, 0)) -> np.ndarray:
    out = image.copy()
    r = max(2, int(round(max(image.shape[:2]) / 200)))
    for u, v in np.asarray(pts):
        cv2.circle(out, (int(round(u)), int(round(v))), r, colour, -1, cv2.LINE_AA)
    return out


def _overlay(image, mask, colour=(255, 230, 0)) -> np.ndarray:
    out = image.copy()
    out[mask] = (0.45 * out[mask] + 0.55 * np.array(colour)).astype(np.uint8)
    return out


def _zoom_landmarks(image, pts, margin=3.0, factor=8) -> np.ndarray:
    """The face cropped, enlarged ``factor`` times, with its landmarks drawn small."""
    pts = np.asarray(pts, np.float64)
    c = pts.mean(axis=0)
    half = margin * np.ptp(pts, axis=0).max() / 2
    x0, y0 = (int(max(0, v - half)) for v in c)
    crop = image[y0:int(c[1] + half), x0:int(c[0] + half)]
    big = cv2.resize(crop, None, fx=factor, fy=factor, interpolation=cv2.INTER_CUBIC)
    out = big.copy()
    for u, v in (pts - [x0, y0]) * factor:
        cv2.circle(out, (int(round(u)), int(round(v))), 3, (0, 255, 0), -1, cv2.LINE_AA)
    return out


def main() -> int:
    from skimage import data
    from test_hair_region import _draw_hat

    from struct2hair.errors import Struct2HairError
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.hair_color import estimate_hair_color, parse_color
    from struct2hair.hair_region import hair_region
    from struct2hair.head import standard_head
    from struct2hair.landmarks import detect_faces, find_face
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import DEFAULT_HAIR_RGB, render_ground_truth, render_strands
    from struct2hair.sketch import draw_strands
    from struct2hair.strands import Strands

    rows = []
    astro = data.astronaut()
    # 1. Rolled 45 degrees.
    mat = cv2.getRotationMatrix2D((256, 256), 45, 1.0)
    rolled = cv2.warpAffine(astro, mat, (512, 512))
    found = find_face(rolled)
    before = "found" if detect_faces(rolled) else "no_face"
    rows.append([_panel(rolled, f"rolled 45: before (dlib) {before}"),
                 _panel(_landmarks(rolled, found.landmarks), f"after: {found.detector}")])
    # 2. A 36 px face in 1024 px.
    box = detect_faces(astro)[0]
    scale = 36 / (box[2] - box[0])
    tiny = cv2.resize(astro, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    canvas = np.full((1024, 1024, 3), 110, np.uint8)
    canvas[520:520 + tiny.shape[0], 380:380 + tiny.shape[1]] = tiny
    found = find_face(canvas)
    before = "found" if detect_faces(canvas) else "no_face"
    rows.append([_panel(canvas, f"36 px face: before {before}"),
                 _panel(_zoom_landmarks(canvas, found.landmarks),
                        f"after (zoom): {found.detector}")])
    # 3. A hat over a synthetic bob; 4. a shaved head; 5. blonde.
    head, size = standard_head(), 384
    camera = eval_camera(size)
    bg = np.array([190, 200, 210], np.uint8)
    bob, _ = generate_hairstyle("bob", head, seed=5, n_strands=3000)
    image = render_strands(bob, camera.P, size, head=head, background=bg, seed=1,
                           face_features=True)
    gt = hair_region_mask(render_ground_truth(bob, camera.P, size, head=head).mask)
    hat_image, _ = _draw_hat(image, gt, camera.project(head.landmarks))
    old = hair_region(hat_image, refine=False)
    new = hair_region(hat_image)
    empty = Strands.empty(2)
    rows.append([_panel(_overlay(hat_image, old.mask), "hat: before (hair = yellow)"),
                 _panel(draw_strands(_overlay(hat_image, new.mask), empty, background_dim=1.0,
                                     excluded=new.headwear), "after: headwear_excluded")])
    shaved = render_strands(Strands.empty(3), camera.P, size, head=head, background=bg,
                            seed=1, face_features=True)
    try:
        hair_region(shaved)
        note = "hair found"
    except Struct2HairError as exc:
        note = exc.code
    rows.append([_panel(shaved, f"shaved: before -> error {note}"),
                 _panel(shaved, "after: warning bald, 0 strands")])
    long_hair, _ = generate_hairstyle("shoulder_length", head, seed=5, n_strands=3000)
    blonde = render_strands(long_hair, camera.P, size, head=head, background=bg, seed=1,
                            face_features=True, hair_color=(0.85, 0.7, 0.45))
    colour = estimate_hair_color(blonde, hair_region(blonde))
    default = render_strands(long_hair, camera.P, size, head=head, background=bg, seed=1,
                             hair_color=DEFAULT_HAIR_RGB)
    estimated = render_strands(long_hair, camera.P, size, head=head, background=bg, seed=1,
                               hair_color=parse_color(colour.hex))
    rows.append([_panel(np.concatenate([blonde, default], axis=1),
                        "blonde: photo | before (brown)"),
                 _panel(np.concatenate([blonde, estimated], axis=1),
                        f"photo | after {colour.hex}")])
    sheet = np.concatenate([np.concatenate(r, axis=1) for r in rows], axis=0)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(OUT), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {OUT.relative_to(ROOT)} {sheet.shape[1]}x{sheet.shape[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
