"""Regenerate docs/RESULTS.md: quality against ground truth and speed against the thesis.

Run through ``benchmarks/run`` (which sets up the venv first)::

    benchmarks/run            # the full report, several minutes on 2 cores
    benchmarks/run --quick    # smaller sets, for a smoke test

Every section runs on its own; one that fails is reported in the file with its error
instead of stopping the rest.  Timings are wall-clock seconds on this machine and, where
a comparison is made, ratios to a baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
IMAGES = DOCS / "images"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))



def _git_commit() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return sha + ("+uncommitted changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _fmt(x, digits=2):
    if x is None:
        return "–"
    if isinstance(x, float):
        if not np.isfinite(x):
            return "–"
        return f"{x:.{digits}f}"
    return str(x)


def _table(headers, rows) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


def _stats(values):
    v = [x for x in values if x is not None and np.isfinite(x)]
    if not v:
        return None, None, None
    return float(np.mean(v)), float(np.median(v)), v


def _flat_scores(score: dict) -> dict:
    """One row of numbers out of a score dict (2D and/or 3D parts)."""
    row = {}
    if "2d" in score:
        s2 = score["2d"]
        row["iou"] = s2["iou"]
        for key in ("precision", "recall", "side_iou"):
            if key in s2:
                row[key] = s2[key]
        row["hair_sale"] = s2["hair_sale_deg"]
    if "3d" in score:
        s3 = score["3d"]
        row["chamfer"] = s3["chamfer_mm"]["mean"]
        for m in s3["point_f1"]:
            row[f"f1@{m['distance_mm']:.0f}mm"] = m["f1"]
        row["len_err"] = s3["strand_length_error_mm"]["mean_abs"]
    return row


# metric name -> (label, True if higher is better)
_METRICS = {
    "iou": ("IoU", True), "precision": ("precision", True), "recall": ("recall", True),
    "side_iou": ("side IoU", True), "hair_sale": ("HairSale (°)", False),
    "chamfer": ("Chamfer (mm)", False), "f1@2mm": ("F1 2mm/20°", True),
    "f1@3mm": ("F1 3mm/30°", True), "f1@4mm": ("F1 4mm/40°", True),
    "len_err": ("length err (mm)", False),
}


def _summary_tables(rows: list[dict]) -> str:
    """Mean / median / worst over all cases, then means per family."""
    metrics = [m for m in _METRICS if any(m in r for r in rows)]
    lines = []
    agg = []
    for stat in ("mean", "median", "worst"):
        vals = []
        for m in metrics:
            mean, median, v = _stats([r.get(m) for r in rows])
            if v is None:
                vals.append(None)
            elif stat == "mean":
                vals.append(mean)
            elif stat == "median":
                vals.append(median)
            else:
                vals.append(min(v) if _METRICS[m][1] else max(v))
        agg.append([stat] + vals)
    lines.append(_table(["over all cases"] + [_METRICS[m][0] for m in metrics], agg))
    lines.append("")
    by_family = defaultdict(list)
    for r in rows:
        by_family[r["family"]].append(r)
    fam_rows = []
    for fam in sorted(by_family):
        fam_rows.append([fam, len(by_family[fam])]
                        + [_stats([r.get(m) for r in by_family[fam]])[0] for m in metrics])
    lines.append(_table(["family", "cases"] + [_METRICS[m][0] for m in metrics], fam_rows))
    return "\n".join(lines)


# ============================================================== shared fixtures
class Context:
    def __init__(self, quick: bool, workdir: Path, configs=None):
        self.quick = quick
        self.configs = configs  # indices into quality.CONFIGS, None for the default
        self.workdir = workdir
        self._head = None
        self._db = None
        self._eval = None
        self._synthetic = None

    @property
    def head(self):
        if self._head is None:
            from struct2hair.head import standard_head

            self._head = standard_head()
        return self._head

    @property
    def db(self):
        if self._db is None:
            from struct2hair.chs import default_chs_database

            self._db = default_chs_database(progress=True)
        return self._db

    def eval_cases(self):
        """The held-out synthetic set (max(24, 2 per family) cases; 4 in a quick run)."""
        if self._eval is None:
            import quality

            count = 4 if self.quick else quality.eval_count()
            self._eval = quality.make_cases(self.workdir, self.head, count=count,
                                            gt_strands=2000 if self.quick else
                                            quality.GT_STRANDS)
        return self._eval

    def synthetic(self):
        """Every method under every configuration on the synthetic set (run once)."""
        if self._synthetic is None:
            import quality

            picks = self.configs if self.configs is not None else (
                (0, 2, 4) if self.quick else range(len(quality.CONFIGS)))
            configs = [quality.CONFIGS[i] for i in picks]
            self._synthetic = quality.run_synthetic(
                self.db, self.head, self.eval_cases(), methods=quality.methods_available(),
                configs=configs)
        return self._synthetic


# ============================================================== quality runs
def run_regrowth(ctx: Context) -> str:
    """(a) §5.4.2: library hairstyles grown back from their own HSD (CHS centres)."""
    from struct2hair.diffusion import DiffusionOptions, regrow_from_chs
    from struct2hair.eval_set import eval_camera, score_prediction
    from struct2hair.library import generate_hairstyle

    db = ctx.db
    lib = db.meta.get("library", {})
    n_strands = int(lib.get("n_strands", 2000))
    per_family = int(lib.get("per_family", 1))
    rows = []
    sources = sorted(set(map(str, db.sources)))
    if ctx.quick:
        sources = sources[:: max(1, per_family)][:4]
    else:
        sources = sources[:: max(1, per_family)]  # one hairstyle per family
    camera = eval_camera(512)
    t_total = 0.0
    provenance = db.meta.get("provenance") or {}
    for source in sources:
        family, style_seed = provenance[source]["family"], provenance[source]["seed"]
        original, _ = generate_hairstyle(family, ctx.head, seed=style_seed, n_strands=n_strands)
        t0 = time.perf_counter()
        regrown = regrow_from_chs(db, source, ctx.head,
                                  DiffusionOptions(n_strands=max(1000, n_strands), seed=0))
        t_total += time.perf_counter() - t0
        row = _flat_scores(score_prediction(original, regrown, camera, 512, head=ctx.head))
        row["family"] = family
        rows.append(row)
    return (f"{len(rows)} library hairstyles (one per family, {n_strands} strands each) regrown "
            f"from their own {db.meta.get('k', 50)}-centre HSD; scored against the original "
            f"(2D from the front at 512², 3D in the head frame). Regrowth took "
            f"{t_total / max(1, len(rows)):.2f} s per hairstyle.\n\n" + _summary_tables(rows))


def run_pipeline_on_renders(ctx: Context) -> str:
    """(b) every method on the held-out renders, every configuration, baseline beside."""
    import quality

    return quality.synthetic_report(ctx.synthetic(), IMAGES, ctx.head)


def run_real_portraits(ctx: Context) -> str:
    """(c) real portraits against hand-made and HairNet masks (automatic region)."""
    import quality

    shared = quality.shared_dir()
    portraits = quality.real_portraits(shared)
    if ctx.quick:
        portraits = portraits[:2]
    run = quality.run_real(ctx.db, ctx.head, portraits,
                           methods=quality.methods_available()) if portraits else None
    floor = ctx._synthetic.reference_floor if ctx._synthetic is not None else []
    return quality.real_report(run, shared, floor, IMAGES, ctx.head)


def run_constants(ctx: Context) -> str:
    """Which constants were tuned on what, and an out-of-sample check of the one tuned on
    the evaluation's own seed range (the painted-face calibration)."""
    import inspect

    from struct2hair import (
        camera,
        fitted,
        hair_region,
        image_io,
        landmarks,
        library,
        orientation,
        pipeline,
        render,
        retrieval,
        scalp,
    )
    from struct2hair.camera import camera_from_landmarks
    from struct2hair.eval_set import eval_camera, trimap_from_mask
    from struct2hair.landmarks import detect_landmarks
    from struct2hair.library import FAMILIES, generate_hairstyle

    def camera_rms(seed_base: int, count: int) -> list[float]:
        rng = np.random.default_rng(seed_base)
        roots = ctx.head.roots[ctx.head.spread_root_indices(500)].astype(np.float64)
        out = []
        for i in range(count):
            strands, _ = generate_hairstyle(FAMILIES[i % len(FAMILIES)], ctx.head,
                                            seed=seed_base + i, n_strands=1500)
            cam = eval_camera(512, yaw_deg=float(rng.uniform(-15, 15)),
                              pitch_deg=float(rng.uniform(-5, 5)))
            img = render.render_strands(strands, cam.P, 512, head=ctx.head,
                                        background=(200, 205, 210), seed=seed_base + i,
                                        face_features=True)
            try:
                fit, _ = camera_from_landmarks(detect_landmarks(img), ctx.head,
                                               image_size=(512, 512))
            except Exception:  # no face found: the worst case, reported as such
                out.append(float("inf"))
                continue
            diff = fit.project(roots) - cam.project(roots)
            out.append(float(np.sqrt((diff ** 2).sum(axis=1).mean())))
        return out

    n = 4 if ctx.quick else 12
    reported = camera_rms(900_000, n)  # the evaluation's own seed range
    fresh = camera_rms(5_000_000, n)  # a range no evaluation or database uses

    def fmt(v):
        finite = [x for x in v if np.isfinite(x)]
        miss = len(v) - len(finite)
        return (f"{statistics.mean(finite):.1f} px mean, {max(finite):.1f} px worst"
                if finite else "no face found") + (f", {miss} without a face" if miss else "")

    rows = [
        ["painted-face calibration `render._BROW_LIFT`, `_BRIDGE_LIFT`, `_NOSTRIL_LIFT` "
         f"({render._BROW_LIFT}, {render._BRIDGE_LIFT}, {render._NOSTRIL_LIFT})",
         "9 renders from the evaluation's seed range (900,000+), i.e. cases that are reported",
         f"re-checked here on {n} renders of seeds 5,000,000+ (never reported, never tuned on): "
         f"landmark camera {fmt(fresh)} from the truth vs {fmt(reported)} on the reported "
         "range"],
        [f"landmark camera: `camera.CHIN_WEIGHT` = {camera.CHIN_WEIGHT} (the chin 5-11 as "
         "across-contour constraints), `landmarks._BOX_SHIFTS` = "
         f"{landmarks._BOX_SHIFTS} of the box size (dlib's points averaged over 9 starts)",
         "the 38 tune-set portraits (`benchmarks/fitted_eval.py --set tune`, master seed 1; "
         "their true cameras)",
         "neither range above was used: both rows of the landmark camera are out of sample "
         "for these two constants"],
        ["automatic-trimap ellipse in `hair_region._auto_hair_mask` (1.35 × face width, "
         "1.5 × face height)",
         "one HairStep portrait (0d28…, a person behind)",
         "that portrait is not scored any more (no reference mask); the masked/ and HairNet "
         "portraits scored below were not used for it"],
        [f"`hair_region._AUTO_WORK_SIDE` = {hair_region._AUTO_WORK_SIDE} px",
         "the HairNet masks (IoU at 384 vs 640 px)",
         "**the HairNet rows of the real-portrait table are its tuning set**"],
        ["hair-region refinement thresholds (headwear colour/texture tests, GrabCut box, "
         "colour models)", "the 2 HairNet masks, the 5 HairStep photos and the astronaut / "
         "grace_hopper samples by eye, and the synthetic hat test",
         "the HairNet rows are tuning data"],
        [f"`hair_region._SKIN_MARGIN` = {hair_region._SKIN_MARGIN} nats (bare-forehead rule)",
         "adjusted once while the IoU of all 12 real photos (masked/ and HairNet) was on "
         "screen", "**the hand-made-mask rows are not fully untouched** by this one constant; "
         "nothing else was tuned on them"],
        [f"`hair_region._UNLIKE_SKIN_PERCENTILE` = {hair_region._UNLIKE_SKIN_PERCENTILE}, "
         f"`_BARE_MIN_SHARE` = {hair_region._BARE_MIN_SHARE}, `_BARE_PATCH` = "
         f"{hair_region._BARE_PATCH}, `_BARE_SPREAD` = {hair_region._BARE_SPREAD}, "
         f"`_GRABCUT_BAND` = {hair_region._GRABCUT_BAND}, `_GRABCUT_FACE_PX` = "
         f"{hair_region._GRABCUT_FACE_PX}, the thin-lock ridge (0.7)",
         "synthetic renders of 7 library families x 4 colours "
         "(`benchmarks/hair_region_synthetic.py`), the tests' shaved and buzz renders, the 2 "
         "HairNet masks, the HairStep photos and grace_hopper by eye",
         "the masked/ overlays were looked at once before the change (failure modes: bare "
         "scalp, ears, light ends); no constant was set on their scores"],
        [f"`hair_region._EAR_REACH` = {hair_region._EAR_REACH}, `_EAR_TOUCH` = "
         f"{hair_region._EAR_TOUCH} (ear zones)",
         "a synthetic portrait with painted ears (the test), the HairStep photos and the "
         "package samples by eye, HairNet 1 (its red wisps against the sky)",
         "the masked/ photos were scored once after the constants were fixed; nothing was "
         "changed after that run"],
        [f"`hair_region._EAR_MIN_CHROMA_GAP` = {hair_region._EAR_MIN_CHROMA_GAP} (the ear "
         "colour rule `_nearer_skin_at_any_lightness`: its only constant)",
         "set by hand; the rule was checked on a painted ear in shade with folds (the test), "
         "the synthetic region set, the HairNet masks and the HairStep photos",
         "the rule was first tried on the masked/ photos (where its lightness weight was "
         "varied before the weight-free form was chosen), then scored there once"],
        [f"`hair_region._EAR_MIN_LIGHTNESS_GAP` = {hair_region._EAR_MIN_LIGHTNESS_GAP} "
         "(beside hair of the skin's own chromaticity the ear rule decides by lightness "
         "alone where the two lie that far apart)",
         "set on principle (a hair's highlight-to-shadow range); the fallback was built on the "
         "tune set's shaded ears (master seed 1: shaved, bun, ponytail, bald_sides; skin and "
         "hair 82-125 apart) and checked on master seed 3, the synthetic region set, the "
         "HairNet masks and the HairStep photos",
         "**the guard was added after one run on the masked/ photos**: without it the "
         "fallback took celeb1k_28412's light brown curls beside the face for an ear "
         "(0.897 -> 0.839; skin and hair 22 apart); with it every masked photo is as before"],
        ["fitted method: retrieval weights, deformation, clip band (0.2 % of the image "
         "side) and snap (3 px at 512²), `hidden_weight`, `SHORT_HAIR_HIDDEN_WEIGHT`, "
         "`CROP_HIDDEN_WEIGHT`, `KNOT_PROTRUSION_M`, `SHORT_HAIR_ORIENTATION_WEIGHT`",
         "38 synthetic tuning cases (`benchmarks/fitted_eval.py --set tune`, master seed 1); "
         "`KNOT_PROTRUSION_M` also 12 bun / ponytail / tied-back cases of master seed 3",
         "the synthetic set reported here (master seed 0) and the fitted report set (seed 2) "
         "were not tuned on"],
        [f"retrieval library (`RETRIEVAL_VERSION` = {retrieval.RETRIEVAL_VERSION}): 12 "
         "hairstyles per family, parameters stratified (`library.stratified_parameters`, a "
         "Latin hypercube) rather than drawn independently",
         "the tune set (master seed 1), two libraries of each design (seed bases 500,000 and "
         "600,000); seed-5 and seed-6 sets of buns, ponytails and tied-back cuts",
         "not tuned on the reported sets"],
        [f"`scalp.LANDMARK_CAMERA_SLACK` = {scalp.LANDMARK_CAMERA_SLACK} (share of the skull "
         "outline's width it may move before a cut's thickness is taken, landmark camera only)",
         "the tune set (master seed 1) and seeds 3 and 4 of the buzz, shaved, short_straight, "
         "receding and bald_sides families (34 cases: every one gets the kind the true camera "
         "gives; 3 % brought short_straight crops to the buzz threshold)",
         "not tuned on the reported sets"],
        [f"`pipeline.GATHERED_CONVERGENCE` = {pipeline.GATHERED_CONVERGENCE} and "
         f"`pipeline.GATHERED_FLOW` = {pipeline.GATHERED_FLOW}; `scalp._DENSE_TOP` = "
         f"{scalp._DENSE_TOP}, `_MIN_HAIRLINE_SHARE` = {scalp._MIN_HAIRLINE_SHARE} (a sleek "
         "cap whose strands lie that many times denser over the top than at its hairline, "
         "and point up to the top that well, is gathered to a knot); `_FOREHEAD_HALF_WIDTH`, "
         "`_SKIN_ROWS`, `_MIN_HAIR_SKIN_DISTANCE`, `scalp._MIN_FLOW_PIXELS` set by hand",
         "the caps the pre-step calls buzz with no knot on the outline in the tune set "
         "(master seed 1) and spare sets of master seeds 3-8 (6,000 strands, given trimap and "
         "camera, and the automatic region; 108 readings): ties 2.37-7.53 and flow 0.53-0.70, "
         "clipper and buzz cuts 1.60-3.24 and 0.35-0.50, receding crops 0.66-3.44 and "
         "0.63-0.76; the ratio's floor midway between the crops' 2.45 and the ties' 2.84, the "
         "flow's midway between the cuts and the ties (the ratio alone at 3.1, set before on "
         "seeds 1 and 5-8 at 3,500-8,000 strands, was wrong on 4 of the 108, the two cues on "
         f"2); the floor `scalp._MIN_UNCOVERED` = {scalp._MIN_UNCOVERED} set on principle (a "
         "fully covered top)",
         "not tuned on the reported sets; no real photo of a bun or a buzz cut was available "
         "to check it"],
        ["hair region: fringe over the face (step 3b, face-feature margin 0.03 face heights) "
         "and hair ends kept by the cut (step 4), both off under headwear",
         "the synthetic region set, the 2 HairNet masks, the HairStep photos and the package "
         "samples by eye",
         "**the step 3b gate under headwear was decided after one run on the masked/ photos** "
         "(the fedora fell 0.486 -> 0.358 without it); nothing else was set on them"],
        ["hair region, hair that is all thin (a bald head's horseshoe): "
         f"`_THIN_HAIR_CHROMA` = {hair_region._THIN_HAIR_CHROMA} (linear-RGB chromaticity "
         f"from the face's skin), `_THIN_HAIR_MIN_PX` = {hair_region._THIN_HAIR_MIN_PX}, "
         f"`_THIN_HAIR_MIN_LINEAR` = {hair_region._THIN_HAIR_MIN_LINEAR}; a small region of "
         f"shaded skin is no hair: `_SHADED_SKIN_AREA` = {hair_region._SHADED_SKIN_AREA}, "
         f"`_SHADED_SKIN_SHARE` = {hair_region._SHADED_SKIN_SHARE}",
         "synthetic bald renders (shaded skin 0.005 from the face; regions 0.00-0.09 unlike "
         "skin) and bald_sides renders of master seeds 5-7 (brown horseshoes 0.25-0.30; "
         "regions 0.20-0.27); checked on the synthetic region set and the tuning photos",
         "not tuned on the reported sets; no real photo of a bald head was available to "
         "check it"],
        [f"hair region, clothes below the jaw: `_HANG_TEXTURE` = {hair_region._HANG_TEXTURE}, "
         f"`_HANG_PATCH` = {hair_region._HANG_PATCH}, `_HANG_AREA` = {hair_region._HANG_AREA}; "
         f"hair ends with strand texture kept: `_SURE_STRANDS` = {hair_region._SURE_STRANDS}, "
         f"`_SURE_OFF_FACE` = {hair_region._SURE_OFF_FACE}; `_TEXTURE_FLOOR` = "
         f"{hair_region._TEXTURE_FLOOR} (set below every seed median seen; a crown at or above "
         "it is hair, not headwear, where the colour leaves a doubt: sleek buns 0.44-0.51, "
         "felt hats and bare skin 0.11-0.12)",
         "the synthetic region set with its 4 dressed cases (drawn jacket, shirt, stubble), "
         "the 2 HairNet masks, the HairStep photos by eye; the headwear use on the "
         "short-hair families of master seeds 3-5 and the tests' drawn hats",
         "the masked/ photos were scored once at the end (unchanged to 3 decimals by the "
         "clothes rule); nothing was changed after that run"],
        [f"hair region, strands over the face (`_strands_over_face`): "
         f"`_FACE_TEXTURE_SIGMA` = {hair_region._FACE_TEXTURE_SIGMA} px, "
         f"`_FACE_TEXTURE_ORIENTATIONS` = {hair_region._FACE_TEXTURE_ORIENTATIONS}, the "
         f"threshold `_SURE_STRANDS` = {hair_region._SURE_STRANDS} of the seeds' median "
         "(the rule below the jaw), the eye sockets grown by `_FRINGE_FEATURE_MARGIN`",
         "the constants are the existing ones or set on principle (the smoothing about a "
         "strand's width at 384 px; 8 orientations: only the confidence is read); the "
         "synthetic region set (mean unchanged) and the HairNet masks (unchanged)",
         "**found on the masked/ photos' stage-by-stage overlays; three forms were scored "
         "on them** (competitors over the face, no eye sockets, sure hair for the cut: "
         "masked mean 0.824-0.830); the form kept is the one that made no photo worse "
         "(0.818 -> 0.824), not the best mean"],
        [f"hair region, temples thinned over skin: `_THINNED_OFF_LINE` = "
         f"{hair_region._THINNED_OFF_LINE} (CIELAB distance of the temples from the line "
         "between the skin's and the crown's colours under which a large colour step is no "
         "sign of a hat: the texture decides)",
         "the tune set's sleek caps (buns, ponytails, tied-backs: 2.0-3.6; one had been "
         "no_hair) against the tests' drawn hats (12.5, 37) and grace_hopper's cap (8.5)",
         "not tuned on the reported sets; the real-mask and synthetic region benchmarks, "
         "the HairStep photos and the package samples give the same regions as without it "
         "(checked)"],
        [f"hair region, an afro's volume: `_VOLUME_RIM_SHARE` = "
         f"{hair_region._VOLUME_RIM_SHARE}, `_VOLUME_STEP` = {hair_region._VOLUME_STEP}, "
         f"`_VOLUME_MAX_SCALE` = {hair_region._VOLUME_MAX_SCALE} (the ellipse round the face "
         "widens while the hair fills half its rim)",
         "the tune set's afros (master seed 1: 0.76 -> 0.98 IoU) against its other 36 cases "
         "(the ellipse stays at 1.0 on every one)",
         "not tuned on the reported sets; no real photo here widens it above the face "
         "(checked)"],
        ["hair region, curls past the ellipse on one side (`_side_widening`: the same share, "
         "step and limit, the ellipse's across semi-axis on one side)",
         "no constant of its own; checked on the synthetic region set (unchanged) and the "
         "HairStep and HairNet photos (no side rim filled)",
         "**the fault was seen on a reported photo** (masked/figaro_Frame00321's curls past "
         "the ellipse beside her turned face); no constant was set on it"],
        [f"library: the afro's ball `puff_radius` 0.11-0.22 m (`LIBRARY_VERSION` = "
         f"{library.LIBRARY_VERSION}; before, 0.17-0.22 m)",
         "the range's low end set from a library afro's silhouette on that photo "
         "(IoU 0.70 at 10-12 cm, 0.51 at 14 cm) and the tips' height off the scalp it gives "
         "(3.5 cm mean at 11 cm)",
         "**the fault was seen on a reported photo** (masked/figaro_Frame00469, an afro "
         "retrieved as a tight-curl cap); the synthetic sets' afros are drawn from the new "
         "range too"],
        [f"hair region, a hat's band: `_HAT_BAND` = {hair_region._HAT_BAND} face heights (a "
         "piece of the hat's colour that near the crown's hat is the hat)",
         "set on principle (a fedora band's width, about 0.07 face heights, with room) and "
         "the tests' drawn hats",
         "**the fault was seen on a reported photo** (masked/celeb1k_28438's brim); the value "
         "was not varied on it; no other real or synthetic region moved"],
        [f"fitted: `DETAIL_SIGMA` = {fitted.DETAIL_SIGMA} points of 100 (the waves and curls "
         "of a textured winner come from the nearest guide, only the shape is blended)",
         "set on principle (a 6 cm wave on a 50 cm strand keeps 89 % of its amplitude), "
         "measured on library hairstyles, then checked once on the tune set (master seed 1: "
         "afros' length error 55 -> 25 and 49 -> 20 mm)",
         "not varied on the reported sets"],
        [f"hair region, a blurred head behind: `_FAR_HEAD` = {hair_region._FAR_HEAD}, "
         f"`_FAR_ABOVE` = {hair_region._FAR_ABOVE}, `_FAR_AREA` = {hair_region._FAR_AREA}, "
         f"`_FAR_HAIR_SPREAD` = {hair_region._FAR_HAIR_SPREAD}",
         "HairStep 0d28 (a second person behind), a synthetic two-head render, the synthetic "
         "region set",
         "**`_FAR_HAIR_SPREAD` was added after a run on the masked/ photos** (the rule "
         "without it took figaro_Frame00321's curls, 0.722 -> 0.569); its value was checked "
         "on tuning data before the second and last run there"],
        [f"fitted: `KINK_DEG` = {fitted.KINK_DEG}°, `KINK_RATIO` = {fitted.KINK_RATIO}, "
         f"`_KINK_SIGMA` = {fitted._KINK_SIGMA}, `_KINK_ZONE` = {fitted._KINK_ZONE}, "
         f"`_KINK_FADE` = {fitted._KINK_FADE}, `_KINK_PASSES` = {fitted._KINK_PASSES} "
         "(neck-cut kinks of long hair)",
         "the library's long hair (its turns at the neck cut against waves and curls) and "
         "the tune set's long families (master seed 1)",
         "not tuned on the reported sets"],
        [f"fitted: `BLEND_LENGTH_RATIO` = {fitted.BLEND_LENGTH_RATIO} (winners of other "
         "mean strand lengths are not blended; where the region comes within "
         f"`FRAME_BOTTOM_SHARE` = {fitted.FRAME_BOTTOM_SHARE} of the height of the "
         "frame's bottom, loose winners are compared at the length they are grown at, "
         "`_unseen_median`)",
         "set on principle (about the 40 mm length target on shoulder-length hair), then "
         "checked once on the tune set (master seed 1); the off-frame comparison checked "
         "on the off-frame cases of the tune set and a seed-3 set",
         "not varied on the reported sets"],
        [f"fitted: guides not blended across a parting (`_same_side`): `PART_TURN_DEG` = "
         f"{fitted.PART_TURN_DEG}, `PART_LEAD_SHARE` = {fitted.PART_LEAD_SHARE}",
         "set on principle (two sides of a parting leave their roots in opposite "
         "directions; a tenth of the strand is its leaving direction, past the root's "
         "jitter), then checked once on the tune set (master seed 1: given camera HairSale "
         "12.75 -> 12.60, length error 24.9 -> 23.9 mm; landmark camera 14.31 -> 14.15)",
         "not varied on the reported sets"],
        [f"fitted: winners warped one by one (`_deform_each`) and each root drawn among "
         f"them by the flow their guides near it show (`_flow_shares`): `FLOW_SHARE_DEG` = "
         f"{fitted.FLOW_SHARE_DEG}, `FLOW_SHARE_NEIGHBOURS` = {fitted.FLOW_SHARE_NEIGHBOURS}",
         "found on the tune set's orientation error maps (case_015: a receding cut blended "
         "with a crop); the two steps checked once on the tune set (master seed 1, same "
         "session): given camera HairSale 12.60 -> 12.52 (warp alone) -> 12.29, length "
         "error 23.9 -> 22.8 mm, F1 0.785 -> 0.797; landmark camera HairSale 14.15 -> "
         "13.92, length error 25.7 -> 24.7 mm, precision 0.922 -> 0.918; 5 deg set on "
         "principle (about the flow error two seeds of one family differ by), not varied",
         "not varied on the reported sets"],
        [f"fitted: `COVER_REACH` = {fitted.COVER_REACH} guide spacings (a root the camera "
         "cannot see grows hair only that close to a winner's guide root)",
         "set on principle (inside a hairstyle's coverage every root lies within about 0.7 "
         "spacings of a guide), then checked on the tune set's bald_sides and receding "
         "cases (master seed 1; receding unchanged, bald_sides side IoU 0.51 -> 0.69)",
         "not varied on the reported sets"],
        [f"fitted: bare bands beside the hair (`_fill_bare`): `BARE_MIN_WIDTH_SHARE` = "
         f"{fitted.BARE_MIN_WIDTH_SHARE}, `BARE_REACH_SHARE` = {fitted.BARE_REACH_SHARE}, "
         f"`BARE_MAX_SHARE` = {fitted.BARE_MAX_SHARE}, `BARE_BEND_M` = {fitted.BARE_BEND_M}",
         "the width: the least at which no case of the tune set (master seed 1, exact trimap "
         "and automatic region) lost front IoU or precision (none: precision 0.973 -> 0.964 "
         "and 0.922 -> 0.910; 0.01: one case lost), checked on master seed 3; the reach, "
         "share and bend set on principle (about 2 cm, the temples' share, a strand's bend)",
         "**the fault was seen on the masked/ photos' overlays, and they were scored at three "
         "widths while the step was built** (none, 0.01, 0.02: masked mean 0.804 at 0.01); "
         "the width was then fixed by the tune-set rule, not by their scores"],
        ["fitted: loose long hair running off the frame regrown at the median of its "
         "family's `length` range above the length at which it is seen reaching past the "
         "frame, a tied tail at the same of its `tail_length` range (`_unseen_median`, "
         "`_frame_reach`), both without the seed's `length_variation` field "
         "(`_unseen_params`); loose hair with `SEEN_ENDING_SHARE` = "
         f"{fitted.SEEN_ENDING_SHARE} of its tips in sight inside the frame keeps its own",
         "no constant but the share: the library's own ranges; checked on the tune set "
         "(master seed 1) and master seeds 3-4 (long_straight 165 -> 135 mm, long_wavy 112 "
         "-> 94 mm; the tails: ponytail and tied_back 41.7 -> 39.5 mm over 12 cases); the "
         "reach and the share (set between the tune set's asymmetric winners' 0.43-0.51 "
         "and the long ones' 0-0.19) on the tune set (30.2 -> 26.1 mm) and master seeds "
         "5-6; no field, on the tune set (26.1 -> 24.7 mm) and master seeds 5-6 (64.2 -> "
         "57.3 and 62.7 -> 57.1 mm over 12 cases each)",
         "the synthetic sets draw their lengths from the same ranges, so the in-distribution "
         "rows favour it; the leave-one-family-out rows and real photos do not"],
        [f"`pipeline.KNOT_FLOW_MARGIN` = {pipeline.KNOT_FLOW_MARGIN} wavelengths (where the "
         "outline shows a knot or a tail, not on a sleek cap, the ranking reads the "
         "photo's flow only that far inside the region, `retrieval.flow_support`); a bun "
         "winner grown with its family's median wound tail (`family_median_length(\"bun\", "
         "\"tail_length\")`)",
         "the margin from the map's error by distance to the outline on the tune set "
         "(master seed 1: 20-43 deg within two wavelengths, 3-9 deg deeper), on for "
         "knots only after the whole region lost a crop there and the sleek caps a "
         "bun to a shaved head; checked with the median tail on the tune set and master "
         "seeds 3 and 5; the median tail: "
         "no constant, the library's own ranges",
         "not varied on the reported sets"],
        [f"fitted: `ORIENTATION_WAVELENGTH` = {fitted.ORIENTATION_WAVELENGTH} px (Gabor "
         "wavelength of the photo's orientation map; the curl prior keeps "
         f"`retrieval.CURL_WAVELENGTH` = {retrieval.CURL_WAVELENGTH} px)",
         "Chai et al. (2012)'s value, not tuned; the photo map's error against the true "
         "orientation measured at 8, 5, 4, 3.5, 3 and 2.5 px on the tune set (master seed 1), "
         "then the fitted method checked once there at 8 and 4 px; the curl wavelength kept "
         "after the HairNet photos' straight hair read as curls at 4 px",
         "not varied on the reported sets"],
        [f"`retrieval.CURL_INCOHERENCE` = {retrieval.CURL_INCOHERENCE}, `CURL_WEIGHT` = "
         f"{retrieval.CURL_WEIGHT}, `CURL_WINDOW_OCULAR` = {retrieval.CURL_WINDOW_OCULAR}, "
         f"`CURL_MIN_AREA_OCULAR2` = {retrieval.CURL_MIN_AREA_OCULAR2} (curl prior)",
         "the unrefined, confidence-weighted orientation map of the tune set (master seed "
         "1) and master seed 3 (curly 0.39-0.53 below the nose, afro 0.33-0.53, straight and "
         "wavy 0.05-0.27; bobs' ends 0.2-0.3 eye spans squared) and of the HairNet and "
         "HairStep photos (straight ones 0.20-0.24, the curly one 0.50)",
         "the thresholds of the refined map's measure (0.12, 0.25, replaced 2026-12-16) were "
         "looked at once on the masked/ photos; the present ones were not looked at on "
         "them, nor on the seed-0 or report sets"],
        [f"`retrieval.CURL_WHOLE_INCOHERENCE` = {retrieval.CURL_WHOLE_INCOHERENCE} (the curl "
         "prior over the whole region, for hair thicker than a buzz cut with none below the "
         "nose)",
         "the tune set (master seed 1: short straight hair, bobs, fringes and side partings "
         "0.23-0.29, buzz cuts up to 0.42, tight curls 0.49-0.58) and the astronaut and "
         "HairStep photos (straight 0.17-0.32)",
         "the masked/ photos were measured before it was set (a curly-haired man 0.65, an "
         "afro 0.84, a short straight crop 0.38): the ramp's start keeps a margin over the "
         "tune set's buzz cuts, not over them"],
        [f"`retrieval.CONTINUE_OCULAR` = {retrieval.CONTINUE_OCULAR}, `_TUCK_FULL_M` = "
         f"{retrieval._TUCK_FULL_M}, `_TUCK_ABOVE_CHIN_M` = {retrieval._TUCK_ABOVE_CHIN_M}, "
         f"`_TUCK_LONGER_M` = {retrieval._TUCK_LONGER_M}, "
         f"`_TUCK_BEHIND_BACK_M` = {retrieval._TUCK_BEHIND_BACK_M} (the sweep's shape from "
         "the side), "
         f"`_BODY_CLOSE_SHARE` = {retrieval._BODY_CLOSE_SHARE}, "
         f"`_BODY_BORDER_PX` = {retrieval._BODY_BORDER_PX}, `_BORDER_MIN_OCULAR` = "
         f"{retrieval._BORDER_MIN_OCULAR}, `_SHOULDER_SPAN_OCULAR` = "
         f"{retrieval._SHOULDER_SPAN_OCULAR} (a body row must span it: a neck alone is no "
         "body); `image_io._BAR_LINE_PX` = "
         f"{image_io._BAR_LINE_PX}, `_BAR_LINE_SHARE` = {image_io._BAR_LINE_SHARE} (long hair "
         "behind the shoulders: continuation reach, sweep ramp, person-mask closing; "
         "letterbox bars)",
         "the HairNet 1-2 and HairStep tuning photos (HairNet 2's ranking: reach 0.25, 0.5, "
         "1.0 eye spans tried; its slanted bars fray 4 px; the sweep's shape: their side "
         "views); no bar on the tune set's renders",
         "not tuned on the reported sets; the synthetic renders draw no body (unchanged)"],
        [f"`retrieval.UNSEEN_HAIR_WEIGHT` = {retrieval.UNSEEN_HAIR_WEIGHT} (prior that a hat "
         "is worn over hair)",
         "set on principle (a quarter of the score scale), then checked on 8 synthetic "
         "tune-set portraits with a drawn hat (neutral there: side IoU -0.003, F1 -0.01, "
         "length -4 mm against no prior)",
         "**added after looking at the fedora photo's ranking (masked/celeb1k_28438, a "
         "reported case)**, where without it a bald-crowned hairstyle wins under the hat; "
         "its value was not varied on it"],
        [f"`orientation.DEFAULT_WAVELENGTH` = {orientation.DEFAULT_WAVELENGTH} px (the thesis "
         "method's and the curl prior's; the fitted method ranks at `ORIENTATION_WAVELENGTH`)",
         "`benchmarks/orientation_filters.py` (synthetic concentric circles)",
         "not a reported case"],
        ["`eval_set.hair_region_mask` closing radius (1.5 % of the image side), "
         f"trimap band {inspect.signature(trimap_from_mask).parameters['band'].default} px",
         "chosen by eye on renders", "define the synthetic reference region itself"],
    ]
    return ("Constants that were set by looking at data, what data, and what that means for "
            "the numbers above.\n\n" + _table(["constant", "tuned on", "status"], rows))


# ============================================================== speed and scale
#: The issue's targets for a 512² portrait and 10,000 strands (default method).
_TARGET_SECONDS = 3.0
_TARGET_MB = 1536.0

# Run in a fresh process per size and method.  Memory is the kernel's high-water mark
# of this process's own address space (``VmHWM``): ``getrusage``'s ``ru_maxrss`` is
# carried over from the parent across fork + exec, so a probe started from a big
# benchmark process reported the parent's peak (the 2.5 GB of earlier reports).
_PROBE = r"""
import json, sys, time
import numpy as np

def _status(field):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    return None

def _reset_peak():
    try:  # "5" resets VmHWM to the current RSS (Linux >= 4.0)
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False

def main():
    size, n, method, repeats = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
    from skimage import data, transform
    from struct2hair.pipeline import Pipeline
    img = (transform.resize(data.astronaut(), (size, size), anti_aliasing=True)
           * 255).astype(np.uint8)
    out = {"rss_imports_mb": _status("VmRSS")}
    pipe = Pipeline(options={"n_strands": n, "method": method})
    pipe.retrieval if method == "fitted" else pipe.chs   # the library / CHS database
    out["rss_constructed_mb"] = _status("VmRSS")
    pipe.run(img)                      # warm-up: numba compilation, lazy model loading
    out["rss_warm_mb"] = _status("VmRSS")
    out["peak_before_runs_mb"] = _status("VmHWM")
    out["peak_reset"] = _reset_peak()
    runs = []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = pipe.run(img)
        runs.append({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
                     "timings": res.timings, "strands": len(res.strands)})
    out["peak_runs_mb"] = _status("VmHWM")
    out["peak_process_mb"] = max(out["peak_before_runs_mb"], out["peak_runs_mb"])
    out["best"] = min(runs, key=lambda r: r["wall"])
    out["median_wall"] = float(np.median([r["wall"] for r in runs]))
    print(json.dumps(out))

main()
"""


def _probe(size: int, n_strands: int, method: str = "fitted", repeats: int = 3) -> dict:
    out = subprocess.run([sys.executable, "-c", _PROBE, str(size), str(n_strands), method,
                          str(repeats)], capture_output=True, text=True, cwd=ROOT,
                         timeout=900)
    if out.returncode != 0:
        raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr else "probe failed")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _stage_rows(results: dict, sizes) -> tuple[list, list]:
    """Table rows (stages, then totals and memory) of one method's probes."""
    first = results[sizes[0]]["best"]["timings"]
    stages = [k for k in first if k != "total"]
    rows = []
    for st in stages:
        label = f"  ↳ {st.split('.', 1)[1]}" if "." in st else st
        rows.append([label] + [results[s]["best"]["timings"].get(st) for s in sizes])
    rows.append(["**total (wall)**"] + [results[s]["best"]["wall"] for s in sizes])
    rows.append(["median wall of the runs"] + [results[s]["median_wall"] for s in sizes])
    rows.append(["CPU (all threads)"] + [results[s]["best"]["cpu"] for s in sizes])
    rows.append(["strands out"] + [results[s]["best"]["strands"] for s in sizes])
    rows.append(["RSS after imports (MB)"] + [results[s]["rss_imports_mb"] for s in sizes])
    rows.append(["RSS after construction (MB)"]
                + [results[s]["rss_constructed_mb"] for s in sizes])
    rows.append(["peak RSS during the timed runs (MB)"]
                + [results[s]["peak_runs_mb"] if results[s]["peak_reset"] else "n/a"
                   for s in sizes])
    rows.append(["**peak RSS of the process (MB)**"]
                + [results[s]["peak_process_mb"] for s in sizes])
    return stages, rows


def run_stage_speed(ctx: Context) -> str:
    """Per-stage time and memory of both methods at 256², 512², 1024² (fresh process
    each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = (256, 512) if ctx.quick else (256, 512, 1024)
    repeats = 2 if ctx.quick else 3
    methods = ("fitted", "thesis")
    results = {m: {s: _probe(s, 10_000, m, repeats) for s in sizes} for m in methods}
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    parts = []
    for ax, method in zip(axes, methods, strict=True):
        stages, rows = _stage_rows(results[method], sizes)
        default = " (the default)" if method == "fitted" else ""
        parts.append(f"**`{method}`{default}**\n\n"
                     + _table(["stage (s)"] + [f"{s}²" for s in sizes], rows))
        bottom = np.zeros(len(sizes))
        # Stacked bars of the stages that add up to the total (the fitted method's
        # sub-steps are drawn instead of their ``fitting`` stage).
        subs = [st for st in stages if "." in st]
        drawn = [st for st in stages if "." not in st and not (subs and st == "fitting")]
        drawn += subs
        for st in drawn:
            vals = np.array([results[method][s]["best"]["timings"].get(st, 0.0)
                             for s in sizes])
            ax.bar([f"{s}²" for s in sizes], vals, bottom=bottom, label=st)
            bottom += vals
        ax.axhline(_TARGET_SECONDS, color="k", ls="--", lw=0.8)
        ax.set_title(f"{method}: portrait → 10,000 strands")
        ax.legend(fontsize=6, ncol=2)
    axes[0].set_ylabel("seconds (best run)")
    fig.tight_layout()
    fig.savefig(IMAGES / "results_stage_speed.png", dpi=110)
    plt.close(fig)

    def verdict(method):
        r = results[method][512]
        wall, peak = r["best"]["wall"], r["peak_process_mb"]
        return (f"`{method}` at 512²: {wall:.2f} s wall (best of {repeats}; median "
                f"{r['median_wall']:.2f} s), {r['best']['cpu']:.2f} s CPU, peak RSS "
                f"{peak:.0f} MB — time target "
                f"**{'met' if wall <= _TARGET_SECONDS else 'not met'}**, "
                f"memory target **{'met' if peak <= _TARGET_MB else 'not met'}**")

    return ("Astronaut portrait (`skimage.data.astronaut()`) resized to each size, default "
            "options, 10,000 strands, one fresh process per size and method: the pipeline "
            "is built (with its retrieval library or CHS database loaded from the cache), "
            "run once to warm up (numba compilation, lazily loaded models), then timed "
            f"{repeats} times; the table gives the stages of the fastest run. The fitted "
            "method's `fitting` stage is split into its steps (`Pipeline.run`'s "
            "`fitting.*` timings). CPU adds up every thread. Memory is the process's own "
            "resident set from `/proc/self/status`: after imports, after construction, "
            "the high-water mark of the timed runs alone (`VmHWM` reset before them) and "
            "of the whole process (construction and warm-up included). Earlier reports "
            "read `getrusage(...).ru_maxrss`, which a child inherits from its parent "
            "across fork and exec, and so showed the benchmark runner's own 2.5 GB for "
            "every size.\n\n"
            f"Targets (issue #10): a 512² portrait to 10,000 strands in ≤ "
            f"{_TARGET_SECONDS:g} s and ≤ 1.5 GB on 2 cores.\n\n"
            f"- {verdict('fitted')}\n- {verdict('thesis')}\n\n"
            + "\n\n".join(parts)
            + "\n\n![per-stage time](images/results_stage_speed.png)")


def run_strand_count(ctx: Context) -> str:
    """Growth cost against strand count (1,000 / 10,000 / 100,000), both methods."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from _timing import best_time_and_result
    from growth_scaling import claim_queries, mean_candidates
    from skimage import data, transform

    from struct2hair.diffusion import DiffusionOptions, diffuse
    from struct2hair.pipeline import Pipeline

    counts = (1000, 10000) if ctx.quick else (1000, 10000, 100000)
    img = (transform.resize(data.astronaut(), (512, 512), anti_aliasing=True)
           * 255).astype(np.uint8)
    # The default (fitted) path: the whole pipeline at each count; its growth is the
    # ``fitting.densify`` step.
    pipe = Pipeline(head=ctx.head)
    pipe.run(img, options={"n_strands": 1000})                   # warm-up
    fitted_rows = []
    for n in counts:
        best = None
        for _ in range(2 if n >= 100_000 else 3):
            t0, c0 = time.perf_counter(), time.process_time()
            res = pipe.run(img, options={"n_strands": n})
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            t = dict({k.split(".", 1)[1]: v for k, v in res.timings.items()
                      if k.startswith("fitting.")}, wall=wall, cpu=cpu)
            # The best of the runs, step by step (each the least disturbed).
            best = t if best is None else {k: min(v, t[k]) for k, v in best.items()}
        fitted_rows.append((n, best))
    # The thesis path: diffusion (Alg. 5.1) from the same portrait's HSD.
    thesis = Pipeline(head=ctx.head, chs=ctx.db, options={"n_strands": 1000,
                                                          "method": "thesis"}).run(img)
    hsd = thesis.hsd
    diffuse(hsd, ctx.head, DiffusionOptions(n_strands=1000, seed=0))   # compile
    diff_rows = []
    for n in counts:
        opts = DiffusionOptions(n_strands=n, seed=0)
        t, out = best_time_and_result(lambda o=opts: diffuse(hsd, ctx.head, o),
                                      2 if n >= 100_000 else 3)
        diff_rows.append((n, t, out.n_rounds, mean_candidates(out.rounds_grown, opts, len(hsd)),
                          claim_queries(out.rounds_grown, len(hsd)),
                          out.timings["claims"] / max(sum(out.timings.values()), 1e-12)))

    g0 = fitted_rows[0][1]
    rows = []
    for (n, f), (_, td, rounds, cand, claims, share) in zip(fitted_rows, diff_rows,
                                                            strict=True):
        rows.append([f"{n:,}", f["densify"], f["densify"] / g0["densify"],
                     1e6 * f["densify"] / n, f["clip"],
                     f["clip"] / g0["clip"], f["wall"], f["wall"] / g0["wall"], td,
                     td / diff_rows[0][1], rounds, cand, claims, f"{100 * share:.0f} %"])
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    ax.loglog(counts, [f["densify"] for _, f in fitted_rows], "o-", label="fitted: densify")
    ax.loglog(counts, [f["clip"] for _, f in fitted_rows], "s-", label="fitted: clip")
    ax.loglog(counts, [r[1] for r in diff_rows], "^-", label="thesis: diffusion")
    ax.loglog(counts, [g0["densify"] * n / counts[0] for n in counts], "k:", lw=0.8,
              label="linear from 1,000")
    ax.set_xlabel("strands")
    ax.set_ylabel("seconds")
    ax.legend(fontsize=7)
    ax.set_title("Growth cost against strand count")
    fig.tight_layout()
    fig.savefig(IMAGES / "results_strand_count.png", dpi=110)
    plt.close(fig)
    last = rows[-1]
    verdict = (f"The default path's growth at {counts[-1]:,} strands takes {last[2]:.0f}× its "
               f"1,000-strand time (target ≤ 120×: **"
               f"{'met' if last[2] <= 120 else 'not met'}**); the thesis diffusion "
               f"{last[9]:.0f}×.") if not ctx.quick else ""
    return ("Astronaut portrait at 512², measured in one process, best of 3 runs (2 at "
            "100,000) for every column, ratios to the 1,000-strand time of the same run. "
            "**fitted** (the default): `Pipeline.run` at each count; *densify* "
            "(`fitting.densify`) is its growth "
            "step (scalp roots, then every strand the blend of its winner's three nearest "
            "deformed guides, kept outside the head), *clip* cuts strands where they show "
            "over the background; retrieval, guides and deformation work on 1,500 guides "
            "whatever the count (about "
            f"{g0['retrieval'] + g0['guides'] + g0['deformation']:.1f} s). **thesis**: "
            "`diffuse` (Alg. 5.1) from the same portrait's HSD "
            f"({len(hsd)} strokes); more strands need more rounds, every round every strand "
            "grown so far claims its 25 nearest free roots (claim queries / strand), and "
            "round *i* regresses each node over `2u + 2` candidates with `u` growing 1.5× a "
            "round up to 16 (candidates / strand). From a portrait's HSD, whose strokes "
            "cover only the visible front of the scalp, the claims spread over the head "
            "25 roots per strand a round, so the rounds grow about as √N and the claim "
            "queries, which dominate (claims' share of the diffusion time), as N^1.5. "
            "An exact pruning of the claims (skip a strand when the triangle inequality "
            "from a sampled neighbour bounds its 25th-nearest free root inside roots "
            "already claimed) gave the same claims in every round but no speed: the "
            "check is itself a KD-tree query far from the free roots, which is what "
            "makes the claim queries slow. The superlinear cost is the thesis's "
            "algorithm; the default method does not have it "
            "([bench_growth.md](bench_growth.md) measures it from a whole-head CHS).\n\n"
            + verdict + "\n\n"
            + _table(["strands", "fitted densify (s)", "ratio", "µs / strand",
                      "fitted clip (s)", "ratio",
                      "fitted whole run (s)", "ratio", "thesis diffusion (s)", "ratio",
                      "rounds", "candidates / strand", "claim queries / strand",
                      "claims' share"], rows)
            + "\n\n![strand count](images/results_strand_count.png)")


def _scaled_database(db, size: int, seed: int = 0):
    """A CHS database of ``size`` centres: the real centres plus jittered copies."""
    from struct2hair.chs import CHSDatabase

    rng = np.random.default_rng(seed)
    reps = int(np.ceil(size / len(db)))
    idx = np.arange(reps * len(db))[:size]
    base = idx % len(db)
    # Copy r > 0 of every centre is shifted rigidly by a few millimetres.
    shift = rng.normal(0, 0.004, (reps, 1, 3)).astype(db.points.dtype)
    shift[0] = 0
    shift = np.repeat(shift, len(db), axis=0)[:size]
    points = db.points[base] + shift
    source = np.array([f"{s}~{i // len(db)}" for i, s in zip(idx, db.source[base], strict=True)])
    sources = np.unique(source)
    return CHSDatabase(points=points, roots=points[:, 0], lengths=db.lengths[base],
                       region=db.region[base], member_count=db.member_count[base],
                       point_count=db.point_count[base], source=source, sources=sources,
                       source_strands=np.zeros(sources.size, np.int64),
                       source_points=np.zeros(sources.size, np.int64), meta=dict(db.meta))


def run_database_size(ctx: Context) -> str:
    """Sketch-to-CHS matching cost against database size (1,000 / 17,000 / 100,000)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from struct2hair.eval_set import eval_camera
    from struct2hair.lifting import CHSIndex, attach_strokes, match_strokes

    case = ctx.eval_cases()[0]
    from struct2hair.pipeline import Pipeline

    res = Pipeline(head=ctx.head, chs=ctx.db, options={"n_strands": 1000,
                                                       "method": "thesis"}).run(
        case.portrait, trimap=case.trimap, camera=case.camera)
    strokes = res.sketch.strokes
    camera = eval_camera(512)
    sizes = (1000, 17000) if ctx.quick else (1000, 17000, 100000)
    rows, times = [], []
    attached = attach_strokes(strokes, camera, ctx.head)
    for size in sizes:
        db = _scaled_database(ctx.db, size)
        t0 = time.perf_counter()
        index = CHSIndex(db, camera)
        t_index = time.perf_counter() - t0
        t0 = time.perf_counter()
        match_strokes(attached, index)
        t_match = time.perf_counter() - t0
        times.append(t_index + t_match)
        rows.append([size, t_index, t_match, len(strokes)])
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.loglog(sizes, times, "o-")
    ax.set_xlabel("CHS centres")
    ax.set_ylabel("projection + index + matching (s)")
    fig.tight_layout()
    fig.savefig(IMAGES / "results_chs_size.png", dpi=110)
    plt.close(fig)
    return ("The 17,000 row is the thesis's database size (17,150 centres); the databases "
            "are the default one plus jittered copies of its centres.\n\n"
            + _table(["centres", "project + index (s)", "match (s)", "strokes"], rows)
            + "\n\n![database size](images/results_chs_size.png)")


# Thesis Table 4.1 (MATLAB, 90 orientations), seconds at 128², 512², 1024².
_THESIS_TABLE_4_1 = {
    "sobel": (0.000347, 0.0039, 0.0174),
    "dog": (0.003, 0.013, 0.0406),
    "steerable": (0.0826, 1.1856, 4.5036),
    "gabor": (0.1682, 2.6503, 11.7213),
}


def run_filter_table(ctx: Context) -> str:
    """The thesis's Table 4.1 beside ours (orientation filters, 90 orientations)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import orientation_filters as bench  # benchmarks/orientation_filters.py

    sizes = (128, 512) if ctx.quick else (128, 512, 1024)
    rows_in = bench.run_timing(sizes, 90, 1 if ctx.quick else 3)
    names = {"sobel": "Sobel", "dog": "Gaussian derivative", "steerable": "steerable",
             "gabor": "Gabor"}
    rows = []
    for key, label in names.items():
        for i, r in enumerate(rows_in):
            thesis = _THESIS_TABLE_4_1[key][i]
            rows.append([label, f"{r['size']}²", thesis * 1000, r[key] * 1000,
                         r[key] / r["baseline_s"], thesis / r[key]])
    return ("Each filter on the noisy concentric-circle image, 90 orientations for the "
            "directional ones, best of several runs; the baseline is OpenCV's two Sobel "
            "derivatives on the same image in the same run. The thesis's numbers are MATLAB "
            "on its own machine, so the last column compares implementations only roughly. "
            "Accuracy and the 32-orientation default: [orientation.md](orientation.md).\n\n"
            + _table(["filter", "size", "thesis (ms)", "ours (ms)", "ours / baseline",
                      "thesis / ours"], rows))


def run_service(ctx: Context) -> str:
    """Jobs per minute with 1 and 2 worker processes (benchmarks/service_throughput.py)."""
    jobs = "8" if ctx.quick else "24"
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "service_throughput.py"),
                          "--jobs", jobs, "--no-write"], capture_output=True, text=True,
                         cwd=ROOT, timeout=1800)
    if out.returncode != 0:
        tail = (out.stderr or out.stdout).strip().splitlines()[-3:]
        raise RuntimeError("service benchmark failed: " + " | ".join(tail))
    text = out.stdout
    if "Measured by" not in text:
        raise RuntimeError("service benchmark printed no report")
    return text[text.index("Measured by"):].strip()


SECTIONS = [
    ("Quality (a): regrowth from the HSD (§5.4.2)", run_regrowth),
    ("Quality (b): the pipeline on held-out synthetic portraits", run_pipeline_on_renders),
    ("Quality (c): real portraits against hand-made masks (2D)", run_real_portraits),
    ("Constants and what they were tuned on", run_constants),
    ("Speed: per stage, per image size", run_stage_speed),
    ("Scale: strand count", run_strand_count),
    ("Scale: CHS database size", run_database_size),
    ("Orientation filters against the thesis (Table 4.1)", run_filter_table),
    ("Service throughput", run_service),
]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller sets (smoke test)")
    parser.add_argument("--only", nargs="*", help="run only sections whose title has these words")
    parser.add_argument("--out", type=Path, default=DOCS / "RESULTS.md")
    parser.add_argument("--configs", type=int, nargs="*", default=None,
                        help="indices into benchmarks/quality.py CONFIGS (default: all; "
                             "0, 2, 4 with --quick)")
    args = parser.parse_args(argv)
    IMAGES.mkdir(parents=True, exist_ok=True)
    commit = _git_commit()  # before this run rewrites its own pictures
    started = time.perf_counter()
    body = []
    with tempfile.TemporaryDirectory(prefix="s2h-results-") as tmp:
        ctx = Context(args.quick, Path(tmp), args.configs)
        for title, fn in SECTIONS:
            if args.only and not any(w.lower() in title.lower() for w in args.only):
                continue
            print(f"== {title}", flush=True)
            t0 = time.perf_counter()
            try:
                text = fn(ctx)
            except Exception as exc:  # a failed section is reported, not hidden
                traceback.print_exc()
                text = f"**not measured** — the run failed: `{type(exc).__name__}: {exc}`"
            body.append(f"## {title}\n\n{text}\n\n_section time: "
                        f"{time.perf_counter() - t0:.0f} s_\n")
    header = (
        "# Struct2Hair results\n\n"
        f"Generated by `benchmarks/run{' --quick' if args.quick else ''}` on commit "
        f"`{commit}`, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, on "
        f"{platform.machine()} with {os.cpu_count()} CPU cores, Python "
        f"{platform.python_version()}; {time.perf_counter() - started:.0f} s in all.\n\n"
        "Metrics (see `struct2hair/evaluation.py`): hair-mask IoU, its precision (1 − spill) "
        "and recall (1 − holes), the same IoU from the side (yaw 90°), and HairSale (mean "
        "angle between strand directions over the intersection of the masks, HairStep); Chamfer "
        "distance both ways; strand-point F1 where a point matches when the other set has a "
        "point within the distance *and* the angle; strand-length error, strands paired by "
        "root.\n"
    )
    args.out.write_text(header + "\n" + "\n".join(body))
    print(f"wrote {args.out} ({resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024} MB "
          "peak)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
