"""Curls through the fitted method: the photo's curl evidence and the strands kept curled."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair import orientation as orient
from struct2hair.errors import InputError
from struct2hair.eval_set import load_eval_case, make_eval_set
from struct2hair.retrieval import CURL_INCOHERENCE, curled_probability, photo_curliness


def _tortuosity(strands, sigma_share: float = 0.06) -> float:
    """Mean ratio of a strand's arc length to that of its Gaussian-smoothed copy (σ a
    share of its points): 1 for a straight or gently bent strand, about √(1 + k²) for a
    helix of slope k = 2πr / period."""
    from scipy.ndimage import gaussian_filter1d

    out = []
    for i in range(len(strands)):
        p = strands.points[strands.offsets[i]:strands.offsets[i + 1]].astype(np.float64)
        smooth = gaussian_filter1d(p, sigma_share * len(p), axis=0, mode="nearest")
        arc = np.linalg.norm(np.diff(smooth, axis=0), axis=1).sum()
        if arc > 0.02:  # strands of 2 cm and more
            out.append(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() / arc)
    return float(np.mean(out))


@pytest.fixture(scope="module")
def curly_and_wavy(tmp_path_factory):
    """A curly (ringlets of 11 mm) and a long wavy held-out portrait, 512², master seed
    3 (a tuning seed), 1,200 strands each: (family, portrait, hair region, landmarks)."""
    from struct2hair.head import standard_head

    head = standard_head()
    folder = tmp_path_factory.mktemp("curls")
    index = make_eval_set(folder, count=2, seed=3, size=512, n_strands=1200, head=head,
                          families=("curly", "long_wavy"), progress=False)
    out = []
    for m in index:
        case = load_eval_case(folder / m["case"])
        out.append((m["family"], case.portrait, case.trimap >= 128,
                    case.camera.project(head.landmarks)))
    return out


def test_ringlets_read_as_curls_on_the_unrefined_map_only(curly_and_wavy):
    """The curl prior's evidence: on the unrefined, confidence-weighted orientation map
    a rendered curly portrait is incoherent nearly to ``CURL_INCOHERENCE[1]`` (curls
    all but sure; 1,200 strands leave gaps the full render fills) and a wavy one
    coherent below ``CURL_INCOHERENCE[0]``; the refined map, which
    carries a ringlet's front diagonal across it, reads the same ringlets as straight
    (why curly portraits used to retrieve straight hair)."""
    lo = CURL_INCOHERENCE[0]
    for family, portrait, hair, lm in curly_and_wavy:
        raw = orient.orientation_map(portrait, hair, refine_passes=0)
        refined = orient.orientation_map(portrait, hair, refine_passes=2)
        unrefined = photo_curliness(raw.theta, hair, lm, raw.confidence)
        if family == "curly":
            assert curled_probability(unrefined) > 0.8, unrefined
            assert photo_curliness(refined.theta, hair, lm, refined.confidence) < lo
        else:
            assert unrefined < lo, unrefined
            assert curled_probability(unrefined) == 0.0
    with pytest.raises(InputError, match="confidence"):
        photo_curliness(raw.theta, hair, lm, raw.confidence[:10])


def test_densified_strands_keep_the_curls_of_their_guides(diffusion_head):
    """Densification (blend of the nearest guides) and the kink relaxation keep a curly
    library hairstyle's helices: the strands' tortuosity stays within 5 % of the
    guides' and far above straight hair's."""
    from struct2hair.fitted import densify_from_guides, relax_kinks
    from struct2hair.library import generate_hairstyle

    guides = generate_hairstyle("curly", diffusion_head, seed=3, n_strands=300,
                                n_points=100)[0]
    straight = generate_hairstyle("long_straight", diffusion_head, seed=3, n_strands=300,
                                  n_points=100)[0]
    roots = diffusion_head.roots[np.random.default_rng(0).choice(
        len(diffusion_head.roots), 400, replace=False)]
    dense = relax_kinks(densify_from_guides(guides, diffusion_head, roots), diffusion_head)
    curled = _tortuosity(guides)
    assert curled > 1.3 and _tortuosity(straight) < 1.15
    assert _tortuosity(dense) == pytest.approx(curled, rel=0.05)


def _arc_lengths(strands) -> np.ndarray:
    return np.array([np.linalg.norm(np.diff(strands.points[strands.offsets[i]:
                                                           strands.offsets[i + 1]], axis=0),
                                    axis=1).sum() for i in range(len(strands))])


def test_densified_afro_strands_keep_their_guides_coiled_length(diffusion_head):
    """Coils grown with their own phases average each other away in a blend of the
    nearest guides, and the strands come out short; with the detail (waves, curls) taken
    from the nearest guide and only the shape blended, each strand keeps about its
    guide's length.  The truth here: the library hairstyle's own strands at the roots,
    a big afro (a 20 cm ball: the longest coils, which a blend shortens most)."""
    from struct2hair.fitted import DETAIL_SIGMA, densify_from_guides
    from struct2hair.library import generate_hairstyle

    truth = generate_hairstyle("afro", diffusion_head, seed=11, n_strands=600, n_points=100,
                               params={"puff_radius": 0.2})[0]
    pick = np.random.default_rng(0).choice(len(truth), 150, replace=False)
    guides = truth.subset(pick)
    roots = truth.points[truth.offsets[:-1]]
    true = _arc_lengths(truth)
    blended = _arc_lengths(densify_from_guides(guides, diffusion_head, roots))
    kept = _arc_lengths(densify_from_guides(guides, diffusion_head, roots,
                                            detail_sigma=DETAIL_SIGMA))
    assert np.mean(blended) < 0.93 * np.mean(true)  # the coils averaged away
    assert np.mean(kept) == pytest.approx(np.mean(true), rel=0.03)
    assert np.mean(np.abs(kept - true)) < 0.4 * np.mean(np.abs(blended - true))
    # The curls themselves are kept, not only the length.
    assert _tortuosity(densify_from_guides(guides, diffusion_head, roots,
                                           detail_sigma=DETAIL_SIGMA)) == pytest.approx(
        _tortuosity(truth), rel=0.05)


def test_densify_detail_comes_from_the_nearest_guide(diffusion_head):
    """Two guides waved in opposite phase: the plain blend at a root between them (nearer
    the first) keeps a fraction of the wave; with the detail rule the strand waves as
    its nearest guide does, at its full amplitude, while the shape is still blended."""
    from struct2hair.fitted import densify_from_guides
    from struct2hair.strands import Strands

    top = diffusion_head.roots[np.argmax(diffusion_head.roots[:, 1])]
    t = np.linspace(0.0, 0.3, 100)
    wave = 0.01 * np.sin(2 * np.pi * t / 0.025)  # 1 cm waves of 2.5 cm, up and away
    guides = []
    for shift, sign, lean in ((0.0, 1.0, 0.0), (0.004, -1.0, 0.05)):
        pts = np.zeros((100, 3))
        pts[:, 0] = top[0] + shift + sign * wave + lean * t
        pts[:, 1] = top[1] + t
        pts[:, 2] = top[2]
        guides.append(pts)
    guides = Strands.from_array(np.array(guides, np.float32))
    root = top + np.array([0.001, 0.0, 0.0])  # a quarter of the way to the second
    plain = densify_from_guides(guides, diffusion_head, root[None], k=2).points
    kept = densify_from_guides(guides, diffusion_head, root[None], k=2,
                               detail_sigma=4.0).points

    def waves(points):  # the x offsets less their trend, as a wave of guide 0's phase
        x = points[:, 0] - points[0, 0]
        trend = np.polyval(np.polyfit(t, x, 1), t)
        return float(np.dot(x - trend, wave) / np.dot(wave, wave))

    assert waves(plain) < 0.7  # opposite phases cancel in the blend
    assert waves(kept) == pytest.approx(1.0, abs=0.05)
    # The shape is still the blend's: the strand is not guide 0 moved to the root, it
    # leans part of the way towards the second guide (whose tip is 15 mm farther out).
    own = guides.points[:100, 0] - guides.points[0, 0]
    drift = (kept[:, 0] - kept[0, 0]) - own
    assert 0.001 < drift[-1] < 0.015


def _recording(monkeypatch, module, name: str, keyword: str) -> list:
    """Replace ``module.name`` by a wrapper that records each call's ``keyword``
    argument (None when not given) and calls the real function; the list of them."""
    seen, real = [], getattr(module, name)

    def spy(*args, **kwargs):
        seen.append(kwargs.get(keyword))
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, spy)
    return seen


@pytest.fixture(scope="module")
def three_family_library(diffusion_head):
    """A tiny retrieval library: one bob, one curly, one long_straight hairstyle."""
    from struct2hair.retrieval import build_retrieval_library

    return build_retrieval_library(diffusion_head, count=3, n_strands=100, n_points=16,
                                   families=("bob", "curly", "long_straight"), progress=False)


def test_fit_hairstyle_keeps_the_detail_of_textured_winners_only(diffusion_head,
                                                                 three_family_library,
                                                                 monkeypatch):
    """The detail rule is asked for exactly the winners with waves or curls."""
    import struct2hair.fitted as fitted
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import is_curled

    library = three_family_library
    camera = eval_camera(192)
    asked = _recording(monkeypatch, fitted, "densify_from_guides", "detail_sigma")
    for index in (0, 1):  # the bob's silhouette, the curly one's
        region = hair_region_mask(render_ground_truth(library.strands(index), camera.P, 192,
                                                      head=diffusion_head).mask)
        asked.clear()
        fit = fitted.fit_hairstyle(region, camera, diffusion_head, library, n_strands=200,
                                   n_guides=30)
        textured = {is_curled(library.entries[c["index"]]["params"])
                    or library.entries[c["index"]]["params"].get("wave_amplitude", 0) > 0
                    for c in fit.candidates}
        assert len(textured) == 1  # no blend across textures
        want = fitted.DETAIL_SIGMA if textured.pop() else None
        assert asked and set(asked) == {want}


def test_densify_detail_is_the_plain_blend_for_one_guide_and_checks_its_width(diffusion_head):
    """With a single guide shape and detail come from the same strand, so the detail
    rule reproduces the plain blend; a width that is not a positive number is refused."""
    from struct2hair.errors import InputError
    from struct2hair.fitted import densify_from_guides
    from struct2hair.library import generate_hairstyle

    guide = generate_hairstyle("curly", diffusion_head, seed=2, n_strands=40, n_points=100)[0]
    one = type(guide).from_array(guide.points.reshape(len(guide), 100, 3)[:1])
    roots = diffusion_head.roots[:20]
    plain = densify_from_guides(one, diffusion_head, roots, k=1)
    detail = densify_from_guides(one, diffusion_head, roots, k=1, detail_sigma=4.0)
    np.testing.assert_allclose(detail.points, plain.points, atol=1e-6)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="detail_sigma"):
            densify_from_guides(one, diffusion_head, roots, detail_sigma=bad)


def _rings(shape, period) -> np.ndarray:
    """Orientation of concentric rings round centres ``period`` px apart (curls)."""
    v, u = np.mgrid[:shape[0], :shape[1]].astype(np.float64)
    return (np.arctan2((v % period) - period / 2, (u % period) - period / 2)
            + np.pi / 2) % np.pi


def test_fit_hairstyle_records_the_curl_evidence_it_ranked_by(diffusion_head,
                                                              three_family_library,
                                                              monkeypatch):
    """``meta["curl"]`` holds the incoherence of ``curl_field`` (not of ``theta``) and
    the probability of curls it gives; without one, ``theta``'s."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.fitted import fit_hairstyle
    from struct2hair.render import render_ground_truth

    library = three_family_library
    camera = eval_camera(192)
    region = hair_region_mask(render_ground_truth(library.strands(1), camera.P, 192,
                                                  head=diffusion_head).mask)
    lm = camera.project(diffusion_head.landmarks)
    rings = _rings((192, 192), 0.12 * np.linalg.norm(lm[36] - lm[45]))
    straight = np.full((192, 192), np.pi / 2)
    import struct2hair.retrieval as retrieval

    ranked_by = _recording(monkeypatch, retrieval, "rank_hairstyles", "curl_probability")
    fits = {name: fit_hairstyle(region, camera, diffusion_head, library, theta=straight,
                                curl_field=field, n_strands=200, n_guides=30)
            for name, field in (("rings", (rings, None)), ("none", None))}
    # The ranking was charged by the curl field's measure, not the theta's own.
    assert ranked_by == [fits["rings"].meta["curl"]["probability"],
                         fits["none"].meta["curl"]["probability"]]
    assert fits["rings"].meta["curl"]["measured"] == "below_nose"
    assert fits["rings"].meta["curl"]["probability"] == 1.0
    assert fits["rings"].meta["curl"]["incoherence"] > CURL_INCOHERENCE[1]
    # Without a curl field the straight theta is measured: coherent, no charge.
    assert fits["none"].meta["curl"]["incoherence"] == pytest.approx(0.0, abs=1e-6)
    assert fits["none"].meta["curl"]["probability"] == 0.0
    assert fits["rings"].candidates[0]["family"] == "curly"


def test_short_curls_are_read_over_the_whole_region_only_when_asked(diffusion_head,
                                                                    three_family_library,
                                                                    monkeypatch):
    """Hair that ends above the nose leaves the curl prior nothing below it to read:
    by default no charge (``measured`` None); with ``curl_whole_region`` (the pipeline's
    hair thicker than a buzz cut) the whole region's incoherence is read against the
    higher ramp ``CURL_WHOLE_INCOHERENCE``: rings charge the straight candidates in
    full, a straight map charges nobody."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.fitted import fit_hairstyle
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import CURL_WHOLE_INCOHERENCE

    library = three_family_library
    camera = eval_camera(192)
    lm = camera.project(diffusion_head.landmarks)
    region = hair_region_mask(render_ground_truth(library.strands(1), camera.P, 192,
                                                  head=diffusion_head).mask)
    region[int(lm[30, 1]) - 2:] = False  # cut to a crop: nothing below the nose
    rings = _rings((192, 192), 0.12 * np.linalg.norm(lm[36] - lm[45]))
    straight = np.full((192, 192), np.pi / 2)
    import struct2hair.retrieval as retrieval

    ranked_by = _recording(monkeypatch, retrieval, "rank_hairstyles", "curl_probability")

    def fit(field, whole):
        return fit_hairstyle(region, camera, diffusion_head, library, theta=straight,
                             curl_field=(field, None), curl_whole_region=whole,
                             n_strands=200, n_guides=30).meta["curl"]

    off, on, calm = fit(rings, False), fit(rings, True), fit(straight, True)
    assert off == {"incoherence": None, "probability": 0.0, "measured": None}
    assert on["measured"] == "whole_region" and on["probability"] == 1.0
    assert on["incoherence"] > CURL_WHOLE_INCOHERENCE[1]
    assert calm["measured"] == "whole_region" and calm["probability"] == 0.0
    assert ranked_by == [0.0, 1.0, 0.0]
