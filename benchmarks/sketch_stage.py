"""Benchmark of the chapter-4 stage (region → orientation → tracing → connection → sketch).

Runs :func:`struct2hair.sketch.sketch_pipeline` on scikit-image's 512×512 astronaut and
matplotlib's grace_hopper portraits (automatic hair region) and, when the shared
portraits exist (``--portraits``, default ``/work/shared/portraits``), on the HairStep
and HairNet portraits there (read only, nothing is copied).  Reports every step's CPU
seconds (``time.process_time``, which other programs on the shared machine disturb less
than the wall clock) and share, and compares in the same run the compiled tracer
(numba kernels, 512-seed batches that skip covered seeds) with the previous numpy
lockstep tracer (one 4096-seed batch, Python de-duplication loop) on each portrait's
field.  Writes ``docs/sketch.md`` and the stage picture ``docs/images/sketch_stages.png``.

Usage::

    .venv/bin/python benchmarks/sketch_stage.py [--repeats 3] [--no-write]
        [--portraits /work/shared/portraits]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from struct2hair.sketch import SKETCH_STEPS, sketch_pipeline, stages_figure
from struct2hair.tracing import (
    _bilinear,
    _directions_from_doubled,
    _field_arrays,
    _sampling_stack,
    seed_points,
    trace_strands,
)

ROOT = Path(__file__).resolve().parents[1]
THESIS_GABOR_S = 2.65  # thesis Table 4.1: Gabor bank at 512², 90 orientations, MATLAB


def _tracing_cpu(field, mask, repeats: int) -> dict:
    """CPU seconds of the compiled tracer vs the numpy lockstep reference on one field."""
    import struct2hair.tracing as tracing
    from struct2hair.strands import Strands

    theta, conf, valid = _field_arrays(field, mask)
    _, params = trace_strands(field, mask, return_parameters=True)

    def timed(engine: str, batch: int | None, threads: int = 1) -> tuple[float, Strands]:
        before, tracing._TRACE_THREADS = tracing._TRACE_THREADS, threads
        try:
            ts = []
            for _ in range(repeats):
                c0 = time.process_time()
                seeds = seed_points(valid, params.seed_spacing, confidence=conf)
                kept = Strands.concat(tracing._trace_batches(
                    theta, conf, valid, seeds, params, engine=engine, batch_seeds=batch))
                ts.append(time.process_time() - c0)
        finally:
            tracing._TRACE_THREADS = before
        return float(np.median(ts)), kept

    old_s, old = timed("numpy", 4096)
    new_s, new = timed("numba", None)
    two_s, _ = timed("numba", None, threads=2)
    return {"seeds": int(seed_points(valid, params.seed_spacing).shape[0]),
            "numpy_s": old_s, "numba_s": new_s, "numba_2threads_s": two_s,
            "strands": (len(old), len(new)),
            "length": (float(old.lengths().sum()), float(new.lengths().sum()))}


BEGIN, END = "<!-- BEGIN BENCHMARK -->", "<!-- END BENCHMARK -->"


def _write_section(path: Path, text: str) -> None:
    """Replace the benchmark section of ``path`` (between the markers), or append it."""
    block = f"{BEGIN}\n{text}\n{END}\n"
    doc = path.read_text(encoding="utf-8") if path.exists() else "# The 2D hair sketch\n\n"
    if BEGIN in doc and END in doc:
        head, rest = doc.split(BEGIN, 1)
        doc = head + block + rest.split(END, 1)[1].lstrip("\n")
    else:
        doc = doc.rstrip("\n") + "\n\n" + block
    path.write_text(doc, encoding="utf-8")


def _portraits(shared: Path) -> list[tuple[str, np.ndarray]]:
    import matplotlib
    from skimage import data

    from struct2hair.image_io import load_portrait

    grace = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    out = [("astronaut", data.astronaut()), ("grace_hopper", load_portrait(grace))]
    paths = sorted((shared / "hairstep").glob("*.png"))
    paths += sorted(p for p in (shared / "hairnet").glob("*.png") if "_seg" not in p.name)
    out += [(f"{p.parent.name}/{p.stem[:6]}", load_portrait(p)) for p in paths]
    return out


def _clustering_costs(sketch, repeats: int) -> tuple[int, list[tuple[int, float, float]]]:
    """(k, seconds with numba's default threads, seconds on one thread) of the CHS
    clustering of the strands :func:`extract_sketch` clusters, for a few k."""
    from struct2hair.chs import cluster_strands
    from struct2hair.sketch import _single_numba_thread

    keep = sketch.connected.lengths() >= sketch.params["clustering"]["min_length"]
    pool = sketch.connected.subset(keep)
    n = len(pool)

    def timed(k: int) -> float:
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            cluster_strands(pool, k, seed=0)
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts))

    out = []
    for k in sorted({max(1, n // 4), max(1, n // 2), min(50, max(1, n - 1))}):
        default = timed(k)
        with _single_numba_thread():
            single = timed(k)
        out.append((k, default, single))
    return n, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    repeats = max(1, args.repeats)

    load_before = os.getloadavg()[0]
    results, medians, cpu = {}, {}, {}
    for name, image in _portraits():
        sketch_pipeline(image, n_strokes=50, seed=0)  # warm-up: numba compilation, caches
        runs = [sketch_pipeline(image, n_strokes=50, seed=0) for _ in range(repeats)]
        results[name] = runs[-1]
        medians[name] = {k: float(np.median([r.timings[k] for r in runs]))
                         for k in SKETCH_STEPS}
        cpu[name] = {k: float(np.median([r.cpu_timings[k] for r in runs]))
                     for k in SKETCH_STEPS}
    astro, med = results["astronaut"], medians["astronaut"]
    speed = _tracing_speedup(astro.field, astro.region.mask)
    n_clustered, clustering = _clustering_costs(astro.sketch, repeats)
    load_after = os.getloadavg()[0]
    names = list(results)
    totals = {n: sum(medians[n].values()) for n in names}
    cpu_totals = {n: sum(cpu[n].values()) for n in names}
    total = totals["astronaut"]
    ours = med["tracing"] + med["connection"] + med["clustering"]
    filters = med["orientation"] + med["refinement"]
    lines = [
        "## Benchmark",
        "",
        "Produced by `benchmarks/sketch_stage.py`: `sketch_pipeline` (automatic hair region, "
        f"50 strokes) on packaged 512-px portraits, median of {repeats} runs after a warm-up; "
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"load average {load_before:.1f} before and {load_after:.1f} after the run (the "
        "machine is shared: read shares and ratios, the seconds scale with the load).",
        "",
        "Wall = elapsed seconds; CPU = CPU seconds of the process (all its threads), which "
        "other programs on the machine disturb less; shares are of the wall total.",
        "",
        "| step | " + " | ".join(f"{n} wall s | CPU s | share" for n in names) + " |",
        "| --- | " + " | ".join("---: | ---: | ---:" for _ in names) + " |",
    ]
    for k in SKETCH_STEPS:
        cells = " | ".join(f"{medians[n][k]:.3f} | {cpu[n][k]:.3f} | "
                           f"{100 * medians[n][k] / totals[n]:.1f} %" for n in names)
        lines.append(f"| {k} | {cells} |")
    lines += [
        "| **total** | " + " | ".join(f"**{totals[n]:.3f}** | **{cpu_totals[n]:.3f}** | 100 %"
                                      for n in names) + " |",
        "",
        "Strands (astronaut / grace_hopper): hair pixels "
        + " / ".join(str(int(results[n].region.mask.sum())) for n in names)
        + ", traced " + " / ".join(str(len(results[n].sketch.traced)) for n in names)
        + ", connected " + " / ".join(str(len(results[n].sketch.connected)) for n in names)
        + ", strokes " + " / ".join(str(len(results[n].sketch.strokes)) for n in names) + ".",
        "",
        f"Target: at most 1 s for the whole stage on astronaut. Measured: {total:.2f} s wall, "
        f"{cpu_totals['astronaut']:.2f} s CPU ({'met' if total <= 1.0 else 'not met'}). "
        "What dominates is the hair region "
        f"({100 * med['region'] / total:.0f} %) and the Gabor filtering with its refinement "
        f"({100 * filters / total:.0f} %, {filters:.2f} s; for scale the thesis's Gabor bank "
        f"alone took {THESIS_GABOR_S} s at 512², 90 orientations, MATLAB). Tracing, "
        f"connection and clustering together take {ours:.3f} s ({100 * ours / total:.0f} %).",
        "",
        "### Tracing: lockstep numpy vs a per-seed loop",
        "",
        "Same field, seeds and Algorithm 4.1 rules on astronaut; the per-seed Python loop "
        "is timed on a random subset of seeds and scaled to all of them.",
        "",
        "| tracer | seconds |",
        "| --- | ---: |",
        f"| per-seed Python loop (baseline) | {speed['python_loop_s']:.2f} |",
        f"| lockstep, all {speed['seeds']} seeds as arrays | {speed['lockstep_s']:.3f} |",
        f"| **speed-up** | **{speed['speedup']:.0f}×** |",
        "",
        "### Clustering",
        "",
        "Connected strands of at least 20 px are clustered; when there are no more of them "
        "than strokes, every strand is its own centre (the unique k-means answer) and the "
        "clustering is skipped. Cost of `chs.cluster_strands` (k-means++ seeding + "
        f"k-medoids under d_s, 3-px resampling) on astronaut's {n_clustered} clustered "
        "strands (wall-clock, medians):",
        "",
        "| k | numba default threads, s | one thread, s (used) | ratio |",
        "| ---: | ---: | ---: | ---: |",
    ]
    lines += [f"| {k} | {a:.3f} | {b:.3f} | {a / b:.1f}× |" for k, a, b in clustering]
    lines += [
        "",
        "The clustering calls its parallel distance kernel once per k-means++ centre and "
        "per medoid update, each on a few thousand points: the parallel launch and "
        "spin-wait cost more than the work, so `extract_sketch` runs it on one numba "
        "thread (identical results).",
    ]
    lines += ["", "![stages](images/sketch_stages.png)", ""]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        (ROOT / "docs" / "images").mkdir(parents=True, exist_ok=True)
        _write_section(ROOT / "docs" / "sketch.md", text)
        fig = stages_figure(astro.image, astro.field, astro.sketch, height=300)
        cv2.imwrite(str(ROOT / "docs" / "images" / "sketch_stages.png"),
                    cv2.cvtColor(fig, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])


if __name__ == "__main__":
    main()
