"""CPU time of the chapter-4 stage on a portrait, and the automatic hair mask's quality.

Writes the section between ``<!-- hair-region-speed -->`` markers of
``docs/orientation.md`` (``benchmarks/orientation_filters.py`` keeps it)::

    .venv/bin/python benchmarks/hair_region_speed.py
    .venv/bin/python benchmarks/hair_region_speed.py --portraits DIR [--references]

Times are CPU seconds (``time.process_time``, best of the repeats) since the machine
is shared; each is also given as a ratio to the earlier code path measured in the
same run ("before": a fresh mediapipe graph per call, the matte solved on a box of up
to 160,000 pixels with multi-threaded BLAS, the orientation filters on the whole
image), the speed-ups being the figures to compare.  ``--portraits`` adds portraits
(``*.png``, ``*.jpg``, ``*.ppm``) to the two packaged ones; with ``--references`` a
portrait ``X.png`` with a hair mask ``X_seg.png`` beside it gets the IoU of the
automatic mask.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _docs import write_section as write_doc_section  # noqa: E402
from _timing import best_time_and_result  # noqa: E402

from struct2hair import hair_region as hr  # noqa: E402
from struct2hair import orientation as ori  # noqa: E402
from struct2hair.image_io import load_mask, load_portrait  # noqa: E402

BEGIN, END = "<!-- hair-region-speed -->", "<!-- /hair-region-speed -->"


def cpu_best(fn, repeats: int):
    """Best CPU time of ``repeats`` calls, and the last result."""
    return best_time_and_result(fn, repeats, clock=time.process_time)


@contextlib.contextmanager
def before_path():
    """The code path before this change: no graph cache, full-size box, BLAS threads."""
    saved = hr._GRAPHS, hr._one_blas_thread, ori._mask_box

    class FreshGraphs(hr._GraphCache):
        def process(self, name, img):
            return hr._GraphCache().process(name, img)

    hr._GRAPHS = FreshGraphs()
    hr._one_blas_thread = contextlib.nullcontext
    ori._mask_box = lambda mask, margin: None
    try:
        yield
    finally:
        hr._GRAPHS, hr._one_blas_thread, ori._mask_box = saved


def portraits(extra: Path | None):
    import matplotlib
    from skimage import data

    yield "astronaut", data.astronaut(), None
    yield "grace_hopper", load_portrait(Path(matplotlib.get_data_path()) / "sample_data"
                                        / "grace_hopper.jpg"), None
    if extra is None:
        return
    for path in sorted(extra.rglob("*")):
        if path.suffix.lower() not in (".png", ".jpg", ".ppm") or path.stem.endswith("_seg"):
            continue
        ref = path.with_name(path.stem + "_seg.png")
        img = load_portrait(path)
        mask = load_mask(ref, img.shape[:2]) >= 0.5 if ref.exists() else None
        yield path.stem[:12], img, mask


def measure(img, repeats: int) -> dict:
    from struct2hair.errors import NoHairError
    from struct2hair.sketch import sketch_pipeline

    def region_of(**kwargs):
        # A photo whose hair is hidden under headwear is no_hair (grace_hopper's cap):
        # the call is still timed, and the orientation runs on the colour-only mask.
        try:
            return hr.hair_region(img, **kwargs)
        except NoHairError:
            return None

    row = {}
    with before_path():
        row["region_before"], _ = cpu_best(lambda: region_of(max_solve_side=None), repeats)
    row["region"], region = cpu_best(lambda: region_of(), repeats)
    # The colour classification alone: the automatic region before the refinement
    # (headwear, bare scalp, GrabCut) of issue 11, whose budget is +20 %.
    row["region_colour"], colour = cpu_best(lambda: region_of(refine=False), repeats)
    mask = (region or colour).mask
    with before_path():
        row["orientation_before"], _ = cpu_best(lambda: ori.orientation_map(img, mask),
                                                repeats)
    row["orientation"], _ = cpu_best(lambda: ori.orientation_map(img, mask), repeats)
    try:
        result = sketch_pipeline(img, seed=0)
        row["stage"] = float(sum(result.cpu_timings.values()))
    except NoHairError:
        row["stage"] = None
    row["hair_fraction"] = float(region.mask.mean()) if region is not None else 0.0
    row["mask"] = region.mask if region is not None else np.zeros(img.shape[:2], bool)
    return row


def quadrature_rows(repeats: int):
    rows = []
    for noise in (0.1, 0.3):
        img, truth, valid = ori.synthetic_circles(512, period=8.0, noise=noise, seed=0)
        for quadrature in (False, True):
            def run(q=quadrature, img=img):
                raw = ori.gabor_orientation(img, quadrature=q)
                return raw, ori.refine_orientation(raw, 2)
            run()
            t_raw, _ = cpu_best(lambda q=quadrature, img=img: ori.gabor_orientation(
                img, quadrature=q), repeats)
            t_all, (raw, refined) = cpu_best(run, repeats)
            err = [float(np.degrees(ori.angular_difference(f.theta, truth)[valid].mean()))
                   for f in (raw, refined)]
            rows.append((noise, quadrature, err[0], err[1], t_raw, t_all))
    return rows


def write_section(path: Path, rows: dict, quad, load) -> None:
    lines = [BEGIN, "## Speed of the hair region and the chapter-4 stage", "",
             f"Generated by `benchmarks/hair_region_speed.py`; CPU seconds "
             f"(`time.process_time`, best of the repeats) on {os.cpu_count()} shared cores "
             f"(load average {load[0]:.1f} → {os.getloadavg()[0]:.1f}). *Before* = the earlier "
             "code path re-enacted in the same run: a mediapipe graph built per call, the matte "
             "solved on the unknown band's box at up to 160,000 pixels with multi-threaded "
             "BLAS, the orientation filters over the whole image (the k-d tree, the CG "
             "tolerance and the trimap's working resolution are today's in both columns, so "
             "the original code was slower still: 1.5–2.4 s of CPU per 512² hairstep "
             "portrait when this change began). *Stage* = "
             "`sketch_pipeline`'s CPU time for region + orientation + refinement + tracing + "
             "connection + clustering (the issue's budget: 1 s at 512²).", "",
             "*Colour only* = `hair_region(refine=False)`, the automatic region without the "
             "refinement of issue 11 (headwear, bare scalp, GrabCut), measured in the same run; "
             "*refined ×* = region / colour only (budget: 1.2).", "",
             "| portrait | size | hair | region before | region | speed-up | colour only "
             "| refined × | orientation before | orientation | speed-up | stage | IoU |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
             "| ---: |"]
    for name, r in rows.items():
        iou = f"{r['iou']:.3f}" if r.get("iou") is not None else ""
        stage = f"{r['stage']:.2f} s" if r["stage"] is not None else "no_hair"
        lines.append(
            f"| {name} | {r['size']} | {100 * r['hair_fraction']:.0f} % | "
            f"{r['region_before']:.2f} s | {r['region']:.2f} s | "
            f"{r['region_before'] / r['region']:.1f}× | {r['region_colour']:.2f} s | "
            f"{r['region'] / r['region_colour']:.2f} | {r['orientation_before']:.2f} s | "
            f"{r['orientation']:.2f} s | {r['orientation_before'] / r['orientation']:.1f}× | "
            f"{stage} | {iou} |")
    lines += ["", "What made the difference: the face-mesh and selfie-segmentation graphs are "
              "built once per process (`hair_region._GRAPHS`, one lock per graph; building "
              "one costs about 0.4 s of CPU), the matte is solved with the unknown band's box "
              "at ≤ 256 px on its long side (`max_solve_side`, about half scale on a 512² "
              "portrait; IoU > 0.95 against the full solve, tests/test_hair_region.py) with "
              "SciPy's k-d tree instead of pymatting's numba one (no JIT start-up), CG to a "
              "relative residual of 1e-4 and BLAS on one thread (OpenBLAS's spinning threads "
              "tripled the solve's CPU time on the busy machine), and `orientation_map` filters "
              "only the hair mask's bounding box plus the kernels' radius (exact: every output "
              "is masked and a hair pixel sees only pixels within that radius).", "",
              "The automatic mask (IoU against the HairNet reference masks, when given): the "
              "person mask is cut to the component(s) holding the face, the hair kept inside "
              "an ellipse around the face above the chin (the hair of someone behind is "
              "dropped), hair below the chin kept where it hangs from the hair above it "
              "(long hair over the neck and shoulders), the colour samples taken closer to "
              "the face. Before that change the same two HairNet portraits scored IoU 0.753 "
              "and 0.851. A cap of a colour unlike skin is still taken for hair "
              "(grace_hopper): colour alone cannot tell it apart.", "",
              "### Quadrature Gabor pair as the default?", "",
              "`gabor_orientation(quadrature=True)` takes the energy of the even and odd "
              "kernels. On `synthetic_circles(512, period=8)`:", "",
              "| noise σ | quadrature | raw error | 2 refinement passes | CPU raw | CPU raw + "
              "2 passes |", "| ---: | --- | ---: | ---: | ---: | ---: |"]
    for noise, q, e_raw, e_ref, t_raw, t_all in quad:
        lines.append(f"| {noise} | {q} | {e_raw:.2f}° | {e_ref:.2f}° | {t_raw:.2f} s | "
                     f"{t_all:.2f} s |")
    lines += ["", "The pipeline always refines (2 passes by default), and after refinement the "
              "quadrature pair is only a few hundredths of a degree better, for about a third "
              "more CPU: the default stays `quadrature=False` (the pair remains an option).",
              END]
    write_doc_section(path, BEGIN, END, "\n".join(lines[1:-1]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--portraits", type=Path, default=None)
    parser.add_argument("--references", action="store_true",
                        help="IoU against X_seg.png masks beside the portraits")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "orientation.md")
    args = parser.parse_args(argv)
    load = os.getloadavg()
    rows = {}
    for name, img, ref in portraits(args.portraits):
        row = measure(img, args.repeats)
        row["size"] = f"{img.shape[1]}×{img.shape[0]}"
        mask = row.pop("mask")
        if args.references and ref is not None:
            row["iou"] = float((mask & ref).sum() / max(1, (mask | ref).sum()))
        rows[name] = row
        print(name, {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()},
              flush=True)
    quad = quadrature_rows(args.repeats)
    for row in quad:
        print("quadrature", [round(x, 3) if isinstance(x, float) else x for x in row])
    write_section(args.out, rows, quad, load)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
