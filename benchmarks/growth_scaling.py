"""How growth cost scales with the strand count: the thesis diffusion and volume growth.

* **Diffusion** (:func:`struct2hair.diffusion.diffuse`, Alg. 5.1) from the HSD of one
  library hairstyle (its CHS centres) on the standard head, at 1,000 / 10,000 / 100,000
  strands.  Besides the time it reports the rounds and the mean number of direction
  candidates per strand (``2u + 2``, ``u`` growing 1.5x per round up to 16): more
  strands need more rounds, and later rounds regress over more neighbours, so the work
  per strand grows with the count even when every step is linear.
* **Volume growth** (:func:`struct2hair.volume.grow_strands`) in the volume of the same
  hairstyle, from 1,000 / 10,000 / 100,000 roots.

Times are the best of a few runs; ratios are to the 1,000-strand time measured in the
same run.  Writes ``docs/bench_growth.md`` (``--no-write``: print only).

Usage::

    .venv/bin/python benchmarks/growth_scaling.py [--quick] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from _docs import DOCS, ROOT
from _timing import best_time, best_time_and_result

from struct2hair.chs import chs_of_hairstyle
from struct2hair.diffusion import (
    DiffusionOptions,
    _candidate_count,
    diffuse,
    direction_neighbour_count,
)
from struct2hair.head import standard_head
from struct2hair.hsd import hsd_from_chs
from struct2hair.library import generate_hairstyle
from struct2hair.volume import grow_strands, volume_from_strands

DOC = DOCS / "bench_growth.md"


def mean_candidates(rounds_grown: list[int], options: DiffusionOptions, n_hsd: int) -> float:
    """Mean direction candidates per grown strand, from the strands grown per round."""
    total, n_s = 0.0, n_hsd
    for r, grown in enumerate(rounds_grown):
        u = min(direction_neighbour_count(r, options.u0, options.u_growth,
                                          options.max_direction_neighbours), n_s)
        total += grown * min(_candidate_count(u), n_s)
        n_s += grown
    return total / max(sum(rounds_grown), 1)


def claim_queries(rounds_grown: list[int], n_hsd: int) -> float:
    """Claim queries per grown strand: every strand of S asks for its nearest free roots
    every round (Alg. 5.1), so the sum over rounds of |S| divided by the strands."""
    sizes = n_hsd + np.concatenate([[0], np.cumsum(rounds_grown)[:-1]])
    return float(sizes.sum() / max(sum(rounds_grown), 1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1,000 and 10,000 only")
    parser.add_argument("--family", default="bob")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    counts = (1000, 10_000) if args.quick else (1000, 10_000, 100_000)

    head = standard_head()
    original, _ = generate_hairstyle(args.family, head, seed=0, n_strands=2000)
    hsd = hsd_from_chs(chs_of_hairstyle(args.family, original, k=50, m=100, seed=0),
                       args.family)
    diffuse(hsd, head, DiffusionOptions(n_strands=1000))          # compile the kernels

    diff_rows = []
    for n in counts:
        opts = DiffusionOptions(n_strands=n, seed=0)
        repeats = 5 if n <= 10_000 else 2
        t, res = best_time_and_result(lambda o=opts: diffuse(hsd, head, o), repeats)
        cpu = best_time(lambda o=opts: diffuse(hsd, head, o), repeats,
                        clock=time.process_time)
        diff_rows.append((n, t, cpu, res.n_rounds,
                          mean_candidates(res.rounds_grown, opts, len(hsd)),
                          claim_queries(res.rounds_grown, len(hsd))))
        print(f"diffusion {n:>7} strands: {t:.3f} s ({cpu:.3f} s CPU), {res.n_rounds} "
              f"rounds, {diff_rows[-1][4]:.1f} candidates/strand", flush=True)

    volume = volume_from_strands(original, head)
    t_volume, _ = best_time_and_result(lambda: volume_from_strands(original, head), 3)
    rng = np.random.default_rng(0)
    grow_strands(volume, head, head.spread_root_indices(100))      # compile
    grow_rows = []
    for n in counts:
        idx = rng.integers(0, len(head.roots), n) if n > len(head.roots) else \
            head.spread_root_indices(n)
        repeats = 5 if n <= 10_000 else 2
        t, strands = best_time_and_result(lambda i=idx: grow_strands(volume, head, i),
                                          repeats)
        cpu = best_time(lambda i=idx: grow_strands(volume, head, i), repeats,
                        clock=time.process_time)
        grow_rows.append((n, t, cpu, float(np.median(strands.lengths()))))
        print(f"volume growth {n:>7} strands: {t:.3f} s ({cpu:.3f} s CPU)", flush=True)

    lines = [
        "# Growth cost against strand count",
        "",
        f"Measured by `benchmarks/growth_scaling.py` on `{args.family}` (CHS of 2,000 "
        f"strands: {len(hsd)} centres), standard head, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"{time.strftime('%Y-%m-%d')}. Best of several runs; ratios to the 1,000-strand "
        "time of the same run. CPU seconds add up every thread's time (a fairer measure of "
        "the work when other jobs share the machine).",
        "",
        "## Diffusion (thesis Alg. 5.1)",
        "",
        "| strands | seconds | ratio to 1,000 | CPU seconds | CPU ratio to 1,000 | rounds "
        "| direction candidates / strand | claim queries / strand |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for n, t, cpu, rounds, cand, claims in diff_rows:
        lines.append(f"| {n:,} | {t:.3f} | {t / diff_rows[0][1]:.1f} | {cpu:.3f} | "
                     f"{cpu / diff_rows[0][2]:.1f} | {rounds} | {cand:.1f} | {claims:.1f} |")
    lines += [
        "",
        "Every step is linear in the strands, but the algorithm does more work per strand "
        "when there are more of them: more strands need more rounds (each strand claims 25 "
        "roots a round, and 100,000 roots are denser); every round, every strand grown so "
        "far asks the KD-tree for its 25 nearest free roots (claim queries / strand), and "
        "round `i` regresses each node over `2u + 2` candidate strands with "
        "`u = ceil(1.5^(i+1))` capped at 16 (§5.3.2; direction candidates / strand). "
        "Both are the thesis's algorithm: faster code cannot remove them without changing "
        "which roots each round grows and from which neighbours.",
        "",
        f"## Volume growth (`grow_strands`, volume of {volume.n_occupied:,} voxels built in "
        f"{t_volume:.2f} s)",
        "",
        "| strands | seconds | ratio to 1,000 | CPU seconds | CPU ratio to 1,000 "
        "| median length (m) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for n, t, cpu, length in grow_rows:
        lines.append(f"| {n:,} | {t:.3f} | {t / grow_rows[0][1]:.1f} | {cpu:.3f} | "
                     f"{cpu / grow_rows[0][2]:.1f} | {length:.3f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if not args.no_write:
        DOC.write_text(text)
        print(f"wrote {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
