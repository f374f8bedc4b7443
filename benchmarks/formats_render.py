"""Benchmark of the hair file formats and of the strand renderer.

* Formats: writes and reads 10,000 strands × 100 points in every format and compares
  each time with the memory-bound floor measured in the same run: ``np.save`` /
  ``np.load`` of the same point array (``.npy``), plus, for ``.data``, a naive reader
  that calls ``struct.unpack`` per strand.
* Renderer: renders the same hairstyle at 512² (supersample 2, with and without the
  head) and compares with drawing every strand by one ``cv2.polylines(..., LINE_AA)``
  call each (flat colour, no depth order, no shading), measured in the same run.

Ratios do not depend on the machine; absolute times are given for reference.  Writes
``docs/bench_formats_render.md`` and the pictures ``docs/images/render_*.png`` (a
front/side preview, a ground-truth orientation map, and one hairstyle per library family).

Usage::

    .venv/bin/python benchmarks/formats_render.py [--repeats 3] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import platform
import struct
import tempfile
from pathlib import Path

import cv2
import numpy as np
from _timing import best_time

from struct2hair import formats
from struct2hair.render import (
    front_side_preview,
    render_ground_truth,
    render_strands,
    standard_views,
)
from struct2hair.strands import Strands

ROOT = Path(__file__).resolve().parents[1]


def demo_hairstyle(head, n_strands: int = 10_000, n_points: int = 100,
                   seed: int = 0) -> Strands:
    """Long wavy hair parted in the middle: each strand leaves its root along the root
    normal, is swept sideways and back (away from the face), then falls under gravity
    with a per-strand wave; the head's SDF keeps it outside the head."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(head.roots), size=min(n_strands, len(head.roots)), replace=False)
    roots = head.roots[pick].astype(np.float64)
    normals = head.root_normals[pick].astype(np.float64)
    x, z = roots[:, 0], roots[:, 2]
    side = np.where(x >= 0, 1.0, -1.0)
    sweep = np.stack([np.where(z > 0, side * 0.8 + x * 4, x * 6), np.zeros_like(x),
                      np.where(z > 0, -0.6, z * 6)], axis=1)
    sweep /= np.linalg.norm(sweep, axis=1, keepdims=True)
    t = np.linspace(0.0, 1.0, n_points)[None, :, None]
    length = rng.uniform(0.24, 0.34, (len(pick), 1, 1))
    phase = rng.uniform(0, 2 * np.pi, (len(pick), 1, 1))
    pts = (roots[:, None] + normals[:, None] * 0.015 * np.sqrt(t)
           + sweep[:, None] * 0.07 * np.sqrt(t)
           + np.array([0.0, -1.0, 0.0]) * length * t ** 1.4
           + 0.006 * np.sin(12 * t + phase) * np.array([1.0, 0.0, 0.4]))
    flat = np.asarray(head.push_outside(pts.reshape(-1, 3), margin=0.003))
    return Strands.from_array(flat.reshape(pts.shape))


_best = best_time


def _naive_read_data(path: Path) -> Strands:
    buf = path.read_bytes()
    (n,) = struct.unpack_from("<i", buf, 0)
    pos, parts = 4, []
    for _ in range(n):
        (c,) = struct.unpack_from("<i", buf, pos)
        parts.append(np.array(struct.unpack_from(f"<{3 * c}f", buf, pos + 4)).reshape(c, 3))
        pos += 4 + 12 * c
    return Strands.from_list(parts)


def _polylines_baseline(strands: Strands, P: np.ndarray, size: int) -> np.ndarray:
    image = np.full((size, size, 3), 240, np.uint8)
    uv = strands.points.astype(np.float64) @ P[:, :3].T + P[:, 3]
    for piece in np.split(np.rint(uv * 4).astype(np.int32), strands.offsets[1:-1]):
        cv2.polylines(image, [piece], False, (90, 60, 40), 1, cv2.LINE_AA, shift=2)
    return image


def bench_formats(strands: Strands, repeats: int) -> list[tuple]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        npy = tmp / "points.npy"
        t_npy_w = _best(lambda: np.save(npy, strands.points), repeats)
        t_npy_r = _best(lambda: np.load(npy), repeats)
        rows.append(("`.npy` (baseline)", t_npy_w, t_npy_r, npy.stat().st_size))
        for ext in formats.FORMATS:
            target = tmp / f"hair{ext}"
            r = 1 if ext == ".obj" else repeats
            t_w = _best(lambda target=target: formats.write_strands(target, strands), r)
            t_r = _best(lambda target=target: formats.read_strands(target), r)
            assert formats.read_strands(target).allclose(strands, atol=0)
            rows.append((f"`{ext}`", t_w, t_r, target.stat().st_size))
        t_naive = _best(lambda: _naive_read_data(tmp / "hair.data"), 1)
        rows.append(("`.data` naive per-strand `struct` reader", np.nan, t_naive,
                     (tmp / "hair.data").stat().st_size))
    return [(name, w, r, size, w / t_npy_w, r / t_npy_r) for name, w, r, size in rows]


def bench_render(strands: Strands, head, repeats: int, size: int = 512):
    views = standard_views(np.concatenate([strands.points, head.vertices]), size)
    P = views["front"]
    render_strands(strands.subset(slice(0, 10)), P, 64, head=head)  # compile / warm up
    t_base = _best(lambda: _polylines_baseline(strands, P, size), repeats)
    t_hair = _best(lambda: render_strands(strands, P, size), repeats)
    t_head = _best(lambda: render_strands(strands, P, size, head=head), repeats)
    t_face = _best(lambda: render_strands(strands, P, size, head=head, face_features=True),
                   repeats)
    t_gt = _best(lambda: render_ground_truth(strands, P, size, head=head), repeats)
    return [("`cv2.polylines` per strand, flat colour (baseline)", t_base, 1.0),
            ("`render_strands`, hair only", t_hair, t_hair / t_base),
            ("`render_strands`, hair + head", t_head, t_head / t_base),
            ("`render_strands`, hair + head + face features", t_face, t_face / t_base),
            ("`render_ground_truth`, hair + head", t_gt, t_gt / t_base)]


def pictures(strands: Strands, head, out_dir: Path) -> list[Path]:
    from PIL import Image

    out_dir.mkdir(parents=True, exist_ok=True)
    preview = front_side_preview(strands, head, size=512)
    paths = [out_dir / "render_front_side.png", out_dir / "render_ground_truth.png"]
    Image.fromarray(preview).save(paths[0])
    views = standard_views(np.concatenate([strands.points, head.vertices]), 512)
    gt = render_ground_truth(strands, views["three_quarter"], 512, head=head)
    hue = np.nan_to_num(gt.orientation / np.pi * 179).astype(np.uint8)
    hsv = np.dstack([hue, np.full_like(hue, 255), np.where(gt.mask, 255, 0).astype(np.uint8)])
    orient = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    Image.fromarray(np.concatenate([gt.image, orient], axis=1)).save(paths[1])
    try:
        from struct2hair.library import FAMILIES, generate_hairstyle
    except ImportError:  # pragma: no cover - another area's module
        return paths
    tiles = []
    for family in FAMILIES:
        style, _ = generate_hairstyle(family, head, seed=0, n_strands=4000)
        cams = standard_views(np.concatenate([style.points, head.vertices]), 256)
        tiles.append(render_strands(style, cams["three_quarter"], 256, head=head))
    columns = 4
    rows = [np.concatenate(tiles[i:i + columns], axis=1) for i in range(0, len(tiles), columns)]
    paths.append(out_dir / "render_families.png")
    Image.fromarray(np.concatenate(rows, axis=0)).save(paths[-1])
    paths.append(face_picture(head, out_dir))
    return paths


def face_picture(head, out_dir: Path, families=("bob", "long_wavy", "side_part"),
                 yaws=(-15.0, 0.0, 15.0)) -> Path:
    """Plain and ``face_features=True`` portraits (as in the evaluation set), the painted
    ones with dlib's 68 landmarks (green) over the projected true ones (red)."""
    from PIL import Image

    from struct2hair.errors import NoFaceError
    from struct2hair.eval_set import EVAL_SEED_BASE, eval_camera
    from struct2hair.landmarks import detect_landmarks
    from struct2hair.library import generate_hairstyle

    crop = (slice(120, 420), slice(106, 406))
    columns = []
    for family, yaw in zip(families, yaws, strict=True):
        style, _ = generate_hairstyle(family, head, seed=EVAL_SEED_BASE + 1, n_strands=4000)
        camera = eval_camera(512, yaw_deg=yaw, pitch_deg=3.0)
        tiles = []
        for paint in (False, True):
            image = render_strands(style, camera, 512, head=head, face_features=paint,
                                   background=(190, 200, 210))
            try:
                found = detect_landmarks(image)
            except NoFaceError:
                found = None
            if paint:
                marks = [(camera.project(head.landmarks), (220, 30, 30))]
                marks += [(found, (30, 200, 30))] if found is not None else []
                for uv, colour in marks:
                    for u, v in np.round(uv).astype(int):
                        cv2.circle(image, (int(u), int(v)), 2, colour, -1, cv2.LINE_AA)
            if found is None:
                cv2.putText(image, "no face", (190, 400), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                            (200, 0, 0), 2)
            tiles.append(image[crop])
        columns.append(np.concatenate(tiles, axis=0))
    path = out_dir / "render_face_features.png"
    Image.fromarray(np.concatenate(columns, axis=1)).save(path)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()

    from struct2hair.head import standard_head

    load = os.getloadavg()[0]
    head = standard_head()
    strands = demo_hairstyle(head)
    fmt_rows = bench_formats(strands, args.repeats)
    render_rows = bench_render(strands, head, args.repeats)

    lines = [
        "# Formats and renderer benchmark",
        "",
        f"Generated by `benchmarks/formats_render.py` on {platform.processor() or 'cpu'}, "
        f"Python {platform.python_version()}, best of {args.repeats}. "
        f"Hairstyle: {strands.n_strands:,} strands × {int(strands.counts[0])} points "
        f"({strands.n_points:,} points) on the standard head. Load average at the start: "
        f"{load:.1f} on {os.cpu_count()} cores (absolute times grow with it; the ratios to "
        "the baselines measured in the same run are what to compare).",
        "",
        "## File formats",
        "",
        "| format | write (s) | read (s) | size (MB) | write / npy | read / npy |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, w, r, size, rw, rr in fmt_rows:
        w_txt = "–" if np.isnan(w) else f"{w:.3f}"
        rw_txt = "–" if np.isnan(rw) else f"{rw:.1f}×"
        lines.append(f"| {name} | {w_txt} | {r:.3f} | {size / 1e6:.1f} | {rw_txt} | {rr:.1f}× |")
    naive = fmt_rows[-1][2]
    ours = next(r for name, _, r, *_ in fmt_rows if name == "`.data`")
    lines += ["", f"The vectorised `.data` reader is **{naive / ours:.0f}×** faster than the "
              "naive per-strand `struct.unpack` reader measured in the same run.", "",
              "## Renderer (512 × 512, supersample 2)", "",
              "| renderer | time (s) | ratio to baseline |", "| --- | ---: | ---: |"]
    for name, t, ratio in render_rows:
        lines.append(f"| {name} | {t:.3f} | {ratio:.2f}× |")
    lines += ["", "The baseline draws unshaded strands without depth order; ours shades every "
              "segment (Kajiya–Kay), z-buffers hair and head per sample and anti-aliases.", ""]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        (ROOT / "docs" / "bench_formats_render.md").write_text(text)
        for path in pictures(strands, head, ROOT / "docs" / "images"):
            print("wrote", path)


if __name__ == "__main__":
    main()
