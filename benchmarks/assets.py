"""Sizes and errors of every game-ready asset, and the cards-vs-strands picture.

For two seeded library hairstyles of the default reconstruction's size (10,000 strands
× 100 points on the standard head: ``shoulder_length`` and the harder ``long_wavy``),
writes every asset a job can return and measures its size; for the lossy ones (compact
and meshopt ``.glb``) the largest distance from an original point to its read-back
strand; for the hair cards the coverage (front-view IoU against the strands' render) per
level of detail.  The baseline is the exact ``.glb`` written in the same run.  Then runs
the Khronos glTF-Validator on each ``.glb`` (when ``tools/`` is installed).

Writes ``docs/bench_assets.md`` and ``docs/images/cards_vs_strands.png`` (the strands'
render, LOD 0 cards and LOD 2 cards, front and back).

Usage::

    .venv/bin/python benchmarks/assets.py [--no-write]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from struct2hair import formats
from struct2hair.cards import build_cards, card_coverage, cards_to_glb, render_cards
from struct2hair.head import standard_head
from struct2hair.library import generate_hairstyle
from struct2hair.render import render_strands, standard_views

ROOT = Path(__file__).resolve().parents[1]
COLOR = "#6b4a2f"


def _validate(paths) -> dict[str, str]:
    script = ROOT / "tools" / "validate_gltf.mjs"
    if not (ROOT / "tools" / "node_modules" / "gltf-validator").is_dir():
        return {}
    done = subprocess.run(["node", str(script), *map(str, paths)], capture_output=True,
                          text=True, check=False)
    out = {}
    for line in done.stdout.splitlines():
        report = json.loads(line)
        out[Path(report["file"]).name] = (f"{report['errors']} errors, {report['warnings']} "
                                          f"warnings, {report['infos']} infos")
    return out


def _picture(strands, head, cards, path: Path) -> None:
    size = 360
    bounds = np.concatenate([strands.points, head.vertices]).astype(np.float64)
    views = standard_views(bounds, size)
    rows = []
    for view in ("front", "back"):
        P = views[view]
        tiles = [render_strands(strands, P, size, head=head, hair_color=COLOR)]
        for lod in (0, 2):
            tiles.append(render_cards(cards, P, size, lod=lod, head=head)[0])
        rows.append(np.concatenate(tiles, axis=1))
    image = np.concatenate(rows, axis=0)
    labels = ["strands (10,000 x 100)",
              f"cards LOD 0 ({cards.levels[0].n_triangles:,} tris)",
              f"cards LOD 2 ({cards.levels[2].n_triangles:,} tris)"]
    for i, text in enumerate(labels):
        cv2.putText(image, text, (i * size + 10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                    (40, 40, 40), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--families", nargs="+", default=["shoulder_length", "long_wavy"],
                        help="library families to measure (default: both)")
    args = parser.parse_args(argv)
    head = standard_head()
    lines = ["# Game-ready assets: sizes and errors", "",
             "Measured by `benchmarks/assets.py` on two seeded library hairstyles of the "
             "default reconstruction's size (10,000 strands × 100 points, standard head, "
             f"hair colour `{COLOR}`); sizes in MB (10⁶ bytes), hair only unless noted.", ""]
    picture_inputs = None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for family in args.families:
            strands = generate_hairstyle(family, head, seed=0, n_strands=10000)[0]
            rows = []

            def add(name, data, error=None, note="", _rows=rows, _family=family,
                    _strands=strands):
                target = tmp / f"{_family}_{name}"
                target.write_bytes(data)
                if error == "measure":  # read it back: the strands, not the claim
                    error = formats.polyline_error(_strands, formats.read_strands(target))
                _rows.append((name, len(data) / 1e6, error, note, target))

            add("hair.glb", formats.strands_to_bytes(strands, "glb", color=COLOR),
                "measure", "exact float32 LINES (baseline)")
            add("hair+head.glb", formats.strands_to_bytes(strands, "glb", head=head,
                                                          color=COLOR), "measure",
                "what `result.glb` serves")
            compact = formats.strands_to_bytes(strands, "glb", color=COLOR, compact=True)
            back = formats.strands_from_bytes(compact, "glb")
            add("compact.glb", compact, "measure",
                f"RDP 0.3 mm + int16, {back.n_points:,} points kept")
            try:
                packed = formats.meshopt_compress(compact)
                add("meshopt.glb", packed, None,
                    "compact + EXT_meshopt_compression (gltfpack); decoded by engines")
            except formats.InputError as exc:
                print(f"meshopt skipped: {exc.message}", file=sys.stderr)
            decimated = formats.strands_to_bytes(strands, "glb", color=COLOR, compact=True,
                                                 n_points=40)
            add("compact_points40.glb", decimated, "measure", "`--compact --points 40`")
            fewer = formats.strands_to_bytes(strands, "glb", color=COLOR, compact=True,
                                             n_strands=5000)
            add("compact_strands5000.glb", fewer, None,
                "`--compact --strands 5000` (half the strands: no per-strand error)")
            for ext in ("hair", "usdc", "usda", "obj", "data"):
                add(f"hair.{ext}", formats.strands_to_bytes(strands, ext, color=COLOR),
                    "measure", "")
            add("hair_polylines.obj", formats.strands_to_bytes(strands, "obj", polylines=True),
                "measure", "`polylines=True`: one `l` record per strand")
            t = time.perf_counter()
            cards = build_cards(strands, head, color=COLOR)
            build_s = time.perf_counter() - t
            add("cards.glb", cards_to_glb(cards), None,
                f"3 LODs + {cards.texture.shape[1]}² RGBA atlas, built in {build_s:.1f} s")
            ious = [card_coverage(cards, strands, head, lod=i, size=256) for i in range(3)]
            reports = _validate([r[4] for r in rows if r[0].endswith(".glb")])
            lines += [f"## `{family}`", "", "| asset | MB | max error (mm) | glTF-Validator "
                      "| note |", "| --- | ---: | ---: | --- | --- |"]
            for name, mb, error, note, target in rows:
                err = "—" if error is None else f"{error * 1e3:.3f}"
                lines.append(f"| `{name}` | {mb:.2f} | {err} | "
                             f"{reports.get(target.name, '')} | {note} |")
            lod_text = ", ".join(
                f"LOD {i}: {lv.n_cards} cards, {lv.n_triangles:,} triangles, IoU {iou:.3f}"
                for i, (lv, iou) in enumerate(zip(cards.levels, ious, strict=True)))
            lines += ["", f"Cards (front view, 256², IoU against the strands' render): "
                      f"{lod_text}.", ""]
            print("\n".join(lines[-(len(rows) + 4):]))
            if picture_inputs is None:
                picture_inputs = (strands, cards)
    if not args.no_write and picture_inputs is not None:
        (ROOT / "docs" / "bench_assets.md").write_text("\n".join(lines) + "\n")
        _picture(*picture_inputs[:1], head, picture_inputs[1],
                 ROOT / "docs" / "images" / "cards_vs_strands.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
