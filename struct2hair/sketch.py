"""The 2D hair sketch of a portrait: ~50 strokes that outline its hairstyle (thesis §4.3).

The chapter-4 stage runs region → orientation → tracing → connection → sketch:

1. the hair region (:mod:`struct2hair.hair_region`, KNN matting under a trimap);
2. the Gabor orientation field and its iterative refinement
   (:mod:`struct2hair.orientation`, eq. 4.10–4.15);
3. 2D strands traced from seeds every 5 px (:func:`struct2hair.tracing.trace_strands`,
   Alg. 4.1);
4. segments joined across occlusions (:func:`struct2hair.tracing.connect_strands`,
   eq. 4.16) and turned root → tip;
5. the strands clustered with the **same** k-means++ / k-medoids under the
   Hausdorff-gradient distance as the critical hair shape database
   (:func:`struct2hair.chs.cluster_strands`, §3.2.2, eq. 3.2–3.4); the cluster centres
   are the sketch strokes (§4.3.2, 50 clusters).

The JSON form of a sketch (``sketch.json`` of the CLI)::

    {"format": "struct2hair.sketch", "version": 1,
     "image_size": {"width": W, "height": H},
     "strokes": [[[u, v], ...], ...],            # pixels, root end first
     "member_count": [...], "scalp_center_uv": [u, v], "params": {...},
     "traced": [...], "connected": [...]}        # optional
"""

from __future__ import annotations

import inspect
import json
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .errors import FormatError, InputError, NoHairError
from .formats.strokes import json_document, jsonable, strokes_from_json, strokes_to_json
from .masks import as_mask
from .progress import Progress, scaled_progress
from .strands import Strands
from .tracing import (
    DEFAULT_C_LOW,
    connect_strands,
    orient_root_to_tip,
    trace_strands,
    upper_centroid,
)

__all__ = [
    "SKETCH_FORMAT",
    "SKETCH_VERSION",
    "SKETCH_STEPS",
    "Sketch",
    "SketchResult",
    "extract_sketch",
    "sketch_pipeline",
    "stroke_colors",
    "draw_strands",
    "EXCLUDED_COLOR",
    "confidence_to_rgb",
    "stages_figure",
]

SKETCH_FORMAT = "struct2hair.sketch"
SKETCH_VERSION = 1

#: The timed steps of :func:`sketch_pipeline`, in order.
SKETCH_STEPS = ("region", "orientation", "refinement", "tracing", "connection", "clustering")

#: Pixel coordinates are stored in JSON rounded to this many decimals.
_DECIMALS = 2
#: Refuse sketch documents with more points than this.
_MAX_POINTS = 5_000_000

#: ``progress(stage, fraction)`` (:data:`struct2hair.progress.Progress`).
ProgressCallback = Progress

#: Keyword arguments of :func:`trace_strands` that ``extract_sketch(tracing=...)`` passes.
_TRACING_OPTIONS = frozenset(
    name for name in inspect.signature(trace_strands).parameters
    if name not in ("field", "mask", "return_parameters"))


# ---------------------------------------------------------------------------- data
@dataclass
class Sketch:
    """A 2D hair sketch: the strokes and the strands they summarise.

    Attributes
    ----------
    strokes : Strands
        2D strokes in ``(u, v)`` pixels, root end first, most populous cluster first.
    traced : Strands
        The de-duplicated traced strands (Alg. 4.1), tracing order.
    connected : Strands
        The strands after connection (eq. 4.16), root end first: what was clustered.
    image_size : tuple of int
        ``(height, width)`` of the portrait, pixels.
    member_count : ndarray of int64
        Clustered strands in each stroke's cluster (connected strands shorter than the
        clustering's ``min_length`` are not clustered).
    scalp_center_uv : ndarray of shape (2,), optional
        The scalp centre used to decide roots, pixels.
    params : dict
        Every parameter used (JSON-serialisable).

    Examples
    --------
    >>> s = Sketch(Strands.from_list([[[1.0, 2.0], [3.0, 4.0]]]), image_size=(8, 8))
    >>> Sketch.from_json(s.to_json()).strokes.allclose(s.strokes)
    True
    """

    strokes: Strands
    traced: Strands = field(default_factory=lambda: Strands.empty(2))
    connected: Strands = field(default_factory=lambda: Strands.empty(2))
    image_size: tuple[int, int] = (0, 0)
    member_count: np.ndarray | None = None
    scalp_center_uv: np.ndarray | None = None
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("strokes", "traced", "connected"):
            value = getattr(self, name)
            if not isinstance(value, Strands) or value.dim != 2:
                raise InputError(f"Sketch.{name} must be 2D Strands in (u, v) pixels")
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        if self.member_count is None:
            self.member_count = np.ones(len(self.strokes), np.int64)
        self.member_count = np.asarray(self.member_count, np.int64).reshape(-1)
        if self.member_count.size != len(self.strokes):
            raise InputError(f"Sketch needs one member count per stroke: "
                             f"{self.member_count.size} for {len(self.strokes)} strokes")

    def __len__(self) -> int:
        return len(self.strokes)

    def to_json(self, *, include_strands: bool = False) -> dict[str, Any]:
        """The JSON-serialisable dict form (pixels rounded to 0.01).

        Parameters
        ----------
        include_strands : bool
            Also store the traced and connected strands (larger document).

        Returns
        -------
        dict
            Pass it to :func:`json.dumps` as is.
        """
        out = {
            "format": SKETCH_FORMAT,
            "version": SKETCH_VERSION,
            "image_size": {"width": self.image_size[1], "height": self.image_size[0]},
            "strokes": _strands_to_lists(self.strokes),
            "member_count": self.member_count.tolist(),
            "scalp_center_uv": (None if self.scalp_center_uv is None
                                else np.round(np.asarray(self.scalp_center_uv, float),
                                              _DECIMALS).tolist()),
            # NaN / infinite options stay floats, so params read back as given
            "params": jsonable(self.params, finite=False),
        }
        if include_strands:
            out["traced"] = _strands_to_lists(self.traced)
            out["connected"] = _strands_to_lists(self.connected)
        return out

    def dumps(self, *, include_strands: bool = False) -> str:
        """The JSON text of :meth:`to_json`."""
        return json.dumps(self.to_json(include_strands=include_strands), separators=(",", ":"))

    @classmethod
    def from_json(cls, data: Any) -> Sketch:
        """Build from :meth:`to_json` output (a dict, or JSON text / bytes).

        Raises
        ------
        FormatError
            If the document is not a sketch of this version or its strokes are not lists
            of finite ``[u, v]`` points.
        """
        data = json_document(data, "sketch", SKETCH_FORMAT, SKETCH_VERSION)
        size = data.get("image_size")
        try:
            image_size = (int(size["height"]), int(size["width"]))
        except (TypeError, KeyError, ValueError):
            raise FormatError("sketch 'image_size' must be {'width': W, 'height': H}") from None
        strokes = _strands_from_lists(data.get("strokes"), "strokes")
        traced = _strands_from_lists(data.get("traced", []), "traced")
        connected = _strands_from_lists(data.get("connected", []), "connected")
        counts = data.get("member_count")
        if counts is not None:
            try:
                counts = np.asarray(counts, np.int64).reshape(-1)
            except (TypeError, ValueError):
                raise FormatError("sketch 'member_count' must be a list of integers") from None
            if counts.size != len(strokes):
                raise FormatError(f"sketch 'member_count' has {counts.size} entries for "
                                  f"{len(strokes)} strokes")
        centre = data.get("scalp_center_uv")
        if centre is not None:
            centre = np.asarray(centre, np.float64).reshape(-1)
            if centre.shape != (2,) or not np.isfinite(centre).all():
                raise FormatError("sketch 'scalp_center_uv' must be two finite numbers")
        params = data.get("params") or {}
        if not isinstance(params, dict):
            raise FormatError("sketch 'params' must be an object")
        return cls(strokes, traced, connected, image_size, counts, centre, dict(params))

    def save(self, path: str | Path, *, include_strands: bool = False) -> Path:
        """Write the sketch as JSON to ``path``; returns the path."""
        path = Path(path)
        path.write_text(self.dumps(include_strands=include_strands), encoding="utf-8")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Sketch:
        """Read a sketch written by :meth:`save` (:class:`FormatError` if malformed)."""
        return cls.from_json(Path(path).read_bytes())


@dataclass
class SketchResult:
    """Everything :func:`sketch_pipeline` computed.

    Attributes
    ----------
    image : ndarray (H, W, 3) uint8
        The portrait.
    region : HairRegion
        The hair region (alpha, mask, trimap).
    field : OrientationField
        The refined orientation field.
    sketch : Sketch
        Strokes, traced and connected strands.
    timings : dict of str to float
        Wall-clock seconds spent in each of :data:`SKETCH_STEPS`.
    cpu_timings : dict of str to float
        CPU seconds of this process (all its threads) in each step: less sensitive than
        wall-clock time to other programs sharing the machine.
    """

    image: np.ndarray
    region: Any
    field: Any
    sketch: Sketch
    timings: dict[str, float]
    cpu_timings: dict[str, float] = field(default_factory=dict)


def _strands_to_lists(strands: Strands) -> list:
    return strokes_to_json(strands, _DECIMALS)


def _strands_from_lists(raw, name: str) -> Strands:
    return strokes_from_json(raw, 2, f"sketch {name!r}", f"sketch {name}", _MAX_POINTS)


# ---------------------------------------------------------------------------- extraction
def _region_mask(region, shape) -> np.ndarray:
    """The boolean hair mask of a HairRegion, a bool mask or an alpha matte."""
    mask = getattr(region, "mask", region)
    if mask is None:
        raise InputError("region must be a HairRegion or an (H, W) hair mask")
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise InputError(f"hair mask must be an (H, W) array, got shape {mask.shape}")
    if shape is not None and mask.shape != tuple(shape):
        raise InputError(f"hair mask of shape {mask.shape} does not match the image "
                         f"of shape {tuple(shape)}")
    return as_mask(mask)


def extract_sketch(image, region, field, *, n_strokes: int = 50, seed: int = 0,
                   scalp_center_uv=None, tracing: dict | None = None,
                   epsilon: float = 8.0, max_angle: float = np.pi / 6,
                   max_iter: int = 20, cluster_step: float | None = None,
                   min_cluster_length: float = 20.0,
                   timings: dict | None = None, cpu_timings: dict | None = None,
                   progress: Progress | None = None) -> Sketch:
    """Trace, connect and cluster the strands of a portrait into sketch strokes (§4.3).

    Parameters
    ----------
    image : ndarray (H, W, 3), optional
        The portrait; only its size is used (``None`` takes the field's size).
    region : HairRegion or (H, W) array
        The hair region (its ``mask``), or a bool mask / alpha matte.
    field : OrientationField
        The (refined) orientation field of the portrait.
    n_strokes : int
        Number of strokes (clusters); fewer when fewer strands were traced (thesis: 50).
    seed : int
        Seed of the k-means++ draws and the medoid subsamples.
    scalp_center_uv : array_like (2,), optional
        Projected scalp centre, pixels; default the region's :func:`upper_centroid`.
    tracing : dict, optional
        Keyword arguments of :func:`~struct2hair.tracing.trace_strands`.
    epsilon, max_angle : float
        Connection gap (pixels) and angle gate (radians) of eq. 4.16.
    max_iter : int
        k-means iterations.
    cluster_step : float, optional
        Resampling step of the strand distance, pixels (default that of
        :func:`struct2hair.chs.resample_for_distance`, 3 px).
    min_cluster_length : float
        Connected strands shorter than this (pixels) are kept in ``connected`` but not
        clustered: k-means++ draws centres with probability ∝ d², so short isolated
        fragments at the region's border would otherwise become strokes that carry no
        hairstyle structure.  If no strand is that long, all are clustered.
    timings : dict, optional
        If given, ``tracing``, ``connection`` and ``clustering`` seconds are stored in it.
    cpu_timings : dict, optional
        The same, in CPU seconds of this process.
    progress : callable, optional
        ``progress(step, fraction)`` with ``"tracing"`` (0), ``"connection"`` (1/3) and
        ``"clustering"`` (2/3) as each starts, and ``("clustering", 1.0)`` at the end
        (:mod:`struct2hair.progress`).

    Returns
    -------
    Sketch

    Raises
    ------
    NoHairError
        If the region is empty or no strand could be traced in it.
    InputError
        For a malformed parameter.

    References
    ----------
    Thesis §4.2 (Alg. 4.1), §4.3.1 (eq. 4.16), §4.3.2 (50 clusters with the k-means++ of
    §3.2.2).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> theta = np.zeros((60, 80), np.float32)
    >>> theta[:, 40:] = np.pi / 2            # horizontal hair left, vertical hair right
    >>> field = SimpleNamespace(theta=theta, confidence=np.ones_like(theta))
    >>> sk = extract_sketch(None, np.ones((60, 80), bool), field, n_strokes=2)
    >>> len(sk), sorted(round(float(np.ptp(s[:, 0]))) > 10 for s in sk.strokes)
    (2, [False, True])
    """
    from .chs import cluster_strands

    timings = {} if timings is None else timings
    cpu_timings = {} if cpu_timings is None else cpu_timings
    report = progress or (lambda step, fraction: None)
    shape = None if image is None else np.asarray(image).shape[:2]
    if shape is None:
        if not hasattr(field, "theta"):
            raise InputError("field must be an OrientationField (with a 'theta' array)")
        shape = np.asarray(field.theta).shape
    mask = _region_mask(region, shape)
    if not mask.any():
        raise NoHairError("the hair region is empty: nothing to trace")
    n_strokes = int(n_strokes)
    if n_strokes < 1:
        raise InputError(f"the number of strokes must be at least 1, got {n_strokes}")
    options = dict(tracing or {})
    unknown = sorted(set(options) - _TRACING_OPTIONS)
    if unknown:
        raise InputError(f"unknown tracing option(s) {unknown}; valid: "
                         f"{sorted(_TRACING_OPTIONS)}")
    options.setdefault("c_low", DEFAULT_C_LOW)
    report("tracing", 0.0)
    t0, c0 = time.perf_counter(), time.process_time()
    traced, tparams = trace_strands(field, mask, return_parameters=True, **options)
    t1, c1 = time.perf_counter(), time.process_time()
    if len(traced) == 0:
        raise NoHairError("no hair strand could be traced in the hair region (the "
                          "orientation confidence may be too low everywhere; try a "
                          "lower c_low)")
    report("connection", 1 / 3)
    connected = connect_strands(traced, field, epsilon=epsilon, max_angle=max_angle)
    connected = orient_root_to_tip(connected, scalp_center_uv, mask=mask)
    centre = (upper_centroid(mask) if scalp_center_uv is None
              else np.asarray(scalp_center_uv, np.float64).reshape(-1))
    report("clustering", 2 / 3)
    t2, c2 = time.perf_counter(), time.process_time()
    pool = np.flatnonzero(connected.lengths() >= float(min_cluster_length))
    if pool.size == 0:
        pool = np.arange(len(connected))
    candidates = connected.subset(pool)
    k = min(n_strokes, len(candidates))
    if k == len(candidates):
        # k-means with one cluster per strand has a unique answer: every strand is its own
        # centre; skip the O(n²) distance work.
        member_count, n_iter = np.ones(k, np.int64), 0
        strokes = candidates
    else:
        with _single_numba_thread():
            clusters = cluster_strands(candidates, k, seed=seed, max_iter=max_iter,
                                       step=cluster_step)
        order = np.argsort(-clusters.member_count, kind="stable")
        member_count, n_iter = clusters.member_count[order], clusters.n_iter
        strokes = clusters.centres.subset(order)
    t3, c3 = time.perf_counter(), time.process_time()
    timings.update(tracing=t1 - t0, connection=t2 - t1, clustering=t3 - t2)
    cpu_timings.update(tracing=c1 - c0, connection=c2 - c1, clustering=c3 - c2)
    params = {
        "n_strokes": n_strokes,
        "seed": int(seed),
        "tracing": tparams.to_dict(),
        "connection": {"epsilon": float(epsilon), "max_angle": float(max_angle)},
        "clustering": {"k": int(k), "clustered": int(len(candidates)),
                       "min_length": float(min_cluster_length), "max_iter": int(max_iter),
                       "n_iter": int(n_iter),
                       "step": cluster_step, "distance": "hausdorff_gradient (eq. 3.3)"},
    }
    report("clustering", 1.0)
    return Sketch(strokes=strokes, traced=traced, connected=connected,
                  image_size=(int(shape[0]), int(shape[1])),
                  member_count=member_count, scalp_center_uv=centre,
                  params=params)


@contextmanager
def _single_numba_thread():
    """Run numba kernels on one thread (of the calling thread) inside the block.

    The clustering calls its parallel distance kernels once per k-means++ centre and per
    medoid update, each on a few thousand points: on a small machine the parallel
    launch and spin-wait cost more than the work.  Measured on the 2-core machine with
    50–975 sketch strands: 5–10× less wall-clock and CPU time on one thread
    (docs/sketch.md).  The results are identical.
    """
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


class _StepClock:
    """Context manager factory recording wall and CPU seconds of named steps."""

    def __init__(self, wall: dict, cpu: dict):
        self.wall, self.cpu = wall, cpu

    @contextmanager
    def __call__(self, name: str):
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.wall[name] = time.perf_counter() - t0
            self.cpu[name] = time.process_time() - c0


def sketch_pipeline(image, trimap=None, mask=None, *, n_strokes: int = 50, seed: int = 0,
                    method: str = "gabor", n_orientations: int = 32,
                    wavelength: float | None = None, refine_passes: int = 2,
                    scalp_center_uv=None, tracing: dict | None = None,
                    epsilon: float = 8.0, max_angle: float = np.pi / 6,
                    progress: ProgressCallback | None = None) -> SketchResult:
    """Run the whole chapter-4 stage on a portrait: region → orientation → sketch.

    Parameters
    ----------
    image : path, bytes or ndarray
        The portrait (anything :func:`struct2hair.image_io.load_portrait` reads).
    trimap : path, bytes or ndarray, optional
        Hair trimap (0 background, 255 hair, other unknown), same size as the image.
    mask : path, bytes or ndarray, optional
        Hair mask or alpha, same size as the image (instead of a trimap).
    n_strokes, seed, scalp_center_uv, tracing, epsilon, max_angle
        See :func:`extract_sketch`.
    method, n_orientations, wavelength, refine_passes
        See :func:`struct2hair.orientation.orientation_map`.
    progress : callable, optional
        ``progress(step, fraction)`` is called as each of :data:`SKETCH_STEPS` starts
        (fraction of steps done) and once with ``("done", 1.0)``.

    Returns
    -------
    SketchResult
        The portrait, region, field, sketch and per-step timings (seconds).

    Raises
    ------
    ImageError
        If the portrait, trimap or mask cannot be read or do not fit each other.
    NoHairError
        If no hair region or no strand is found.

    References
    ----------
    Thesis chapter 4 (§4.1 region, §4.1.2–4.2 orientation, Alg. 4.1, eq. 4.16, §4.3.2).
    """
    from . import orientation as orient
    from .hair_region import hair_region
    from .image_io import load_mask, load_portrait, load_trimap

    if trimap is not None and mask is not None:
        raise InputError("give a trimap or a mask, not both")
    report = progress or (lambda step, fraction: None)
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    n_steps = len(SKETCH_STEPS)

    report("region", 0.0)
    clock = _StepClock(timings, cpu)
    with clock("region"):
        img = load_portrait(image)
        trimap_arr = None if trimap is None else load_trimap(trimap, img.shape[:2])
        mask_arr = None if mask is None else load_mask(mask, img.shape[:2])
        region = hair_region(img, trimap=trimap_arr, mask=mask_arr)
        hair = _region_mask(region, img.shape[:2])
        if not hair.any():
            raise NoHairError("no hair was found in the portrait")

    report("orientation", 1 / n_steps)
    lam = orient.DEFAULT_WAVELENGTH if wavelength is None else float(wavelength)
    with clock("orientation"):
        raw = orient.orientation_map(img, hair, method=method, n_orientations=n_orientations,
                                     wavelength=lam, refine_passes=0)

    report("refinement", 2 / n_steps)
    with clock("refinement"):
        fld = orient.refine_orientation(raw, refine_passes, wavelength=lam)

    sk = extract_sketch(img, hair, fld, n_strokes=n_strokes, seed=seed,
                        scalp_center_uv=scalp_center_uv, tracing=tracing, epsilon=epsilon,
                        max_angle=max_angle, timings=timings, cpu_timings=cpu,
                        progress=scaled_progress(report, 3 / n_steps, 3 / n_steps))
    sk.params["orientation"] = {"method": method, "n_orientations": int(n_orientations),
                                "wavelength": lam, "refine_passes": int(refine_passes)}
    sk.params["region_source"] = str(getattr(region, "source", "mask"))
    report("done", 1.0)
    return SketchResult(image=img, region=region, field=fld, sketch=sk,
                        timings={k: timings[k] for k in SKETCH_STEPS},
                        cpu_timings={k: cpu[k] for k in SKETCH_STEPS})


# ---------------------------------------------------------------------------- pictures
def stroke_colors(n: int) -> np.ndarray:
    """``n`` distinct saturated RGB colours (golden-ratio hue steps), (n, 3) uint8.

    Examples
    --------
    >>> stroke_colors(3).shape
    (3, 3)
    """
    hue = (np.arange(n) * 0.618033988749895 % 1.0) * 179.0
    sat = np.where(np.arange(n) % 2 == 0, 255, 190)
    hsv = np.stack([hue, sat, np.full(n, 255)], 1).astype(np.uint8)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0] if n else np.zeros((0, 3), np.uint8)


#: Tint of what the automatic hair region left out as headwear (hat, cap, hood): a
#: hatched cyan no stroke colour is close to (the strokes are saturated hues at full value).
EXCLUDED_COLOR = (0, 170, 200)


def draw_strands(image, strands: Strands, *, colors=None, mark_roots: bool = False,
                 thickness: int = 1, background_dim: float = 0.45,
                 excluded=None) -> np.ndarray:
    """Draw 2D strands over a dimmed copy of the portrait (OpenCV anti-aliased polylines).

    Parameters
    ----------
    image : ndarray (H, W, 3) uint8
        The portrait (RGB).
    strands : Strands
        2D strands, ``(u, v)`` pixels.
    colors : array_like (S, 3), optional
        RGB colour per strand; default :func:`stroke_colors`.
    mark_roots : bool
        Draw a dot on each strand's root (its first point).
    thickness : int
        Line width, pixels.
    background_dim : float
        Brightness factor of the portrait under the strands.
    excluded : array_like (H, W) bool, optional
        Pixels left out of the hair as headwear, drawn hatched in
        :data:`EXCLUDED_COLOR` under the strands.

    Returns
    -------
    ndarray (H, W, 3) uint8
        RGB picture.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"image must be (H, W, 3), got shape {img.shape}")
    out = np.ascontiguousarray((img.astype(np.float32) * background_dim).astype(np.uint8))
    if excluded is not None:
        ex = as_mask(excluded, img.shape, what="the excluded (headwear) mask")
        vv, uu = np.nonzero(ex)
        hatch = ((uu + vv) // 4) % 2 == 0
        tint = np.asarray(EXCLUDED_COLOR, np.float32)
        out[vv, uu] = (0.5 * out[vv, uu] + 0.5 * tint).astype(np.uint8)
        out[vv[hatch], uu[hatch]] = tint.astype(np.uint8)
    cols = stroke_colors(len(strands)) if colors is None else np.asarray(colors, np.uint8)
    shift = 4  # sub-pixel precision of the polylines: 1/16 px
    for i, pts in enumerate(strands):
        col = tuple(int(c) for c in cols[i % len(cols)])
        poly = np.rint(pts * (1 << shift)).astype(np.int32)
        cv2.polylines(out, [poly], False, col, int(thickness), cv2.LINE_AA, shift)
        if mark_roots:
            cv2.circle(out, tuple(int(c) for c in poly[0]), (thickness + 2) << shift, col,
                       -1, cv2.LINE_AA, shift)
            cv2.circle(out, tuple(int(c) for c in poly[0]), (thickness + 2) << shift,
                       (255, 255, 255), 1, cv2.LINE_AA, shift)
    return out


def confidence_to_rgb(confidence, mask=None) -> np.ndarray:
    """Colour-code a confidence map (inferno, mean-1 scale clipped at 2), (H, W, 3) uint8.

    Pixels outside ``mask`` (or with zero confidence when no mask is given) are black.
    """
    conf = np.nan_to_num(np.asarray(confidence, np.float32))
    if conf.ndim != 2:
        raise InputError(f"confidence must be an (H, W) array, got shape {conf.shape}")
    level = (np.clip(conf / 2.0, 0.0, 1.0) * 255).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(level, cv2.COLORMAP_INFERNO), cv2.COLOR_BGR2RGB)
    inside = conf > 0 if mask is None else np.asarray(mask, bool)
    rgb[~inside] = 0
    return rgb


def _hair_crop(mask: np.ndarray, margin: float) -> tuple[slice, slice]:
    """Rows and columns of the hair's bounding box grown by ``margin`` of its size."""
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return slice(None), slice(None)
    h, w = mask.shape
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    pad = int(round(margin * max(r1 - r0, c1 - c0)))
    return (slice(max(r0 - pad, 0), min(r1 + pad, h)),
            slice(max(c0 - pad, 0), min(c1 + pad, w)))


def stages_figure(image, field, sketch: Sketch, *, height: int = 320,
                  crop_margin: float | None = 0.25) -> np.ndarray:
    """Side-by-side picture: portrait | orientation | traced strands | sketch strokes.

    Parameters
    ----------
    image : ndarray (H, W, 3) uint8
        The portrait.
    field : OrientationField
        Its orientation field (drawn with hue = angle, Fig. 4.9).
    sketch : Sketch
        Its sketch (traced strands and strokes).
    height : int
        Height of every panel, pixels.
    crop_margin : float, optional
        Crop every panel to the hair's bounding box grown by this fraction of its size;
        ``None`` keeps the whole portrait.

    Returns
    -------
    ndarray (height, W', 3) uint8
        RGB picture, panels separated by white gaps.
    """
    from .orientation import orientation_to_rgb

    img = np.asarray(image)
    colour_field = orientation_to_rgb(field.theta, field.confidence)
    rows, cols = slice(None), slice(None)
    if crop_margin is not None:
        rows, cols = _hair_crop(np.isfinite(np.asarray(field.theta)), float(crop_margin))
    img, colour_field = img[rows, cols], colour_field[rows, cols]
    h, w = img.shape[:2]
    scale = height / h
    size = (max(1, round(w * scale)), height)
    img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    colour_field = cv2.resize(colour_field, size, interpolation=cv2.INTER_AREA)
    # strands are drawn after resizing so that lines keep their width at any zoom
    origin = np.array([cols.start or 0, rows.start or 0], np.float32)

    def moved(strands: Strands) -> Strands:
        return strands.with_points((strands.points - origin + 0.5) * scale - 0.5)

    panels = [img, colour_field, draw_strands(img, moved(sketch.traced)),
              draw_strands(img, moved(sketch.strokes), mark_roots=True, thickness=2)]
    gap = np.full((height, 4, 3), 255, np.uint8)
    row = []
    for p in panels:
        row += [p, gap]
    return np.hstack(row[:-1])
