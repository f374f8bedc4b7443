"""The whole Struct2Hair reconstruction: one portrait in, a full head of strands out.

:class:`Pipeline` chains the stages of the thesis, each a function of the other
modules working on numpy arrays, and times them:

============  =====================================================================
stage         what runs
============  =====================================================================
load          :func:`~struct2hair.image_io.load_portrait` (and trimap / mask)
landmarks     :func:`~struct2hair.landmarks.find_face` (§5.1 step 1(a); dlib, then mediapipe)
camera        :func:`~struct2hair.camera.camera_from_landmarks` (§5.1 step 1(b))
hair_region   :func:`~struct2hair.hair_region.hair_region` (§4.1)
orientation   :func:`~struct2hair.orientation.orientation_map` (§4.1.2-4.2)
tracing       tracing and connection in :func:`~struct2hair.sketch.extract_sketch`
              (Alg. 4.1, eq. 4.16)
sketch        clustering of the traced strands into sketch strokes (§4.3.2)
hsd           :func:`~struct2hair.lifting.build_hsd` (§5.1-5.2)
diffusion     :func:`~struct2hair.diffusion.diffuse_hairstyle` (§5.3, Alg. 5.1)
============  =====================================================================

The face stages run right after loading, before the expensive image stages, so that a
portrait without a face fails in a fraction of a second; the camera also gives the
projected scalp centre that orients the traced strands root to tip.

A :class:`Pipeline` holds the head, the CHS database and its centre arrays, so one
instance serves many jobs (the service keeps one per worker).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .camera import AffineCamera, camera_from_landmarks
from .errors import CameraError, InputError, NoHairError
from .hsd import HSD
from .progress import Progress
from .retrieval import ORIENTATION_WEIGHT
from .scalp import (
    BUZZ_EXTENT_M,
    BUZZ_LENGTH_M,
    LANDMARK_CAMERA_SLACK,
    assess_scalp,
    hairline_convergence,
    hairline_flow,
    short_hair_strands,
)
from .strands import Strands

__all__ = ["STAGES", "FITTED_STAGES", "METHODS", "stages_for", "PipelineOptions",
           "PipelineResult", "Pipeline", "reconstruct", "align_chs_to_head"]

#: Stage names of the thesis method, in the order they run (``progress(stage,
#: fraction)`` reports them).
STAGES = ("load", "landmarks", "camera", "hair_region", "orientation", "tracing", "sketch",
          "hsd", "diffusion")

#: Stage names of the fitted method (:mod:`struct2hair.fitted`): retrieval,
#: deformation, densification and clipping all run in ``fitting``.
FITTED_STAGES = ("load", "landmarks", "camera", "hair_region", "orientation", "fitting")

#: Reconstruction methods (``PipelineOptions.method``).
METHODS = ("fitted", "thesis")

# Rough share of the run time of each stage, for the overall progress fraction.
_STAGE_WEIGHTS = {"load": 0.02, "landmarks": 0.04, "camera": 0.01, "hair_region": 0.12,
                  "orientation": 0.18, "tracing": 0.12, "sketch": 0.08, "hsd": 0.05,
                  "diffusion": 0.38}
_FITTED_WEIGHTS = {"load": 0.02, "landmarks": 0.06, "camera": 0.01, "hair_region": 0.15,
                   "orientation": 0.06, "fitting": 0.70}


def stages_for(method: str) -> tuple[str, ...]:
    """The stage names ``Pipeline.run`` reports for ``method`` (``fitted``/``thesis``)."""
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    return FITTED_STAGES if method == "fitted" else STAGES

#: Warn when the camera fit leaves this much RMS landmark error, relative to the
#: distance between the outer eye corners.
_RESIDUAL_WARNING = 0.08

#: A sketch stroke matched farther than this (metres at the head, through the camera
#: scale) has no real counterpart in the CHS database.
_POOR_MATCH_M = 0.05
#: Weight of the retrieval prior against hair the photo cannot see
#: (:func:`~struct2hair.retrieval.rank_hairstyles`'s ``hidden_weight``) when the scalp
#: pre-step finds short hair and the fitted method retrieves it from the library.
SHORT_HAIR_HIDDEN_WEIGHT = 1.0
#: The same prior's weight where the hair stands thicker off the skull than a buzz cut
#: (the scalp pre-step says ``hair``) but the region still ends above the ears: enough
#: that a knot or a tail hidden behind the head (tens of centimetres beyond the layer the
#: outline shows) loses to any cap, too little to choose between crops a few
#: millimetres apart, which the silhouette and the flow decide.
CROP_HIDDEN_WEIGHT = 0.25
#: Weight of the retrieval's flow term (:func:`~struct2hair.retrieval.rank_hairstyles`'s
#: ``orientation_weight``, default 0.5) when the scalp pre-step finds hair within the
#: buzz thickness of the skull.  Strands that short, standing off the scalp, are seen
#: end-on or a few pixels long: the photo's orientation map there follows their shading,
#: not their direction (on the tuning set the 8 px map lies 34-43° from the true flow of
#: buzz and clipper cuts, and every buzz and clipper cut of the library 45-50° from it, while
#: flat-combed crops fit it within about 20°), so the flow would pick a crop combed flat
#: for every buzz cut.  The silhouette and the hidden-hair prior decide (only while that
#: prior is on: with a knot seen beside the head, the flow weighs as usual).  The cost:
#: a crop combed flat that also stays within the buzz thickness loses the flow that
#: tells it from a buzz cut (2 of 8 such 512 px short_straight renders then retrieved a
#: buzz cut; none of the tuning set's).  Set on the 8 px map; the fitted method's 4 px
#: map (``fitted.ORIENTATION_WAVELENGTH``) is 15-25° from the flow of the tune set's
#: buzz and shaved renders.  Measured again there (the 3 cases the pre-step calls buzz,
#: same run, weight 0 against 0.5): the flow on took a shaved cut for buzz case_000
#: (length error 1.4 -> 5.2 mm given camera, 1.6 -> 4.6 mm estimated) and moved the
#: others both ways (HairSale -0.7 to -1.9° given, +2.1 to -1.4° estimated; front IoU
#: -0.01 to -0.03 given, +0.01 to +0.05 estimated), so it stays off.  The photo's flow
#: comes back after the retrieval instead: the retrieved buzz cut is combed the way the
#: confident map combs it (``fitted.fit_hairstyle(comb=True)``,
#: :func:`~struct2hair.flow_align.comb_to_flow`), where a rigid turn on the scalp cannot
#: move the silhouette the ranking chose.
SHORT_HAIR_ORIENTATION_WEIGHT = 0.0
#: Hair standing this much farther off the skull in one place of the outline than in the
#: rest (:func:`~struct2hair.scalp.assess_scalp`'s ``protrusion_m``, metres) is a knot or
#: a tail the photo shows: the prior against hidden hair is off.  Crops of even thickness
#: stay within about 5 mm of their median thickness.
KNOT_PROTRUSION_M = 0.010
#: Hair within the buzz thickness whose strands lie at least this many times denser over
#: the top than at the front hairline (:func:`~struct2hair.scalp.hairline_convergence`)
#: and flow up to the top (:data:`GATHERED_FLOW`) is hair gathered to a tie behind the
#: head, combed flat and converging on its way up, not a clipper cut: the prior against
#: hidden hair is off as for a knot seen.  The ratio alone was the rule first (at 3.1,
#: set on renders of the tuning set, master seed 1, and of buns, ties, clipper cuts and
#: buzz cuts of master seeds 5-8 at 3,500-8,000 strands, given trimap and camera: hair
#: drawn to a tie with no knot on the outline 3.2-6.2, clipper cuts 1.8-3.0, buzz cuts
#: 1.5-2.3).  With the floor ``scalp._MIN_UNCOVERED`` its margin was thin both ways:
#: on the caps the pre-step calls buzz with no knot on the outline, at 6,000 strands, of
#: master seeds 1 and 3-8 (given trimap and camera, and the automatic region with the
#: landmark camera; 108 readings), hair drawn to a tie read 2.37-7.53, clipper and buzz
#: cuts 1.60-3.24 and receding crops combed back 0.66-3.44, so 4 decisions were wrong
#: (a tie at 2.84 taken for a cut, a clipper cut at 3.24 for a tie, a tie at 2.37, a
#: combed crop at 3.44).  The flow tells the cuts apart (:data:`GATHERED_FLOW`); the
#: ratio is left to tell the combed crops, whose flow reads like a tie's: their readings
#: under 2.45 and the ties' from 2.84 up (but for the one at 2.37) put the floor midway.
#: On those readings the two cues together are wrong on 2 (the tie at 2.37, the crop at
#: 3.44); no real photo of either was there to check them.
GATHERED_CONVERGENCE = 2.65
#: Least :func:`~struct2hair.scalp.hairline_flow` (how well the strands over the
#: forehead point to the top of the hair) of hair gathered to a tie, with
#: :data:`GATHERED_CONVERGENCE`.  On the readings named there, hair drawn to a tie read
#: 0.53-0.70 and receding crops combed back 0.63-0.76, while clipper and buzz cuts, whose
#: orientation map follows their shading across that direction, read 0.35-0.50: set
#: midway.  Read on the fitted method's map (Gabor filters at
#: ``fitted.ORIENTATION_WAVELENGTH``, refined); another filter or wavelength chosen in
#: the options reads on its own scale, not measured.  With too few oriented pixels to
#: read (None) the prior stays on.  The orientation incoherence over the cap had been
#: tried as the second cue before and overlapped (gathered 0.12-0.23, clipper
#: 0.18-0.36, buzz 0.16-0.24).
GATHERED_FLOW = 0.51
#: Where the outline shows a knot or a tail (:data:`KNOT_PROTRUSION_M`), the fitted
#: method's ranking reads the photo's flow only this many Gabor wavelengths inside the
#: hair region's outline (:func:`~struct2hair.retrieval.flow_support`): within about two
#: wavelengths the map reads the edge between hair and background, 20-43 deg from the
#: true strands where they meet the outline at an angle (tune set, master seed 1:
#: ponytails, buns, buzz cuts; 3-9 deg deeper in), which ordered the library's
#: ponytails by tie height the wrong way.  Everywhere it turned a crop into a buzz cut,
#: whose difference only the band showed; on a sleek cap's hair drawn to a tie
#: (:data:`GATHERED_FLOW`), whose thin region is mostly the band, it let a shaved head
#: win (docs/reconstruction.md).
KNOT_FLOW_MARGIN = 2.0


#: ``progress(stage, fraction)`` (:data:`struct2hair.progress.Progress`).
ProgressCallback = Progress


class PipelineOptions(BaseModel):
    """Options of a reconstruction (validated; JSON with ``model_dump_json``).

    Parameters
    ----------
    n_strands : int
        Strands of the output hairstyle, 1,000 to 100,000 (thesis: 10,000).
    seed : int
        Seed of every random choice (clustering, root sampling).
    face_index : int, optional
        Which face, counted from the largest (default the largest).
    n_strokes : int
        Sketch strokes, i.e. HSD strokes (thesis: 50).
    patch_size : int
        ``m``, roots claimed per strand and diffusion round (Fig. 5.4: 10, 25, 50).
    fringe_ratio, fringe_length : float
        Fringe region (fraction of the most frontal roots) and its length proportion
        (§5.3.1, Table 5.1); ``fringe_ratio = 0`` disables it.
    formats : list of str
        Output formats (``glb``, ``data``, ``hair``, ``obj``, ``usda``, ``usdc``).
    k_candidates : int
        CHS centres re-ranked exactly per stroke (§5.2 matching).
    orientation_method : str
        Filter of the orientation field (``gabor``, ``sobel``, ``dog``, ``steerable``).
    n_orientations : int
        Filter orientations (thesis: 32).
    refine_passes : int
        Confidence-weighted refinement passes of the orientation field (0-5).
    orientation_wavelength : float, optional
        Wavelength of the Gabor filter and of the refinement's envelopes, pixels of the
        working image; default the method's own:
        :data:`~struct2hair.fitted.ORIENTATION_WAVELENGTH` (4 px) for ``fitted``,
        :data:`~struct2hair.orientation.DEFAULT_WAVELENGTH` (8 px) for ``thesis``.  The
        fitted method's curl prior reads an unrefined Gabor map at
        :data:`~struct2hair.retrieval.CURL_WAVELENGTH` whatever this says.  The
        wavelengths used are recorded in ``hsd.meta["orientation"]``.
    scaled_orthographic : bool
        Project the fitted affine camera onto rotation + scale + translation (§5.1).
    hair_color : str, optional
        ``'#rrggbb'`` sRGB hair colour of the assets; default: estimated from the
        portrait (:func:`~struct2hair.hair_color.estimate_hair_color`).
    method : {"fitted", "thesis"}
        ``fitted`` (default): a retrieved library hairstyle deformed to the photo
        (:mod:`struct2hair.fitted`; ``n_strokes`` guides form its HSD); ``thesis``:
        sketch strokes lifted to an HSD and diffused (chapters 4-5).

    Examples
    --------
    >>> PipelineOptions(n_strands=2000).model_dump()["n_strands"]
    2000
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_strands: int = Field(10_000, ge=1_000, le=100_000)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    face_index: int | None = Field(None, ge=0, le=100)
    n_strokes: int = Field(50, ge=1, le=500)
    patch_size: int = Field(25, ge=1, le=1_000)
    fringe_ratio: float = Field(0.0, ge=0.0, lt=1.0)
    fringe_length: float = Field(0.4, ge=0.0, le=1.0)
    formats: list[str] = Field(default_factory=lambda: ["glb"], min_length=1, max_length=6)
    k_candidates: int = Field(128, ge=1, le=10_000)
    orientation_method: str = "gabor"
    n_orientations: int = Field(32, ge=4, le=180)
    refine_passes: int = Field(2, ge=0, le=5)
    orientation_wavelength: float | None = Field(None, ge=2.0, le=32.0)
    scaled_orthographic: bool = True
    hair_color: str | None = None

    @field_validator("hair_color")
    @classmethod
    def _hex_colour(cls, value: str | None) -> str | None:
        if value is None:
            return None
        from .formats.color import color_to_hex, parse_color

        try:
            return color_to_hex(parse_color(value, "hair_color"))
        except InputError as exc:
            raise ValueError(str(exc)) from None
    method: Literal["fitted", "thesis"] = "fitted"

    @field_validator("formats")
    @classmethod
    def _known_formats(cls, value: list[str]) -> list[str]:
        from .formats import FORMATS

        out = []
        for fmt in value:
            ext = "." + str(fmt).lower().lstrip(".")
            if ext not in FORMATS:
                raise ValueError(f"unknown output format {fmt!r}; expected one of "
                                 f"{', '.join(f[1:] for f in FORMATS)}")
            if ext[1:] not in out:
                out.append(ext[1:])
        return out

    @field_validator("orientation_method")
    @classmethod
    def _known_method(cls, value: str) -> str:
        if value not in ("gabor", "sobel", "dog", "steerable"):
            raise ValueError(f"unknown orientation method {value!r}; expected gabor, sobel, "
                             "dog or steerable")
        return value

    @classmethod
    def parse(cls, data: Any = None, **overrides) -> PipelineOptions:
        """Validate options from a dict / JSON / instance, raising :class:`InputError`."""
        try:
            if isinstance(data, PipelineOptions):
                return data.model_copy(update=overrides) if overrides else data
            if isinstance(data, (str, bytes)):
                base = cls.model_validate_json(data).model_dump()
            else:
                base = dict(data or {})
            base.update(overrides)
            return cls.model_validate(base)
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'options'}: {e['msg']}"
                                 for e in exc.errors())
            raise InputError(f"invalid pipeline options: {problems}") from None


@dataclass
class PipelineResult:
    """Everything a reconstruction produced.

    Attributes
    ----------
    strands : Strands
        The full-head hairstyle (3D, head frame, metres).
    hsd : HSD
        The hair shape descriptor it was diffused from.
    camera : AffineCamera
        The portrait's camera.
    sketch : Sketch
        The 2D hair sketch (strokes, traced and connected strands).
    timings : dict
        Seconds per stage (:data:`STAGES`) and ``total``.
    residual_px : float or None
        RMS landmark reprojection error of the camera, in pixels (None when the camera
        was given).
    warnings : list of str
        Things that went worse than expected but did not stop the run.
    landmarks : ndarray (68, 2) or None
        Detected landmarks, pixels.
    image : ndarray (H, W, 3)
        The portrait as loaded.
    region : HairRegion
        The hair region (alpha, mask, trimap).
    hair_color : str or None
        ``'#rrggbb'`` sRGB colour of the hair (estimated, or ``options.hair_color``).
    face : dict or None
        How the face was found (:meth:`~struct2hair.landmarks.FaceFinding.to_dict`:
        ``detector``, ``box``, ``roll_deg``, ``other_faces`` ...); None with a given camera.
    method : str
        ``"thesis"`` or ``"fitted"``.
    fitted : FittedResult or None
        The fitted method's retrieval winners, guides and clip report (None for the
        thesis method, whose ``sketch`` is then set; the fitted method has no sketch).
    """

    strands: Strands
    hsd: HSD
    camera: AffineCamera
    sketch: Any
    timings: dict[str, float]
    residual_px: float | None
    warnings: list[str] = field(default_factory=list)
    landmarks: np.ndarray | None = None
    image: np.ndarray | None = None
    region: Any = None
    face: dict | None = None
    hair_color: str | None = None
    method: str = "thesis"
    fitted: Any = None

    def summary(self) -> dict:
        """A JSON-serialisable digest (counts, timings, camera, warnings)."""
        return {"method": self.method,
                "n_strands": len(self.strands), "n_points": self.strands.n_points,
                "n_strokes": len(self.hsd), "camera": self.camera.to_dict(),
                "residual_px": self.residual_px,
                "timings": {k: round(v, 4) for k, v in self.timings.items()},
                "warnings": list(self.warnings), "face": self.face,
                "hair_color": self.hair_color}


class Pipeline:
    """Portrait-to-hairstyle reconstruction, reusable across portraits.

    Parameters
    ----------
    head : Head, optional
        The head the hair grows on (default :func:`~struct2hair.head.standard_head`).
    chs : CHSDatabase, optional
        The critical hair shape database (default
        :func:`~struct2hair.chs.default_chs_database`); its centres must live in the
        head's frame.
    options : PipelineOptions or dict, optional
        Default options of :meth:`run`.

    Examples
    --------
    >>> # result = Pipeline().run("portrait.jpg")
    >>> # write_strands("hair.glb", result.strands, head=Pipeline().head)
    """

    def __init__(self, head=None, chs=None, options: PipelineOptions | dict | None = None,
                 retrieval=None):
        self.options = PipelineOptions.parse(options)
        if head is None:
            from .head import standard_head

            head = standard_head()
        self.head = head
        self._chs = self.chs_alignment = None
        if chs is not None or self.options.method == "thesis":
            self._set_chs(chs)
        # The retrieval library of the fitted method (default: built on first use).
        self._retrieval = retrieval
        from .landmarks import load_models

        load_models()
        # The scalp centre is projected per portrait to orient traced strands.
        self._scalp_centre = np.asarray(head.roots, np.float64).mean(axis=0)

    def _set_chs(self, chs) -> None:
        if chs is None:
            from .chs import default_chs_database

            chs = default_chs_database(progress=False)
        if len(chs) == 0:
            from .errors import CHSError

            raise CHSError("the CHS database is empty: there is nothing to match the "
                           "sketch to", code="empty_chs")
        self._chs, self.chs_alignment = align_chs_to_head(chs, self.head)

    @property
    def chs(self):
        """The CHS database in the head's frame (the default one loaded on first use
        when the pipeline was made for the fitted method without one)."""
        if self._chs is None:
            self._set_chs(None)
        return self._chs

    @property
    def retrieval(self):
        """The retrieval library of the fitted method (built or loaded on first use)."""
        if self._retrieval is None:
            from .retrieval import default_retrieval_library

            self._retrieval = default_retrieval_library(self.head, progress=False)
        return self._retrieval

    def options_for(self, options: PipelineOptions | dict | None = None) -> PipelineOptions:
        """The options of one run: the pipeline's, replaced by a ``PipelineOptions`` or
        overridden field by field by a dict (validated, :class:`InputError`)."""
        if options is None:
            return self.options
        if isinstance(options, PipelineOptions):
            return options
        if not isinstance(options, dict):
            raise InputError(f"options must be a dict or PipelineOptions, got "
                             f"{type(options).__name__}")
        return PipelineOptions.parse(self.options.model_dump(), **options)

    def run(self, portrait, *, trimap=None, mask=None, camera=None,
            progress: ProgressCallback | None = None,
            options: PipelineOptions | dict | None = None) -> PipelineResult:
        """Reconstruct the hairstyle of one portrait.

        Parameters
        ----------
        portrait : path, bytes or ndarray (H, W, 3)
            The portrait.
        trimap, mask : path, bytes or ndarray, optional
            Hair trimap or hair mask of the portrait (at most one); default: automatic.
        camera : AffineCamera, dict or path, optional
            A known camera (JSON form accepted); skips landmark detection.
        progress : callable, optional
            ``progress(stage, fraction)`` as every stage starts and ends, ``fraction`` the
            estimated share of the whole run done (0 to 1).
        options : PipelineOptions or dict, optional
            Options of this run: a ``PipelineOptions`` replaces the pipeline's, a dict
            overrides some of them.

        Returns
        -------
        PipelineResult

        Raises
        ------
        ImageError, NoFaceError, NoHairError, CameraError, InputError
            From the stage that could not proceed.

        References
        ----------
        Thesis chapters 4 and 5 (Fig. 1.4, the Struct2Hair framework).
        """
        from . import orientation as orient
        from .diffusion import DiffusionOptions, diffuse_hairstyle
        from .image_io import load_mask, load_portrait, load_trimap
        from .landmarks import find_face
        from .lifting import CHSIndex, build_hsd
        from .sketch import extract_sketch

        opts = self.options_for(options)
        if trimap is not None and mask is not None:
            raise InputError("give a hair trimap or a hair mask, not both")
        given_camera = _parse_camera(camera)
        clock = _StageClock(progress, opts.method)
        warnings: list[str] = []

        with clock.stage("load"):
            image = load_portrait(portrait)
            height, width = image.shape[:2]
            trimap_arr = None if trimap is None else load_trimap(trimap, (height, width))
            mask_arr = None if mask is None else load_mask(mask, (height, width))

        landmarks = residual = face = frame = None
        with clock.stage("landmarks"):
            if given_camera is None:
                found = find_face(image, opts.face_index)
                landmarks, face = found.landmarks, found.to_dict()
                warnings.extend(_face_warnings(found, opts.face_index))
                # A phone-sized photo: the image stages work on a crop around the head
                # at a fixed resolution; the results are mapped back at the end.
                frame = _head_frame(found.box, (height, width))
                if frame is not None:
                    full = (image, landmarks)
                    image = frame.apply(image, "image")
                    trimap_arr = frame.apply(trimap_arr, "trimap")
                    mask_arr = frame.apply(mask_arr, "mask")
                    landmarks = frame.to_work(landmarks)
                    height, width = image.shape[:2]
        with clock.stage("camera"):
            if given_camera is None:
                cam, residual = camera_from_landmarks(
                    landmarks, self.head, scaled_orthographic=opts.scaled_orthographic,
                    image_size=(width, height))
                ocular = float(np.linalg.norm(landmarks[36] - landmarks[45]))
                if residual > _RESIDUAL_WARNING * ocular:
                    warnings.append(f"the head fits the face landmarks loosely (RMS "
                                    f"{residual:.1f} px for an eye span of {ocular:.0f} px): "
                                    "the pose may be off")
            else:
                cam = given_camera
                if cam.image_size is not None and tuple(cam.image_size) != (width, height):
                    raise CameraError(f"the camera is for a {cam.image_size[0]}x"
                                      f"{cam.image_size[1]} image but the portrait is "
                                      f"{width}x{height}")
                cam = AffineCamera(cam.P, (width, height))
            scalp_uv = cam.project(self._scalp_centre)[0]

        with clock.stage("hair_region"):
            from .hair_region import hair_region

            try:
                region = hair_region(image, trimap=trimap_arr, mask=mask_arr)
            except NoHairError as exc:
                # The automatic path finds no hair on a bald head: not an error; hair
                # hidden under headwear (a cap over thin side hair) stays no_hair, and so
                # does a person the segmentation lost (that is not a bald head either).
                if trimap_arr is not None or mask_arr is not None \
                        or exc.details.get("headwear_px") or exc.details.get("person_lost"):
                    raise
                region, no_hair = None, str(exc)
            if region is not None:
                warnings.extend(region.warnings)
                hair_color = _hair_color(image, region, opts.hair_color, warnings)
            else:
                hair_color = opts.hair_color
            # Pre-step of every reconstruction method: a bald head or a buzz cut is
            # reconstructed as what it is, not traced.  A camera fitted to the landmarks
            # puts the skull outline a few pixels off, which alone would make a buzz cut
            # look thicker than one: the outline may move that much.
            scalp = assess_scalp(None if region is None else region.mask, cam, self.head,
                                 headwear=None if region is None else region.headwear,
                                 camera_slack=LANDMARK_CAMERA_SLACK if given_camera is None
                                 else 0.0)
        # The fitted method's library holds buzz cuts, clipper cuts and bald-crowned
        # horseshoes as whole hairstyles: where the photo shows some hair, it retrieves
        # them (a crop's real lengths and flow, a horseshoe's hidden back) instead of
        # growing uniform short strands.  A front view cannot tell hair combed flat to a
        # tie hidden behind the head from a crop, so near-ties go to the hairstyle with
        # less hair the photo cannot see beyond the thickness it shows at the outline.
        # Where the outline shows a knot or a tail standing off beside or above the head,
        # or a sleek cap's strands converge from its hairline as hair drawn to a tie's do,
        # the hair gathered behind it is what the photo shows: no prior against it.
        retrieve_short = (scalp["kind"] != "hair" and opts.method == "fitted"
                          and region is not None)
        knot_seen = scalp["protrusion_m"] >= KNOT_PROTRUSION_M
        scalp["hairline_convergence"] = scalp["hairline_flow"] = None
        # The head's own landmarks through the camera, as the ranking uses them (and as
        # GATHERED_CONVERGENCE and GATHERED_FLOW were measured), whether the camera was
        # given or fitted.
        head_uv = cam.project(self.head.landmarks)
        sleek_cap = retrieve_short and scalp["kind"] == "buzz" and not knot_seen
        if sleek_cap:
            # A sleek cap: a clipper cut, or hair combed flat to a knot the front hides;
            # the strands converging from the hairline to the top tell the knot, with
            # their flow towards the top once the orientation map is there.
            convergence = hairline_convergence(image, region.mask, head_uv)
            scalp["hairline_convergence"] = (None if convergence is None
                                             else round(convergence, 3))
            sleek_cap = convergence is not None and convergence >= GATHERED_CONVERGENCE
        if scalp["kind"] != "hair" and not retrieve_short:
            result = self._short_hair_result(
                scalp, region, image, cam, opts, clock, warnings, residual, landmarks, face,
                hair_color, no_hair if region is None else None)
            return result if frame is None else frame.map_back(result, *full)
        hair = _region_mask(region, (height, width))
        try:
            # The face's size as the camera places the head (its landmarks through the
            # camera, fitted or given): the detected jaw contour, which the camera fit
            # leaves out as unreliable, made a thin horseshoe "too little hair" with the
            # landmark camera and a horseshoe with the true one.
            _require_visible_hair(hair, region, head_uv)
        except NoHairError:
            if not retrieve_short:
                raise
            # Too little hair to retrieve a hairstyle by: the short-hair pre-step's result.
            result = self._short_hair_result(
                scalp, region, image, cam, opts, clock, warnings, residual, landmarks, face,
                hair_color, None)
            return result if frame is None else frame.map_back(result, *full)
        # Hair thicker than the buzz threshold that still ends above the ears is a crop
        # as far as the photo goes: a knot or a tail behind the head would be free on
        # the silhouette (a bun's front is a cap).
        crop = (opts.method == "fitted" and scalp["kind"] == "hair" and not knot_seen
                and _ends_above_ears(hair, head_uv))

        with clock.stage("orientation"):
            lam = opts.orientation_wavelength
            if lam is None and opts.method == "fitted":
                from .fitted import ORIENTATION_WAVELENGTH

                lam = ORIENTATION_WAVELENGTH
            elif lam is None:
                lam = orient.DEFAULT_WAVELENGTH
            # The filter bank's own field, then its refinement: the fitted method's curl
            # prior reads the unrefined one (retrieval.CURL_INCOHERENCE), so it is kept
            # rather than filtered a second time where it has the wavelength the prior
            # was set at (retrieval.CURL_WAVELENGTH); at any other Gabor wavelength the
            # prior gets one more unrefined pass of its own (the other filters have no
            # wavelength: their unrefined field serves as it is).
            raw_fld = orient.orientation_map(image, hair, method=opts.orientation_method,
                                             n_orientations=opts.n_orientations,
                                             wavelength=lam, refine_passes=0)
            fld = orient.refine_orientation(raw_fld, opts.refine_passes, wavelength=lam)
            curl_fld, curl_lam = raw_fld, lam
            if opts.method == "fitted" and opts.orientation_method == "gabor":
                from .retrieval import CURL_WAVELENGTH

                curl_lam = CURL_WAVELENGTH
                if lam != CURL_WAVELENGTH:
                    curl_fld = orient.orientation_map(
                        image, hair, method=opts.orientation_method,
                        n_orientations=opts.n_orientations, wavelength=CURL_WAVELENGTH,
                        refine_passes=0)
            # The wavelengths actually filtered at (the options say None for "the
            # method's own").
            orientation_meta = {"method": opts.orientation_method, "wavelength": float(lam),
                                "curl_wavelength": (float(curl_lam) if opts.method == "fitted"
                                                    else None)}

        if sleek_cap:
            # Converging strands alone are also a clipper cut's foreshortened top; hair
            # drawn to a tie flows up to the top as well, a clipper cut's map follows
            # its shading across that way.
            flow = hairline_flow(fld.theta, fld.confidence, hair, head_uv)
            scalp["hairline_flow"] = None if flow is None else round(flow, 3)
            knot_seen = flow is not None and flow >= GATHERED_FLOW
        hidden_weight = (SHORT_HAIR_HIDDEN_WEIGHT if retrieve_short and not knot_seen
                         else CROP_HIDDEN_WEIGHT if crop else 0.0)
        hidden_layer_m = float(scalp["extent_m"])
        # Where the prior against hidden hair decides between caps, a buzz cut's flow
        # must not pick the crop combed flat; with a knot seen the flow stays.
        # The photo combs it instead, once retrieved (fitted.fit_hairstyle's comb).
        # Hair drawn to a knot the outline shows meets the outline at an angle, and
        # there the map reads the edge, not the strands (retrieval.flow_support): the
        # ranking reads its flow inside the band.  Not on a sleek cap, whose thin
        # region is mostly that band: its flow is what tells it from a shaved head.
        flow_margin_px = (KNOT_FLOW_MARGIN * float(lam)
                          if scalp["protrusion_m"] >= KNOT_PROTRUSION_M else 0.0)
        buzz_cap = scalp["kind"] == "buzz" and hidden_weight > 0
        orientation_weight = SHORT_HAIR_ORIENTATION_WEIGHT if buzz_cap else ORIENTATION_WEIGHT
        if opts.method == "fitted":
            from .fitted import fitted_pipeline_result

            if retrieve_short:
                warnings.append(f"{scalp['kind']}: short hair or a bald crown (crown "
                                f"{scalp['crown_coverage']:.0%} under hair, hair within "
                                f"{scalp['extent_m'] * 1000:.0f} mm of the skull); retrieved "
                                "from the library, " + (
                                    "keeping the knot or tail its outline or its hairline "
                                    "shows" if knot_seen
                                    else "preferring less hair the photo cannot see"))
            result = fitted_pipeline_result(self, opts, clock, image=image, region=region,
                                            hair=hair, field=fld, curl_field=curl_fld,
                                            camera=cam,
                                            landmarks=landmarks, residual=residual,
                                            warnings=warnings, hidden_weight=hidden_weight,
                                            hidden_layer_m=hidden_layer_m,
                                            orientation_weight=orientation_weight,
                                            comb=buzz_cap,
                                            flow_margin_px=flow_margin_px,
                                            curl_whole_region=(
                                                scalp["kind"] == "hair"
                                                and scalp["extent_m"] >= BUZZ_EXTENT_M))
            result.hsd.meta["scalp"] = scalp
            result.hsd.meta["orientation"] = orientation_meta
            result.hsd.meta["hidden_prior"] = {"weight": hidden_weight,
                                               "layer_m": hidden_layer_m,
                                               "orientation_weight": orientation_weight,
                                               "flow_margin_px": flow_margin_px}
            # What the face and region stages found belongs to every method's result.
            result.face, result.hair_color = face, hair_color
            result.hsd.meta.update(face=face, hair_color=hair_color)
            return result if frame is None else frame.map_back(result, *full)

        sketch_times: dict[str, float] = {}
        with clock.stage("tracing", end=False):
            sketch = extract_sketch(image, hair, fld, n_strokes=opts.n_strokes, seed=opts.seed,
                                    scalp_center_uv=scalp_uv, timings=sketch_times)
        # extract_sketch traces, connects and clusters in one call: split its time.
        clustering = float(sketch_times.get("clustering", 0.0))
        clock.split("tracing", "sketch", clustering)
        if len(sketch.strokes) < opts.n_strokes:
            warnings.append(f"only {len(sketch.strokes)} sketch strokes could be extracted "
                            f"({opts.n_strokes} requested)")

        with clock.stage("hsd"):
            index = CHSIndex(self.chs, cam)
            hsd = build_hsd(sketch.strokes, self.chs, cam, self.head, index=index,
                            k_candidates=opts.k_candidates)
            dropped = hsd.meta.get("dropped_strokes") or []
            if dropped:
                far_px = sum(d["distance"] > d["limit_px"] for d in dropped)
                warnings.append(f"{len(dropped)} of {len(sketch.strokes)} sketch strokes were "
                                f"left out of the HSD as they match no critical hair shape "
                                f"({far_px} lie more than {dropped[0]['limit_px']:.0f} px, "
                                f"{hsd.meta['max_match_ratio']:g}x the median match, from "
                                f"the closest; {len(dropped) - far_px} are over "
                                f"{hsd.meta['max_stretch']:g}x longer than it): their depth "
                                "and length would be guesses")
            far = _poor_matches(hsd, cam)
            if far:
                warnings.append(f"{far} of {len(hsd)} sketch strokes have no close critical "
                                f"hair shape (eq. 3.3 distance above {_POOR_MATCH_M * 100:.0f} "
                                "cm in the image): their depth is a guess; a larger CHS "
                                "database would help")
            hsd.meta.update(options=opts.model_dump(), image_size=[width, height], face=face,
                            hair_color=hair_color, orientation=orientation_meta,
                            residual_px=residual,
                            chs_alignment=self.chs_alignment["method"])

        with clock.stage("diffusion"):
            dopts = DiffusionOptions(n_strands=opts.n_strands, patch_size=opts.patch_size,
                                     fringe_ratio=opts.fringe_ratio,
                                     fringe_length=opts.fringe_length, seed=opts.seed)
            strands = diffuse_hairstyle(hsd, self.head, dopts,
                                        progress=clock.sub_progress("diffusion"))
        clock.finish()
        result = PipelineResult(strands=strands, hsd=hsd, camera=cam, sketch=sketch,
                                timings=clock.timings, residual_px=residual, warnings=warnings,
                                landmarks=landmarks, image=image, region=region, face=face,
                                hair_color=hair_color)
        return result if frame is None else frame.map_back(result, *full)

    def _short_hair_result(self, scalp, region, image, cam, opts, clock, warnings, residual,
                           landmarks, face, hair_color, no_hair) -> PipelineResult:
        """A bald head's visible fringe (or nothing), or a buzz cut's uniform short strands."""
        from .sketch import Sketch

        height, width = image.shape[:2]
        mask = None if region is None else region.mask
        strands = short_hair_strands(self.head, cam, mask, kind=scalp["kind"],
                                     n_strands=opts.n_strands, seed=opts.seed)
        figures = (f"crown {scalp['crown_coverage']:.0%} under hair, hair within "
                   f"{scalp['extent_m'] * 1000:.0f} mm of the skull")
        if scalp["kind"] == "bald":
            what = f"{len(strands)} short strands of the fringe the photo shows" if len(
                strands) else "an empty hairstyle"
            warnings.append(f"bald: the head looks bald ({no_hair or figures}); "
                            f"reconstructed as {what}")
        else:
            warnings.append(f"buzz: a buzz cut or shaved head ({figures}); reconstructed as "
                            f"{len(strands)} uniform {BUZZ_LENGTH_M * 1000:.0f} mm strands")
        step = max(1, len(strands) // max(opts.n_strokes, 1))
        hsd = HSD(strands.subset(np.arange(0, len(strands), step)[:opts.n_strokes]),
                  meta={"options": opts.model_dump(), "image_size": [width, height],
                        "face": face, "hair_color": hair_color, "residual_px": residual,
                        "scalp": scalp,
                        # The fitted method never loads the CHS database.
                        "chs_alignment": (self.chs_alignment or {}).get("method")})
        for name in stages_for(opts.method):
            clock.timings.setdefault(name, 0.0)
        clock.finish()
        sketch = Sketch(strokes=Strands.empty(2), image_size=(width, height))
        # Both methods end here on a bald or shaved head; the result says which was asked
        # for (``hsd.meta["scalp"]`` says the short-hair route was taken).
        return PipelineResult(strands=strands, hsd=hsd, camera=cam, sketch=sketch,
                              timings=clock.timings, residual_px=residual, warnings=warnings,
                              landmarks=landmarks, image=image, region=region, face=face,
                              hair_color=hair_color, method=opts.method)


#: Long side (pixels) of the head crop the image stages of a large photo work on: above
#: it (a phone photo) the crop is shrunk to it, so that a 12-megapixel upload costs about
#: what a 1-megapixel one does.  Portraits whose crop is smaller are left as they are.
WORK_SIDE = 768
#: The crop around the face box, in face-box sides: beside it, above it and below it
#: (long hair falls to the shoulders and past them).
_CROP_SIDES, _CROP_ABOVE, _CROP_BELOW = 2.0, 1.6, 3.5


@dataclass
class _HeadFrame:
    """A crop ``[x0, x1) x [y0, y1)`` of the full image, scaled by ``scale``."""

    x0: int
    y0: int
    x1: int
    y1: int
    scale: float

    @property
    def size(self) -> tuple[int, int]:
        return (max(1, int(round((self.x1 - self.x0) * self.scale))),
                max(1, int(round((self.y1 - self.y0) * self.scale))))

    def to_work(self, uv) -> np.ndarray:
        return (np.asarray(uv, np.float64) - [self.x0, self.y0]) * self.scale

    def to_full(self, uv) -> np.ndarray:
        return np.asarray(uv, np.float64) / self.scale + [self.x0, self.y0]

    def apply(self, array, kind: str):
        """``array`` (image, trimap or mask of the full photo) cropped and resized."""
        import cv2

        if array is None:
            return None
        crop = np.ascontiguousarray(array[self.y0:self.y1, self.x0:self.x1])
        if crop.dtype == bool:
            crop = crop.astype(np.float32)
        interp = cv2.INTER_NEAREST if kind == "trimap" else cv2.INTER_AREA
        return cv2.resize(crop, self.size, interpolation=interp)

    def _paste(self, array, full_shape, interp):
        import cv2

        big = cv2.resize(np.ascontiguousarray(array), (self.x1 - self.x0, self.y1 - self.y0),
                         interpolation=interp)
        out = np.zeros(tuple(full_shape[:2]) + big.shape[2:], big.dtype)
        out[self.y0:self.y1, self.x0:self.x1] = big
        return out

    def map_back(self, result: PipelineResult, image, landmarks) -> PipelineResult:
        """The result in the full photo's pixels (camera, landmarks, region, sketch)."""
        from dataclasses import replace

        import cv2

        height, width = image.shape[:2]
        P = np.asarray(result.camera.P, np.float64) / self.scale
        P[:, 3] += [self.x0, self.y0]
        result.camera = AffineCamera(P, (width, height))
        result.image, result.landmarks = image, landmarks
        if result.residual_px is not None:
            result.residual_px = float(result.residual_px) / self.scale
        region = result.region
        if region is not None:
            alpha = self._paste(region.alpha.astype(np.float32), image.shape, cv2.INTER_LINEAR)
            headwear = region.headwear
            if headwear is not None:
                headwear = self._paste(headwear.astype(np.uint8), image.shape,
                                       cv2.INTER_NEAREST) > 0
            result.region = replace(region, alpha=alpha, mask=alpha >= 0.5,
                                    trimap=self._paste(region.trimap, image.shape,
                                                       cv2.INTER_NEAREST),
                                    headwear=headwear)
        sk = result.sketch
        for name in ("strokes", "traced", "connected"):
            strands = getattr(sk, name, None)
            if strands is not None and len(strands):
                setattr(sk, name, strands.with_points(
                    self.to_full(strands.points).astype(strands.points.dtype)))
        if getattr(sk, "scalp_center_uv", None) is not None:
            sk.scalp_center_uv = self.to_full(sk.scalp_center_uv)
        if sk is not None:
            sk.image_size = (width, height)
        result.hsd.meta.update(image_size=[width, height], residual_px=result.residual_px,
                               work_frame={"box": [self.x0, self.y0, self.x1, self.y1],
                                           "scale": round(self.scale, 6)})
        return result


def _head_frame(box, shape) -> _HeadFrame | None:
    """The crop of a large photo the image stages work on; None when the photo is small."""
    height, width = shape
    left, top, right, bottom = (float(v) for v in box)
    side = max(right - left, bottom - top, 1.0)
    cx = (left + right) / 2.0
    x0 = int(max(0, np.floor(cx - (0.5 + _CROP_SIDES) * side)))
    x1 = int(min(width, np.ceil(cx + (0.5 + _CROP_SIDES) * side)))
    y0 = int(max(0, np.floor(top - _CROP_ABOVE * side)))
    y1 = int(min(height, np.ceil(bottom + _CROP_BELOW * side)))
    long_side = max(x1 - x0, y1 - y0)
    if long_side <= WORK_SIDE:
        return None  # a portrait-sized photo: the whole image, as before
    return _HeadFrame(x0, y0, x1, y1, WORK_SIDE / long_side)


def reconstruct(portrait, *, head=None, chs=None, options=None, **kwargs) -> PipelineResult:
    """One-shot :meth:`Pipeline.run` (builds a :class:`Pipeline` first)."""
    return Pipeline(head=head, chs=chs, options=options).run(portrait, **kwargs)


def align_chs_to_head(chs, head) -> tuple[Any, dict]:
    """The CHS database in the frame of ``head`` (a similarity transform if needed).

    CHS centres are matched in the image after projection with the camera fitted to
    ``head``'s landmarks (§5.2), so they must live in that head's frame.  The default
    database grows on the standard head, whose frame differs from, e.g., the
    USC-HairSalon head (origin at the feet, 1.7 m below).  When the centres' roots are not
    on ``head``'s scalp (median distance to its nearest root above 1 cm), the database is
    mapped by the similarity (scale, rotation, translation; Umeyama's least squares) that
    takes the landmarks 17-67 of the head it was built on (the standard head, recorded in
    ``chs.meta["library"]["head"]``) onto ``head``'s; a database of unknown origin is
    mapped by matching the centroid and RMS radius of its roots to the scalp's.

    Parameters
    ----------
    chs : CHSDatabase
    head : Head

    Returns
    -------
    chs : CHSDatabase
        ``chs`` itself, or a transformed copy.
    alignment : dict
        ``{"method": "none" | "landmarks" | "roots", "scale", "offset_m", ...}``.

    References
    ----------
    Umeyama (1991), least-squares similarity between two point sets.
    """
    from dataclasses import replace

    from scipy.spatial import cKDTree

    roots = np.asarray(chs.roots, np.float64)
    scalp = np.asarray(head.roots, np.float64)
    offset = float(np.median(cKDTree(scalp).query(roots)[0])) if len(roots) else 0.0
    if offset <= 0.01:
        return chs, {"method": "none", "offset_m": offset}
    built_on = (chs.meta.get("library") or {}).get("head") if isinstance(chs.meta, dict) else None
    if built_on == "standard":
        from .camera import CAMERA_LANDMARKS
        from .head import standard_head

        source = np.asarray(standard_head().landmarks, np.float64)[CAMERA_LANDMARKS]
        target = np.asarray(head.landmarks, np.float64)[CAMERA_LANDMARKS]
        scale, rotation, shift = _umeyama(source, target)
        method = "landmarks"
    else:
        c_src, c_dst = roots.mean(axis=0), scalp.mean(axis=0)
        scale = float(np.sqrt(np.mean(np.sum((scalp - c_dst) ** 2, axis=1))
                              / np.mean(np.sum((roots - c_src) ** 2, axis=1))))
        rotation, shift = np.eye(3), c_dst - scale * c_src
        method = "roots"
    points = np.asarray(chs.points, np.float64) @ (scale * rotation).T + shift
    aligned = replace(chs, points=points.astype(np.float32),
                      roots=(roots @ (scale * rotation).T + shift).astype(np.float32),
                      lengths=np.asarray(chs.lengths) * scale, _version=None)
    return aligned, {"method": method, "offset_m": offset, "scale": scale,
                     "rotation": rotation.tolist(), "translation": shift.tolist()}


def _umeyama(source: np.ndarray, target: np.ndarray):
    """Least-squares ``s, R, t`` with ``target ≈ s R source + t`` (Umeyama 1991, eq. 40-42)."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    xs, xt = source - mu_s, target - mu_t
    u, sv, vt = np.linalg.svd(xt.T @ xs / len(source))
    sign = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rotation = u @ sign @ vt
    scale = float(np.trace(np.diag(sv) @ sign) / np.mean(np.sum(xs * xs, axis=1)))
    return scale, rotation, mu_t - scale * rotation @ mu_s


# ---------------------------------------------------------------------- helpers
def _parse_camera(camera) -> AffineCamera | None:
    if camera is None or isinstance(camera, AffineCamera):
        return camera
    if isinstance(camera, dict):
        return AffineCamera.from_dict(camera)
    if isinstance(camera, (str, bytes)) and str(camera).lstrip().startswith("{"):
        return AffineCamera.from_json(camera)
    try:
        from pathlib import Path

        return AffineCamera.load(Path(camera))
    except TypeError:
        raise CameraError(f"camera must be an AffineCamera, a dict or a JSON file, got "
                          f"{type(camera).__name__}") from None


def _hair_color(image, region, override: str | None, warnings: list) -> str | None:
    """The asset colour: the option, else the estimate from the confident hair pixels."""
    if override is not None:
        return override
    from .errors import NoHairError
    from .hair_color import estimate_hair_color

    try:
        return estimate_hair_color(image, region).hex
    except NoHairError as exc:
        warnings.append(f"hair colour not estimated ({exc}); the writers' default is used")
        return None


def _face_warnings(found, face_index) -> list[str]:
    """Say which face was used when there were several, and how it was found."""
    out = []
    if found.other_faces:
        which = "the largest" if face_index is None else f"face {face_index}"
        out.append(f"{len(found.other_faces) + 1} faces found; {which} was used, at "
                   f"{list(found.box)} (face_index picks another, counted from the largest)")
    if found.detector != "dlib" or found.landmarks_from != "dlib":
        out.append(f"the face was found by {found.detector} (landmarks from "
                   f"{found.landmarks_from}, roll {found.roll_deg:.0f} degrees)")
    return out


def _poor_matches(hsd: HSD, camera: AffineCamera) -> int:
    """Strokes whose eq. 3.3 match distance exceeds :data:`_POOR_MATCH_M` at head scale."""
    limit = _POOR_MATCH_M * camera.decompose()[1]
    return sum(1 for p in hsd.provenance if float(p.get("distance", 0.0)) > limit)


#: Below this share of the face's area (the hull of the head's 68 landmarks through the
#: camera, fitted or given, not of the detected ones) the hair region is
#: too small to reconstruct from: tracing finds no strand, retrieval has no silhouette. A
#: short haircut seen from the front covers well over a third of the face's area.
MIN_HAIR_FACE_RATIO = 0.03


def _require_visible_hair(hair: np.ndarray, region, landmarks) -> None:
    """Raise ``no_hair`` with the reason when the photo shows (almost) no hair to fit:
    less than :data:`MIN_HAIR_FACE_RATIO` of the face's area, the hull of ``landmarks``
    (the pipeline passes the head's 68 landmarks through the camera)."""
    import cv2

    count = int(hair.sum())
    hull = cv2.convexHull(np.asarray(landmarks, np.float32).reshape(-1, 1, 2))
    face_px = max(float(cv2.contourArea(hull)), 1.0)
    if count >= MIN_HAIR_FACE_RATIO * face_px:
        return
    headwear = getattr(region, "headwear", None)
    hidden = int(np.count_nonzero(headwear)) if headwear is not None else 0
    reason = (f"; {hidden} px were excluded as headwear, so the hair is hidden under it"
              if hidden > count else "")
    raise NoHairError(f"the hair region has only {count} px ({count / face_px:.1%} of the "
                      f"face's area), too little to reconstruct a hairstyle from{reason}",
                      details={"hair_px": count, "face_px": round(face_px),
                               "headwear_px": hidden})


def _ends_above_ears(hair: np.ndarray, landmarks) -> bool:
    """Whether the hair region ends above the middle of the ears (length class 0 of
    :func:`~struct2hair.retrieval.length_class`, the class retrieval filters by)."""
    from .retrieval import LENGTH_CLASSES, length_class

    return length_class(hair, landmarks) == LENGTH_CLASSES.index("above_ears")


def _region_mask(region, shape) -> np.ndarray:
    mask = getattr(region, "mask", region)
    mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise InputError(f"hair region of shape {mask.shape} does not fit the portrait "
                         f"{tuple(shape)}")
    from .masks import as_mask

    return as_mask(mask)


class _StageClock:
    """Times stages and reports ``progress(stage, overall_fraction)`` at start and end."""

    def __init__(self, progress: ProgressCallback | None, method: str = "thesis"):
        self.progress = progress
        self.timings: dict[str, float] = {}
        self._start = time.perf_counter()
        stages = stages_for(method)
        weights = _FITTED_WEIGHTS if method == "fitted" else _STAGE_WEIGHTS
        total = sum(weights[name] for name in stages)
        self._before = {}
        acc = 0.0
        for name in stages:
            self._before[name] = acc / total
            acc += weights[name]
        self._weight = {name: weights[name] / total for name in stages}

    def _report(self, stage: str, fraction: float) -> None:
        if self.progress is not None:
            self.progress(stage, float(min(max(fraction, 0.0), 1.0)))

    def stage(self, name: str, *, end: bool = True):
        clock = self

        class _Ctx:
            def __enter__(self):
                clock._report(name, clock._before[name])
                self.t0 = time.perf_counter()

            def __exit__(self, exc_type, exc, tb):
                clock.timings[name] = time.perf_counter() - self.t0
                if exc_type is None and end:
                    clock._report(name, clock._before[name] + clock._weight[name])
                return False

        return _Ctx()

    def split(self, first: str, second: str, seconds_second: float) -> None:
        """Move ``seconds_second`` of ``first``'s time to ``second`` (one call did both)."""
        total = self.timings.get(first, 0.0)
        seconds_second = min(max(seconds_second, 0.0), total)
        self.timings[first] = total - seconds_second
        self.timings[second] = seconds_second
        self._report(first, self._before[first] + self._weight[first])
        self._report(second, self._before[second])
        self._report(second, self._before[second] + self._weight[second])

    def sub_progress(self, name: str) -> Progress:
        """``progress(stage, fraction)`` for a call inside stage ``name`` (reported as it)."""
        def report(stage: str, fraction: float) -> None:
            self._report(name, self._before[name] + self._weight[name] * float(fraction))

        return report

    def finish(self) -> None:
        self.timings["total"] = time.perf_counter() - self._start
