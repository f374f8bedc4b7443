"""The quality evaluation behind docs/RESULTS.md: how a user would judge a result.

Used by ``benchmarks/results.py`` (its quality sections); also runnable alone::

    .venv/bin/python benchmarks/quality.py --cases 6 --out /tmp/quality.md

What it measures, and why each part is there (issue 9 and 10):

* **Held-out synthetic portraits** (:func:`struct2hair.eval_set.make_eval_set`): at least
  two per family of :data:`struct2hair.library.FAMILIES` (read at run time), checked
  against the CHS database by :func:`~struct2hair.eval_set.check_held_out` (name,
  family + seed, parameters) before anything runs.
* Each case is reconstructed under several **configurations**: the database as built
  (*in-distribution*: the case's family is in it, only its seed differs) or without the
  case's family (*leave-one-family-out*, :func:`~struct2hair.eval_set.leave_family_out`);
  the hair region from the exact trimap cut from the truth, or found automatically (no
  trimap, as a user runs it); the camera given or estimated from the landmarks.
* Scores (:func:`~struct2hair.eval_set.score_prediction`): front mask IoU, precision
  (1 − spill) and recall (1 − holes), side-view (yaw 90°) IoU, HairSale, point F1 at
  3 mm / 30°, strand-length error.  A **failed** case scores IoU 0, precision / recall 0,
  side IoU 0, F1 0, HairSale 90° and a length error equal to the true mean strand length
  (nothing was grown), and counts in every mean, median and worst value.
* A **trivial baseline** beside every row: one fixed hairstyle (a bob of the procedural
  library with a seed no evaluation or database hairstyle uses), the same for every
  input, scored the same way.
* A **noise floor** beside it: the case's own hairstyle grown again from its exact
  parameters with other random roots and other random fields (``noise_seed``: the smooth
  length, curl-phase and wisp noise), i.e. the same hairstyle as a person would name it,
  another instance of it.  A photo cannot tell the two apart, so no method can be
  expected to score better than this on average; where it is far from perfect (curls'
  HairSale, long hair's lengths) so is every method.
* **Methods** are option overrides of one :class:`~struct2hair.pipeline.Pipeline`
  (``{"method": "thesis"}``, ``{"method": "fitted"}``); when ``PipelineOptions`` has no
  ``method`` field only the thesis pipeline runs.
* **Real portraits** with references the pipeline did not make: the hand-made hair masks
  in ``<shared>/portraits/masked/`` (``NAME.{png,jpg}`` + ``NAME_hair.png``) and the
  HairNet masks (``<shared>/portraits/hairnet/N.png`` + ``N_seg.png``), reconstructed with
  the automatic region (no trimap from the reference), scored by
  :func:`~struct2hair.eval_set.score_portrait_2d` against the whole mask.  ``<shared>`` is
  ``$STRUCT2HAIR_SHARED``, else ``../shared`` beside the repository; without it the real
  rows are skipped and the report says so.  HairSale is not reported on real photos: no
  independent orientation reference exists there, and the one tried (a steerable filter
  at σ = 3 px) is itself tens of degrees from the true directions on the synthetic
  portraits (measured in the same run and printed).
* **Contact sheets** in ``docs/images/``: portrait | result front | truth side | result
  side per synthetic case, portrait | result front | result side per real portrait.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Seed of the fixed-hairstyle baseline: outside the evaluation range (900,000 and up) and
#: the default database's seeds (``seed * 10,000 + r`` for small seeds).
BASELINE_FAMILY = "bob"
BASELINE_SEED = 424_242
BASELINE_LABEL = f"fixed {BASELINE_FAMILY} (baseline)"

#: The noise floor: each case's hairstyle regrown from its own parameters with the root
#: sampling's seed and the random fields' ``noise_seed`` moved by these offsets.
FLOOR_LABEL = "same hairstyle resampled (floor)"
FLOOR_SEED_OFFSET = 100_003
FLOOR_NOISE_OFFSET = 7_919

#: Strands the pipeline grows in the evaluation (its default) and the truth has.
N_STRANDS = 10_000
GT_STRANDS = 6_000
SIZE = 512

#: (metric key, column label, higher is better, value given to a failed case or None
#: for "filled per case").
METRICS = (
    ("iou", "front IoU", True, 0.0),
    ("precision", "precision", True, 0.0),
    ("recall", "recall", True, 0.0),
    ("side_iou", "side IoU", True, 0.0),
    ("hair_sale", "HairSale (°)", False, 90.0),
    ("f1@3mm", "F1 3mm/30°", True, 0.0),
    ("len_err", "length err (mm)", False, None),
)
REAL_METRICS = (
    ("iou", "front IoU", True, 0.0),
    ("iou_as_seen", "IoU past body and headwear", True, 0.0),
    ("precision", "precision", True, 0.0),
    ("recall", "recall", True, 0.0),
)


def shared_dir() -> Path | None:
    """``$STRUCT2HAIR_SHARED``, else ``../shared`` beside the repository; None if absent."""
    env = os.environ.get("STRUCT2HAIR_SHARED")
    candidates = [Path(env)] if env else []
    candidates.append(ROOT.parent / "shared")
    for path in candidates:
        if path.is_dir():
            return path
    return None


# ============================================================== methods and configurations
def methods_available() -> list[str]:
    """The ``method`` values of ``PipelineOptions``; ``["thesis"]`` when it has none."""
    from struct2hair.pipeline import PipelineOptions

    fld = PipelineOptions.model_fields.get("method")
    if fld is None:
        return ["thesis"]
    values = [v for v in typing.get_args(fld.annotation) if isinstance(v, str)]
    return values or ["thesis", "fitted"]


def method_options(method: str) -> dict:
    """The option override that selects ``method`` (none without a ``method`` field)."""
    from struct2hair.pipeline import PipelineOptions

    return {"method": method} if "method" in PipelineOptions.model_fields else {}


@dataclass(frozen=True)
class Config:
    """One way of running the pipeline on a synthetic case."""

    database: str  # "in-distribution" | "leave-one-family-out"
    region: str  # "exact trimap" | "automatic region"
    camera: str  # "given camera" | "estimated camera"

    @property
    def label(self) -> str:
        return f"{self.database}, {self.region}, {self.camera}"


CONFIGS = (
    Config("in-distribution", "exact trimap", "given camera"),
    Config("in-distribution", "exact trimap", "estimated camera"),
    Config("in-distribution", "automatic region", "estimated camera"),
    Config("leave-one-family-out", "exact trimap", "given camera"),
    Config("leave-one-family-out", "automatic region", "estimated camera"),
)
#: The configuration the synthetic contact sheet shows: what ``Pipeline().run(photo)``
#: does with the default database.
SHEET_CONFIG = CONFIGS[2]


@dataclass
class Row:
    """Scores of one method (or the baseline) on one case under one configuration."""

    method: str
    config: str
    case: str
    family: str
    values: dict
    failed: str | None = None
    seconds: float | None = None


# ============================================================== scoring helpers
def flat_scores(score: dict) -> dict:
    """The reported numbers out of :func:`score_prediction`'s dict."""
    s2, s3 = score["2d"], score["3d"]
    f1 = {f"f1@{m['distance_mm']:.0f}mm": m["f1"] for m in s3["point_f1"]}
    return {"iou": s2["iou"], "precision": s2["precision"], "recall": s2["recall"],
            "side_iou": s2["side_iou"], "hair_sale": s2["hair_sale_deg"],
            "f1@3mm": f1.get("f1@3mm"), "len_err": s3["strand_length_error_mm"]["mean_abs"]}


def failure_scores(gt) -> dict:
    """What a failed case counts as (see the module docstring)."""
    out = {key: worst for key, _, _, worst in METRICS if worst is not None}
    out["len_err"] = float(gt.lengths().mean() * 1000) if len(gt) else None
    return out


def resampled_hairstyle(meta: dict, head):
    """The noise floor's hairstyle for one case: its family and parameters, other seeds.

    Parameters
    ----------
    meta : dict
        The case's ``meta.json`` (:func:`struct2hair.eval_set.make_eval_set`): ``family``,
        ``seed`` and ``parameters`` as :func:`~struct2hair.library.generate_hairstyle`
        returned them.
    head : Head

    Returns
    -------
    Strands
        :data:`N_STRANDS` strands of the same hairstyle, another instance of it.
    """
    from struct2hair.library import generate_hairstyle

    params = {k: v for k, v in meta["parameters"].items() if k not in ("family", "seed")}
    params["noise_seed"] = (int(params["noise_seed"]) + FLOOR_NOISE_OFFSET) % (2**31 - 1)
    return generate_hairstyle(meta["family"], head, seed=int(meta["seed"]) + FLOOR_SEED_OFFSET,
                              n_strands=N_STRANDS, params=params)[0]


def baseline_hairstyle(head):
    """The fixed hairstyle every input gets from the trivial baseline."""
    from struct2hair.library import generate_hairstyle

    return generate_hairstyle(BASELINE_FAMILY, head, seed=BASELINE_SEED, n_strands=N_STRANDS)[0]


# ============================================================== synthetic set
@dataclass
class SyntheticRun:
    rows: list[Row] = field(default_factory=list)
    cases: list = field(default_factory=list)
    sheet: dict = field(default_factory=dict)  # method -> list of (case, strands or None)
    camera_px: dict = field(default_factory=dict)  # method -> [rms px]
    reference_floor: list[float] = field(default_factory=list)
    seconds: float = 0.0
    sheet_config: Config = SHEET_CONFIG


def eval_count(per_family: int = 2) -> int:
    from struct2hair.library import FAMILIES

    return max(24, per_family * len(FAMILIES))


def make_cases(workdir: Path, head, *, count: int, gt_strands: int = GT_STRANDS,
               progress: bool = True) -> list:
    """Render the held-out synthetic set (``count`` cases, families cycling) and load it."""
    from struct2hair.eval_set import load_eval_case, make_eval_set

    index = make_eval_set(workdir / "evalset", count=count, seed=0, size=SIZE,
                          n_strands=gt_strands, head=head, progress=progress)
    return [load_eval_case(workdir / "evalset" / m["case"]) for m in index]


#: Per-process state of the synthetic run (set by :func:`_init_worker`).
_STATE: dict = {}


def _init_worker(db, head) -> None:
    """Set up one process of the synthetic run: the database, head, baseline, pipelines."""
    from struct2hair.pipeline import Pipeline

    _STATE.clear()
    _STATE.update(db=db, head=head, baseline=baseline_hairstyle(head), lofo={},
                  pipe=Pipeline(head=head, chs=db, options={"n_strands": N_STRANDS}))


def _pipeline_for(database: str, family: str):
    from struct2hair.eval_set import leave_family_out
    from struct2hair.pipeline import Pipeline

    if database == "in-distribution":
        return _STATE["pipe"]
    lofo = _STATE["lofo"]
    if family not in lofo:
        # Both priors lose the family: the thesis method's CHS database and the fitted
        # method's retrieval library.
        lofo[family] = Pipeline(head=_STATE["head"], chs=leave_family_out(_STATE["db"], family),
                                retrieval=_STATE["pipe"].retrieval.without_families(family),
                                options={"n_strands": N_STRANDS})
    return lofo[family]


def _run_case(case_dir: str, methods: list[str], configs: list[Config],
              sheet_config: Config) -> dict:
    """Every method under every configuration on one case (runs in a worker process)."""
    from struct2hair.errors import Struct2HairError
    from struct2hair.eval_set import (
        PORTRAIT_ORIENTATION_REFERENCE,
        load_eval_case,
        score_prediction,
    )
    from struct2hair.evaluation import hair_sale
    from struct2hair.orientation import orientation_map

    head = _STATE["head"]
    case = load_eval_case(case_dir)
    fam, name = case.meta["family"], case.meta["case"]
    out = {"rows": [], "sheet": {}, "camera_px": {}}
    base_row = flat_scores(score_prediction(case.gt, _STATE["baseline"], case.camera, SIZE,
                                            head=head, chamfer=False))
    floor_row = flat_scores(score_prediction(case.gt, resampled_hairstyle(case.meta, head),
                                             case.camera, SIZE, head=head, chamfer=False))
    ref = orientation_map(case.portrait, case.gt_mask, **PORTRAIT_ORIENTATION_REFERENCE)
    out["floor"] = hair_sale(case.gt_orientation, ref.theta, case.gt_mask, case.gt_mask)
    roots = head.roots[head.spread_root_indices(500)].astype(np.float64)
    for cfg in configs:
        out["rows"].append(Row(BASELINE_LABEL, cfg.label, name, fam, base_row))
        out["rows"].append(Row(FLOOR_LABEL, cfg.label, name, fam, floor_row))
        pipe = _pipeline_for(cfg.database, fam)
        for method in methods:
            t0 = time.perf_counter()
            try:
                res = pipe.run(case.portrait,
                               trimap=case.trimap if cfg.region == "exact trimap" else None,
                               camera=case.camera if cfg.camera == "given camera" else None,
                               options=method_options(method))
            except Struct2HairError as exc:
                out["rows"].append(Row(method, cfg.label, name, fam, failure_scores(case.gt),
                                       failed=exc.code))
                if cfg == sheet_config:
                    out["sheet"][method] = None
                continue
            seconds = time.perf_counter() - t0
            row = flat_scores(score_prediction(case.gt, res.strands, case.camera, SIZE,
                                               head=head, chamfer=False))
            out["rows"].append(Row(method, cfg.label, name, fam, row, seconds=seconds))
            if cfg == Config("in-distribution", "exact trimap", "estimated camera"):
                diff = res.camera.project(roots) - case.camera.project(roots)
                out["camera_px"][method] = float(np.sqrt((diff ** 2).sum(axis=1).mean()))
            if cfg == sheet_config:
                out["sheet"][method] = (res.strands, res.hair_color)
    return out


def run_synthetic(db, head, cases: list, *, methods: list[str], configs=CONFIGS,
                  progress: bool = True, jobs: int | None = None) -> SyntheticRun:
    """Reconstruct and score the held-out synthetic set under every configuration.

    ``jobs`` worker processes take one case each at a time (default: 2, or 1 on a
    one-core machine); the scores do not depend on it.
    """
    from struct2hair.eval_set import check_held_out

    t_start = time.perf_counter()
    out = SyntheticRun()
    check_held_out(db, cases)  # raises if any case is in the database
    out.cases = cases
    configs = list(configs)
    out.sheet_config = SHEET_CONFIG if SHEET_CONFIG in configs else configs[0]
    jobs = min(2, os.cpu_count() or 1) if jobs is None else int(jobs)
    args = [(str(c.directory), list(methods), configs, out.sheet_config) for c in cases]
    if jobs <= 1:
        _init_worker(db, head)
        results = (_run_case(*a) for a in args)
        pool = None
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        # spawn: numba's threading layer is not fork-safe once it has started.
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                                   initializer=_init_worker, initargs=(db, head))
        results = pool.map(_run_case, *zip(*args, strict=True))
    try:
        for case, res in zip(cases, results, strict=True):
            out.rows += res["rows"]
            out.reference_floor.append(res["floor"])
            for method, px in res["camera_px"].items():
                out.camera_px.setdefault(method, []).append(px)
            for method, strands in res["sheet"].items():
                out.sheet.setdefault(method, []).append((case, strands))
            if progress:
                print(f"  {case.meta['case']} ({case.meta['family']}) done, "
                      f"{time.perf_counter() - t_start:.0f} s", flush=True)
    finally:
        if pool is not None:
            pool.shutdown()
    out.seconds = time.perf_counter() - t_start
    return out


# ============================================================== real portraits
@dataclass
class RealPortrait:
    name: str
    image: np.ndarray
    mask: np.ndarray  # float coverage in [0, 1], the hand-made reference
    reference: str


def real_portraits(shared: Path | None) -> list[RealPortrait]:
    """The portraits with hand-made / HairNet hair masks under ``shared`` (may be [])."""
    from struct2hair.image_io import load_mask, load_portrait

    if shared is None:
        return []
    out = []
    masked = shared / "portraits" / "masked"
    for hair in sorted(masked.glob("*_hair.png")) if masked.is_dir() else []:
        stem = hair.name[: -len("_hair.png")]
        image = next((masked / f"{stem}{ext}" for ext in (".png", ".jpg", ".jpeg")
                      if (masked / f"{stem}{ext}").exists()), None)
        if image is not None:
            img = load_portrait(image)
            out.append(RealPortrait(f"masked/{stem}", img, load_mask(hair, img.shape),
                                    "hand-made mask"))
    hairnet = shared / "portraits" / "hairnet"
    for seg in sorted(hairnet.glob("*_seg.png")) if hairnet.is_dir() else []:
        image = hairnet / f"{seg.name[: -len('_seg.png')]}.png"
        if image.exists():
            img = load_portrait(image)
            out.append(RealPortrait(f"hairnet/{image.stem}", img, load_mask(seg, img.shape),
                                    "HairNet mask"))
    return out


@dataclass
class RealRun:
    rows: list[Row] = field(default_factory=list)
    sheet: dict = field(default_factory=dict)  # method -> list of (portrait, result|None)
    seconds: float = 0.0


def run_real(db, head, portraits: list[RealPortrait], *, methods: list[str]) -> RealRun:
    """Reconstruct each real portrait with the automatic region; score against its mask."""
    from struct2hair.camera import camera_from_landmarks
    from struct2hair.errors import Struct2HairError
    from struct2hair.eval_set import score_portrait_2d, strands_past_body
    from struct2hair.hair_region import hair_region
    from struct2hair.landmarks import detect_landmarks
    from struct2hair.pipeline import Pipeline
    from struct2hair.retrieval import photo_body

    t_start = time.perf_counter()
    out = RealRun()
    pipe = Pipeline(head=head, chs=db, options={"n_strands": N_STRANDS})
    baseline = baseline_hairstyle(head)

    def scores(p, strands, camera, region):
        # Twice: the render as it is, and as the photo can show it: the hair the photo's
        # body hides behind the shoulders and the headwear the region left out covers
        # taken out (the render draws the head alone, bare).
        s = score_portrait_2d(p.image, p.mask, strands, camera, head=head, kind="mask")["2d"]
        hat = region.headwear if region.headwear is not None and region.headwear.any() \
            else None
        try:
            past = strands_past_body(strands, camera,
                                     photo_body(p.image, region.mask, camera, head), head)
        except Struct2HairError:  # no body to read (e.g. an empty region): the head alone
            past = strands
        s["iou_as_seen"] = (s["iou"] if past is strands and hat is None
                            else score_portrait_2d(p.image, p.mask, past, camera, head=head,
                                                   kind="mask", covered=hat)["2d"]["iou"])
        return s

    for p in portraits:
        try:  # the baseline needs a camera too: the landmark fit, as the pipeline's
            camera, _ = camera_from_landmarks(detect_landmarks(p.image), head,
                                              image_size=(p.image.shape[1], p.image.shape[0]))
            # Its body: below the chin, all the person but the automatic hair region.
            region = hair_region(p.image)
            out.rows.append(Row(BASELINE_LABEL, p.reference, p.name, p.reference,
                                scores(p, baseline, camera, region)))
        except Struct2HairError as exc:
            out.rows.append(Row(BASELINE_LABEL, p.reference, p.name, p.reference,
                                _real_failure(), failed=exc.code))
        for method in methods:
            t0 = time.perf_counter()
            try:
                res = pipe.run(p.image, options=method_options(method))
            except Struct2HairError as exc:
                out.rows.append(Row(method, p.reference, p.name, p.reference, _real_failure(),
                                    failed=exc.code))
                out.sheet.setdefault(method, []).append((p, None))
                continue
            seconds = time.perf_counter() - t0
            out.rows.append(Row(method, p.reference, p.name, p.reference,
                                scores(p, res.strands, res.camera, res.region),
                                seconds=seconds))
            out.sheet.setdefault(method, []).append((p, res))
    out.seconds = time.perf_counter() - t_start
    return out


def _real_failure() -> dict:
    return {key: worst for key, _, _, worst in REAL_METRICS}


# ============================================================== tables
def _fmt(x, digits=2):
    if x is None:
        return "–"
    if isinstance(x, float):
        return "–" if not np.isfinite(x) else f"{x:.{digits}f}"
    return str(x)


def table(headers, rows) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return "\n".join(out)


def _aggregate(rows: list[Row], metrics, stat: str) -> list:
    vals = []
    for key, _, higher, _ in metrics:
        v = [r.values.get(key) for r in rows]
        v = [x for x in v if x is not None and np.isfinite(x)]
        if not v:
            vals.append(None)
        elif stat == "mean":
            vals.append(float(np.mean(v)))
        elif stat == "median":
            vals.append(float(np.median(v)))
        else:  # worst
            vals.append(min(v) if higher else max(v))
    return vals


def _labels(rows: list[Row]) -> list[str]:
    """Methods in order of first appearance, then the noise floor and the baseline."""
    references = (FLOOR_LABEL, BASELINE_LABEL)
    seen = []
    for r in rows:
        if r.method not in seen and r.method not in references:
            seen.append(r.method)
    return seen + [label for label in references if any(r.method == label for r in rows)]


def summary_table(rows: list[Row], metrics=METRICS, group_label="configuration") -> str:
    """One line per (configuration, method): mean over every case, failures counted."""
    headers = [group_label, "method", "cases", "failures"] + [m[1] for m in metrics]
    lines = []
    for cfg in dict.fromkeys(r.config for r in rows):
        sub = [r for r in rows if r.config == cfg]
        for method in _labels(sub):
            mine = [r for r in sub if r.method == method]
            lines.append([cfg, method, len(mine), sum(r.failed is not None for r in mine)]
                         + _aggregate(mine, metrics, "mean"))
    return table(headers, lines)


def detail_tables(rows: list[Row], metrics=METRICS) -> str:
    """Per configuration: mean / median / worst per method, then means per family with
    the baseline beside every method."""
    parts = []
    for cfg in dict.fromkeys(r.config for r in rows):
        sub = [r for r in rows if r.config == cfg]
        agg = []
        for method in _labels(sub):
            mine = [r for r in sub if r.method == method]
            n_fail = sum(r.failed is not None for r in mine)
            for stat in ("mean", "median", "worst"):
                agg.append([method, stat, n_fail] + _aggregate(mine, metrics, stat))
        fam_rows = []
        for fam in sorted({r.family for r in sub}):
            for method in _labels(sub):
                mine = [r for r in sub if r.family == fam and r.method == method]
                fam_rows.append([fam, method, len(mine), sum(r.failed is not None for r in mine)]
                                + _aggregate(mine, metrics, "mean"))
        failed = sorted({f"{r.case} ({r.method}): {r.failed}" for r in sub if r.failed})
        parts.append(
            f"**{cfg}**\n\n"
            + table(["method", "over all cases", "failures"] + [m[1] for m in metrics], agg)
            + "\n\n" + table(["family", "method", "cases", "failures"] + [m[1] for m in metrics],
                             fam_rows)
            + (f"\n\nFailed: {'; '.join(failed)}." if failed else ""))
    return "\n\n".join(parts)


def real_table(rows: list[Row]) -> str:
    headers = ["portrait", "reference", "method", "failed"] + [m[1] for m in REAL_METRICS] \
        + ["time (s)"]
    lines = [[r.case, r.config, r.method, r.failed or ""]
             + [r.values.get(k) for k, *_ in REAL_METRICS] + [r.seconds] for r in rows]
    return table(headers, lines)


# ============================================================== contact sheets
def _tile(image, size: int) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    h, w = img.shape[:2]
    s = size / max(h, w)
    small = cv2.resize(img, (max(1, round(w * s)), max(1, round(h * s))),
                       interpolation=cv2.INTER_AREA)
    out = np.full((size, size, 3), 255, np.uint8)
    y, x = (size - small.shape[0]) // 2, (size - small.shape[1]) // 2
    out[y:y + small.shape[0], x:x + small.shape[1]] = small[..., :3]
    return out


def _failed_tile(size: int, text: str = "failed") -> np.ndarray:
    import cv2

    out = np.full((size, size, 3), 235, np.uint8)
    cv2.putText(out, text, (8, size // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (160, 0, 0), 1,
                cv2.LINE_AA)
    return out


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    import cv2

    out = tile.copy()
    cv2.putText(out, text[:24], (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1,
                cv2.LINE_AA)
    return out


def _side_render(strands, head, size: int, *others, hair_color=None):
    from struct2hair.eval_set import side_view_camera
    from struct2hair.render import DEFAULT_HAIR_RGB, render_strands

    return render_strands(strands, side_view_camera(head, size, strands, *others), size,
                          head=head, hair_color=hair_color or DEFAULT_HAIR_RGB)


def _front_render(strands, camera, shape, head, hair_color=None):
    """The result through the portrait's camera, in its estimated hair colour if any."""
    from struct2hair.render import DEFAULT_HAIR_RGB, render_strands

    return render_strands(strands, getattr(camera, "P", camera), shape[:2], head=head,
                          hair_color=hair_color or DEFAULT_HAIR_RGB)


def _grid(rows_of_tiles: list[list[np.ndarray]], per_line: int) -> np.ndarray:
    """Case strips (each a list of tiles) arranged ``per_line`` strips side by side."""
    strips = [np.concatenate(t, axis=1) for t in rows_of_tiles]
    if not strips:
        return np.zeros((1, 1, 3), np.uint8)
    gap = np.full((strips[0].shape[0], 8, 3), 255, np.uint8)
    lines = []
    for i in range(0, len(strips), per_line):
        chunk = strips[i:i + per_line]
        while len(chunk) < per_line:
            chunk.append(np.full_like(strips[0], 255))
        line = []
        for s in chunk:
            line += [s, gap]
        lines.append(np.concatenate(line[:-1], axis=1))
    hgap = np.full((8, lines[0].shape[1], 3), 255, np.uint8)
    out = []
    for line in lines:
        out += [line, hgap]
    return np.concatenate(out[:-1], axis=0)


def synthetic_sheet(entries, head, path: Path, *, tile: int = 128) -> None:
    """portrait | result front | truth side | result side, one strip per case."""
    from PIL import Image

    strips = []
    from struct2hair.strands import Strands

    for case, result in entries:
        strands, color = result if result is not None else (None, None)
        portrait = _label(_tile(case.portrait, tile), f"{case.meta['case']} {case.meta['family']}")
        # Truth and result from the side through one camera, as score_prediction sees them.
        truth_side = _tile(_side_render(case.gt, head, 256, strands or Strands.empty()), tile)
        if strands is None or len(strands) == 0:
            strips.append([portrait, _failed_tile(tile), truth_side, _failed_tile(tile)])
            continue
        front = _tile(_front_render(strands, case.camera, case.portrait.shape, head, color),
                      tile)
        side = _tile(_side_render(strands, head, 256, case.gt, hair_color=color), tile)
        strips.append([portrait, front, truth_side, side])
    Image.fromarray(_grid(strips, 3)).save(path, optimize=True)


def real_sheet(entries, head, path: Path, *, tile: int = 160) -> None:
    """portrait | result front | result side, one strip per portrait."""
    from PIL import Image

    strips = []
    for p, res in entries:
        portrait = _label(_tile(p.image, tile), p.name.split("/")[-1])
        if res is None:
            strips.append([portrait, _failed_tile(tile), _failed_tile(tile)])
            continue
        front = _tile(_front_render(res.strands, res.camera, p.image.shape, head,
                                    res.hair_color), tile)
        side = _tile(_side_render(res.strands, head, 256, hair_color=res.hair_color), tile)
        strips.append([portrait, front, side])
    Image.fromarray(_grid(strips, 3)).save(path, optimize=True)


# ============================================================== report text
REVIEW_LINE = ("What a person sees on these contact sheets, and what is still wrong there, "
               "is written down by hand after each run in "
               "[quality_review.md](quality_review.md).")


def synthetic_report(run: SyntheticRun, images: Path, head, *, image_prefix="images/") -> str:
    from struct2hair.library import FAMILIES

    fams = sorted({c.meta["family"] for c in run.cases})
    methods = [m for m in _labels(run.rows) if m not in (BASELINE_LABEL, FLOOR_LABEL)]
    pics = []
    for method in methods:
        if run.sheet.get(method):
            name = f"results_sheet_synthetic_{method}.png"
            synthetic_sheet(run.sheet[method], head, images / name)
            pics.append(f"![{method}: portrait | result front | truth side | result side]"
                        f"({image_prefix}{name})")
    cam = "; ".join(f"{m}: {statistics.mean(v):.1f} px RMS (worst {max(v):.1f} px)"
                    for m, v in run.camera_px.items() if v)
    missing = sorted(set(FAMILIES) - set(fams))
    text = (
        f"{len(run.cases)} held-out synthetic portraits at {SIZE}² ({len(fams)} families"
        + (f"; **missing families: {', '.join(missing)}**" if missing else ", every family of "
           "the library") + f", ≥ {len(run.cases) // max(1, len(fams))} each), "
        f"{GT_STRANDS:,}-strand truths, random yaw ±15°, painted faces; "
        "`check_held_out` verified no case shares a name, a (family, seed) or the parameters "
        "with a CHS database source. Methods: "
        + ", ".join(f"`{m}`" for m in methods)
        + f"; baseline: {BASELINE_LABEL} (seed {BASELINE_SEED}, the same {N_STRANDS:,} strands "
        f"for every input); reference: {FLOOR_LABEL} (each case's hairstyle grown again from "
        "its own parameters with other random roots and random fields, another instance of "
        "the same hairstyle: what no method can be expected to beat on average). Failures "
        "count as IoU 0 / F1 0 / HairSale 90° / length error = "
        "the true mean length. Front scores through the true camera, side scores from +X "
        "(yaw 90°), 3D scores in the head frame.\n\n"
        + (f"The camera estimated from the landmarks puts the hair roots {cam} from where "
           "the true camera does.\n\n" if cam else "")
        + summary_table(run.rows) + "\n\n<details><summary>Per configuration: mean / median "
        "/ worst and per family</summary>\n\n" + detail_tables(run.rows) + "\n\n</details>\n\n"
        + (f"Contact sheet, **{run.sheet_config.label}**"
           + (" (what `Pipeline().run(portrait)` does)" if run.sheet_config == SHEET_CONFIG
              else "") + ":"
           "\n\n" + "\n\n".join(pics) + "\n\n" + REVIEW_LINE + "\n\n" if pics else "")
        + f"_{run.seconds:.0f} s for the synthetic runs._"
    )
    return text


def real_report(run: RealRun | None, shared: Path | None, floor: list[float], images: Path,
                head, *, image_prefix="images/") -> str:
    floor_text = (f"HairSale is not reported on real photos: there is no independent "
                  f"orientation reference. The candidate tried — a steerable filter at σ = 3 px, "
                  f"not the pipeline's Gabor bank — is itself "
                  f"{statistics.mean(floor):.1f}° (mean) from the true strand directions on "
                  f"the {len(floor)} synthetic portraits above, so it cannot tell a good flow "
                  "from a bad one." if floor else
                  "HairSale is not reported on real photos (no independent orientation "
                  "reference).")
    if run is None or not run.rows:
        where = "no shared folder" if shared is None else f"no masked portraits under {shared}"
        return (f"**Skipped**: {where} (set `STRUCT2HAIR_SHARED` or put `shared/` beside the "
                f"repository). {floor_text}")
    # The photos' licences are research-only: their contact sheets are for looking at on
    # this machine and never go into the repository (build/ is ignored by git).
    local = Path(__file__).resolve().parents[1] / "build" / "results"
    local.mkdir(parents=True, exist_ok=True)
    pics = []
    for method, entries in run.sheet.items():
        name = f"results_sheet_real_{method}.png"
        real_sheet(entries, head, local / name)
        pics.append(f"Contact sheet ({method}: portrait | result front | result side): "
                    f"written to `build/results/{name}`, outside the repository, because "
                    "the photos may not be redistributed.")
    return (
        "Real portraits with references the pipeline did not make — hand-made hair masks and "
        "the HairNet masks — reconstructed with the automatic hair region and the camera "
        "from the landmarks (no trimap or mask from the reference is fed in); the rendered "
        "hair region is compared with the whole reference mask. The baseline is the fixed "
        "hairstyle through the camera fitted to the same landmarks. *IoU past body and "
        "headwear* scores the same render as the photo can show it: the hair that the "
        "photo's body hides taken out (`eval_set.strands_past_body`: the person mask below "
        "the chin, and only hair behind the shoulders' plane; the renderer draws the head "
        "alone, so long hair grown down the back shows as spill over the clothes in the "
        "plain render), and the render's hair hidden where the automatic region found "
        "headwear (`score_portrait_2d(covered=...)`: the hair grown under a hat; reference "
        "hair there still counts as missed).\n\n"
        + summary_table(run.rows, REAL_METRICS, "reference") + "\n\n<details><summary>Every "
        "portrait</summary>\n\n" + real_table(run.rows) + "\n\n</details>\n\n" + floor_text
        + "\n\n" + "\n\n".join(pics + [REVIEW_LINE])
        + f"\n\n_{run.seconds:.0f} s for the real portraits._")


# ============================================================== stand-alone
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, default=None,
                        help="synthetic cases (default: max(24, 2 per family))")
    parser.add_argument("--methods", nargs="*", default=None)
    parser.add_argument("--configs", type=int, nargs="*", default=None,
                        help="indices into CONFIGS (default all)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default 2)")
    parser.add_argument("--no-real", action="store_true")
    parser.add_argument("--real-limit", type=int, default=None, help="first N real portraits")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--images", type=Path, default=None)
    args = parser.parse_args(argv)
    import tempfile

    from struct2hair.chs import default_chs_database
    from struct2hair.head import standard_head

    head = standard_head()
    db = default_chs_database(progress=True)
    methods = args.methods or methods_available()
    configs = [CONFIGS[i] for i in args.configs] if args.configs else list(CONFIGS)
    images = args.images or args.out.parent
    images.mkdir(parents=True, exist_ok=True)
    prefix = os.path.relpath(images, args.out.parent) + "/"
    with tempfile.TemporaryDirectory(prefix="s2h-quality-") as tmp:
        cases = make_cases(Path(tmp), head, count=args.cases or eval_count())
        syn = run_synthetic(db, head, cases, methods=methods, configs=configs, jobs=args.jobs)
        text = "## Synthetic\n\n" + synthetic_report(syn, images, head, image_prefix=prefix)
    shared = shared_dir()
    real = None if args.no_real else run_real(
        db, head, real_portraits(shared)[:args.real_limit], methods=methods)
    text += "\n\n## Real\n\n" + real_report(real, shared, syn.reference_floor, images, head,
                                            image_prefix=prefix)
    args.out.write_text(text + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    # Run as the importable module "quality", so that the worker processes (spawned)
    # and this one agree on its classes (Row, Config) when results come back.
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import quality

    sys.exit(quality.main())
