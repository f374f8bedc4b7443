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


SHARED = ROOT.parent / "shared"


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
    def __init__(self, quick: bool, workdir: Path):
        self.quick = quick
        self.workdir = workdir
        self._head = None
        self._db = None
        self._eval = None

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
        if self._eval is None:
            from struct2hair.eval_set import load_eval_case, make_eval_set
            from struct2hair.library import FAMILIES

            count = 4 if self.quick else len(FAMILIES)
            out = self.workdir / "evalset"
            index = make_eval_set(out, count=count, seed=0, size=512,
                                  n_strands=2000 if self.quick else 6000, head=self.head)
            self._eval = [load_eval_case(out / m["case"]) for m in index]
        return self._eval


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
    for source in sources:
        family, r = source.rsplit("_", 1)
        # The default database grows "<family>_<r>" with seed `seed * 10_000 + r`.
        style_seed = int(db.meta.get("seed", 0)) * 10_000 + int(r)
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
    """(b) the whole pipeline on held-out renders, with the given and the estimated camera."""
    from struct2hair.errors import Struct2HairError
    from struct2hair.eval_set import check_held_out, score_prediction
    from struct2hair.pipeline import Pipeline

    cases = ctx.eval_cases()
    check_held_out(ctx.db, cases)
    n = 4000 if ctx.quick else 10000
    pipes = {m: Pipeline(head=ctx.head, chs=ctx.db, options={"n_strands": n, "method": m})
             for m in ("fitted", "thesis")}
    parts = []
    roots = ctx.head.roots[ctx.head.spread_root_indices(500)].astype(np.float64)
    for method, mode in [(m, c) for m in pipes for c in ("given camera", "estimated camera")]:
        pipe = pipes[method]
        rows, failures, seconds = [], defaultdict(int), []
        landmark_px, camera_px = [], []
        for case in cases:
            t0 = time.perf_counter()
            try:
                res = pipe.run(case.portrait, trimap=case.trimap,
                               camera=case.camera if mode == "given camera" else None)
            except Struct2HairError as exc:
                failures[exc.code] += 1
                continue
            seconds.append(time.perf_counter() - t0)
            if mode == "estimated camera":
                truth = case.camera.project(ctx.head.landmarks)
                if res.landmarks is not None:  # brows, nose, eyes, mouth (not the jaw line)
                    found = np.asarray(res.landmarks, np.float64)
                    landmark_px.append(float(np.linalg.norm(found[17:] - truth[17:],
                                                            axis=1).mean()))
                diff = res.camera.project(roots) - case.camera.project(roots)
                camera_px.append(float(np.sqrt((diff ** 2).sum(axis=1).mean())))
            row = _flat_scores(score_prediction(case.gt, res.strands, case.camera, 512,
                                                head=ctx.head))
            row["family"] = case.meta["family"]
            rows.append(row)
        head = (f"**{method} method, {mode}**: {len(rows)} of {len(cases)} cases reconstructed"
                + (f" (failed: {dict(failures)})" if failures else "")
                + (f", {statistics.mean(seconds):.1f} s per portrait" if seconds else "") + ".")
        if camera_px:
            head += (f" dlib's landmarks (brows, nose, eyes, mouth) lie "
                     f"{statistics.mean(landmark_px):.1f} px (mean) from the projected true "
                     f"ones; the estimated camera puts the hair roots "
                     f"{statistics.mean(camera_px):.1f} px RMS from where the true camera "
                     f"does (worst case {max(camera_px):.1f} px).")
        parts.append(head + ("\n\n" + _summary_tables(rows) if rows else ""))
    return ("Held-out library hairstyles (seeds the CHS database never used) rendered at 512² "
            "with a random yaw of ±15° on the standard head with painted facial features "
            "(so that dlib finds the face), reconstructed from the portrait and its trimap; "
            "scored against the true strands.\n\n" + "\n\n".join(parts))


def _real_portraits():
    """(name, image, trimap or None) for the portraits this machine has."""
    import matplotlib
    from PIL import Image
    from skimage import data

    from struct2hair.eval_set import trimap_from_mask

    out = [("astronaut", data.astronaut(), None)]
    gh = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    out.append(("grace_hopper", np.asarray(Image.open(gh).convert("RGB")), None))
    hairnet = SHARED / "portraits" / "hairnet"
    for name in ("1", "2"):
        img, seg = hairnet / f"{name}.png", hairnet / f"{name}_seg.png"
        if img.exists() and seg.exists():
            s = np.asarray(Image.open(seg)).astype(np.float64)
            if s.ndim == 2:
                alpha = s
            elif s.shape[2] == 4 and np.ptp(s[..., 3]) > 0:
                alpha = s[..., 3]
            else:  # the HairNet masks are white-on-black RGB with an opaque alpha
                alpha = s[..., :3].mean(axis=2)
            out.append((f"hairnet/{name}", np.asarray(Image.open(img).convert("RGB")),
                        trimap_from_mask(alpha > 127, band=4)))
    for p in sorted((SHARED / "portraits" / "hairstep").glob("*.png")):
        out.append((f"hairstep/{p.stem[:8]}", np.asarray(Image.open(p).convert("RGB")), None))
    return out


def run_real_portraits(ctx: Context) -> str:
    """(c) real portraits: 2D scores against the trimap's hair and the Gabor field."""
    from struct2hair.errors import Struct2HairError
    from struct2hair.eval_set import score_portrait_2d
    from struct2hair.pipeline import Pipeline

    n = 4000 if ctx.quick else 10000
    pipes = {m: Pipeline(head=ctx.head, chs=ctx.db, options={"n_strands": n, "method": m})
             for m in ("fitted", "thesis")}
    rows = []
    portraits = _real_portraits()
    if ctx.quick:
        portraits = portraits[:2]
    for (name, image, trimap), method in [(p, m) for p in portraits for m in pipes]:
        try:
            res = pipes[method].run(image, trimap=trimap)
        except Struct2HairError as exc:
            rows.append([name, method, "user" if trimap is not None else "auto", None, None,
                         f"failed: {exc.code}"])
            continue
        ref = trimap if trimap is not None else res.region.trimap
        s = score_portrait_2d(image, ref, res.strands, res.camera, head=ctx.head)["2d"]
        rows.append([name, method, "reference mask" if trimap is not None else "auto trimap",
                     s["iou"], s["hair_sale_deg"], f"{res.timings.get('total', 0):.1f} s"])
    return ("Real portraits have no 3D truth: the reconstruction is rendered with the "
            "estimated camera and compared with the hair region (the HairNet reference masks "
            "where the portrait has one, else the automatic trimap's sure-hair region — which "
            "the pipeline itself used, so that IoU is optimistic) and with the Gabor "
            "orientation field.\n\n"
            + _table(["portrait", "method", "reference", "IoU", "HairSale (°)", "time"], rows))


# ============================================================== speed and scale
_PROBE = r"""
import json, resource, sys, time
import numpy as np
from skimage import data, transform
from struct2hair.pipeline import Pipeline
size, n = int(sys.argv[1]), int(sys.argv[2])
img = (transform.resize(data.astronaut(), (size, size), anti_aliasing=True) * 255).astype(np.uint8)
pipe = Pipeline(options={"n_strands": n, "method": "thesis"})
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
pipe.run(img)                      # warm-up: numba compilation, model loading
t0 = time.perf_counter()
res = pipe.run(img)
wall = time.perf_counter() - t0
print(json.dumps({"timings": res.timings, "wall": wall, "base_rss_mb": base / 1024,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _probe(size: int, n_strands: int) -> dict:
    out = subprocess.run([sys.executable, "-c", _PROBE, str(size), str(n_strands)],
                         capture_output=True, text=True, cwd=ROOT, timeout=900)
    if out.returncode != 0:
        raise RuntimeError(out.stderr.strip().splitlines()[-1] if out.stderr else "probe failed")
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_stage_speed(ctx: Context) -> str:
    """Per-stage time and peak memory at 256², 512², 1024² (fresh process each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = (256, 512) if ctx.quick else (256, 512, 1024)
    results = {s: _probe(s, 10_000) for s in sizes}
    stages = [k for k in results[sizes[0]]["timings"] if k != "total"]
    rows = [[st] + [results[s]["timings"].get(st) for s in sizes] for st in stages]
    rows.append(["**total**"] + [results[s]["timings"].get("total", results[s]["wall"])
                                 for s in sizes])
    rows.append(["peak RSS (MB)"] + [results[s]["peak_rss_mb"] for s in sizes])
    fig, ax = plt.subplots(figsize=(7, 3.6))
    bottom = np.zeros(len(sizes))
    for st in stages:
        vals = np.array([results[s]["timings"].get(st, 0.0) for s in sizes])
        ax.bar([f"{s}²" for s in sizes], vals, bottom=bottom, label=st)
        bottom += vals
    ax.set_ylabel("seconds")
    ax.set_title("Portrait → 10,000 strands, per stage")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(IMAGES / "results_stage_speed.png", dpi=110)
    plt.close(fig)
    return ("Astronaut portrait resized to each size, default options (10,000 strands), "
            "second run in a fresh process (the first warms numba and the models); peak RSS "
            "of that process.\n\n"
            + _table(["stage (s)"] + [f"{s}²" for s in sizes], rows)
            + "\n\n![per-stage time](images/results_stage_speed.png)")


def run_strand_count(ctx: Context) -> str:
    """Diffusion cost against strand count (1,000 / 10,000 / 100,000)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from struct2hair.diffusion import DiffusionOptions, diffuse_hairstyle
    from struct2hair.hsd import hsd_from_chs

    db = ctx.db
    source = sorted(set(map(str, db.sources)))[0]
    hsd = hsd_from_chs(db, source)
    counts = (1000, 10000) if ctx.quick else (1000, 10000, 100000)
    times = []
    for n in counts:
        t0 = time.perf_counter()
        diffuse_hairstyle(hsd, ctx.head, DiffusionOptions(n_strands=n, seed=0))
        times.append(time.perf_counter() - t0)
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.loglog(counts, times, "o-")
    ax.set_xlabel("strands")
    ax.set_ylabel("diffusion seconds")
    ax.set_title(f"Full-head diffusion from one HSD ({source})")
    fig.tight_layout()
    fig.savefig(IMAGES / "results_strand_count.png", dpi=110)
    plt.close(fig)
    rows = [[n, t, t / times[0]] for n, t in zip(counts, times, strict=True)]
    return (_table(["strands", "seconds", "ratio to 1,000"], rows)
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
    ("Quality (c): real portraits (2D)", run_real_portraits),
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
    args = parser.parse_args(argv)
    IMAGES.mkdir(parents=True, exist_ok=True)
    commit = _git_commit()  # before this run rewrites its own pictures
    started = time.perf_counter()
    body = []
    with tempfile.TemporaryDirectory(prefix="s2h-results-") as tmp:
        ctx = Context(args.quick, Path(tmp))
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
        "Metrics (see `struct2hair/evaluation.py`): hair-mask IoU and HairSale (mean angle "
        "between strand directions over the intersection of the masks, HairStep); Chamfer "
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
