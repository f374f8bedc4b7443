"""Procedural hairstyle library: full-head strand hairstyles of many families.

The thesis builds its critical hair shape (CHS) database from the 343 USC-HairSalon
hairstyles (§3.1-3.2), which cannot ship with the project.  This module grows
equivalent hairstyles procedurally on any :class:`~struct2hair.head.Head`, so that the
CHS database, the evaluation set and the tests have real full-head strand models:
10,000 strands of 100 points (the USC-HairSalon layout) from the head's scalp roots.

A hairstyle is a family (``bob``, ``long_wavy``, ``tied_back``...) plus a parameter
dict drawn by :func:`sample_parameters`.  Every parameter acts as a smooth field over
the scalp (length, parting side, fringe region, wave phase), so that neighbouring
strands are similar, and all strands are grown at once:

1. **Comb direction** at each root: a flow vector (away from the parting, backwards,
   down, forwards for a fringe, towards the tie for a ponytail) projected onto the
   scalp's tangent plane, lifted off the scalp by ``lift``.
2. **Growth** (lockstep over an ``(n_strands, 3)`` array): each step the direction bends
   under gravity (curvature ``gravity``, per metre), the new points are pushed out of the
   head to a volume layer (strands from higher roots lie farther out, so they cover the
   lower ones) and out of a shoulder ellipsoid, and the direction is re-taken from the
   pushed points, so hair drapes over the head and the shoulders.
3. **Haircut**: strands end at their length field or where they first cross a cut
   surface (bob line, fringe line above the brows), then are resampled to ``n_points``
   equally spaced points.
4. **Wisps**: strands are pulled towards the strand of their wisp guide, more at the tip;
   a strand's pull is scaled down where it would drag it into the head, the shoulders
   or the face region (the last push would then make straight jumps across them).
5. **Waves and curls**: a sine (waves) or helix (curls) offset in a frame that turns
   round the head, ramped in from the root; a wisp's strands share its guide's offsets.
6. A last push keeps every point but the root outside the head.

Some families (library version 3) switch on more: a hairline region (``receding``,
``bald_sides``: only part of the scalp grows hair), a puffed ball the strand axes end on
(``afro``), a bun the gathered strands coil round (``bun``), and a torso below the
shoulders with friction on it (``very_long``).  All are off in the older families, which
grow the same strands as in version 2.

References
----------
W. Zhang, *Hairstyle Modelling Based on A Single Image*, §3.1.1 (USC-HairSalon: 343
hairstyles of ~10,000 strands of 100 points aligned to one head), §3.1.3 (``.data``),
§5.3.1 (a fringe region of 20 % of the scalp), §5.4.2 (short straight and long wavy
reference hairstyles).
"""

from __future__ import annotations

import functools
import json
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .errors import InputError
from .progress import Progress, as_progress, track_progress
from .strands import Strands
from .vectors import unitize

__all__ = [
    "FAMILIES",
    "FAMILY_DESCRIPTIONS",
    "LIBRARY_VERSION",
    "generate_hairstyle",
    "body_centre",
    "sample_parameters",
    "stratified_parameters",
    "build_library",
]

FAMILY_DESCRIPTIONS: dict[str, str] = {
    "buzz": "very short (1.5-3 cm), standing off the scalp",
    "short_straight": "short (5-10 cm), combed back and down, shorter at the sides",
    "side_part": "medium (10-20 cm), parted on one side and combed over",
    "bob": "chin-length cut along a straight line, centre or side parting",
    "shoulder_length": "straight, cut at the shoulders",
    "long_straight": "long (35-60 cm) straight hair falling over the back and shoulders",
    "long_wavy": "long hair with waves (amplitude 6-15 mm, period 4-8 cm)",
    "curly": "medium-long ringlets (radius 7-14 mm)",
    "tight_curls": "short dense tight curls standing off the head",
    "fringe": "bangs cut above the brows over a bob or longer hair",
    "tied_back": "gathered at the back of the head into a ponytail",
    "asymmetric": "deep side parting, one side much longer than the other",
    "afro": "rounded volume of tight kinky coils standing 3-18 cm off the scalp, short to big",
    "shaved": "uniform clipper cut, 6-12 mm everywhere",
    "bald_sides": "bald crown and front, a horseshoe of short hair at the sides and back",
    "receding": "short cut with the hairline receded at the temples and the front",
    "ponytail": "gathered high at the back of the head, a long tail hanging down",
    "bun": "gathered at the back of the head and coiled into a round knot",
    "very_long": "straight or softly waved, 50-75 cm, over the shoulders and down the back",
}
FAMILIES: tuple[str, ...] = tuple(FAMILY_DESCRIPTIONS)

#: Bumped whenever the same (family, seed) grows different strands, so that caches built
#: from the library (the default CHS database) are rebuilt.  4: the afro's ball
#: (``puff_radius``) from 11 cm instead of 17 cm, so short afros are in the library.
LIBRARY_VERSION = 4

_DOWN = np.array([0.0, -1.0, 0.0])
_MAX_STRANDS = 200_000
_MAX_POINTS = 1000
_MAX_TOTAL_POINTS = 20_000_000  # strands x growth steps: ~1 GB of float64 at most

#: Default value, and the allowed range, of every parameter.
_PARAMETER_RANGES: dict[str, tuple[float, float]] = {
    "length": (0.005, 1.2),            # longest strands, metres
    "length_variation": (0.0, 0.5),    # relative amplitude of the smooth length noise
    "side_length": (0.1, 2.0),         # length factor at the sides (ears) vs the top
    "back_length": (0.1, 2.0),         # length factor at the back vs the top
    "left_right": (-0.9, 0.9),         # +: the subject's left (+X) side longer
    "parting_x": (-0.06, 0.06),        # metres; the parting line's x
    "parting_strength": (0.0, 3.0),    # how strongly hair is combed away from it
    "comb_back": (0.0, 3.0),           # backwards component of the comb flow
    "comb_down": (0.0, 3.0),           # downwards component of the comb flow
    "lift": (0.0, 4.0),                # root elevation: normal weight at the root
    "volume": (0.0, 0.04),             # metres of offset of the outermost layer
    "gravity": (0.0, 80.0),            # curvature towards -Y, per metre
    "cut_height": (-1.0, 0.2),         # metres (head frame y) of the cut line; -1: none
    "cut_slope": (-1.0, 1.0),          # cut height change per metre towards +Z
    "fringe": (0.0, 0.4),              # fraction of scalp roots in the fringe region
    "fringe_height": (-0.05, 0.08),    # fringe cut height relative to the brows, metres
    "wave_amplitude": (0.0, 0.03),     # metres
    "wave_period": (0.01, 0.3),        # metres of arc length
    "curl_radius": (0.0, 0.03),        # metres
    "curl_period": (0.004, 0.2),       # metres of arc length per turn
    "clump": (0.0, 0.95),              # pull of a strand's tip towards its wisp guide
    "n_wisps": (4, 2000),              # number of wisp guides
    "ponytail": (0.0, 1.0),            # 1: gather at the tie point
    "tie_height": (-0.08, 0.1),        # metres above eye height of the ponytail tie
    "tail_length": (0.02, 0.6),        # metres of ponytail below the tie
    "noise_seed": (0, 2**31 - 1),      # seed of the smooth random fields
    "nape_length": (0.1, 2.0),         # length factor at the lowest roots vs the top
    "recession": (0.0, 0.08),          # metres the front hairline has receded (up)
    "temple_recession": (0.0, 0.06),   # metres more at the temples (the "M" shape)
    "crown_band": (0.0, 0.2),          # >0: bald top, hair only in a band this high
    "bun": (0.0, 1.0),                 # 1: the gathered tail coils into a knot
    "bun_radius": (0.015, 0.05),       # metres
    "torso": (0.0, 1.0),               # 1: a torso below the shoulders stops the hair
    "puff_radius": (0.0, 0.3),         # >0: axes radial, ending on a ball this big (m)
}
_INTEGER_PARAMETERS = {"n_wisps", "noise_seed"}

_DEFAULTS: dict[str, float] = {
    "length": 0.2, "length_variation": 0.08, "side_length": 1.0, "back_length": 1.0,
    "left_right": 0.0, "parting_x": 0.0, "parting_strength": 0.0, "comb_back": 1.0,
    "comb_down": 1.0, "lift": 0.3, "volume": 0.01, "gravity": 25.0, "cut_height": -1.0,
    "cut_slope": 0.0, "fringe": 0.0, "fringe_height": 0.012, "wave_amplitude": 0.0,
    "wave_period": 0.06, "curl_radius": 0.0, "curl_period": 0.03, "clump": 0.3,
    "n_wisps": 150, "ponytail": 0.0, "tie_height": 0.0, "tail_length": 0.25,
    "noise_seed": 0, "nape_length": 1.0, "recession": 0.0, "temple_recession": 0.0,
    "crown_band": 0.0, "bun": 0.0, "bun_radius": 0.03, "torso": 0.0, "puff_radius": 0.0,
}


# ====================================================================== parameters
def sample_parameters(family: str, rng: np.random.Generator | int, *,
                      quantiles=None) -> dict:
    """Random parameters of a hairstyle of ``family``.

    After the draws common to every family, the family's own are made in the order
    ``hairstyle_families.toml`` lists them (its header gives the forms of an entry).

    Parameters
    ----------
    family : str
        One of :data:`FAMILIES`.
    rng : numpy.random.Generator or int
        Random generator (or its seed).
    quantiles : sequence of float in [0, 1), optional
        Where each uniform draw falls in its range, in the order the draws are made
        (:func:`stratified_parameters` passes a row of a Latin hypercube); draws past
        its end, and every other kind of draw (the parting side, seeds, counts), come
        from ``rng``.  Default: every draw from ``rng``.

    Returns
    -------
    dict
        Every key of the parameter table (JSON-serialisable floats and ints), lengths
        and heights in metres in the head frame (relative to eye height).

    Examples
    --------
    >>> p = sample_parameters("bob", 0)
    >>> 0.0 < p["length"] < 1.2 and p["cut_height"] < 0
    True
    """
    _check_family(family)
    rng = np.random.default_rng(rng)
    return _draw_parameters(family, rng if quantiles is None else _QuantileDraws(rng, quantiles))


def _draw_parameters(family: str, rng) -> dict:
    """:func:`sample_parameters` with a generator (or :class:`_QuantileDraws`) given."""
    u = rng.uniform
    side = float(rng.choice([-1.0, 1.0]))
    p = dict(_DEFAULTS)
    p["noise_seed"] = int(rng.integers(0, 2**31 - 1))
    p["length_variation"] = u(0.04, 0.12)
    p["clump"] = u(0.2, 0.5)
    p["n_wisps"] = int(rng.integers(80, 250))
    for name, spec in _family_draws()[family].items():
        p[name] = _draw(spec, rng, side, p)
    return {k: (int(v) if k in _INTEGER_PARAMETERS else float(v)) for k, v in p.items()}


def stratified_parameters(family: str, count: int, seed: int) -> list[dict]:
    """``count`` parameter sets of ``family`` that cover every one of its ranges evenly.

    Independent draws leave gaps: 12 bun knots drawn at random between 0 and 8 cm above
    eye height may all sit below 6 cm, and a library holding nothing higher cannot
    match a knot seen above the crown.  Here the uniform draws of the ``count`` sets
    form a Latin hypercube (McKay et al. 1979): each range drawn from uniformly (the
    table's plain ranges, a ``sided`` entry's magnitude, a bun's turns) is cut into
    ``count`` equal strata and every stratum holds exactly one of the sets, so the
    value nearest any point of such a range is at most one stratum away.  The other
    draws are not stratified: the parting side, a ``one_of`` entry's choice (a fringe
    cut or none, a wave or none), seeds and counts come from ``seed + j`` as before.

    Parameters
    ----------
    family : str
        One of :data:`FAMILIES`.
    count : int
        Number of parameter sets, 1 or more.
    seed : int
        Seed of the hypercube; set ``j`` draws its other values (parting side, seeds,
        counts) from ``seed + j``.

    Returns
    -------
    list of dict
        ``count`` parameter dicts as :func:`sample_parameters` returns them.

    References
    ----------
    McKay et al. (1979), Latin hypercube sampling (``docs/REFERENCES.md``);
    :class:`scipy.stats.qmc.LatinHypercube`.

    Examples
    --------
    >>> sets = stratified_parameters("bun", 4, seed=7)
    >>> sorted(int(4 * p["tie_height"] / 0.08) for p in sets)  # one per quarter of [0, 8 cm]
    [0, 1, 2, 3]
    """
    from scipy.stats import qmc

    _check_family(family)
    count = int(count)
    if count < 1:
        raise InputError(f"count must be at least 1, got {count}")
    seed = int(seed)
    # The number of uniform draws a family makes is fixed by its table's entries.
    counter = _QuantileDraws(np.random.default_rng(seed), ())
    _draw_parameters(family, counter)
    cube = qmc.LatinHypercube(d=max(counter.uniform_draws, 1), rng=seed).random(count)
    return [sample_parameters(family, seed + j, quantiles=row) for j, row in enumerate(cube)]


class _QuantileDraws:
    """A generator whose uniform draws take given quantiles of their ranges, in order.

    Past the quantiles, and for every other kind of draw, the wrapped generator draws;
    ``uniform_draws`` counts the uniform draws made.
    """

    def __init__(self, rng: np.random.Generator, quantiles):
        self._rng = rng
        self._quantiles = [float(q) for q in quantiles]
        self.uniform_draws = 0

    def uniform(self, low: float = 0.0, high: float = 1.0) -> float:
        k = self.uniform_draws
        self.uniform_draws += 1
        if k < len(self._quantiles):
            return low + self._quantiles[k] * (high - low)
        return float(self._rng.uniform(low, high))

    def __getattr__(self, name):
        return getattr(self._rng, name)


@functools.cache
def _family_draws() -> dict[str, dict]:
    """Each family's parameter draws, in order, from ``hairstyle_families.toml``."""
    with open(Path(__file__).with_name("hairstyle_families.toml"), "rb") as f:
        table = tomllib.load(f)
    if set(table) != set(FAMILIES):
        raise RuntimeError(f"hairstyle_families.toml lists {sorted(table)}, not FAMILIES")
    unknown = {k for draws in table.values() for k in draws} - set(_DEFAULTS)
    if unknown:
        raise RuntimeError(f"hairstyle_families.toml has unknown parameters {sorted(unknown)}")
    return table


def _draw(spec, rng: np.random.Generator, side: float, drawn: dict):
    """One parameter's value from its entry in ``hairstyle_families.toml``.

    Parameters
    ----------
    spec : list, number or dict
        The entry (the file's header lists the forms).
    rng : numpy.random.Generator
        The hairstyle's generator (each form makes the same draws as it says, in order).
    side : float
        The parting side, +1 or -1.
    drawn : dict
        The parameters so far (what ``coiled`` and ``bun_turns`` build on).

    Returns
    -------
    float or int
    """
    if isinstance(spec, list):
        return rng.uniform(*spec)
    if not isinstance(spec, dict):
        return spec
    if "sided" in spec:
        return side * rng.uniform(*spec["sided"])
    if "opposite_side" in spec:
        return -side * rng.uniform(*spec["opposite_side"])
    if "count" in spec:
        return int(rng.integers(*spec["count"]))
    if "one_of" in spec:
        return float(rng.choice([_draw(s, rng, side, drawn) for s in spec["one_of"]]))
    if "coiled" in spec:
        radius, period = drawn["curl_radius"], drawn["curl_period"]
        return spec["coiled"] * float(np.sqrt(1 + (2 * np.pi * radius / period) ** 2))
    if "bun_turns" in spec:
        return min(2 * np.pi * drawn["bun_radius"] * rng.uniform(*spec["bun_turns"]),
                   spec["max"])
    raise RuntimeError(f"hairstyle_families.toml: unknown entry {spec!r}")


def _check_family(family) -> None:
    if family not in FAMILY_DESCRIPTIONS:
        raise InputError(f"unknown hairstyle family {family!r}; choose one of "
                         f"{', '.join(FAMILIES)}")


def _validated(params: dict) -> dict:
    out = {}
    for key, value in params.items():
        if key not in _PARAMETER_RANGES:
            raise InputError(f"unknown hairstyle parameter {key!r}; known: "
                             f"{', '.join(sorted(_PARAMETER_RANGES))}")
        lo, hi = _PARAMETER_RANGES[key]
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise InputError(f"hairstyle parameter {key} must be a number, got "
                             f"{value!r}") from None
        if not np.isfinite(number) or not lo <= number <= hi:
            raise InputError(f"hairstyle parameter {key}={value!r} is outside [{lo}, {hi}]")
        out[key] = int(round(number)) if key in _INTEGER_PARAMETERS else number
    return out


# ====================================================================== smooth fields
def _smooth_noise(directions: np.ndarray, seed: int, *, frequency: float = 3.0,
                  terms: int = 8) -> np.ndarray:
    """A smooth random field of unit variance over unit directions (random Fourier terms)."""
    rng = np.random.default_rng(seed)
    omega = rng.normal(size=(terms, 3)) * frequency / np.sqrt(3.0)
    phase = rng.uniform(0, 2 * np.pi, terms)
    return np.sqrt(2.0 / terms) * np.cos(directions @ omega.T + phase).sum(axis=1)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class _Frame:
    """Head-relative reference positions: works for the standard head and user heads."""

    def __init__(self, head):
        roots = np.asarray(head.roots, np.float64)
        lm = np.asarray(head.landmarks, np.float64)
        self.eye_y = float(lm[36:48, 1].mean())
        self.brow_y = float(lm[17:27, 1].mean())
        self.chin = lm[8]
        self.centre = np.array([float(lm[[0, 16], 0].mean()), self.eye_y,
                                float(0.5 * (roots[:, 2].min() + roots[:, 2].max()))])
        self.back_z = float(roots[:, 2].min())
        self.top_y = float(roots[:, 1].max())
        self.scale = float(np.ptp(roots[:, 0])) / 0.15  # 1 for an average head
        # Shoulders/torso: an ellipsoid whose top is ~11 cm below the chin.
        s = self.scale
        self.body_centre = self.chin + s * np.array([0.0, -0.25, -0.095])
        self.body_radii = s * np.array([0.20, 0.14, 0.115])
        # Very long hair also meets the torso: below the ellipsoid's equator the body
        # goes on as a vertical elliptic cylinder of the equator's radii.
        self.torso = False
        jaw = lm[2:15]
        self.face_half_width = float(0.5 * np.ptp(jaw[:, 0])) + 0.012 * s
        self.face_z = float(jaw[:, 2].min() - self.centre[2])
        top = self.brow_y - self.eye_y + 0.025 * s           # below the front hairline
        bottom = float(self.chin[1] - self.eye_y) - 0.015 * s
        self.face_mid = 0.5 * (top + bottom)
        self.face_half_height = 0.5 * (top - bottom)


def body_centre(head) -> np.ndarray:
    """Centre of the shoulder ellipsoid the library's long hair drapes over (metres,
    head frame): 25 cm below and 9.5 cm behind the chin on an average head, the middle
    of the shoulders between chest and back.  :class:`~struct2hair.retrieval.BodyOccluder`
    puts the photo's body plane through it."""
    return _Frame(head).body_centre.copy()


def _ellipsoid_distance(p, centre, radii):
    """Approximate signed distance to an ellipsoid (exact on its surface) and gradient."""
    q = (p - centre) / radii
    k0 = np.linalg.norm(q, axis=1)
    k1 = np.linalg.norm(q / radii, axis=1)
    d = k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)
    return d, unitize(q / radii)


def _body_distance(p, frame: _Frame):
    """Signed distance (approximate) to the shoulder ellipsoid, and with ``frame.torso``
    to its union with the torso cylinder below the equator; and the outward normal."""
    if not frame.torso:
        return _ellipsoid_distance(p, frame.body_centre, frame.body_radii)
    # Below the equator, the distance to the cylinder is the distance to the equator's
    # ellipse in the horizontal plane: query the point lifted to the equator's height.
    lifted = p.copy()
    lifted[:, 1] = np.maximum(lifted[:, 1], frame.body_centre[1])
    d, g = _ellipsoid_distance(lifted, frame.body_centre, frame.body_radii)
    return d, g


def _push_out_of_body(p, frame: _Frame, margin: float, return_normal: bool = False):
    normal = np.zeros_like(p) if return_normal else None
    top = frame.body_centre[1] + frame.body_radii[1] + margin
    near = np.flatnonzero(p[:, 1] < top)
    if near.size:
        d, g = _body_distance(p[near], frame)
        low = d < margin
        if low.any():
            p = p.copy()
            p[near[low]] += (margin - d[low])[:, None] * g[low]
            if return_normal:
                normal[near[low]] = g[low]
    return (p, normal) if return_normal else p


# ====================================================================== growth
def _comb_directions(roots, normals, params, frame: _Frame, fringe_mask, rel):
    """Unit comb direction of every root in its tangent plane (§ module docstring 1)."""
    x = roots[:, 0] - frame.centre[0]
    side = np.tanh((x - params["parting_x"]) / 0.006)
    flow = (params["parting_strength"] * side[:, None] * np.array([1.0, 0.0, 0.0])
            + params["comb_back"] * np.array([0.0, 0.0, -1.0])
            + params["comb_down"] * _DOWN)
    # At the front of the head, hair is combed away from the face unless it is fringe.
    front = _smoothstep((rel[:, 2] - 0.02) / 0.06)[:, None]
    flow = flow + front * (np.array([0.0, 0.1, -0.6]) * params["comb_back"]
                           + np.array([1.0, 0.0, 0.0]) * side[:, None])
    if params["ponytail"] > 0:
        tie = frame.tie_point
        flow = (1 - params["ponytail"]) * flow + params["ponytail"] * 3.0 * unitize(tie - roots)
    if fringe_mask.any():
        fringe_flow = np.array([0.0, -0.3, 1.0]) + 0.4 * side[:, None] * [1.0, 0, 0]
        flow = np.where(fringe_mask[:, None], fringe_flow, flow)
    tangent = flow - np.einsum("ij,ij->i", flow, normals)[:, None] * normals
    weak = np.linalg.norm(tangent, axis=1) < 1e-3
    if weak.any():  # flow along the normal: fall back to across the scalp
        across = np.cross(normals[weak], [0.0, 0.0, 1.0])
        across[np.linalg.norm(across, axis=1) < 1e-3] = [1.0, 0.0, 0.0]
        tangent[weak] = across
    return unitize(tangent)


def _fringe_mask(roots, frame: _Frame, ratio: float) -> np.ndarray:
    """The ``ratio`` of roots nearest the front hairline centre (thesis §5.3.1: 20 %)."""
    if ratio <= 0:
        return np.zeros(len(roots), bool)
    front = roots[:, 2] + 0.6 * (roots[:, 1] - frame.top_y)
    # Score: in front and near the midline.
    score = front - 0.5 * np.abs(roots[:, 0] - frame.centre[0])
    k = max(1, int(round(ratio * len(roots))))
    return score >= np.partition(score, len(score) - k)[len(score) - k]


def _root_region(head_roots, params, frame: _Frame) -> np.ndarray | None:
    """Which of the head's roots grow hair (``None``: all of them).

    Heights are arcs over the scalp up from the head's own hairline: at every azimuth
    round the vertical axis, the lowest root (by elevation seen from the head's centre,
    smoothed over neighbouring azimuths; an arc of 9 cm per radian), so the rule works
    on any head and keeps working over the top, where heights in y would saturate.
    A receding hairline (``recession`` at the front, more by ``temple_recession`` at
    the temples, ~30 degrees off the midline) drops the roots less than that far above it;
    a horseshoe (``crown_band`` > 0) keeps only the roots less than ``crown_band`` above
    it at the sides, 2.8 times that at the back and none at the front.
    """
    recede, temple, band = (params["recession"], params["temple_recession"],
                            params["crown_band"])
    if recede <= 0 and temple <= 0 and band <= 0:
        return None
    rel = (np.asarray(head_roots, np.float64) - frame.centre) / frame.scale
    azimuth = np.arctan2(rel[:, 0], rel[:, 2])  # 0 at the front, +-pi at the back
    bins = 36
    which = np.clip(((azimuth + np.pi) / (2 * np.pi) * bins).astype(int), 0, bins - 1)
    elevation = np.arctan2(rel[:, 1], np.hypot(rel[:, 0], rel[:, 2]))
    lowest = np.full(bins, np.nan)
    np.fmin.at(lowest, which, elevation)
    filled = np.isfinite(lowest)
    if not filled.any():
        return None
    centres = (np.arange(bins) + 0.5) / bins * 2 * np.pi - np.pi
    # Empty bins (a sparse root set) take their circular neighbours' value.
    lowest = np.interp(centres, centres[filled], lowest[filled], period=2 * np.pi)
    lowest = (np.roll(lowest, 1) + lowest + np.roll(lowest, -1)) / 3.0
    above = 0.09 * (elevation - lowest[which])
    keep = np.ones(len(rel), bool)
    front = np.cos(azimuth)
    if recede > 0 or temple > 0:
        at_front = _smoothstep((front - 0.2) / 0.6)
        at_temples = np.exp(-(((np.abs(azimuth) - 0.5) / 0.2) ** 2))  # ~30 degrees
        keep &= above >= recede * at_front + temple * at_temples
    if band > 0:
        # Round the back the hairline drops to the nape: the band is 2.8 times higher.
        width = band * (1 + 1.8 * _smoothstep(-front / 0.9)) * _smoothstep(
            (0.55 - front) / 0.45)
        keep &= (above < width) & (width > 1e-4)
    return keep


def _length_field(roots, params, frame: _Frame, rel):
    """Nominal strand lengths (metres): top/side/back profile times smooth noise."""
    direction = unitize(rel)
    side_w = _smoothstep((np.abs(rel[:, 0]) - 0.03) / 0.05) * _smoothstep(
        (0.06 - rel[:, 1]) / 0.06)
    back_w = _smoothstep((-rel[:, 2] - 0.02) / 0.06) * (1 - side_w)
    profile = ((1 - side_w - back_w) + side_w * params["side_length"]
               + back_w * params["back_length"])
    lr = params["left_right"]
    profile = profile * (1 + lr * np.tanh(rel[:, 0] / 0.03))
    if params["nape_length"] != 1.0:
        # Shorter (or longer) towards the lowest roots, smoothly from eye height down:
        # an afro rounds off at the nape and above the ears instead of hanging down.
        low = _smoothstep((0.04 - rel[:, 1]) / 0.1)
        profile = profile * (1 + (params["nape_length"] - 1) * low)
    noise = _smooth_noise(direction, params["noise_seed"])
    noise = np.clip(noise, -2.5, 2.5)
    return params["length"] * profile * np.maximum(1 + params["length_variation"] * noise, 0.3)


def _face_region_half_width(points, frame: _Frame, clearance: float = 0.0):
    """Half-width (x) of the region before the face at each point's height, and whether
    each point is inside it.

    The region is a super-ellipse (exponent 4) in (x, y) spanning the face's width (the
    jaw landmarks 2-14, plus ``clearance``) from the front hairline down to below the
    chin, in front of the jaw.
    """
    rel = points - frame.centre
    t = (rel[..., 1] - frame.face_mid) / frame.face_half_height
    half = (frame.face_half_width + clearance) * np.sqrt(np.sqrt(np.clip(1.0 - t**4, 0, 1)))
    inside = ((rel[..., 2] > frame.face_z) & (np.abs(t) < 1.0)
              & (np.abs(rel[..., 0]) < half))
    return half, inside


def _keep_off_face(points, frame: _Frame, active, clearance: float = 0.0, strand_of=None,
                   allow_up: bool = False):
    """Push points of the ``active`` strands out of the region before the face
    (:func:`_face_region_half_width`): hair falls beside the face, not over it.  A point
    moves onto the region's smooth boundary in x, so strands bend round it; with
    ``allow_up``, up over the forehead instead where that is shorter (under the flat top
    of the region a sideways move would be a jump of up to the face's half-width).
    Growth moves sideways only: it runs on from the moved point, and moving it up would
    make a strand that runs into the region there grow forwards along the top edge.

    ``strand_of`` (optional, the strand index of every point) sends all the inside
    points of a strand to one side, the side most of them are on: deciding per point
    would split a strand that crosses the midline to both sides of the face, a straight
    jump of the face's whole width.
    """
    half, inside = _face_region_half_width(points, frame, clearance)
    cand = np.flatnonzero(active & inside)
    if not cand.size:
        return points
    x = points[cand, 0] - frame.centre[0]
    side = np.where(x >= 0, 1.0, -1.0)
    if strand_of is not None:
        owner = np.asarray(strand_of)[cand]
        vote = np.bincount(owner, weights=x, minlength=int(owner.max()) + 1)
        side = np.where(vote[owner] >= 0, 1.0, -1.0)
    sideways = frame.centre[0] + side * half[cand] - points[cand, 0]
    rel_x = x / (frame.face_half_width + clearance)
    top = frame.centre[1] + frame.face_mid + frame.face_half_height * np.sqrt(np.sqrt(
        np.clip(1.0 - rel_x**4, 0, 1)))
    upwards = top - points[cand, 1]
    up = (upwards < np.abs(sideways)) & allow_up
    points = points.copy()
    points[cand[~up], 0] += sideways[~up]
    points[cand[up], 1] += upwards[up]
    return points


def _puff(roots, normals, params, frame: _Frame, rel):
    """Initial directions and axis lengths of a puffed-out hairstyle (an afro).

    The axes leave the scalp radially from a point 4 cm above and 2.5 cm behind the
    head's centre (tilted out along the scalp normal, so none grazes the scalp) and end
    where they reach a ball of ``puff_radius`` round that point, slightly flattened
    front to back and modulated by the smooth length noise: a rounded silhouette, not
    an offset of the scalp.
    """
    s = frame.scale
    centre = frame.centre + s * np.array([0.0, 0.04, -0.025])
    direction = unitize(unitize(roots - centre) + 0.5 * normals)
    radii = s * params["puff_radius"] * np.array([1.0, 1.0, 0.92])
    # Ray-ellipsoid intersection in the ellipsoid's unit-sphere coordinates.
    o = (roots - centre) / radii
    d = direction / radii
    a = np.einsum("ij,ij->i", d, d)
    b = np.einsum("ij,ij->i", o, d)
    c = np.einsum("ij,ij->i", o, o) - 1.0
    t = (-b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / a
    noise = np.clip(_smooth_noise(unitize(rel), params["noise_seed"] + 2), -2.5, 2.5)
    t = t * (1 + params["length_variation"] * noise)
    return direction, np.maximum(t, 0.01 * s)


def _grow(head, roots, normals, comb, lengths, params, frame: _Frame, layer, n_steps,
          face_free, initial=None):
    """Integrate all strands in lockstep; returns (n_strands, n_steps, 3) points.
    ``initial`` (optional) replaces the comb-and-lift start directions."""
    n = len(roots)
    step = lengths / (n_steps - 1)
    lift = params["lift"]
    direction = unitize(comb + lift * normals) if initial is None else initial
    gravity = params["gravity"]
    ramp_len = 0.025 * frame.scale
    volume = params["volume"] * frame.scale
    min_offset = 0.0015 * frame.scale
    tie_radius = 0.018 * frame.scale
    out = np.empty((n, n_steps, 3))
    out[:, 0] = roots
    p = roots.copy()
    arc = np.zeros(n)
    tied = np.zeros(n, bool)
    ponytail = params["ponytail"] > 0
    tail_radius = 0.015 * frame.scale
    # Waves and curls are added round the grown centre lines: keep those clear of the face.
    clearance = params["wave_amplitude"] + params["curl_radius"]
    for k in range(1, n_steps):
        # Near the root the scalp and the neighbours hold a strand up against gravity.
        bend = gravity * step * (0.6 + 0.4 * _smoothstep(arc / (0.03 * frame.scale)))
        if ponytail:
            to_tie = frame.tie_point - p
            dist = np.linalg.norm(to_tie, axis=1)
            tied |= dist < tie_radius
            pull = np.where(tied[:, None], 0.0, 4.0 * unitize(to_tie))
            # Below the tie, strands hang and gather round the tail's axis.
            axis_pull = frame.tie_point - p
            axis_pull[:, 1] = 0.0
            # Gather into a tail of about tail_radius, not onto its axis.
            spread = np.linalg.norm(axis_pull, axis=1, keepdims=True)
            axis_pull *= np.clip(1.0 - tail_radius / np.maximum(spread, 1e-9), 0.0, None)
            hang = np.where(tied[:, None], 40.0 * axis_pull + 3.0 * _DOWN, 0.0)
            direction = unitize(direction + step[:, None] * (40.0 * pull + 25.0 * hang))
            bend = np.where(tied, gravity * step, 0.2 * gravity * step)
        direction = unitize(direction + bend[:, None] * _DOWN)
        new = p + step[:, None] * direction
        arc += step
        offset = min_offset + volume * layer * _smoothstep(arc / ramp_len)
        if ponytail:
            offset = np.where(tied, min_offset, offset)
        new, head_normal = _push_out_with(head, new, offset)
        new, body_normal = _push_out_of_body(new, frame, 0.004 * frame.scale,
                                             return_normal=True)
        new = _keep_off_face(new, frame, face_free, clearance)
        # A strand that meets the scalp or the shoulders slides along them: drop the
        # inward part of its direction (the push itself only lifts the points).
        for normal in (head_normal, body_normal):
            inward = np.minimum(np.einsum("ij,ij->i", direction, normal), 0.0)
            direction = direction - inward[:, None] * normal
        if frame.torso:
            # Friction: hair lying on the shoulders slides off to the front or the back,
            # not out along them to the arms (the ellipsoid's slope would spread it into
            # a cape as wide as the shoulders).
            on_body = np.any(body_normal != 0.0, axis=1)
            direction[on_body, 0] *= 0.2
        direction = unitize(direction)
        out[:, k] = new
        p = new
    return out


def _coil_bun(grown, step, params, frame: _Frame, head):
    """Coil every strand, from where it reaches the tie, round the bun's centre.

    The bun is a ball of radius ``bun_radius`` resting on the back of the head at the
    tie: each strand leaves the tie on a circle round the ball's centre in the plane of
    its arrival direction (so it turns on smoothly, and neighbouring strands, arriving
    alike, wind together), the radius shrinking to half as it winds in.
    """
    tie = frame.tie_point
    radius = params["bun_radius"] * frame.scale
    normal = unitize(head.sdf_grid.query(tie[None])[1][0])
    centre = tie + radius * normal
    reached = np.linalg.norm(grown - tie, axis=2) < 0.018 * frame.scale
    reached[:, :2] = False
    rows = np.flatnonzero(reached.any(axis=1))
    if not rows.size:
        return grown
    grown = grown.copy()
    n_steps = grown.shape[1]
    start = np.argmax(reached[rows], axis=1)
    at = grown[rows, start]
    arrive = unitize(at - grown[rows, start - 1])
    a = at - centre
    r0 = np.linalg.norm(a, axis=1)
    a = unitize(a)
    b = arrive - np.einsum("ij,ij->i", arrive, a)[:, None] * a
    weak = np.linalg.norm(b, axis=1) < 1e-6
    b[weak] = np.cross(a[weak], [1.0, 0.0, 0.0])
    b = unitize(b)
    k = np.arange(n_steps)[None, :] - start[:, None]          # steps after the tie
    s = np.maximum(k, 0) * step[rows, None]
    total = np.maximum((n_steps - 1 - start) * step[rows], 1e-9)[:, None]
    r = r0[:, None] * (1.0 - 0.5 * s / total)
    # Arc length along a shrinking circle: the angle grows by ds / r.
    angle = np.cumsum(np.where(k > 0, step[rows, None] / np.maximum(r, 1e-6), 0.0), axis=1)
    coil = centre + r[..., None] * (np.cos(angle)[..., None] * a[:, None]
                                    + np.sin(angle)[..., None] * b[:, None])
    grown[rows] = np.where((k > 0)[..., None], coil, grown[rows])
    return grown


def _push_out_with(head, points, offset):
    """Push each point out of the head to its own offset (a per-point margin).

    Returns the points and, for the pushed ones, the outward unit normal (else 0).
    """
    grid = head.sdf_grid
    d = grid.query(points, gradient=False)[0]
    low = np.flatnonzero(d < offset)
    normal = np.zeros_like(points)
    if not low.size:
        return points, normal
    points = points.copy()
    for _ in range(2):  # a second projection corrects for the curvature of the scalp
        d, g = grid.query(points[low])
        g = unitize(g)
        points[low] += (offset[low] - d)[:, None] * g
    normal[low] = g
    return points, normal


# ====================================================================== haircut
def _cut_index(grown, params, frame: _Frame, fringe_mask, n_steps) -> np.ndarray:
    """Number of points each strand keeps after the haircut (at least 2)."""
    n = len(grown)
    seg = np.linalg.norm(np.diff(grown, axis=1), axis=2)
    arc = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, axis=1)], axis=1)
    keep = np.full(n, n_steps)
    min_len = 0.015 * frame.scale
    y = grown[..., 1] - frame.eye_y
    z = grown[..., 2] - frame.centre[2]
    if params["cut_height"] > -1.0:
        below = (y < params["cut_height"] * frame.scale + params["cut_slope"] * z) & (
            arc > min_len)
        below &= ~fringe_mask[:, None]
        keep = np.where(below.any(axis=1), np.argmax(below, axis=1) + 1, keep)
    if fringe_mask.any():
        fringe_line = (frame.brow_y - frame.eye_y) + params["fringe_height"] * frame.scale
        below = (y < fringe_line) & (arc > min_len) & fringe_mask[:, None]
        keep = np.where(below.any(axis=1), np.minimum(keep, np.argmax(below, axis=1) + 1),
                        keep)
    return np.maximum(keep, 2)


def _resample_prefix(points: np.ndarray, keep: np.ndarray, count: int) -> np.ndarray:
    """Resample the first ``keep[i]`` points of every strand to ``count`` points equally
    spaced in arc length (piecewise linear; the grown steps are short and smooth).
    All strands at once: one ``searchsorted`` over the strands laid end to end."""
    n, length, _ = points.shape
    seg = np.linalg.norm(np.diff(points, axis=1), axis=2)
    seg = np.where(np.arange(1, length)[None, :] < keep[:, None], seg, 0.0)
    arc = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, axis=1)], axis=1)
    total = arc[:, -1]
    target = np.linspace(0.0, 1.0, count)[None, :] * total[:, None]
    # Offset each strand's arc so that all strands share one increasing axis.
    shift = (np.cumsum(total + 1.0) - (total + 1.0))[:, None]
    flat = (arc + shift).ravel()
    j = np.searchsorted(flat, (target + shift).ravel(), side="right") - 1
    row = np.repeat(np.arange(n), count)
    j = np.clip(j - row * length, 0, (keep - 2)[row])
    a = arc[row, j]
    h = arc[row, j + 1] - a
    w = np.clip(np.where(h > 0, ((target.ravel()) - a) / np.where(h > 0, h, 1.0), 0.0), 0, 1)
    out = points[row, j] + w[:, None] * (points[row, j + 1] - points[row, j])
    return out.reshape(n, count, 3)


# ====================================================================== waves, curls, wisps
def _strand_frames(points: np.ndarray, frame: _Frame):
    """Unit tangent ``t`` and two normals ``u`` (around the head), ``v = t x u`` (outwards).

    ``u`` is perpendicular to the strand and to the direction from the head's centre
    (from its vertical axis below eye level), so it points around the head the same way
    for neighbouring strands: waves along ``u`` stay in the sheet of hair.
    """
    t = unitize(np.gradient(points, axis=1))
    radial = points - frame.centre
    below = radial[..., 1] < 0
    radial[..., 1] = np.where(below, 0.0, radial[..., 1])
    u = np.cross(radial, t)
    weak = np.linalg.norm(u, axis=-1) < 1e-6
    if weak.any():
        u[weak] = np.cross([1.0, 0.0, 0.0], t[weak])
    u = unitize(u)
    return t, u, np.cross(t, u)


def _add_waves_and_curls(points, normals, params, phase, frame: _Frame, wisp):
    """Add waves or curls; the members of a wisp share their guide's offsets, so a wisp
    waves (or forms a ringlet) as one."""
    amp = params["wave_amplitude"] * frame.scale
    radius = params["curl_radius"] * frame.scale
    if amp <= 0 and radius <= 0:
        return points
    guides, member_of = np.unique(wisp, return_inverse=True)
    offsets = _wave_offsets(points[guides], normals[guides], params, phase[guides], frame)
    return points + offsets[member_of]


def _wave_offsets(points, normals, params, phase, frame: _Frame):
    amp = params["wave_amplitude"] * frame.scale
    radius = params["curl_radius"] * frame.scale
    seg = np.linalg.norm(np.diff(points, axis=1), axis=2)
    arc = np.concatenate([np.zeros((len(points), 1)), np.cumsum(seg, axis=1)], axis=1)
    _, u, v = _strand_frames(points, frame)
    out = np.zeros_like(points)
    if amp > 0:
        # Waves keep their height across the sheet: the phase follows the height.
        ramp = _smoothstep(arc / (0.05 * frame.scale))
        angle = (2 * np.pi * (frame.eye_y - points[..., 1]) / (params["wave_period"]
                                                              * frame.scale)
                 + phase[:, None])
        out += (amp * ramp * np.sin(angle))[..., None] * u
    if radius > 0:
        ramp = _smoothstep(arc / (0.02 * frame.scale))
        angle = 2 * np.pi * arc / params["curl_period"] + phase[:, None]
        out += (radius * ramp)[..., None] * (np.cos(angle)[..., None] * u
                                             + np.sin(angle)[..., None] * v)
    return out


def _clump(points, roots, params, seed, groups, head, frame: _Frame, face_free,
           clearance: float = 0.0):
    """Pull every strand towards its wisp guide, more at the tip.

    A strand's guide is the nearest guide root of its own group (the same side of the
    parting, fringe or not), so no wisp straddles a parting.  The pull is a straight
    blend towards the guide, which can cut through the neck or the shoulders, or (for
    the ``face_free`` strands, whose grown centre lines keep clear of the face) into the
    region before the face; the final push out of the head would then move such points
    to the nearest surface, a jump across the neck or the face.  So a strand's pull is
    scaled down (1, 1/2, 1/4, 1/8, else 0; the whole strand alike, so it stays smooth)
    until no point of it goes more than 3 mm into the head or the shoulders, or into the
    region before the face.
    """
    n = len(points)
    n_wisps = int(min(params["n_wisps"], n))
    strength = params["clump"]
    if strength <= 0 or n_wisps < 1 or n < 2:
        return points, np.arange(n)
    from .head import farthest_point_order

    rng = np.random.default_rng(seed)
    guides = farthest_point_order(roots, n_wisps, start=int(rng.integers(n)))
    wisp = np.arange(n)
    for group in np.unique(groups):
        members = np.flatnonzero(groups == group)
        own = guides[groups[guides] == group]
        if own.size == 0:
            own = members[:1]
        wisp[members] = own[cKDTree(roots[own]).query(roots[members])[1]]
    t = np.linspace(0.0, 1.0, points.shape[1]) ** 0.8
    guide_pts = points[wisp] + (roots - roots[wisp])[:, None, :] * (1 - t)[None, :, None]
    towards = strength * t[None, :, None] * (guide_pts - points)
    too_deep = 0.003 * frame.scale
    scale = np.zeros(n)
    pending = np.arange(n)
    for factor in (1.0, 0.5, 0.25, 0.125):
        moved = points[pending] + factor * towards[pending]
        enters = (_face_region_half_width(moved, frame, clearance)[1].any(axis=1)
                  & face_free[pending])
        flat = moved[:, 1:].reshape(-1, 3)
        depth = np.minimum(
            head.sdf_grid.query(flat, gradient=False)[0],
            _body_distance(flat, frame)[0])
        enters |= (depth < -too_deep).reshape(len(pending), -1).any(axis=1)
        scale[pending[~enters]] = factor
        pending = pending[enters]
        if not pending.size:
            break
    return points + scale[:, None, None] * towards, wisp


# ====================================================================== public API
def generate_hairstyle(family: str, head, *, seed: int, n_strands: int | None = None,
                       params: dict | None = None, n_points: int = 100
                       ) -> tuple[Strands, dict]:
    """Grow a full-head hairstyle of ``family`` on ``head``.

    Parameters
    ----------
    family : str
        One of :data:`FAMILIES`.
    head : Head
        The head (its roots, normals, landmarks and signed distance).
    seed : int
        Seed of the parameters and of the wisps: the same seed gives the same strands.
    n_strands : int, optional
        Grow from this many evenly spread roots (a farthest-point subset of the head's
        roots, so small hairstyles still cover the scalp); default all roots.  Families
        with a receded or bald top grow ``min(n_strands, roots left)`` strands, spread
        evenly over their part of the scalp.
    params : dict, optional
        Parameters that replace the sampled ones (see :func:`sample_parameters`; lengths
        in metres); unknown keys or values out of range raise :class:`InputError`.
    n_points : int
        Points per strand, 2 to 1000 (USC-HairSalon uses 100).

    Returns
    -------
    strands : Strands
        ``n_strands`` strands of ``n_points`` points in the head frame, in metres; the
        first point of every strand is exactly its root; no point is inside the head.
    params : dict
        The parameters used (JSON-serialisable), with ``family`` and ``seed``.

    References
    ----------
    Thesis §3.1.1 (USC-HairSalon layout), §5.3.1 (fringe region of 20 % of the scalp).

    Examples
    --------
    >>> from struct2hair.head import standard_head
    >>> strands, p = generate_hairstyle("bob", standard_head(), seed=1, n_strands=200)
    >>> len(strands), int(strands.counts[0]), p["family"]
    (200, 100, 'bob')
    """
    _check_family(family)
    for attr in ("roots", "root_normals", "landmarks", "sdf_grid"):
        if not hasattr(head, attr):
            raise InputError(f"head must be a struct2hair.head.Head (missing {attr!r})")
    try:
        seed = int(seed)
    except (TypeError, ValueError):
        raise InputError(f"seed must be an integer, got {seed!r}") from None
    n_points = int(n_points)
    if not 2 <= n_points <= _MAX_POINTS:
        raise InputError(f"n_points must be between 2 and {_MAX_POINTS}, got {n_points}")
    n_head = len(head.roots)
    if n_strands is not None:
        n_strands = int(n_strands)
        if not 1 <= n_strands <= min(n_head, _MAX_STRANDS):
            raise InputError(f"n_strands must be between 1 and {n_head} (the head's roots), "
                             f"got {n_strands}")
    if params is not None and not isinstance(params, dict):
        raise InputError("params must be a dict of hairstyle parameters")
    rng = np.random.default_rng(seed)
    p = sample_parameters(family, rng)
    p.update(_validated(params or {}))
    frame = _Frame(head)
    frame.torso = p["torso"] > 0
    region = _root_region(head.roots, p, frame)
    if region is None:
        index = np.arange(n_head) if n_strands is None else np.sort(
            head.spread_root_indices(n_strands))
    else:
        from .head import farthest_point_order

        allowed = np.flatnonzero(region)
        if not allowed.size:
            raise InputError("the hairline parameters (recession, temple_recession, "
                             "crown_band) leave no root on this head's scalp")
        count = len(allowed) if n_strands is None else min(n_strands, len(allowed))
        index = np.sort(allowed[farthest_point_order(head.roots[allowed], count)])
    if len(index) * max(n_points, 100) > _MAX_TOTAL_POINTS:
        raise InputError(f"{len(index)} strands x {n_points} points is too many; at most "
                         f"{_MAX_TOTAL_POINTS:,} points per hairstyle")

    roots = np.asarray(head.roots, np.float64)[index]
    normals = unitize(np.asarray(head.root_normals, np.float64)[index])
    frame.tie_point = frame.centre + frame.scale * np.array(
        [0.0, p["tie_height"], 0.0]) + np.array([0.0, 0.0, frame.back_z - frame.centre[2]
                                                  - 0.012 * frame.scale])
    rel = (roots - frame.centre) / frame.scale
    fringe = _fringe_mask(roots, frame, p["fringe"])
    comb = _comb_directions(roots, normals, p, frame, fringe, rel)
    lengths = _length_field(roots, p, frame, rel) * frame.scale
    if p["ponytail"] > 0:
        lengths = 1.25 * np.linalg.norm(frame.tie_point - roots, axis=1) + p["tail_length"] * (
            1 + p["length_variation"] * _smooth_noise(unitize(rel), p["noise_seed"]))
    if p["curl_radius"] > 0:  # a helix of this radius and pitch is longer than its axis
        k = 2 * np.pi * p["curl_radius"] / p["curl_period"]
        lengths = lengths / np.sqrt(1 + k * k)
    initial = None
    if p["puff_radius"] > 0:
        initial, axis = _puff(roots, normals, p, frame, rel)
        lengths = np.minimum(lengths, axis)
    lengths = np.maximum(lengths, 0.004 * frame.scale)
    height = (roots[:, 1] - roots[:, 1].min()) / max(np.ptp(roots[:, 1]), 1e-9)
    layer = 0.25 + 0.75 * height
    n_steps = max(n_points, 100)
    grown = _grow(head, roots, normals, comb, lengths, p, frame, layer, n_steps, ~fringe,
                  initial)
    if p["bun"] > 0 and p["ponytail"] > 0:
        grown = _coil_bun(grown, lengths / (n_steps - 1), p, frame, head)

    keep = _cut_index(grown, p, frame, fringe, n_steps)
    pts = _resample_prefix(grown, keep, n_points)
    pts[:, 0] = roots

    groups = 2 * (roots[:, 0] - frame.centre[0] > p["parting_x"]) + fringe
    pts, wisp = _clump(pts, roots, p, seed, groups, head, frame, ~fringe,
                       p["wave_amplitude"] + p["curl_radius"])
    flat = _keep_off_face(pts.reshape(-1, 3), frame, np.repeat(~fringe, n_points),
                          p["wave_amplitude"] + p["curl_radius"],
                          strand_of=np.repeat(np.arange(len(pts)), n_points), allow_up=True)
    pts = flat.reshape(pts.shape)
    phase = 0.5 * np.pi * _smooth_noise(unitize(rel), p["noise_seed"] + 1, frequency=2.0)
    pts = _add_waves_and_curls(pts, normals, p, phase, frame, wisp)

    body = pts[:, 1:].reshape(-1, 3)
    body = _push_out_of_body(body, frame, 0.002 * frame.scale)
    body = head.push_outside(body, margin=0.001 * frame.scale)
    pts[:, 1:] = body.reshape(len(pts), n_points - 1, 3)
    pts[:, 0] = roots
    strands = Strands.from_array(pts.astype(np.float32))
    strands.points[strands.offsets[:-1]] = np.asarray(head.roots, np.float32)[index]
    p = {"family": family, "seed": seed, **p}
    return strands, p


def build_library(out_dir, *, count: int, seed: int, n_strands: int | None = None,
                  head=None, progress: Progress | bool | None = True,
                  n_points: int = 100) -> list[dict]:
    """Generate ``count`` hairstyles, families cycling, as ``.data`` files plus ``index.json``.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created).
    count : int
        Number of hairstyles, 1 to 100,000.
    seed : int
        Master seed; hairstyle ``i`` gets its own seed drawn from it.
    n_strands : int, optional
        Strands per hairstyle (default all the head's roots).
    head : Head, optional
        Default :func:`~struct2hair.head.standard_head`.
    progress : callable or bool
        ``progress("library", fraction)`` after each hairstyle (:mod:`struct2hair.progress`);
        ``True`` (default) for a tqdm bar, ``False`` for none.
    n_points : int
        Points per strand.

    Returns
    -------
    list of dict
        The index entries ``{id, family, seed, parameters, n_strands, file}`` (also in
        ``index.json``, with ``seconds`` per hairstyle).

    References
    ----------
    Thesis §3.1.1 (a library of full-head hairstyles on one head, 343 in USC-HairSalon),
    §3.1.3 (the ``.data`` layout).

    Examples
    --------
    >>> import tempfile
    >>> index = build_library(tempfile.mkdtemp(), count=2, seed=0, n_strands=50,
    ...                       progress=False)
    >>> [entry["family"] for entry in index]
    ['buzz', 'short_straight']
    """

    from .formats import write_data
    from .head import standard_head

    count = int(count)
    if not 1 <= count <= 100_000:
        raise InputError(f"count must be between 1 and 100000, got {count}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    head = head if head is not None else standard_head()
    seeds = np.random.default_rng(int(seed)).integers(0, 2**31 - 1, size=count)
    index = []
    report = as_progress(progress, "library")
    for i in track_progress(range(count), report, "library", count):
        family = FAMILIES[i % len(FAMILIES)]
        start = time.perf_counter()
        strands, params = generate_hairstyle(family, head, seed=int(seeds[i]),
                                             n_strands=n_strands, n_points=n_points)
        ident = f"{i:04d}_{family}"
        write_data(out / f"{ident}.data", strands)
        index.append({"id": ident, "family": family, "seed": int(seeds[i]),
                      "parameters": {k: v for k, v in params.items()
                                     if k not in ("family", "seed")},
                      "n_strands": strands.n_strands, "file": f"{ident}.data",
                      "seconds": round(time.perf_counter() - start, 3)})
    (out / "index.json").write_text(json.dumps(index, indent=1))
    return index
