"""The fitted method against the thesis method and a constant bob, on held-out portraits.

Usage (from the repository root)::

    PYTHONPATH=$PWD .venv/bin/python benchmarks/fitted_eval.py synthetic --set report
    PYTHONPATH=$PWD .venv/bin/python benchmarks/fitted_eval.py synthetic --set tune --methods fitted
    PYTHONPATH=$PWD .venv/bin/python benchmarks/fitted_eval.py synthetic --master-seed 3
    PYTHONPATH=$PWD .venv/bin/python benchmarks/fitted_eval.py real
    PYTHONPATH=$PWD .venv/bin/python benchmarks/fitted_eval.py speed

``synthetic`` renders an evaluation set (:func:`struct2hair.eval_set.make_eval_set`; the
``tune`` set uses master seed 1, the ``report`` set master seed 2, so nothing is tuned on
the cases that are reported), reconstructs every case with each method (given camera,
with ``--estimated`` the camera from the landmarks too, with ``--auto-region`` the
automatic hair region and the camera from the landmarks as a user runs it, the
configuration of ``benchmarks/quality.py``'s "automatic region") and scores it against the
true strands: front IoU / precision / recall, side IoU, HairSale, F1 at 3 mm / 30°,
strand-length error; per family and overall.  ``fitted_lofo`` is the fitted method with
the case's own family removed from the retrieval library (the prior has never seen that
kind of hairstyle).  It writes ``<out>/synthetic_<set>.json``, ``.md`` and a contact sheet
(portrait | fitted front | fitted side | thesis front | thesis side | truth side, one row
per family, or per case with ``--sheet-cases``; with ``--auto-region`` the fitted method's
automatic-region front and side too).

``real`` runs both methods on the package sample portraits and, when present, on the
portraits in ``$STRUCT2HAIR_SHARED/portraits`` (default ``../shared`` beside the
repository; skipped when absent), scored against the hand-made hair masks where there
are some (and, as "IoU past body and headwear", with the hair the photo's body hides
and the headwear the region left out covers taken out of the render, which draws the
head alone), and writes a contact sheet (portrait | fitted front | fitted side | thesis
front | thesis side).

``speed`` times 512² → 10,000 strands end to end for both methods in one process (best
of 3 after a warm-up).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED = Path(os.environ.get("STRUCT2HAIR_SHARED", ROOT.parent / "shared"))

METRICS = (("iou", "front IoU", "2d"), ("precision", "precision", "2d"),
           ("recall", "recall", "2d"), ("side_iou", "side IoU", "2d"),
           ("hair_sale_deg", "HairSale °", "2d"), ("f1", "F1 3mm/30°", "3d"),
           ("length_mm", "length err mm", "3d"))
TARGETS = {"iou": ">= 0.85", "precision": ">= 0.95", "side_iou": ">= 0.75",
           "hair_sale_deg": "<= 12", "f1": ">= 0.5", "length_mm": "<= 40"}


def _flat(score: dict) -> dict:
    two = score["2d"]
    f1 = next((m["f1"] for m in score["3d"]["point_f1"]
               if abs(m["distance_mm"] - 3.0) < 1e-6), None)
    return {"iou": two["iou"], "precision": two.get("precision"), "recall": two.get("recall"),
            "side_iou": two.get("side_iou"), "hair_sale_deg": two["hair_sale_deg"], "f1": f1,
            "length_mm": score["3d"]["strand_length_error_mm"]["mean_abs"]}


def _mean(values):
    values = [v for v in values if v is not None]
    return statistics.mean(values) if values else None


def _fmt(x):
    return "—" if x is None else (f"{x:.3f}" if abs(x) < 10 else f"{x:.1f}")


def _tables(rows: list[dict], methods: list[str]) -> str:
    lines = ["| method | cases | " + " | ".join(m[1] for m in METRICS) + " |",
             "|---|---|" + "---|" * len(METRICS)]
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        lines.append(f"| {method} | {len(mine)} | "
                     + " | ".join(_fmt(_mean([r[k] for r in mine])) for k, _, _ in METRICS)
                     + " |")
    lines.append("| *target* | | " + " | ".join(TARGETS.get(k, "") for k, _, _ in METRICS)
                 + " |")
    lines += ["", "Per family (front IoU / side IoU / HairSale / F1 / length error):", "",
              "| family | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    families = sorted({r["family"] for r in rows})
    for fam in families:
        cells = []
        for method in methods:
            mine = [r for r in rows if r["method"] == method and r["family"] == fam]
            cells.append(" / ".join(_fmt(_mean([r[k] for r in mine]))
                                    for k in ("iou", "side_iou", "hair_sale_deg", "f1",
                                              "length_mm")))
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _render_views(strands, camera, size, head, hair_color=None):
    """Front and side renders, in the pipeline's estimated hair colour when given."""
    from struct2hair.render import DEFAULT_HAIR_RGB, render_strands, standard_views

    color = hair_color or DEFAULT_HAIR_RGB
    front = render_strands(strands, camera.P, size, head=head, hair_color=color)
    side = render_strands(strands, standard_views(head, size)["side"], size, head=head,
                          hair_color=color)
    return front, side


def _label(img, text):
    import cv2

    out = np.ascontiguousarray(img.copy())
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                cv2.LINE_AA)
    return out


def _sheet(rows_of_images, path: Path, tile: int = 256) -> None:
    import cv2
    from PIL import Image

    rows = []
    for images in rows_of_images:
        tiles = [cv2.resize(np.asarray(im)[..., :3], (tile, tile), interpolation=cv2.INTER_AREA)
                 for im in images]
        rows.append(np.concatenate(tiles, axis=1))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255)
            for r in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(rows, axis=0)).save(path)


# ====================================================================== synthetic
def _reused_set(folder: Path, count: int, master: int) -> list[dict] | None:
    """The index of an evaluation set already rendered in ``folder`` when its cases are
    the families, seeds and parameters :func:`~struct2hair.eval_set.eval_case_plan` gives
    now (a family's ranges change with the library version; the renders themselves are
    trusted: use it between runs of one code version only)."""
    from struct2hair.eval_set import eval_case_plan

    path = folder / "index.json"
    if not path.exists():
        return None
    index = json.loads(path.read_text())
    plan = eval_case_plan(count, seed=master)

    def plain(value):  # as the index's JSON holds it
        return json.loads(json.dumps(value, default=lambda x: x.item()))

    if len(index) != count or any(
            (m["family"], m["seed"], m.get("parameters"))
            != (p["family"], p["seed"], plain(p["parameters"]))
            for m, p in zip(index, plan, strict=True)):
        return None
    print(f"reusing the evaluation set in {folder}", flush=True)
    return index


def run_synthetic(args) -> None:
    from struct2hair.errors import Struct2HairError
    from struct2hair.eval_set import EVAL_SEED_BASE, load_eval_case, make_eval_set, score_prediction
    from struct2hair.head import standard_head
    from struct2hair.library import FAMILIES, generate_hairstyle
    from struct2hair.pipeline import Pipeline
    from struct2hair.retrieval import (
        RETRIEVAL_SEED_BASE,
        RetrievalLibrary,
        default_retrieval_library,
    )

    master = (args.master_seed if args.master_seed is not None
              else {"tune": 1, "report": 2}[args.set])
    count = args.count or 2 * len(FAMILIES)
    out = Path(args.out)
    head = standard_head()
    tag = args.set if args.master_seed is None else f"seed{master}"
    folder = out / f"evalset_{tag}"
    index = _reused_set(folder, count, master) if args.reuse_set else None
    if index is None:
        index = make_eval_set(folder, count=count, seed=master, size=512, head=head,
                              progress=True)
    wanted = set(args.families.split(",")) if args.families else None
    if wanted and not wanted <= set(FAMILIES):
        raise SystemExit(f"unknown families: {', '.join(sorted(wanted - set(FAMILIES)))}")
    cases = [load_eval_case(folder / m["case"]) for m in index
             if (wanted is None or m.get("family") in wanted)
             and (not args.cases or m["case"] in args.cases.split(","))]
    library = default_retrieval_library(head)
    seeds = {e["seed"] for e in library.entries}
    assert all(RETRIEVAL_SEED_BASE <= s < EVAL_SEED_BASE for s in seeds)
    assert not seeds & {c.meta["seed"] for c in cases}
    methods = args.methods.split(",")
    pipes = {}
    if "fitted" in methods or "fitted_lofo" in methods:
        pipes["fitted"] = Pipeline(head=head, retrieval=library,
                                   options={"n_strands": args.strands, "method": "fitted"})
    if "thesis" in methods:
        pipes["thesis"] = Pipeline(head=head, options={"n_strands": args.strands,
                                                       "method": "thesis"})
    bob = generate_hairstyle("bob", head, seed=123, n_strands=args.strands)[0]
    modes = (["given"] + (["estimated"] if args.estimated else [])
             + (["auto"] if args.auto_region else []))
    suffix = {"given": "", "estimated": " (est. camera)", "auto": " (auto region)"}
    rows, sheets, failures = [], {}, defaultdict(int)
    seconds = defaultdict(list)
    for case in cases:
        fam = case.meta["family"]
        for mode in modes:
            for method in methods:
                if method == "bob" and mode != "given":
                    continue
                name = method + suffix[mode]
                # The automatic region is what a user gets: no trimap, camera from the
                # landmarks (benchmarks/quality.py's "automatic region" configuration).
                trimap = None if mode == "auto" else case.trimap
                t0 = time.perf_counter()
                color = None
                try:
                    if method == "bob":
                        strands = bob
                    elif method == "fitted_lofo":
                        keep = [i for i, e in enumerate(library.entries) if e["family"] != fam]
                        lofo = RetrievalLibrary(library.points[keep],
                                                [library.entries[i] for i in keep],
                                                library.root_index, library.meta)
                        pipe = pipes["fitted"]
                        saved, pipe._retrieval = pipe._retrieval, lofo
                        try:
                            res = pipe.run(case.portrait, trimap=trimap,
                                           camera=case.camera if mode == "given" else None)
                            strands, color = res.strands, res.hair_color
                        finally:
                            pipe._retrieval = saved
                    else:
                        res = pipes[method].run(
                            case.portrait, trimap=trimap,
                            camera=case.camera if mode == "given" else None)
                        strands, color = res.strands, res.hair_color
                except Struct2HairError as exc:
                    failures[(name, exc.code)] += 1
                    continue
                if len(strands) == 0:
                    # An empty hairstyle (a bald head) is an answer and is scored as one
                    # (front and side IoU 0, no 3D scores); counted here to be seen.
                    failures[(name, "empty")] += 1
                seconds[name].append(time.perf_counter() - t0)
                row = _flat(score_prediction(case.gt, strands, case.camera, 512, head=head,
                                             max_points=100_000))
                row.update(method=name, family=fam, case=case.meta["case"])
                rows.append(row)
                print(f"{case.meta['case']} {fam:16s} {name:28s} "
                      + " ".join(f"{k}={_fmt(row[k])}" for k, _, _ in METRICS), flush=True)
                key = case.meta["case"] if args.sheet_cases else fam
                if ((mode == "given" or (mode == "auto" and method == "fitted"))
                        and (key, method, mode) not in sheets and not args.no_sheet
                        and method in ("fitted", "thesis")):
                    sheets[(key, method, mode)] = _render_views(strands, case.camera, 512,
                                                                head, color)
        key = case.meta["case"] if args.sheet_cases else fam
        if not args.no_sheet and (key, "truth") not in sheets:
            sheets[(key, "truth")] = _render_views(case.gt, case.camera, 512, head)
            sheets[(key, "portrait")] = (case.portrait, f"{key} {fam}" if args.sheet_cases
                                         else fam)
    names = methods + [m + suffix[mode] for mode in modes[1:] for m in methods if m != "bob"]
    text = (f"Set `{tag}` (master seed {master}): {len(cases)} held-out cases, "
            f"{len(set(c.meta['family'] for c in cases))} families, 512², {args.strands} "
            f"strands per prediction.\n\nFailures: {dict(failures) or 'none'}.\n\n"
            f"Seconds per portrait (mean): "
            + ", ".join(f"{k} {statistics.mean(v):.2f}" for k, v in seconds.items())
            + "\n\n" + _tables(rows, names) + "\n")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"synthetic_{tag}.json").write_text(json.dumps(rows, indent=1))
    (out / f"synthetic_{tag}.md").write_text(text)
    print(text)
    if not args.no_sheet:
        grid = []
        keys = sorted({c.meta["case"] if args.sheet_cases else c.meta["family"]
                       for c in cases})
        for key in keys:
            portrait, title = sheets[(key, "portrait")]
            row = [_label(portrait, title)]
            for method, mode in (("fitted", "given"), ("thesis", "given"), ("fitted", "auto")):
                label = method + (" auto" if mode == "auto" else "")
                if (key, method, mode) in sheets:
                    f, s = sheets[(key, method, mode)]
                    row += [_label(f, f"{label} front"), _label(s, f"{label} side")]
                elif mode == "auto" and args.auto_region:
                    row += [_label(np.full((64, 64, 3), 255, np.uint8), "failed")] * 2
            row.append(_label(sheets[(key, "truth")][1], "truth side"))
            grid.append(row)
        _sheet(grid, out / f"synthetic_{tag}_sheet.png", tile=200)


# ====================================================================== real
def _real_portraits(only=()):
    """The real portraits (name, image, hand-made hair mask or None); with ``only``, just
    those whose name starts with one of its prefixes (the others are not even read)."""
    import matplotlib
    from PIL import Image
    from skimage import data

    def wanted(name):
        return not only or any(name.startswith(p) for p in only)

    out = [("astronaut", data.astronaut(), None)] if wanted("astronaut") else []
    gh = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    if wanted("grace_hopper"):
        out.append(("grace_hopper", np.asarray(Image.open(gh).convert("RGB")), None))
    portraits = SHARED / "portraits"
    if not portraits.is_dir():
        print(f"{portraits} is absent: only the package samples are run")
        return out

    def mask_of(path):
        s = np.asarray(Image.open(path)).astype(np.float64)
        if s.ndim == 3:
            s = s[..., 3] if s.shape[2] == 4 and np.ptp(s[..., 3]) > 0 else s[..., :3].mean(2)
        return s > 127

    for img in sorted((portraits / "masked").glob("*")):
        if img.stem.endswith("_hair") or not wanted(f"masked/{img.stem}"):
            continue
        hair = img.with_name(img.stem + "_hair.png")
        out.append((f"masked/{img.stem}", np.asarray(Image.open(img).convert("RGB")),
                    mask_of(hair) if hair.exists() else None))
    for name in ("1", "2"):
        img = portraits / "hairnet" / f"{name}.png"
        if img.exists() and wanted(f"hairnet/{name}"):
            seg = portraits / "hairnet" / f"{name}_seg.png"
            out.append((f"hairnet/{name}", np.asarray(Image.open(img).convert("RGB")),
                        mask_of(seg) if seg.exists() else None))
    for p in sorted((portraits / "hairstep").glob("*.png")):
        if wanted(f"hairstep/{p.stem[:8]}"):
            out.append((f"hairstep/{p.stem[:8]}", np.asarray(Image.open(p).convert("RGB")), None))
    return out


def run_real(args) -> None:
    from struct2hair.errors import Struct2HairError
    from struct2hair.eval_set import hair_region_mask, strands_past_body
    from struct2hair.evaluation import mask_iou, mask_precision_recall
    from struct2hair.head import standard_head
    from struct2hair.pipeline import Pipeline
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import photo_body

    head = standard_head()
    methods = args.methods.split(",")
    pipes = {m: Pipeline(head=head, options={"n_strands": args.strands, "method": m})
             for m in methods if m in ("fitted", "thesis")}
    rows, grid = [], []
    only = tuple(p for p in args.only.split(",") if p)
    for name, image, hand in _real_portraits(only):
        if hand is not None and hand.shape != image.shape[:2]:
            hand = None
        tiles = [_label(image, name)]
        for method, pipe in pipes.items():
            try:
                res = pipe.run(image)
            except Struct2HairError as exc:
                rows.append([name, method, None, None, None, None, None,
                             f"failed: {exc.code}"])
                tiles += [np.full((64, 64, 3), 255, np.uint8)] * 2
                continue
            shown = hair_region_mask(render_ground_truth(res.strands, res.camera.P,
                                                         image.shape[:2], head=head).mask)
            auto = res.region.mask.astype(bool)
            ref = hand if hand is not None else auto
            precision, recall = mask_precision_recall(ref, shown)
            past = hair_region_mask(render_ground_truth(
                strands_past_body(res.strands, res.camera,
                                  photo_body(image, auto, res.camera, head), head), res.camera.P,
                image.shape[:2], head=head).mask)
            if res.region.headwear is not None:  # the hair grown under a hat is hidden
                past &= ~res.region.headwear.astype(bool)
            rows.append([name, method, mask_iou(ref, shown), mask_iou(ref, past), precision,
                         recall,
                         "hand mask" if hand is not None else "own auto region",
                         f"{res.timings['total']:.1f} s"
                         + (f"; auto region IoU vs hand {mask_iou(hand, auto):.2f}"
                            if hand is not None else "")])
            print(rows[-1], flush=True)
            f, s = _render_views(res.strands, res.camera, image.shape[:2], head,
                                 res.hair_color)
            tiles += [_label(f, f"{method} front"), _label(s, f"{method} side")]
        grid.append(tiles)
    lines = ["| portrait | method | IoU | IoU past body and headwear | precision | recall "
             "| reference | notes |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(x) if isinstance(x, float) else str(x)
                                       for x in r) + " |")
    if not grid:
        raise SystemExit(f"no real portrait matches --only {args.only!r}")
    text = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "real" if not only else "real_only"  # a subset never overwrites the full run
    (out / f"{stem}.md").write_text(text)
    print(text)
    _sheet(grid, out / f"{stem}_sheet.png", tile=200)


# ====================================================================== speed
def run_speed(args) -> None:
    from skimage import data, transform

    from struct2hair.head import standard_head
    from struct2hair.pipeline import Pipeline

    img = (transform.resize(data.astronaut(), (512, 512), anti_aliasing=True) * 255
           ).astype(np.uint8)
    head = standard_head()
    lines = []
    for method in args.methods.split(","):
        if method not in ("fitted", "thesis"):
            continue
        pipe = Pipeline(head=head, options={"n_strands": 10_000, "method": method})
        pipe.run(img)  # warm-up: numba compilation, models, caches
        best, cpu = None, []
        for _ in range(3):
            c0 = time.process_time()
            res = pipe.run(img)
            cpu.append(time.process_time() - c0)
            if best is None or res.timings["total"] < best.timings["total"]:
                best = res
        stages = ", ".join(f"{k} {v:.2f}" for k, v in best.timings.items() if k != "total")
        lines.append(f"{method}: {best.timings['total']:.2f} s wall, {min(cpu):.2f} s CPU "
                     f"(all threads), {len(best.strands)} strands ({stages})")
        print(lines[-1], flush=True)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    text = (f"512² astronaut → 10,000 strands, best of 3, {cores} cores (load average "
            f"{load:.1f}):\n\n") + "\n".join(
        f"- {line}" for line in lines) + "\n"
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "speed.md").write_text(text)
    print(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("what", choices=("synthetic", "real", "speed"))
    parser.add_argument("--set", choices=("tune", "report"), default="report")
    parser.add_argument("--master-seed", type=int, default=None, choices=range(3, 9),
                        metavar="{3..8}",
                        help="a spare tuning set's master seed, instead of --set (0 is "
                             "the held-out set RESULTS reports, 1 the tune set, 2 the "
                             "report set)")
    parser.add_argument("--count", type=int, default=None,
                        help="cases (default two per family)")
    parser.add_argument("--methods", default="fitted,thesis,bob")
    parser.add_argument("--strands", type=int, default=10_000)
    parser.add_argument("--estimated", action="store_true",
                        help="also with the camera estimated from the landmarks")
    parser.add_argument("--auto-region", action="store_true",
                        help="also with the automatic hair region and the camera from the "
                             "landmarks (no trimap), as a user runs it")
    parser.add_argument("--reuse-set", action="store_true",
                        help="reuse the evaluation set already rendered under --out when it "
                             "holds the same cases (tuning loops on one code version)")
    parser.add_argument("--sheet-cases", action="store_true",
                        help="one contact-sheet row per case instead of per family")
    parser.add_argument("--families", default="",
                        help="comma-separated families to run (default all)")
    parser.add_argument("--cases", default="",
                        help="comma-separated case names to run, e.g. case_000 (default all)")
    parser.add_argument("--only", default="",
                        help="real: comma-separated name prefixes of the portraits to run, "
                             "e.g. hairnet/,hairstep/5914 (default all)")
    parser.add_argument("--no-sheet", action="store_true")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "fitted"))
    args = parser.parse_args(argv)
    {"synthetic": run_synthetic, "real": run_real, "speed": run_speed}[args.what](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
