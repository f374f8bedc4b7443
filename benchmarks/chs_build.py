"""Benchmark the CHS build: strand-distance kernels and per-hairstyle build time.

Writes ``docs/chs_build.md``.  Every speed is given with the baseline it is compared to,
measured in the same run on the same machine:

* the batched numba distance (:func:`pairwise_strand_distance`) against the scalar
  numpy/scipy reference (:func:`hausdorff_gradient_distance` per pair, ``cdist``);
* the early-abandoning nearest-centre search (:func:`nearest_strand`) against argmin
  over the full matrix;
* the build time of one hairstyle against its strand count (ratio to 1,000 strands),
  from which the full-size build (343 hairstyles x 10,000 strands) is extrapolated, or
  measured with ``--full``.

Usage::

    .venv/bin/python benchmarks/chs_build.py [--full] [--default] [--strands 500 1000 ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from struct2hair import chs
from struct2hair.head import standard_head
from struct2hair.library import generate_hairstyle
from struct2hair.strands import Strands

OUT = Path(__file__).resolve().parents[1] / "docs" / "chs_build.md"
FAMILIES = ("short_straight", "shoulder_length", "long_wavy")


def _best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def kernel_rows(head) -> list[str]:
    strands, _ = generate_hairstyle("shoulder_length", head, seed=1, n_strands=400)
    sampled, step = chs.resample_for_distance(strands)
    a = sampled.subset(np.arange(200))
    b = sampled.subset(np.arange(200, 220))
    chs.pairwise_strand_distance(a, b)  # compile
    chs.nearest_strand(a, b)
    t_batched = _best_of(lambda: chs.pairwise_strand_distance(a, b))
    ref_a, ref_b = a.to_list(), b.to_list()
    t_ref = _best_of(lambda: [[chs.hausdorff_gradient_distance(x, y) for y in ref_b]
                              for x in ref_a], repeat=1)
    big = sampled
    centres = sampled.subset(np.arange(0, 400, 8))
    t_full = _best_of(lambda: chs.pairwise_strand_distance(big, centres).argmin(axis=1))
    t_near = _best_of(lambda: chs.nearest_strand(big, centres))
    pts = a.counts.mean()
    return [
        f"Strands of `shoulder_length`, resampled at {step * 1000:.0f} mm "
        f"({pts:.0f} points on average).",
        "",
        "| operation | baseline (same run) | time | baseline time | speed-up |",
        "| --- | --- | --- | --- | --- |",
        f"| `pairwise_strand_distance` 200 x 20 | scalar numpy/scipy `cdist` per pair | "
        f"{t_batched * 1e3:.1f} ms | {t_ref * 1e3:.0f} ms | {t_ref / t_batched:.0f}x |",
        f"| `nearest_strand` 400 strands to 50 centres | argmin of the full "
        f"`pairwise_strand_distance` | {t_near * 1e3:.1f} ms | {t_full * 1e3:.1f} ms | "
        f"{t_full / t_near:.1f}x |",
    ]


def build_rows(head, strand_counts, full) -> tuple[list[str], dict]:
    rows = ["| family | strands | mean points | build s (wall) | CPU s | k-means iterations "
            "| stop | CPU time / CPU time(1,000 strands) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    per_count: dict[int, list[float]] = {}
    counts = list(strand_counts) + ([10000] if full and 10000 not in strand_counts else [])
    for family in FAMILIES:
        base = None
        for n in counts:
            strands, _ = generate_hairstyle(family, head, seed=3, n_strands=n)
            t0, c0 = time.perf_counter(), time.process_time()
            part = chs.chs_of_hairstyle(family, strands, k=50, m=100, seed=0)
            secs, cpu = time.perf_counter() - t0, time.process_time() - c0
            sampled, _ = chs.resample_for_distance(strands)
            res = part.meta["iterations"][family]
            base = cpu if n == 1000 else base
            ratio = f"{cpu / base:.2f}" if base else "-"
            rows.append(f"| {family} | {n} | {sampled.counts.mean():.0f} | {secs:.2f} | "
                        f"{cpu:.2f} | {res} "
                        f"| {part.meta.get('stop', {}).get(family, '')} | {ratio} |")
            per_count.setdefault(n, []).append(secs)
    return rows, per_count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true",
                        help="also time 10,000-strand hairstyles (minutes)")
    parser.add_argument("--strands", type=int, nargs="+", default=[500, 1000, 2000, 4000])
    parser.add_argument("--default", action="store_true",
                        help="also time the first build of the default database (minutes)")
    args = parser.parse_args()
    head = standard_head()
    t_start = time.perf_counter()
    lines = ["# CHS build benchmark", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU "
             f"cores, load average at start {os.getloadavg()[0]:.1f} (the 2-core machine is "
             f"shared: absolute times vary, ratios within one run do not).", "",
             "Generated by `benchmarks/chs_build.py`; k = 50 centres, m = 100 maximin roots "
             "per hairstyle.", "", "## Strand distance kernels", ""]
    lines += kernel_rows(head)
    lines += ["", "## Build time per hairstyle", ""]
    rows, per_count = build_rows(head, args.strands, args.full)
    lines += rows
    # t ~ a n^alpha fitted over the measured counts, to extrapolate 10,000 strands.
    ns = np.array(sorted(per_count))
    ts = np.array([np.mean(per_count[n]) for n in ns])
    alpha, log_a = np.polyfit(np.log(ns), np.log(ts), 1)
    t10k = float(np.mean(per_count[10000])) if 10000 in per_count else \
        float(np.exp(log_a) * 10000 ** alpha)
    how = "measured" if 10000 in per_count else f"extrapolated (t ~ n^{alpha:.2f})"
    lines += ["", "## Full-size build", "",
              f"Mean time of one 10,000-strand hairstyle ({how}): {t10k:.1f} s; the "
              f"USC-HairSalon-size build of 343 hairstyles x 10,000 strands takes about "
              f"{343 * t10k / 60:.0f} min of wall time with `--jobs 1` at this load "
              f"(`struct2hair chs build --library DIR --out chs.npz`; `--jobs 2` runs two "
              f"hairstyles at once).", ""]
    if args.default:
        import resource
        import tempfile

        def cpu_all():  # this process and its (finished) worker processes
            own = resource.getrusage(resource.RUSAGE_SELF)
            kids = resource.getrusage(resource.RUSAGE_CHILDREN)
            return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime

        t0, c0 = time.perf_counter(), cpu_all()
        with tempfile.TemporaryDirectory() as tmp:
            db = chs.default_chs_database(tmp, progress=False)
        secs, cpu = time.perf_counter() - t0, cpu_all() - c0
        lib = db.meta["library"]
        lines += ["## Default database", "",
                  f"`default_chs_database()` first build: {len(db.sources)} hairstyles "
                  f"({lib['per_family']} per family x {len(lib['families'])} families, "
                  f"{lib['n_strands']} strands each) -> {len(db)} centres in {secs:.0f} s "
                  f"wall with its default 2 worker processes, {cpu:.0f} CPU seconds in all "
                  f"(generating the library: {lib['generate_seconds']:.0f} wall seconds summed "
                  f"over the workers). Later calls load the cache.", ""]
    strands = Strands.concat([generate_hairstyle("long_wavy", head, seed=0,
                                                 n_strands=10000)[0]])
    part = chs.chs_of_hairstyle("long_wavy", strands.subset(np.arange(0, 10000, 5)))
    rep = part.size_report()
    per_style = rep["stored_bytes"]
    raw = 4 + len(strands) * 4 + 12 * strands.n_points
    lines += ["## Size", "",
              f"One hairstyle of 10,000 strands x 100 points is {raw / 1e6:.1f} MB as `.data`; "
              f"its 50 centres of 32 points take {per_style / 1e3:.1f} kB "
              f"({raw / per_style:.0f}x smaller). For 343 hairstyles: "
              f"{343 * raw / 1e9:.2f} GB raw -> {343 * per_style / 1e6:.1f} MB of centres "
              f"(the thesis, §5.4.2: 3.53 GB -> 41.2 MB).", "",
              f"Benchmark wall time: {time.perf_counter() - t_start:.0f} s.", ""]
    OUT.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
