"""Benchmark of the chapter-4 stage (region → orientation → tracing → connection → sketch).

Runs :func:`struct2hair.sketch.sketch_pipeline` on scikit-image's 512×512 astronaut and
matplotlib's grace_hopper portraits (automatic hair region) and, when the shared
portraits exist (``--portraits``, default ``/work/shared/portraits``), on the HairStep
and HairNet portraits there (read only, nothing is copied).  Reports every step's CPU
seconds (``time.process_time``, which other programs on the shared machine disturb less
than the wall clock) and share, and compares in the same run the compiled tracer
(numba kernels, small seed batches that skip covered seeds) with the previous numpy
lockstep tracer (one 4096-seed batch, Python de-duplication loop) on each portrait's
field.  Writes ``docs/sketch.md`` and the stage picture ``docs/images/sketch_stages.png``.

Usage::

    .venv/bin/python benchmarks/sketch_stage.py [--repeats 3] [--no-write]
        [--portraits /work/shared/portraits]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np
from _docs import write_section

from struct2hair.sketch import SKETCH_STEPS, sketch_pipeline, stages_figure
from struct2hair.tracing import (
    _field_arrays,
    seed_points,
    trace_strands,
)

ROOT = Path(__file__).resolve().parents[1]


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
    parser.add_argument("--portraits", type=Path, default=Path("/work/shared/portraits"))
    args = parser.parse_args()
    repeats = max(1, args.repeats)
    from struct2hair import tracing

    load_before = os.getloadavg()[0]
    results, wall, cpu, tracers = {}, {}, {}, {}
    for name, image in _portraits(args.portraits):
        sketch_pipeline(image, n_strokes=50, seed=0)  # warm-up: numba compilation, caches
        runs = [sketch_pipeline(image, n_strokes=50, seed=0) for _ in range(repeats)]
        results[name] = runs[-1]
        wall[name] = float(np.median([sum(r.timings.values()) for r in runs]))
        cpu[name] = {k: float(np.median([r.cpu_timings[k] for r in runs]))
                     for k in SKETCH_STEPS}
        tracers[name] = _tracing_cpu(runs[-1].field, runs[-1].region.mask, repeats)
        print(name, {k: round(v, 3) for k, v in cpu[name].items()}, flush=True)
    astro = results["astronaut"]
    n_clustered, clustering = _clustering_costs(astro.sketch, repeats)
    load_after = os.getloadavg()[0]
    names = list(results)
    cpu_totals = {n: sum(cpu[n].values()) for n in names}
    met = [n for n in names if cpu_totals[n] <= 1.0]
    steps = " | ".join(SKETCH_STEPS)
    lines = [
        "## Benchmark",
        "",
        "Produced by `benchmarks/sketch_stage.py`: `sketch_pipeline` (automatic hair region, "
        f"50 strokes) on 512-px portraits, median of {repeats} runs after a warm-up; "
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"load average {load_before:.1f} before and {load_after:.1f} after the run. The "
        "machine is shared, so the times are **CPU seconds** of the process "
        "(`time.process_time`, all its threads), which the other programs disturb less than "
        "the wall clock; shares are of the CPU total. astronaut and grace_hopper are the "
        "packaged portraits; `hairstep/…` and `hairnet/…` are the shared test portraits "
        "(`/work/shared/portraits`, named by their file-name prefix). The `clustering` step "
        "is the sketch (k-means++ / k-medoids into 50 strokes).",
        "",
        "CPU seconds per step (share of the stage):",
        "",
        f"| portrait | hair % | {steps} | **total CPU** | wall | CPU with the numpy tracer |",
        "| --- | ---: | " + " | ".join("---:" for _ in SKETCH_STEPS) + " | ---: | ---: | ---: |",
    ]
    for n in names:
        hair = 100 * float(np.mean(results[n].region.mask > 0.5))
        cells = " | ".join(f"{cpu[n][k]:.3f} ({100 * cpu[n][k] / cpu_totals[n]:.0f} %)"
                           for k in SKETCH_STEPS)
        before = cpu_totals[n] + tracers[n]["numpy_s"] - tracers[n]["numba_s"]
        lines.append(f"| {n} | {hair:.0f} | {cells} | **{cpu_totals[n]:.2f}** | "
                     f"{wall[n]:.2f} | {before:.2f} |")
    ours = {n: cpu[n]["tracing"] + cpu[n]["connection"] + cpu[n]["clustering"]
            for n in names}
    lines += [
        "",
        "The last column is the stage's CPU total with the previous (numpy lockstep) "
        "tracer instead, from the tracer comparison below (same run, same fields).",
        "",
        "Target: at most 1 s for the whole stage on a 512² portrait. Met (CPU) on "
        + ("all " if len(met) == len(names) else f"{len(met)} of ") + f"{len(names)} "
        "portraits" + (f" (not on {', '.join(n for n in names if n not in met)})"
                       if len(met) < len(names) else "") + "; the slowest takes "
        f"{max(cpu_totals.values()):.2f} s CPU ({max(cpu_totals, key=cpu_totals.get)}). "
        "Tracing, connection and sketch together take "
        f"{min(ours.values()):.3f}–{max(ours.values()):.3f} s CPU "
        f"({min(100 * ours[n] / cpu_totals[n] for n in names):.0f}–"
        f"{max(100 * ours[n] / cpu_totals[n] for n in names):.0f} % of the stage); the rest "
        "is the hair region and the orientation filters with their refinement.",
        "",
        "### Tracing: compiled kernels vs the numpy lockstep tracer",
        "",
        "Same field and Algorithm 4.1 rules, CPU seconds (median) of seeding, tracing and "
        "de-duplication. *numpy* is the previous tracer: all seeds in one 4096-seed "
        "lockstep batch of array operations and a Python de-duplication loop. *numba* is "
        "`trace_strands` now: `_trace_kernel` (one compiled loop per tracer, parallel over "
        "tracers, bilinear sampling of the doubled-angle field inside) and `_dedup_kernel`, "
        f"on {tracing._BATCH_SEEDS}-seed batches in confidence order, each later batch "
        "skipping the seeds that "
        "already lie on accepted strands; on one thread (the default) and on two.",
        "",
        "| portrait | seeds | numpy s | numba s (1 thread, used) | speed-up | "
        "numba 2 threads s | strands numpy → numba | traced length numpy → numba, px |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for n in names:
        t = tracers[n]
        lines.append(
            f"| {n} | {t['seeds']} | {t['numpy_s']:.3f} | {t['numba_s']:.3f} | "
            f"**{t['numpy_s'] / t['numba_s']:.1f}×** | {t['numba_2threads_s']:.3f} | "
            f"{t['strands'][0]} → {t['strands'][1]} | "
            f"{t['length'][0]:.0f} → {t['length'][1]:.0f} |")
    lines += [
        "",
        "The compiled tracer keeps fewer near-duplicate strands (the skipped seeds would "
        "have retraced accepted curves) while the traced length, the curves and the "
        "coverage of the hair stay the same (tests: the kernel matches the numpy "
        "lockstep tracer step for step, the compiled de-duplication matches the Python "
        "loop exactly, sine curves are followed within 1–2 px and > 97 % of the hair is "
        "within 3 px of a strand). A batch is a few milliseconds of work, too little for a second "
        "thread to pay for its launch and spin-wait on this machine.",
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
        write_section(ROOT / "docs" / "sketch.md", BEGIN, END, text,
                      new_page="# The 2D hair sketch\n")
        fig = stages_figure(astro.image, astro.field, astro.sketch, height=300)
        cv2.imwrite(str(ROOT / "docs" / "images" / "sketch_stages.png"),
                    cv2.cvtColor(fig, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])


if __name__ == "__main__":
    main()
