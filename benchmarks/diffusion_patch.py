"""Patch-size trade-off of the full-head diffusion (thesis Fig. 5.4) and its scaling.

For a library hairstyle grown on the standard head, its HSD (the critical hair shape
centres, §5.4.2) is diffused back with patch sizes m = 10, 25 and 50; for each m the
script reports the time, the number of rounds of Alg. 5.1 and the regrowth error
against the original hairstyle (mean distance between root-matched strands, both
resampled to 32 points).  It then times m = 25 for 1,000, 10,000 and 100,000 strands.
Times are given as ratios to a baseline measured in the same run (m = 25 and 1,000
strands respectively), so they compare across machines.

Writes the results between the markers of ``docs/diffusion.md`` and the pictures
``docs/images/patch_tradeoff.png`` (the three regrowths, roots coloured by the round
that grew them) and ``docs/images/diffusion_edits.png`` (blending and editing).

Usage::

    .venv/bin/python benchmarks/diffusion_patch.py [--family bob] [--quick]
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import numpy as np
from _timing import best_time_and_result
from scipy.spatial import cKDTree

from struct2hair.chs import chs_of_hairstyle
from struct2hair.diffusion import DiffusionOptions, diffuse
from struct2hair.head import standard_head
from struct2hair.hsd import hsd_from_chs
from struct2hair.library import generate_hairstyle

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "diffusion.md"
PICTURE = ROOT / "docs" / "images" / "patch_tradeoff.png"
EDITS_PICTURE = ROOT / "docs" / "images" / "diffusion_edits.png"
START, END = "<!-- results:start -->", "<!-- results:end -->"
PATCH_SIZES = (10, 25, 50)


def matched_error(original, regrown, count: int = 32) -> tuple[float, float]:
    """Mean root-matched strand distance and mean length error, in metres."""
    _, match = cKDTree(regrown.roots).query(original.roots)
    a = original.resample(count=count).as_array()
    b = regrown.resample(count=count).as_array()[match]
    distance = float(np.linalg.norm(a - b, axis=-1).mean())
    length = float(np.abs(original.lengths() - regrown.lengths()[match]).mean())
    return distance, length


timed = best_time_and_result  # best wall time of ``repeats`` calls, and the last result


def render_rounds(results, head, path: Path) -> None:
    """The three regrowths side by side, each strand coloured by its round."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    try:
        from struct2hair.render import render_strands, standard_views
    except ImportError:  # pragma: no cover - render.py is another area's module
        render_strands = None
    cmap = plt.get_cmap("tab10")
    fig, axes = plt.subplots(3, len(results), figsize=(4.2 * len(results), 12.6))
    for col, (m, res) in enumerate(results.items()):
        colors = cmap(res["result"].round_index % 10)[:, :3]
        strands = res["result"].strands
        for row, view in enumerate(("back", "side")):
            ax = axes[row, col]
            if render_strands is not None:
                cams = standard_views(np.concatenate([strands.points, head.vertices]), 420)
                img = render_strands(strands.subset(slice(None, None, 2)), cams[view], 420,
                                     head=head, colors=colors[::2], line_width=1.0)
                ax.imshow(img)
            else:  # pragma: no cover
                arr = strands.as_array()[::4]
                i, j = (0, 1) if view == "back" else (2, 1)
                for s, c in zip(arr, colors[::4], strict=True):
                    ax.plot(s[:, i], s[:, j], color=c, lw=0.3)
                ax.set_aspect("equal")
            ax.set_axis_off()
            if row == 0:
                ax.set_title(f"m = {m}: {res['rounds']} rounds, {res['time']:.1f} s,\n"
                             f"error {1000 * res['error']:.1f} mm", fontsize=10)
        # Fig. 5.4: the scalp roots seen from above, coloured by their round
        roots = res["result"].roots
        ax = axes[2, col]
        order = np.argsort(roots[:, 1])
        ax.scatter(roots[order, 0], -roots[order, 2], c=colors[order], s=2, linewidths=0)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title("roots from above (face at the bottom)", fontsize=9)
    fig.suptitle("Alg. 5.1 patch sizes: strands and roots coloured by the round that "
                 "grew them", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fringe_comparison(seeds=(0, 1, 2), n: int = 2000) -> list[dict]:
    """Regrowth of the library's ``fringe`` hairstyles with and without fringe handling.

    The errors are measured on the same front roots for both runs (the fringe region at
    the hairstyle's own fringe ratio) and on the rest of the head.
    """
    from struct2hair.diffusion import fringe_mask

    head = standard_head(n)
    rows = []
    for seed in seeds:
        original, params = generate_hairstyle("fringe", head, seed=seed, n_strands=n)
        hsd = hsd_from_chs(chs_of_hairstyle("fringe", original, k=50, m=100, seed=seed),
                           "fringe")
        front = fringe_mask(original.roots, head.roots, params["fringe"])
        row = {"seed": seed, "ratio": params["fringe"]}
        for name, ratio in (("off", 0.0), ("on", 0.2)):
            opts = DiffusionOptions(n_strands=n, seed=seed, fringe_ratio=ratio,
                                    fringe_length=1.0)
            regrown = diffuse(hsd, head, opts).strands
            _, match = cKDTree(regrown.roots).query(original.roots)
            a = original.resample(count=32).as_array()
            b = regrown.resample(count=32).as_array()[match]
            error = np.linalg.norm(a - b, axis=-1).mean(axis=1)
            length_error = np.abs(original.lengths() - regrown.lengths()[match])
            row[name] = {"front": float(error[front].mean()), "rest": float(error[~front].mean()),
                         "front_length": float(length_error[front].mean())}
        rows.append(row)
        print(f"fringe seed {seed}: off {row['off']}, on {row['on']}")
    return rows


def render_applications(path: Path, seed: int = 0, n: int = 3000) -> None:
    """Blending (§6.1) and editing (§6.2) of two library hairstyles, front views."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from struct2hair.applications import blend_hsds, edit_hsd
    from struct2hair.render import render_strands, standard_views

    head = standard_head(n)
    hsds = []
    for family in ("short_straight", "long_straight"):
        strands, _ = generate_hairstyle(family, head, seed=seed, n_strands=n)
        hsds.append(hsd_from_chs(chs_of_hairstyle(family, strands, k=50, m=100, seed=seed),
                                 family))
    opts = DiffusionOptions(n_strands=n, seed=seed)
    panels = []
    for gamma in (1.0, 0.5, 0.0):
        _, mixed = blend_hsds(hsds, [gamma, 1 - gamma], head, opts)
        panels.append((f"blend {gamma:g} : {1 - gamma:g}", mixed))
    long_hsd = hsds[1]
    edits = [("cut 0.5", edit_hsd(long_hsd, cut=0.5), opts),
             ("cut 0.5 + curl 8 mm", edit_hsd(long_hsd, cut=0.5, curl=0.008, head=head), opts),
             ("fringe", edit_hsd(long_hsd, fringe=True, head=head, seed=seed),
              DiffusionOptions(n_strands=n, seed=seed, fringe_ratio=0.2, fringe_length=1.0))]
    for title, hsd, o in edits:
        panels.append((title, diffuse(hsd, head, o).strands))
    cams = standard_views(np.concatenate([p[1].points for p in panels] + [head.vertices]), 360)
    fig, axes = plt.subplots(2, 3, figsize=(10.5, 7.4))
    for ax, (title, strands) in zip(axes.ravel(), panels, strict=True):
        ax.imshow(render_strands(strands, cams["three_quarter"], 360, head=head))
        ax.set_title(title, fontsize=10)
        ax.set_axis_off()
    fig.suptitle("HSD blending (short straight : long straight) and editing of the long one",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", default="bob")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true",
                        help="2,000 strands and no 100,000-strand run (a smoke test)")
    args = parser.parse_args()
    n_main = 2000 if args.quick else 10_000
    counts = (1000, 2000) if args.quick else (1000, 10_000, 100_000)
    repeats = 1 if args.quick else 2

    head = standard_head(n_main)
    original, _ = generate_hairstyle(args.family, head, seed=args.seed, n_strands=n_main)
    source = f"{args.family}_{args.seed}"
    t0 = time.perf_counter()
    db = chs_of_hairstyle(source, original, k=50, m=100, seed=args.seed)
    chs_time = time.perf_counter() - t0
    hsd = hsd_from_chs(db, source)
    mean_length = float(original.lengths().mean())
    print(f"{args.family}: {len(original)} strands, mean length {mean_length:.3f} m, "
          f"{len(hsd)} centres (CHS {chs_time:.1f} s)")

    results = {}
    for m in PATCH_SIZES:
        opts = DiffusionOptions(n_strands=n_main, patch_size=m, seed=args.seed)
        t, res = timed(lambda opts=opts: diffuse(hsd, head, opts), repeats)
        error, length_error = matched_error(original, res.strands)
        results[m] = {"time": t, "rounds": res.n_rounds, "grown": res.rounds_grown,
                      "error": error, "length_error": length_error, "result": res}
        print(f"m={m}: {t:.2f} s, {res.n_rounds} rounds {res.rounds_grown}, "
              f"error {1000 * error:.1f} mm ({100 * error / mean_length:.1f} % of length), "
              f"length error {1000 * length_error:.1f} mm")

    scaling = {}
    for n in counts:
        h = standard_head(n)
        opts = DiffusionOptions(n_strands=n, patch_size=25, seed=args.seed)
        t, res = timed(lambda h=h, opts=opts: diffuse(hsd, h, opts), repeats if n < 50_000 else 1)
        scaling[n] = {"time": t, "rounds": res.n_rounds}
        print(f"{n} strands: {t:.2f} s, {res.n_rounds} rounds")

    fringe_rows = fringe_comparison()
    render_rounds(results, head, PICTURE)
    render_applications(EDITS_PICTURE, args.seed)
    write_doc(args, results, scaling, mean_length, len(hsd), n_main, fringe_rows)
    print(f"wrote {DOC.relative_to(ROOT)}, {PICTURE.relative_to(ROOT)} and "
          f"{EDITS_PICTURE.relative_to(ROOT)}")


def write_doc(args, results, scaling, mean_length, n_centres, n_main, fringe_rows) -> None:
    base = results[25]["time"]
    lines = [
        f"Measured by `benchmarks/diffusion_patch.py` on `{args.family}` (seed {args.seed}): "
        f"{n_main} strands, mean length {1000 * mean_length:.0f} mm, HSD of {n_centres} CHS "
        f"centres. Times are the best of the runs, as ratios to the baseline in the same run.",
        "",
        "| patch size m | time / time(m=25) | rounds | strands per round | regrowth error "
        "| error / mean length | length error |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m, r in results.items():
        lines.append(f"| {m} | {r['time'] / base:.2f} | {r['rounds']} | "
                     f"{', '.join(map(str, r['grown']))} | {1000 * r['error']:.1f} mm | "
                     f"{100 * r['error'] / mean_length:.1f} % | "
                     f"{1000 * r['length_error']:.1f} mm |")
    lines += ["", f"Baseline m = 25: {base:.2f} s.", "",
              "| strands | time / time(1,000) | rounds |", "| --- | --- | --- |"]
    t1 = scaling[min(scaling)]["time"]
    for n, r in scaling.items():
        lines.append(f"| {n:,} | {r['time'] / t1:.1f} | {r['rounds']} |")
    lines += ["", f"Baseline 1,000 strands: {t1:.2f} s.", "",
              "Fringe handling (§5.3.1; `fringe_ratio` 0.2, `fringe_length` 1) when regrowing "
              "the library's `fringe` hairstyles (2,000 strands), errors on the hairstyle's "
              "fringe roots and on the rest:", "",
              "| seed | front error off → on | front length error off → on "
              "| rest error off → on |", "| --- | --- | --- | --- |"]
    for r in fringe_rows:
        off, on = r["off"], r["on"]
        lines.append(f"| {r['seed']} | {1000 * off['front']:.1f} → {1000 * on['front']:.1f} mm "
                     f"| {1000 * off['front_length']:.1f} → {1000 * on['front_length']:.1f} mm "
                     f"| {1000 * off['rest']:.1f} → {1000 * on['rest']:.1f} mm |")
    lines += ["",
              "![patch trade-off](images/patch_tradeoff.png)", "",
              "![blending and editing](images/diffusion_edits.png)"]
    block = "\n".join([START, *lines, END])
    text = DOC.read_text(encoding="utf-8") if DOC.exists() else f"# Diffusion\n\n{START}\n{END}\n"
    text = re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: block, text, flags=re.S)
    DOC.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
