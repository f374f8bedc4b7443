"""End-to-end benchmark: one 512×512 portrait to 10,000 strands, every stage timed.

Each method (``fitted``, the default, and ``thesis``) is measured in a fresh Python
subprocess so that its peak resident memory is the pipeline's own: the kernel's
high-water mark of that process (``VmHWM`` in ``/proc/self/status``; ``ru_maxrss`` would
start from the parent's, which a child inherits across fork and exec).  In that process:

1. a reference workload (a fixed 512×512 float64 FFT convolution bank, numpy only) is
   timed, so that the pipeline time can be given as a ratio to it: the ratio transfers
   between machines and load levels far better than seconds do;
2. the :class:`~struct2hair.pipeline.Pipeline` is built (head, face models, and the
   retrieval library or the CHS database of its method);
3. the portrait is reconstructed ``--repeat`` times (the first run also compiles the
   numba kernels);
4. for the thesis method, CHS matching with the KD-tree index is compared with the
   exhaustive scan on the run's own sketch.

Results are written to ``docs/reconstruction.md`` (``--no-write`` to only print).

Usage::

    .venv/bin/python benchmarks/end_to_end.py [--portrait PATH] [--chs chs.npz]
        [--strands 10000] [--repeat 3] [--method fitted|thesis|both]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "reconstruction.md"
#: Issue #10: a 512² portrait to 10,000 strands in at most 3 s and 1.5 GB on 2 cores.
TARGET_SECONDS = 3.0
TARGET_PEAK_GB = 1.5
METHODS = ("fitted", "thesis")


def _peak_rss_gb() -> float:
    """This process's peak resident set (``VmHWM``), GB."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024 ** 2
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 ** 2


def _reference_workload() -> float:
    """Seconds of a fixed numpy workload (16 FFT convolutions of a 512² image)."""
    import numpy as np

    rng = np.random.default_rng(0)
    image = rng.random((512, 512))
    kernels = rng.random((16, 512, 512))
    t0 = time.perf_counter()
    spectrum = np.fft.rfft2(image)
    for k in kernels:
        np.fft.irfft2(spectrum * np.fft.rfft2(k), s=image.shape)
    return time.perf_counter() - t0


def _child(args) -> dict:
    import resource

    import numpy as np
    from PIL import Image

    from struct2hair.pipeline import Pipeline

    reference = min(_reference_workload() for _ in range(3))
    if args.portrait:
        image = np.asarray(Image.open(args.portrait).convert("RGB").resize((512, 512)))
        name = Path(args.portrait).name
    else:
        from skimage import data

        image, name = data.astronaut(), "skimage astronaut"
    t0 = time.perf_counter()
    chs = None
    if args.chs:
        from struct2hair.chs import CHSDatabase

        chs = CHSDatabase.load(args.chs)
    pipeline = Pipeline(chs=chs, options={"n_strands": args.strands, "method": args.method})
    if args.method == "fitted":
        pipeline.retrieval  # noqa: B018 - loads the retrieval library now
    else:
        pipeline.chs  # noqa: B018 - the CHS database
    setup = time.perf_counter() - t0
    runs, cpu, walls = [], [], []
    result = None
    for _ in range(args.repeat):
        before = resource.getrusage(resource.RUSAGE_SELF)
        t0 = time.perf_counter()
        result = pipeline.run(image)
        walls.append(time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_SELF)
        runs.append(result.timings)
        cpu.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)

    match = {}
    if args.method == "thesis":
        from struct2hair.lifting import CHSIndex, attach_strokes, match_strokes

        index = CHSIndex(pipeline.chs, result.camera)
        attached = attach_strokes(result.sketch.strokes, result.camera, pipeline.head)
        match_strokes(attached, index, 128)  # warm the numba kernel
        t0 = time.perf_counter()
        fast = match_strokes(attached, index, 128)
        t_fast = time.perf_counter() - t0
        t0 = time.perf_counter()
        brute = match_strokes(attached, index, len(index))
        t_brute = time.perf_counter() - t0
        agree = float(np.mean([f.centre == b.centre for f, b in zip(fast, brute,
                                                                    strict=True)]))
        match = {"match_index_s": t_fast, "match_brute_s": t_brute,
                 "match_agreement": agree, "chs_centres": len(pipeline.chs)}
        if args.figure:
            Image.fromarray(lifting_figure(result, pipeline.head)).save(args.figure)
    else:
        match = {"library": len(pipeline.retrieval),
                 "winners": [c["family"] for c in result.fitted.candidates]}
    return {"method": args.method, "portrait": name, "shape": list(image.shape),
            "reference_s": reference, "setup_s": setup, "runs": runs, "walls": walls,
            "cpu_s": cpu, "n_strands": len(result.strands), "n_strokes": len(result.hsd),
            "residual_px": result.residual_px, "warnings": result.warnings,
            "peak_rss_gb": _peak_rss_gb(), **match}


def lifting_figure(result, head):
    """Portrait with landmarks, projected scalp roots and sketch strokes; the attached and
    lifted HSD strokes; then front and side renders of the hairstyle (one row)."""
    import cv2
    import numpy as np
    from PIL import Image

    from struct2hair.render import front_side_preview

    cam = result.camera
    left = result.image.copy()
    contours, _ = cv2.findContours(result.region.mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(left, contours, -1, (255, 255, 0), 1)
    facing = head.root_normals @ cam.view_direction >= -0.2
    for (u, v) in cam.project(head.roots[facing][::8]):
        cv2.circle(left, (int(u), int(v)), 1, (40, 90, 255), -1)
    for (u, v) in cam.project(head.landmarks):
        cv2.circle(left, (int(u), int(v)), 2, (255, 40, 40), -1)
    for (u, v) in result.landmarks:
        cv2.circle(left, (int(u), int(v)), 2, (40, 255, 40), -1)
    for stroke in result.sketch.strokes:
        cv2.polylines(left, [np.round(stroke).astype(np.int32)], False, (255, 0, 255), 1,
                      cv2.LINE_AA)
    middle = (result.image * 0.6).astype(np.uint8)
    for stroke in result.hsd.strokes:
        uv = np.round(cam.project(stroke)).astype(np.int32)
        cv2.polylines(middle, [uv], False, (255, 220, 0), 1, cv2.LINE_AA)
        cv2.circle(middle, tuple(int(c) for c in uv[0]), 3, (255, 60, 60), -1)
    views = front_side_preview(result.strands, head, size=result.image.shape[0])
    panels = [left, middle]
    height = views.shape[0]
    panels = [np.asarray(Image.fromarray(p).resize(
        (round(p.shape[1] * height / p.shape[0]), height))) for p in panels]
    return np.concatenate(panels + [views], axis=1)


def _method_block(res: dict) -> list[str]:
    """The table and notes of one method's child process."""
    cold = res["runs"][0]
    warm_at = (min(range(1, len(res["runs"])), key=lambda i: res["walls"][i])
               if len(res["runs"]) > 1 else 0)
    warm, wall, cpu = res["runs"][warm_at], res["walls"][warm_at], res["cpu_s"][warm_at]
    stages = [k for k in warm if k != "total"]
    ref = res["reference_s"]
    default = " (the default)" if res["method"] == "fitted" else ""
    if res["method"] == "thesis":
        what = (f"{res['n_strands']:,} strands from {res['n_strokes']} HSD strokes; "
                f"{res['chs_centres']:,} CHS centres")
    else:
        what = (f"{res['n_strands']:,} strands (after the clip) from a {res['library']}-"
                f"hairstyle retrieval library; winners {', '.join(res['winners'])}")
    lines = [
        f"### `{res['method']}`{default}",
        "",
        f"- {what}; landmark RMS {res['residual_px']:.2f} px; reference workload "
        f"(16 FFT convolutions of a 512² image, same process): {ref * 1000:.0f} ms",
        "",
        "| stage | first run (s) | best warm run (s) | warm / reference |",
        "| --- | ---: | ---: | ---: |",
    ]
    for stage in stages:
        label = f"↳ {stage.split('.', 1)[1]}" if "." in stage else stage
        lines.append(f"| {label} | {cold[stage]:.2f} | {warm[stage]:.2f} | "
                     f"{warm[stage] / ref:.1f}× |")
    lines.append(f"| **total** | **{cold['total']:.2f}** | **{warm['total']:.2f}** | "
                 f"**{warm['total'] / ref:.1f}×** |")
    ok_time = "meets" if wall <= TARGET_SECONDS else "misses"
    ok_mem = "meets" if res["peak_rss_gb"] <= TARGET_PEAK_GB else "misses"
    lines += [
        "",
        f"- pipeline construction (head, face models, "
        f"{'CHS database' if res['method'] == 'thesis' else 'retrieval library'}): "
        f"{res['setup_s']:.2f} s, paid once per process",
        f"- best warm run {wall:.2f} s wall (of {max(1, len(res['runs']) - 1)}), "
        f"{cpu:.2f} s CPU (all threads): {ok_time} the {TARGET_SECONDS:.0f} s target on "
        "this machine at this load",
        f"- peak resident memory of the process {res['peak_rss_gb']:.2f} GB: {ok_mem} the "
        f"{TARGET_PEAK_GB} GB target",
    ]
    if "match_index_s" in res:
        lines.append(
            f"- CHS matching of the sketch: KD-tree index with 128 candidates "
            f"{res['match_index_s'] * 1000:.1f} ms vs exhaustive scan "
            f"{res['match_brute_s'] * 1000:.1f} ms "
            f"(**{res['match_brute_s'] / max(res['match_index_s'], 1e-9):.1f}× faster**), "
            f"same centre for {100 * res['match_agreement']:.0f}% of the strokes")
    if res["warnings"]:
        lines.append(f"- warnings: {'; '.join(res['warnings'])}")
    return lines + [""]


def _markdown(results: list[dict], cpus: int, load: float) -> str:
    first = results[0]
    lines = [
        "## Benchmark: portrait to strands",
        "",
        "Measured by `benchmarks/end_to_end.py`: one fresh subprocess per method; peak "
        "memory is that process's `VmHWM` (earlier versions read `ru_maxrss`, which a "
        "child inherits from its parent).",
        "",
        f"- machine: {platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}, {cpus} CPU cores (shared; load average "
        f"{load:.1f} when measured)",
        f"- portrait: {first['portrait']} {first['shape'][1]}×{first['shape'][0]}; "
        f"target (issue #10): ≤ {TARGET_SECONDS:g} s and ≤ {TARGET_PEAK_GB} GB",
        "",
    ]
    for res in results:
        lines += _method_block(res)
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--portrait", help="portrait file (default: skimage astronaut)")
    parser.add_argument("--chs", help="CHS database .npz (default: the default database)")
    parser.add_argument("--strands", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--method", choices=(*METHODS, "both"), default="both")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--figure", help="also save the lifting figure (PNG) here")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args)))
        return 0
    import os

    results = []
    for method in (METHODS if args.method == "both" else (args.method,)):
        cmd = [sys.executable, __file__, "--child", "--strands", str(args.strands),
               "--repeat", str(max(1, args.repeat)), "--method", method]
        if args.portrait:
            cmd += ["--portrait", args.portrait]
        if args.chs:
            cmd += ["--chs", args.chs]
        if args.figure and method == "thesis":
            cmd += ["--figure", str(Path(args.figure).resolve())]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if proc.returncode != 0:
            sys.stderr.write(proc.stderr)
            return proc.returncode
        results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    text = _markdown(results, os.cpu_count(), os.getloadavg()[0])
    print(text)
    if not args.no_write:
        DOC.write_text(_existing_prefix() + text)
    return 0


def _existing_prefix() -> str:
    """Keep any hand-written part of docs/reconstruction.md above the generated block."""
    marker = "<!-- benchmark results below are generated by benchmarks/end_to_end.py -->\n"
    if DOC.exists():
        text = DOC.read_text()
        if marker in text:
            return text[:text.index(marker) + len(marker)]
    return marker


if __name__ == "__main__":
    sys.exit(main())
