"""Figure of the CHS clustering (like thesis Fig. 3.9): ``docs/images/chs_clusters.png``.

One procedural hairstyle is clustered into 50 wisps (§3.2); the top row shows its
strands coloured by cluster, the bottom row the 50 critical hair shapes (the cluster
centres) in the same colours, from the front and from the side.  A third column shows
the scalp segmentation: the roots coloured by maximin region, with the 100
representatives.

Usage::

    .venv/bin/python benchmarks/figures_chs.py [--family long_wavy] [--strands 3000]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from struct2hair import chs  # noqa: E402
from struct2hair.head import standard_head  # noqa: E402
from struct2hair.library import generate_hairstyle  # noqa: E402
from struct2hair.render import render_strands, standard_views  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "images" / "chs_clusters.png"


def _palette(k: int, seed: int = 0) -> np.ndarray:
    """k distinct, saturated colours (golden-ratio hues), shuffled so neighbours differ."""
    hues = (np.arange(k) * 0.61803398875) % 1.0
    rng = np.random.default_rng(seed)
    rng.shuffle(hues)
    rgb = matplotlib.colors.hsv_to_rgb(np.stack([hues, np.full(k, 0.85),
                                                 np.full(k, 0.95)], axis=1))
    return rgb


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", default="long_wavy")
    parser.add_argument("--strands", type=int, default=3000)
    parser.add_argument("--k", type=int, default=50)
    parser.add_argument("--m", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=420)
    args = parser.parse_args()

    head = standard_head()
    strands, _ = generate_hairstyle(args.family, head, seed=args.seed, n_strands=args.strands)
    strands = strands.subset(strands.counts >= 2)
    t0 = time.perf_counter()
    rep, phi = chs.maximin_design(strands.roots, args.m, seed=args.seed)
    regions = chs.assign_regions(strands.roots, strands.roots[rep])
    res = chs.cluster_strands(strands, args.k, candidates=rep, seed=args.seed)
    secs = time.perf_counter() - t0
    colours = _palette(args.k)

    views = standard_views(strands, args.size, margin=0.04)
    panels = {}
    for name in ("front", "side"):
        camera = views[name]
        panels[("all", name)] = render_strands(strands, camera, args.size, head=head,
                                               colors=colours[res.labels], line_width=1.0)
        panels[("centres", name)] = render_strands(res.centres, camera, args.size, head=head,
                                                   colors=colours, line_width=2.5)
    region_colours = _palette(args.m, seed=1)

    fig, axes = plt.subplots(2, 3, figsize=(12, 8.4), dpi=110)
    titles = {("all", "front"): f"{len(strands)} strands, coloured by cluster (front)",
              ("all", "side"): "strands by cluster (side)",
              ("centres", "front"): f"the {args.k} cluster centres = critical hair shapes",
              ("centres", "side"): "centres (side)"}
    for r, row in enumerate(("all", "centres")):
        for c, name in enumerate(("front", "side")):
            ax = axes[r, c]
            ax.imshow(panels[(row, name)])
            ax.set_title(titles[(row, name)], fontsize=10)
            ax.axis("off")
    # Scalp segmentation, seen from above: x to the right, +z (the face) up.
    ax = axes[0, 2]
    roots = strands.roots
    ax.scatter(roots[:, 0], roots[:, 2], s=3, c=region_colours[regions], linewidths=0)
    ax.scatter(roots[rep, 0], roots[rep, 2], s=14, c="k", marker="x", linewidths=0.8)
    ax.set_aspect("equal")
    ax.set_title(f"scalp regions from {args.m} maximin roots (x), top view\n"
                 f"Φ_50 = {phi:.1f} /m (eq. 3.1)", fontsize=10)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("face towards the top; +x to the right")
    ax = axes[1, 2]
    ax.bar(np.arange(args.k), np.sort(res.member_count)[::-1],
           color=colours[np.argsort(res.member_count)[::-1]])
    ax.set_title("strands per cluster", fontsize=10)
    ax.set_xlabel("cluster (sorted)")
    ax.set_ylabel("strands")
    fig.suptitle(f"CHS clustering of a procedural '{args.family}' hairstyle: k-means++ "
                 f"seeded from maximin roots, d_s = d_H / g (eq. 3.2-3.4); "
                 f"{res.n_iter} iterations ({res.stop_reason}), {secs:.1f} s", fontsize=11)
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT)
    print(f"wrote {OUT} ({secs:.1f} s of clustering, {res.n_iter} iterations)")


if __name__ == "__main__":
    main()
