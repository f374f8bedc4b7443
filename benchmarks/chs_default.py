"""The default CHS database: its build time, and the regrowth quality of its size.

``default_chs_database()`` clusters every library hairstyle into 50 critical hair shape
centres.  The strands per hairstyle set both its build time and how well a hairstyle
grows back from its centres (thesis §5.4.2).  This script measures, in one run:

* **regrowth** (§5.4.2): for a few families, the CHS centres of one hairstyle clustered
  from ``--strands`` strands each (the candidates), the hairstyle diffused back from
  them (2,000 strands), and scored against the same 2,000-strand original (front mask
  IoU at 512², Chamfer, point F1 at 3 mm / 30°, strand-length error) — the first
  strand count is the baseline;
* **build time**: ``default_chs_database()`` in a fresh cache folder (``--full``), or
  its per-hairstyle CPU and wall time over one hairstyle per family, extrapolated to
  the default size (the machine is shared: the extrapolation from CPU seconds on
  2 free cores is the fairer figure, and is labelled so).

Writes the block between ``<!-- chs-default:start -->`` and ``<!-- chs-default:end -->``
of ``docs/head_library.md``.

Usage::

    .venv/bin/python benchmarks/chs_default.py [--full] [--strands 2000 1000]
"""

from __future__ import annotations

import argparse
import os
import re
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

from struct2hair import chs
from struct2hair.diffusion import DiffusionOptions, regrow_from_chs
from struct2hair.eval_set import eval_camera, score_prediction
from struct2hair.head import standard_head
from struct2hair.library import FAMILIES, generate_hairstyle

DOC = Path(__file__).resolve().parents[1] / "docs" / "head_library.md"
REGROWTH_FAMILIES = ("short_straight", "long_wavy", "curly", "afro", "very_long", "bun")
REFERENCE_STRANDS = 2000


def regrowth_rows(head, strand_counts, seed: int = 3) -> list[dict]:
    camera = eval_camera(512)
    rows = []
    for family in REGROWTH_FAMILIES:
        original, _ = generate_hairstyle(family, head, seed=seed,
                                         n_strands=REFERENCE_STRANDS)
        for n in strand_counts:
            source = f"{family}_{n}"
            strands, _ = generate_hairstyle(family, head, seed=seed, n_strands=n)
            db = chs.build_chs_database([(source, strands)], progress=False, jobs=1)
            regrown = regrow_from_chs(db, source, head,
                                      DiffusionOptions(n_strands=REFERENCE_STRANDS, seed=0))
            score = score_prediction(original, regrown, camera, 512, head=head)
            s3 = score["3d"]
            f1 = {m["distance_mm"]: m["f1"] for m in s3["point_f1"]}
            rows.append({"family": family, "strands": n, "iou": score["2d"]["iou"],
                         "chamfer": s3["chamfer_mm"]["mean"], "f1": f1[3.0],
                         "len_err": s3["strand_length_error_mm"]["mean_abs"]})
            print(rows[-1])
    return rows


def timing(n_strands: int, jobs: int) -> dict:
    """One hairstyle per family through the default build's own worker path."""
    items = [(f"{fam}_000", partial(chs._library_hairstyle, fam, 0, n_strands))
             for fam in FAMILIES]
    # Warm the numba caches and the standard head outside the timing.
    chs.build_chs_database(items[:1], progress=False, jobs=1)
    c0, t0 = os.times(), time.perf_counter()
    db = chs.build_chs_database(items, progress=False, jobs=1)
    wall, c1 = time.perf_counter() - t0, os.times()
    cpu = (c1.user + c1.system) - (c0.user + c0.system)
    total = chs.DEFAULT_PER_FAMILY * len(FAMILIES)
    return {"styles": len(items), "cpu_per_style": cpu / len(items),
            "wall_per_style": wall / len(items), "total": total,
            "estimate_2_cores_s": cpu / len(items) * total / min(2, jobs),
            "centres": len(db), "load": os.getloadavg()[0]}


def full_build(jobs: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        c0, t0 = os.times(), time.perf_counter()
        db = chs.default_chs_database(tmp, progress=True, jobs=jobs)
        wall, c1 = time.perf_counter() - t0, os.times()
        # This process plus the (reaped) worker processes.
        cpu = sum(getattr(c1, f) - getattr(c0, f)
                  for f in ("user", "system", "children_user", "children_system"))
        t1 = time.perf_counter()
        chs.default_chs_database(tmp, progress=False)
        cached = time.perf_counter() - t1
    return {"wall": wall, "cpu": cpu, "cached": cached, "sources": len(db.sources),
            "centres": len(db), "load": os.getloadavg()[0]}


def write_block(rows, strand_counts, tim, full) -> None:
    lines = ["<!-- chs-default:start -->",
             f"Measured by `benchmarks/chs_default.py` ({os.cpu_count()} CPU cores, shared "
             f"machine, load average {tim['load']:.1f} during the timing).", ""]
    lines += [f"Default library: {chs.DEFAULT_PER_FAMILY} hairstyles x {len(FAMILIES)} "
              f"families = {tim['total']} hairstyles of {chs.DEFAULT_STRANDS} strands, "
              "50 centres each.", ""]
    lines += ["| build | time |", "| --- | --- |",
              f"| one hairstyle (generate + cluster), mean over {tim['styles']} families "
              f"| {tim['cpu_per_style']:.2f} CPU s, {tim['wall_per_style']:.2f} s wall |",
              f"| {tim['total']} hairstyles on 2 free cores (CPU time / 2, estimate) "
              f"| {tim['estimate_2_cores_s']:.0f} s |"]
    if full:
        lines += [f"| `default_chs_database()` first build, measured ({full['sources']} "
                  f"hairstyles, {full['centres']} centres, load {full['load']:.1f}) "
                  f"| {full['wall']:.0f} s wall, {full['cpu']:.0f} CPU s in all "
                  f"(= {full['cpu'] / 2:.0f} s on 2 free cores) |",
                  f"| later calls (load the cache) | {full['cached']:.2f} s |"]
    base = strand_counts[0]
    lines += ["", f"Regrowth from the centres (§5.4.2), {REFERENCE_STRANDS} strands "
              f"regrown and scored against the same {REFERENCE_STRANDS}-strand original; "
              f"baseline: centres from {base} strands.", "",
              "| family | strands clustered | IoU | Chamfer (mm) | F1 3mm/30° | "
              "length err (mm) |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['family']} | {r['strands']} | {r['iou']:.3f} | "
                     f"{r['chamfer']:.2f} | {r['f1']:.3f} | {r['len_err']:.1f} |")
    for n in strand_counts:
        sel = [r for r in rows if r["strands"] == n]
        lines.append(f"| **mean** | {n} | {np.mean([r['iou'] for r in sel]):.3f} | "
                     f"{np.mean([r['chamfer'] for r in sel]):.2f} | "
                     f"{np.mean([r['f1'] for r in sel]):.3f} | "
                     f"{np.mean([r['len_err'] for r in sel]):.1f} |")
    lines.append("<!-- chs-default:end -->")
    block = "\n".join(lines)
    text = DOC.read_text()
    if "<!-- chs-default:start -->" in text:
        text = re.sub(r"<!-- chs-default:start -->.*<!-- chs-default:end -->",
                      lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    DOC.write_text(text)
    print(block)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strands", type=int, nargs="+",
                        default=[REFERENCE_STRANDS, chs.DEFAULT_STRANDS],
                        help="strands per hairstyle to cluster; the first is the baseline")
    parser.add_argument("--full", action="store_true",
                        help="also time a whole default_chs_database() first build")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    counts = list(dict.fromkeys(args.strands))
    head = standard_head()
    rows = regrowth_rows(head, counts)
    tim = timing(chs.DEFAULT_STRANDS, args.jobs)
    full = full_build(args.jobs) if args.full else None
    write_block(rows, counts, tim, full)


if __name__ == "__main__":
    main()
