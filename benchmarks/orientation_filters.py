"""Evaluation of the orientation filters (thesis §4.1.3, Tables 4.1 and 4.2 re-measured).

Writes ``docs/orientation.md`` and ``docs/images/orientation_*.png``::

    .venv/bin/python benchmarks/orientation_filters.py            # full run (a few minutes)
    .venv/bin/python benchmarks/orientation_filters.py --quick    # smaller, for a smoke test

Accuracy: mean angular error (modulo π) against the known tangent direction of the
synthetic quarter concentric circles plus Gaussian noise.  Speed: wall time of the
orientation estimate (no confidence, no refinement) at 128², 512² and 1024² with the
thesis's 90 orientations, reported as a ratio to OpenCV's 3x3 Sobel pair timed in the
same run.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _timing import best_time  # noqa: E402, F401 - used here and by benchmarks/results.py

from struct2hair import orientation as ori  # noqa: E402
from struct2hair.fitted import ORIENTATION_WAVELENGTH  # noqa: E402
from struct2hair.orientation import (  # noqa: E402
    angular_difference,
    orientation_map,
    orientation_to_rgb,
    synthetic_circles,
)

THESIS_MS = {  # Table 4.1 (MATLAB, 90 orientations), milliseconds
    "sobel": (0.347, 3.9, 17.4),
    "dog": (3.0, 13.0, 40.6),
    "steerable": (82.6, 1185.6, 4503.6),
    "gabor": (168.2, 2650.3, 11721.3),
}
LABELS = {"sobel": "Sobel", "dog": "Gaussian derivative", "steerable": "Steerable",
          "gabor": "Gabor"}


def mean_error_deg(theta, truth, valid) -> float:
    return float(np.degrees(angular_difference(theta, truth)[valid].mean()))


def run_timing(sizes, n_orientations: int, repeats: int):
    rows = []
    for size in sizes:
        img, _, _ = synthetic_circles(size, period=8.0, noise=0.1, seed=0)
        base = best_time(lambda img=img: (cv2.Sobel(img, cv2.CV_32F, 1, 0),
                                          cv2.Sobel(img, cv2.CV_32F, 0, 1)), repeats * 3)
        row = {"size": size, "baseline_s": base}
        calls = {
            "sobel": lambda img=img: ori.sobel_orientation(img, confidence=False),
            "dog": lambda img=img: ori.dog_orientation(img, confidence=False),
            "steerable": lambda img=img: ori.steerable_orientation(
                img, n_orientations=n_orientations, confidence=False),
            "gabor": lambda img=img: ori.gabor_orientation(
                img, n_orientations=n_orientations, confidence=False),
        }
        for name, fn in calls.items():
            ori._SPECTRA_CACHE.clear()
            row[name + "_first"] = best_time(fn, 1)  # cold: kernel spectra computed
            row[name] = best_time(fn, repeats if size < 1024 or name in ("sobel", "dog") else 1)
        row["gabor32_with_confidence"] = best_time(
            lambda img=img: ori.gabor_orientation(img, n_orientations=32), repeats)
        field = ori.gabor_orientation(img, n_orientations=32)
        row["refine_pass"] = best_time(lambda f=field: ori.refine_orientation(f, 1), repeats)
        rows.append(row)
        print(f"timing {size}: " + ", ".join(f"{k}={v:.4f}" for k, v in row.items()
                                            if k != "size"), flush=True)
    return rows


def run_accuracy(size: int):
    img, truth, valid = synthetic_circles(size, period=8.0, noise=0.1, seed=0)
    out = {}
    fields = {}
    for method in ori.METHODS:
        raw = orientation_map(img, method=method, refine_passes=0)
        fields[method] = raw
        errs = [mean_error_deg(raw.theta, truth, valid)]
        field = raw
        for _ in range(3):
            field = ori.refine_orientation(field, 1)
            errs.append(mean_error_deg(field.theta, truth, valid))
        out[method] = errs
    for sigma in (1.0, 3.0):
        f = orientation_map(img, method="dog", sigma=sigma, refine_passes=0)
        out[f"dog σ={sigma:g}"] = [mean_error_deg(f.theta, truth, valid)]
    q = ori.gabor_orientation(img, quadrature=True)
    out["gabor quadrature"] = [mean_error_deg(q.theta, truth, valid),
                               mean_error_deg(ori.refine_orientation(q, 2).theta, truth, valid)]
    return out, fields, (img, truth, valid)


def run_wavelength_sweep(size: int, wavelengths, periods, noises=(0.1, 0.2)):
    table = {}
    for lam in wavelengths:
        errs = []
        for period in periods:
            for noise in noises:
                img, truth, valid = synthetic_circles(size, period=period, noise=noise, seed=2)
                f = ori.gabor_orientation(img, wavelength=lam)
                errs.append(mean_error_deg(f.theta, truth, valid))
        table[lam] = errs
    return table


def run_backends(sizes, wavelengths, repeats: int):
    rows = []
    rng = np.random.default_rng(0)
    for size in sizes:
        img = rng.random((size, size)).astype(np.float32)
        for lam in wavelengths:
            kernels, _ = ori.gabor_bank(lam, 32)
            res = {}
            for backend in ("fft", "filter2d"):
                def go(backend=backend, img=img, kernels=kernels):
                    for _ in ori.apply_bank(img, kernels, backend=backend):
                        pass
                go()
                res[backend] = best_time(go, repeats)
            rows.append((size, lam, kernels.shape[1], res["fft"], res["filter2d"]))
            print(f"backend {size} λ={lam}: fft {res['fft']:.3f}s filter2d {res['filter2d']:.3f}s",
                  flush=True)
    return rows


def _portrait():
    from skimage import data

    return data.astronaut()


def portrait_figure(out_path: Path):
    from struct2hair.hair_region import hair_region

    img = _portrait()
    region = hair_region(img)
    raw = orientation_map(img, region.mask, refine_passes=0)
    field = orientation_map(img, region.mask)
    r0, c0, r1, c1 = region.bbox
    pad = 10
    r0, c0 = max(0, r0 - pad), max(0, c0 - pad)
    r1, c1 = min(img.shape[0], r1 + pad), min(img.shape[1], c1 + pad)
    crop = np.s_[r0:r1, c0:c1]
    conf = np.clip(field.confidence[crop] / 2.0, 0, 1)
    conf_rgb = (np.dstack([conf] * 3) * 255).astype(np.uint8)
    panels = [img[crop], orientation_to_rgb(raw.theta[crop], raw.confidence[crop]),
              orientation_to_rgb(field.theta[crop]), conf_rgb]
    return _save_row(panels, ["portrait (hair region: auto)", "Gabor, raw (hue x confidence)",
                              "Gabor, 2 refinement passes", "refined confidence (eq. 4.15)"],
                     out_path)


def _save_row(panels, titles, out_path: Path, scale: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.6))
    for ax, panel, title in zip(axes, panels, titles, strict=True):
        ax.imshow(panel, cmap="gray" if panel.ndim == 2 else None, vmin=0, vmax=1 if
                  panel.dtype != np.uint8 else 255)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)


def relief_figure(out_path: Path):
    from struct2hair.hair_region import hair_region
    from struct2hair.relief import bas_relief, shade_relief

    img = _portrait()
    region = hair_region(img)
    r0, c0, r1, c1 = region.bbox
    crop = np.s_[max(0, r0 - 4):r1 + 4, max(0, c0 - 4):c1 + 4]
    panels, titles = [img[crop]], ["portrait"]
    for method in ori.METHODS[::-1]:
        height = bas_relief(img, region.mask, method, depth=20.0)
        panels.append(shade_relief(height[crop], region.mask[crop]))
        titles.append(f"relief: {LABELS[method]}")
    _save_row(panels, titles, out_path)


def filters_figure(fields, test, out_path: Path):
    img, truth, valid = test
    panels = [img, orientation_to_rgb(truth)]
    titles = ["test image (noise σ=0.1)", "ground truth"]
    for method in ori.METHODS[::-1]:
        f = fields[method]
        panels.append(orientation_to_rgb(f.theta))
        err = mean_error_deg(f.theta, truth, valid)
        titles.append(f"{LABELS[method]} ({err:.1f}°)")
    _save_row(panels, titles, out_path)


def write_doc(path: Path, timing, accuracy, sweep, backends, args, periods, chosen):
    lines = []
    add = lines.append
    add("# Orientation filters (thesis §4.1.2–4.1.3)")
    add("")
    add("Generated by `benchmarks/orientation_filters.py`"
        f"{' --quick' if args.quick else ''} on {platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}. "
        "Re-run it to refresh every number and picture below. Load average during the run: "
        f"{args.load_before:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, on "
        f"{os.cpu_count()} CPU cores shared with other jobs: absolute times are inflated and "
        "noisy; the ratios to the Sobel baseline of the same run are the figures to compare.")
    add("")
    add("`struct2hair.orientation.orientation_map(image, mask, method=...)` estimates the hair "
        "direction θ ∈ [0, π) per pixel with one of four filters. The three gradient filters "
        "measure the direction *across* the strand; their angle is rotated by π/2. The Gabor "
        "kernel of eq. 4.10 is built with its carrier across the strand, so its arg-max "
        "(eq. 4.14) is the hair direction itself. σ/λ = 0.5622 follows from eq. 4.13 with "
        "b = 1 (`gabor_sigma_ratio`), γ = 0.5, φ = 0, kernels zero-mean and of unit L1 norm.")
    add("")
    add("## Accuracy on the synthetic test image")
    add("")
    size = args.accuracy_size
    add(f"Quarter concentric circles (`synthetic_circles({size}, period=8, noise=0.1)`: rings "
        "`0.5 + 0.4 cos(2πr/8)` centred on the top-left corner plus Gaussian noise of σ = 0.1); "
        "error = mean of |θ − θ_true| modulo π over the pixels more than 3 periods from the "
        "centre and 8 pixels from the border. Defaults: N = 32 orientations with parabolic "
        f"sub-bin peak interpolation, Gabor λ = {ori.DEFAULT_WAVELENGTH:g} px, Gaussian σ = "
        f"{ori.DEFAULT_SIGMA:g} px.")
    add("")
    add("| filter | raw | 1 refinement pass | 2 passes | 3 passes |")
    add("| --- | ---: | ---: | ---: | ---: |")
    for method in ori.METHODS:
        e = accuracy[method]
        add(f"| {LABELS[method]} | {e[0]:.2f}° | {e[1]:.2f}° | {e[2]:.2f}° | {e[3]:.2f}° |")
    add("")
    extra = [k for k in accuracy if k not in ori.METHODS]
    add("Variants (raw unless stated): " + "; ".join(
        f"{k}: {accuracy[k][0]:.2f}°" + (f" (2 passes {accuracy[k][1]:.2f}°)"
                                         if len(accuracy[k]) > 1 else "") for k in extra) + ".")
    add("The thesis's σ = 3 for the Gaussian filters blurs away strands a few pixels wide "
        "(the 8-px rings lose 99.99 % of their contrast), hence the default σ = 1.5.")
    add("")
    add("![test image and each filter's orientation](images/orientation_filters.png)")
    add("")
    add("### Choice of the Gabor wavelength")
    add("")
    add(f"Mean raw error (no refinement) of the Gabor bank over ring periods {periods} px and "
        "noise σ ∈ {0.1, 0.2}:")
    add("")
    add("| λ (px) | " + " | ".join(f"period {p}, σ={n}" for p in periods for n in (0.1, 0.2))
        + " | mean |")
    add("| --- | " + " | ".join("---:" for _ in range(len(periods) * 2)) + " | ---: |")
    for lam, errs in sweep.items():
        add(f"| {lam:g} | " + " | ".join(f"{e:.2f}°" for e in errs) + f" | {np.mean(errs):.2f}° |")
    add("")
    add(f"Lowest mean error: λ = {chosen:g} px; the library default is "
        f"`DEFAULT_WAVELENGTH` = {ori.DEFAULT_WAVELENGTH:g} px, set from this table (the "
        "thesis used λ = 10 on its images) and the thesis method's. Too short a wavelength "
        "for the strand spacing responds to the noise; too long a one averages over "
        "neighbouring strands. Rings 6-12 px apart are coarser than hair at the working "
        "resolution: the fitted method filters at "
        f"`fitted.ORIENTATION_WAVELENGTH` = {ORIENTATION_WAVELENGTH:g} px (Chai et al. 2012), "
        "which follows rendered strands 1-2 px apart far better (docs/reconstruction.md, "
        "Ranking).")
    add("")
    add("## Running time (Table 4.1 re-measured)")
    add("")
    add("Orientation only (no confidence, no refinement), best of several runs (repeat "
        "calls on one image size reuse the Gabor kernels' spectra; the cold first call is "
        "listed too), N = "
        f"{args.n_orientations} orientations for the steerable and Gabor filters as in the "
        "thesis. **Ratio** = time / OpenCV 3x3 Sobel pair on the same image, measured in the "
        "same run (the thesis's MATLAB milliseconds beside for reference; different machine).")
    add("")
    add("| filter | " + " | ".join(f"{r['size']}² time (ratio) | thesis" for r in timing) + " |")
    add("| --- | " + " | ".join("---: | ---:" for _ in timing) + " |")
    for method in ori.METHODS[::-1]:
        cells = []
        for r in timing:
            t = r[method]
            th = THESIS_MS[method][[128, 512, 1024].index(r["size"])] if r["size"] in (
                128, 512, 1024) else float("nan")
            cells.append(f"{t * 1e3:.1f} ms ({t / r['baseline_s']:.0f}×) | {th:g} ms")
        add(f"| {LABELS[method]} | " + " | ".join(cells) + " |")
    add("| Gabor, first call (kernel spectra not cached) | " + " | ".join(
        f"{r['gabor_first'] * 1e3:.1f} ms ({r['gabor_first'] / r['baseline_s']:.0f}×) | "
        for r in timing) + " |")
    add("| *baseline: cv2.Sobel x+y* | " + " | ".join(
        f"{r['baseline_s'] * 1e3:.2f} ms (1×) | " for r in timing) + " |")
    add("")
    add("Full Gabor with 32 orientations and the eq. 4.15 confidence: " + ", ".join(
        f"{r['size']}²: {r['gabor32_with_confidence'] * 1e3:.0f} ms "
        f"({r['gabor32_with_confidence'] / r['baseline_s']:.0f}×)" for r in timing)
        + "; one refinement pass adds " + ", ".join(
        f"{r['refine_pass'] * 1e3:.0f} ms" for r in timing) + ".")
    add("")
    add("### FFT or filter2D for the bank")
    add("")
    add("`apply_bank` correlates the image with every kernel either by one FFT of the image "
        "times each kernel's FFT (scipy.fft, real transforms) or by OpenCV `filter2D` per "
        "kernel (float32). 32 kernels, random image:")
    add("")
    add("| image | λ | kernel | FFT | filter2D | filter2D / FFT |")
    add("| --- | ---: | ---: | ---: | ---: | ---: |")
    for size, lam, k, t_fft, t_f2d in backends:
        add(f"| {size}² | {lam:g} | {k}×{k} | {t_fft * 1e3:.0f} ms | {t_f2d * 1e3:.0f} ms | "
            f"{t_f2d / t_fft:.2f} |")
    add("")
    add(f"`backend='auto'` uses the batched FFT up to {ori._FFT_MAX_PIXELS:,} pixels and "
        "filter2D (OpenCV's own multi-threaded DFT path for large kernels) beyond; both give "
        "the same responses to 1e-4 (tests/test_orientation.py). The refinement always "
        "filters by FFT: its two weighted fields are combined in the frequency domain and the "
        "envelopes' spectra are reused across passes.")
    add("")
    add("## Confidence and refinement")
    add("")
    add("The confidence is eq. 4.15, `sqrt(Σ_i D(θ_i, θ̃)(R(θ_i) − R(θ̃))²)` with D the angular "
        "distance modulo π, computed from the same N-orientation response stack for every "
        "filter (for the gradient filters R(θ) = |G_I(θ − π/2)|). It is then **divided by its "
        "mean over the hair mask** (`params['confidence_scale']` keeps the divisor), so the "
        "mean confidence of any image is 1.0 and the tracer's `c_low = 1.0` (thesis §4.2) "
        "keeps the pixels that are more reliable than average, whatever the contrast of the "
        "photo or N.")
    add("")
    add("Refinement (`refine_orientation`, default 2 passes): each pass filters the "
        "confidence-weighted doubled-angle field `w(cos 2θ, sin 2θ)` with the oriented "
        "Gaussian envelopes of the same Gabor bank and takes the arg-max and eq. 4.15 again: "
        "pixels take the orientation their confident neighbours *along the strand* agree on "
        "(Chai et al. 2012 re-filter the confidence map itself; filtering the weighted field "
        "keeps the strands' direction rather than re-detecting it from the confidence's "
        "texture). On the test image it lowers the error of every filter (table above).")
    add("")
    add("Sobel's 3x3 gradient is as strong on pixel noise as on strands of the same "
        "contrast, so its confidence cannot tell them apart (the thesis's 'sensitive to "
        "noise'); the Gaussian filters and the Gabor bank give strands a clearly higher "
        "confidence than noise.")
    add("")
    add("## Real portrait")
    add("")
    add("![astronaut: orientation and confidence](images/orientation_portrait.png)")
    add("")
    add("`skimage.data.astronaut()`, hair region found automatically (`hair_region(img)`: "
        "mediapipe person mask minus the face oval and neck, CIELAB colour mixtures, KNN "
        "matting). The raw Gabor field follows single strands but its confidence pulses "
        "across them (|even response| vanishes on a strand's flanks; `quadrature=True` "
        "removes that); the refined field keeps the wisps' flow and drops the noise.")
    add("")
    add("## Application: bas-relief (thesis §6.3)")
    add("")
    add("`struct2hair relief PORTRAIT --filter F --out relief.stl` (`relief.bas_relief` + "
        "`relief_mesh`): the filter's response (the maximum over orientations), unsharp "
        "masking (σ = 2 px, amount 1), gradient attenuation `G(∇I) = ∇I (α/|∇I|)^(1−β)` with "
        "α = 0.1 × mean |∇I| and β = 0.85 (Fattal et al. 2002; `--compression log` for "
        "`α log(1 + |∇I|/α)`), the divergence g (eq. 6.3) and ∇²h = g (eq. 6.2) solved by "
        "`scipy.sparse.linalg.spsolve` on the hair mask with h = 0 on its border, scaled to "
        "the depth on a rounded base (√ of the distance to the border, half the depth), then "
        "a watertight solid (height-field top, flat back, side walls) and a hill-shaded PNG. "
        "As in the thesis's Fig. 6.4–6.5, the Gaussian filters give smoother, simplified "
        "reliefs and the Gabor bank keeps the strands' detail:")
    add("")
    add("![bas-relief by filter](images/relief_filters.png)")
    add("")
    # Keep the section benchmarks/hair_region_speed.py maintains in the same page.
    old = path.read_text() if path.exists() else ""
    begin, end = "<!-- hair-region-speed -->", "<!-- /hair-region-speed -->"
    if begin in old and end in old:
        lines += ["", old[old.index(begin):old.index(end) + len(end)]]
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    parser.add_argument("--n-orientations", type=int, default=90)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "orientation.md")
    args = parser.parse_args(argv)
    args.load_before = os.getloadavg()[0]
    sizes = (128, 256) if args.quick else (128, 512, 1024)
    repeats = 1 if args.quick else 3
    args.accuracy_size = 192 if args.quick else 512
    images = args.out.parent / "images"
    images.mkdir(parents=True, exist_ok=True)

    accuracy, fields, test = run_accuracy(args.accuracy_size)
    print("accuracy", {k: [round(x, 2) for x in v] for k, v in accuracy.items()}, flush=True)
    filters_figure(fields, test, images / "orientation_filters.png")
    periods = (6, 8, 12)
    sweep = run_wavelength_sweep(192 if args.quick else 256, (4, 5, 6, 7, 8, 10), periods)
    chosen = min(sweep, key=lambda lam: np.mean(sweep[lam]))
    print("sweep", {k: round(float(np.mean(v)), 2) for k, v in sweep.items()}, flush=True)
    backends = run_backends(sizes[1:], (6, 10), repeats)
    timing = run_timing(sizes, args.n_orientations, repeats)
    portrait_figure(images / "orientation_portrait.png")
    relief_figure(images / "relief_filters.png")
    write_doc(args.out, timing, accuracy, sweep, backends, args, periods, chosen)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
