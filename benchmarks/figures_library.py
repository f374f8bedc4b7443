"""Pictures and timings of the standard head and the procedural hairstyle library.

Writes ``docs/images/library_families.png`` (every family, front and side views, over
the head and the shoulder ellipsoid the hair drapes on) and rewrites the timing block of
``docs/head_library.md`` (between ``<!-- bench:start -->`` and ``<!-- bench:end -->``).

Timings are given as ratios to a baseline measured in the same run:

* SDF queries: trilinear grid lookup (``Head.signed_distance``) against the brute-force
  alternative, a KD-tree nearest-neighbour query on dense surface samples;
* library: seconds per 10,000-strand hairstyle, and the estimate for the 343
  hairstyles of USC-HairSalon.

Usage::

    .venv/bin/python benchmarks/figures_library.py [--strands 10000] [--timing-styles 3]
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IMAGE = ROOT / "docs" / "images" / "library_families.png"
DOC = ROOT / "docs" / "head_library.md"


def _scene_mesh(head, torso: bool = False):
    """Head mesh plus the (clipped) shoulder ellipsoid the library drapes hair on, and
    with ``torso`` the cylinder below its equator that very long hair also avoids."""
    import trimesh

    from struct2hair.library import _Frame

    frame = _Frame(head)
    body = trimesh.creation.icosphere(subdivisions=4)
    body.vertices = body.vertices * frame.body_radii + frame.body_centre
    if torso:  # the lower half stretched down into the cylinder
        below = body.vertices[:, 1] < frame.body_centre[1]
        body.vertices[below, 1] = frame.body_centre[1] - 0.5
        keep = np.ones(len(body.faces), bool)
    else:
        keep = body.vertices[body.faces].mean(axis=1)[:, 1] > frame.body_centre[1] - 0.08
    vertices = np.concatenate([head.vertices, body.vertices])
    faces = np.concatenate([head.faces, body.faces[keep] + len(head.vertices)])
    return vertices, faces


def render_families(head, n_strands: int, size: int = 320, families=None,
                    image=IMAGE) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from struct2hair.library import FAMILIES, generate_hairstyle
    from struct2hair.render import render_strands, standard_views

    families = tuple(families or FAMILIES)
    scenes = {torso: _scene_mesh(head, torso) for torso in (False, True)}
    # Frame the head, the shoulders and the longest hair (75 cm from the crown) and the afro ball.
    frame_pts = np.array([[-0.23, -0.55, -0.23], [0.23, 0.30, 0.23]])
    views = standard_views(frame_pts, size, margin=0.02)
    cols = 4
    rows = int(np.ceil(2 * len(families) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 2.6, rows * 2.75), dpi=110,
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, family in enumerate(families):
        seed = 7 + FAMILIES.index(family)
        strands, params = generate_hairstyle(family, head, seed=seed, n_strands=n_strands)
        scene = scenes[params["torso"] > 0]
        for j, view in enumerate(("front", "side")):
            image_ = render_strands(strands, views[view], size, head=scene, seed=seed)
            ax = axes.ravel()[2 * i + j]
            ax.imshow(image_)
            ax.set_title(f"{family} ({view})", fontsize=9)
        print(f"rendered {family}: median length {np.median(strands.lengths()):.3f} m")
    fig.suptitle(f"Struct2Hair procedural library: {len(families)} families, "
                 f"{n_strands} strands each", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / rows))
    Path(image).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(image)
    print(f"wrote {image}")


def time_sdf(head, n_queries: int = 1_000_000) -> dict:
    from scipy.spatial import cKDTree

    from struct2hair.head import _dense_surface_samples

    rng = np.random.default_rng(0)
    lo, hi = head.vertices.min(axis=0) - 0.03, head.vertices.max(axis=0) + 0.03
    points = rng.uniform(lo, hi, (n_queries, 3))
    head.signed_distance(points[:1000])  # build the grid outside the timing
    start = time.perf_counter()
    head.signed_distance(points)
    grid_s = time.perf_counter() - start
    start = time.perf_counter()
    pushed = head.push_outside(points, margin=0.002)
    push_s = time.perf_counter() - start
    assert head.signed_distance(pushed).min() > 0.0015
    samples, _ = _dense_surface_samples(head.vertices, head.faces, spacing=0.00125, seed=0)
    tree = cKDTree(samples)
    subset = points[: n_queries // 20]  # the brute force is slow: time 5 % and scale up
    start = time.perf_counter()
    tree.query(subset)
    kd_s = (time.perf_counter() - start) * n_queries / len(subset)
    return {"queries": n_queries, "grid_s": grid_s, "push_s": push_s, "kdtree_s": kd_s}


def time_library(head, n_styles: int, n_strands: int) -> dict:
    from struct2hair.library import FAMILIES, generate_hairstyle

    generate_hairstyle("bob", head, seed=0, n_strands=100)  # warm caches
    seconds = []
    for i in range(n_styles):
        family = FAMILIES[(3 * i + 5) % len(FAMILIES)]
        start = time.perf_counter()
        generate_hairstyle(family, head, seed=100 + i, n_strands=n_strands)
        seconds.append(time.perf_counter() - start)
    return {"styles": n_styles, "strands": n_strands, "mean_s": float(np.mean(seconds)),
            "usc_343_min": float(np.mean(seconds)) * 343 / 60.0}


def time_head_build() -> float:
    from struct2hair import head as head_module

    head_module._MESH_CACHE.clear()
    start = time.perf_counter()
    head_module._build_standard_head(10000, 0)
    return time.perf_counter() - start


def write_timings(sdf: dict, lib: dict, build_s: float) -> None:
    import os

    block = "\n".join([
        "<!-- bench:start -->",
        f"Measured by `benchmarks/figures_library.py` ({os.cpu_count()} CPU cores, shared "
        f"machine, load average {os.getloadavg()[0]:.1f} at the end: absolute times are "
        "pessimistic, ratios are within one run):",
        "",
        "| what | time | ratio |",
        "| --- | --- | --- |",
        f"| standard head build (mesh, SDF grid, 10,000 roots) | {build_s:.1f} s | |",
        f"| `signed_distance`, {sdf['queries']:,} points | {sdf['grid_s']:.2f} s "
        f"({sdf['queries'] / sdf['grid_s'] / 1e6:.1f} M points/s) | "
        f"{sdf['kdtree_s'] / sdf['grid_s']:.1f}x faster than a KD-tree on surface samples "
        f"({sdf['kdtree_s']:.1f} s, unsigned; timed on 5 %) |",
        f"| `push_outside`, {sdf['queries']:,} points | {sdf['push_s']:.2f} s | |",
        f"| one hairstyle, {lib['strands']:,} strands x 100 points (mean of {lib['styles']}) "
        f"| {lib['mean_s']:.1f} s | |",
        f"| 343 hairstyles (USC-HairSalon size) | ~{lib['usc_343_min']:.0f} min (estimate) | |",
        "<!-- bench:end -->",
    ])
    text = DOC.read_text()
    text = re.sub(r"<!-- bench:start -->.*<!-- bench:end -->", lambda _: block, text,
                  flags=re.S)
    DOC.write_text(text)
    print(block)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strands", type=int, default=10000)
    parser.add_argument("--timing-styles", type=int, default=3)
    parser.add_argument("--no-figure", action="store_true")
    parser.add_argument("--figure-only", action="store_true",
                        help="only draw the figure (no timings, docs unchanged)")
    parser.add_argument("--families", nargs="*", help="draw only these families")
    parser.add_argument("--out", type=Path, default=IMAGE, help="figure path")
    args = parser.parse_args()

    from struct2hair.head import standard_head

    if args.figure_only:
        render_families(standard_head(), args.strands, families=args.families,
                        image=args.out)
        return
    build_s = time_head_build()
    head = standard_head()
    sdf = time_sdf(head)
    lib = time_library(head, args.timing_styles, args.strands)
    write_timings(sdf, lib, build_s)
    if not args.no_figure:
        render_families(head, args.strands, families=args.families, image=args.out)


if __name__ == "__main__":
    main()
