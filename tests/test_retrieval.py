"""Retrieval of a whole library hairstyle from a portrait's hair region."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.errors import InputError, NoHairError
from struct2hair.eval_set import EVAL_SEED_BASE, eval_camera, hair_region_mask
from struct2hair.render import render_ground_truth
from struct2hair.retrieval import (
    LENGTH_CLASSES,
    RETRIEVAL_SEED_BASE,
    RetrievalLibrary,
    build_retrieval_library,
    default_retrieval_library,
    hair_silhouette,
    length_class,
    project_points,
    rank_hairstyles,
    regenerate,
    unproject_points,
)

FAMILIES = ("buzz", "bob", "long_straight", "curly", "tied_back", "side_part")


@pytest.fixture(scope="module")
def small_library(diffusion_head):
    """Two hairstyles of six families, 150 strands of 16 points."""
    return build_retrieval_library(diffusion_head, count=12, n_strands=150, n_points=16,
                                   families=FAMILIES, progress=False)


def test_library_layout_and_seeds(small_library):
    from struct2hair.library import stratified_parameters

    lib = small_library
    assert lib.points.shape == (12, 150, 16, 3)
    assert [e["family"] for e in lib.entries[:6]] == list(FAMILIES)
    seeds = [e["seed"] for e in lib.entries]
    assert len(set(seeds)) == 12
    # Each family's hairstyles are its stratified parameter sets, in order.
    for fi, family in enumerate(FAMILIES):
        design = stratified_parameters(family, 2, seed=RETRIEVAL_SEED_BASE + 1000 * fi)
        assert [e["params"] for e in lib.entries[fi::6]] == design
    # Disjoint from the evaluation sets (and from the CHS database's small seeds).
    assert all(RETRIEVAL_SEED_BASE <= s < EVAL_SEED_BASE for s in seeds)


def test_retrieval_returns_the_source_of_its_own_render(small_library, diffusion_head):
    """Each hairstyle, rendered by the evaluation renderer (not the retrieval raster),
    is its own best match, under a turned camera too, but for pairs of one family that
    look alike from the front (two ponytails hidden behind the head): then the source
    is second, after its look-alike sibling."""
    exact = 0
    for yaw in (0.0, 12.0):
        camera = eval_camera(256, yaw_deg=yaw, pitch_deg=3.0)
        for i in range(len(small_library)):
            truth = render_ground_truth(small_library.strands(i), camera.P, 256,
                                        head=diffusion_head)
            ranked = rank_hairstyles(small_library, diffusion_head, camera,
                                     hair_region_mask(truth.mask), theta=truth.orientation)
            top = [c.index for c in ranked[:3]]
            exact += top[0] == i
            assert top[0] == i or (ranked[0].family == FAMILIES[i % 6] and top[1] == i), \
                (yaw, i, top)
    assert exact >= 20


def test_regenerate_reproduces_the_reduced_hairstyle(small_library, diffusion_head):
    ranked = rank_hairstyles(small_library, diffusion_head, eval_camera(256),
                             hair_region_mask(render_ground_truth(
                                 small_library.strands(3), eval_camera(256).P, 256,
                                 head=diffusion_head).mask))
    again = regenerate(ranked[0], diffusion_head, n_strands=150, n_points=16)
    assert np.allclose(again.points, small_library.strands(3).points, atol=1e-6)


def test_length_class_known_answers():
    lm = np.zeros((68, 2))
    lm[36:48, 1] = 100.0          # eyes
    lm[[1, 15], 1] = 120.0        # middle of the ears
    lm[[3, 13], 1] = 150.0        # ear lobes
    lm[[5, 11], 1] = 180.0        # jaw
    lm[8, 1] = 200.0              # chin; class 4 starts at 200 + 25
    expected = {110: 0, 130: 1, 170: 2, 210: 3, 260: 4}
    for lowest, cls in expected.items():
        mask = np.zeros((300, 100), bool)
        mask[20:lowest + 1, 30:70] = True
        mask[lowest + 40:lowest + 41, 50] = lowest + 41 < 300  # a stray pixel is ignored
        assert length_class(mask, lm) == cls, (lowest, LENGTH_CLASSES[cls])
    with pytest.raises(InputError):
        length_class(np.ones((4, 4), bool), np.zeros((5, 2)))


def test_projection_helpers_match_the_camera(rng):
    camera = eval_camera(300, yaw_deg=20, pitch_deg=-4)
    pts = rng.normal(scale=0.1, size=(50, 3))
    uv, depth = project_points(camera, pts)
    assert np.allclose(uv, camera.project(pts)) and np.allclose(depth, camera.depth(pts))
    assert np.allclose(unproject_points(camera, uv, depth), pts)


def test_silhouette_hides_hair_behind_the_head(diffusion_head, small_library):
    from struct2hair.retrieval import HeadOccluder

    camera = eval_camera(128)
    back = small_library.points[0].copy()
    back = back[back[:, 0, 2] < np.median(back[:, 0, 2])]  # strands rooted at the back
    shown = hair_silhouette(back, camera, (128, 128))
    hidden = hair_silhouette(back, camera, (128, 128),
                             occluder=HeadOccluder(diffusion_head, camera, (128, 128)))
    assert hidden.sum() < 0.5 * shown.sum()


def test_bad_input(small_library, diffusion_head):
    camera = eval_camera(64)
    with pytest.raises(NoHairError):
        rank_hairstyles(small_library, diffusion_head, camera, np.zeros((64, 64), bool))
    with pytest.raises(InputError, match="camera is for a 64x64"):
        rank_hairstyles(small_library, diffusion_head, camera, np.ones((32, 32), bool))
    with pytest.raises(InputError, match="another head"):
        other = RetrievalLibrary(small_library.points, small_library.entries,
                                 small_library.root_index, {"head": "0123"})
        rank_hairstyles(other, diffusion_head, camera, np.ones((64, 64), bool))


def test_default_library_is_cached(tmp_path, diffusion_head):
    first = default_retrieval_library(diffusion_head, cache_dir=tmp_path, count=3,
                                      progress=False)
    files = list(tmp_path.glob("retrieval_*.npz"))
    assert len(files) == 1
    again = default_retrieval_library(diffusion_head, cache_dir=tmp_path, count=3,
                                      progress=False)
    assert np.array_equal(first.points, again.points) and first.entries == again.entries
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a retrieval library"):
        RetrievalLibrary.load(tmp_path / "junk.npz")


def test_hidden_hair_prior_prefers_the_shorter_hidden_hairstyle(small_library, diffusion_head):
    """A ponytail hides far more hair behind the head than a buzz cut; with the prior
    on, a score gap of that much turns towards the buzz cut."""
    from struct2hair.retrieval import HeadOccluder, _hidden_length

    camera = eval_camera(128)
    occ = HeadOccluder(diffusion_head, camera, (128, 128))
    buzz, tied = FAMILIES.index("buzz"), FAMILIES.index("tied_back")
    hidden_buzz = _hidden_length(small_library.points[buzz], camera, occ)
    hidden_tied = _hidden_length(small_library.points[tied], camera, occ)
    assert hidden_tied > 3 * hidden_buzz
    region = hair_region_mask(render_ground_truth(small_library.strands(tied), camera.P, 128,
                                                  head=diffusion_head).mask)
    plain = {c.index: c.score for c in rank_hairstyles(small_library, diffusion_head, camera,
                                                       region, length_tolerance=9)}
    prior = {c.index: c.score for c in rank_hairstyles(small_library, diffusion_head, camera,
                                                       region, length_tolerance=9,
                                                       hidden_weight=0.05)}
    assert prior[tied] - plain[tied] > prior[buzz] - plain[buzz] + 0.02


def test_without_families_leaves_the_family_out(small_library):
    lib = small_library
    family = lib.entries[0]["family"]
    rest = lib.without_families(family)
    assert len(rest) == sum(e["family"] != family for e in lib.entries) < len(lib)
    assert all(e["family"] != family for e in rest.entries)
    kept = [i for i, e in enumerate(lib.entries) if e["family"] != family]
    np.testing.assert_array_equal(rest.points, lib.points[kept])
    with pytest.raises(InputError, match="leaves no hairstyle"):
        lib.without_families({e["family"] for e in lib.entries})


def test_hidden_prior_forgives_the_thickness_the_outline_shows(diffusion_head):
    """A 3 cm buzz cut seen from the front: charging every hidden segment sends it to
    a shorter clipper cut (all hair behind the head costs, so the shortest cut always
    wins); charging only the hidden hair farther from the scalp than the photo shows it
    standing at the outline keeps the buzz cut first, while a bun's knot, far beyond
    that layer, still costs more than any silhouette gap."""
    from struct2hair.library import generate_hairstyle
    from struct2hair.scalp import assess_scalp

    lib = build_retrieval_library(diffusion_head, count=6, n_strands=150, n_points=16,
                                  families=("buzz", "bun", "shaved"), progress=False)
    camera = eval_camera(256)
    buzz, _ = generate_hairstyle("buzz", diffusion_head, seed=6, n_strands=1000)
    region = hair_region_mask(render_ground_truth(buzz, camera.P, 256,
                                                  head=diffusion_head).mask)
    layer = assess_scalp(region, camera, diffusion_head)["extent_m"]
    assert 0.015 < layer < 0.03  # thicker than the scalp step's buzz threshold

    def ranked(**prior):
        return rank_hairstyles(lib, diffusion_head, camera, region, length_tolerance=9,
                               **prior)

    plain = {c.index: c.score for c in ranked()}
    every = ranked(hidden_weight=1.0)
    layered = ranked(hidden_weight=1.0, hidden_layer_m=layer)
    assert every[0].family == "shaved"
    assert layered[0].family == "buzz"
    assert "bun" not in {c.family for c in layered[:3]}  # nothing combined has a knot
    charge = {c.index: c.score - plain[c.index] for c in layered}
    # The buzz cut pays little (mostly the crown pixels its 150 strands leave uncovered).
    assert max(charge[i] for i in range(6) if lib.entries[i]["family"] == "buzz") < 0.1
    assert min(charge[i] for i in range(6) if lib.entries[i]["family"] == "bun") > 1.0
    with pytest.raises(InputError, match="hidden_layer_m"):
        ranked(hidden_weight=1.0, hidden_layer_m=-0.01)


def test_hidden_prior_charges_a_hairline_the_photo_does_not_show(diffusion_head):
    """With the prior on, a shorter hidden back must not buy a receded hairline: on a
    clipper cut with its full hairline, the most receded candidate is charged, beyond
    its hidden hair, more for the crown it leaves bare than any clipper cut; on a photo
    whose crown is bare itself nothing is charged for it."""
    from struct2hair.library import generate_hairstyle
    from struct2hair.retrieval import HeadOccluder, _hidden_length
    from struct2hair.scalp import assess_scalp

    lib = build_retrieval_library(diffusion_head, count=6, n_strands=150, n_points=16,
                                  families=("shaved", "receding"), progress=False)
    camera = eval_camera(256)
    occluder = HeadOccluder(diffusion_head, camera, (128, 128), 0.5)  # work_side 128

    def bare_charges(family):
        cut, _ = generate_hairstyle(family, diffusion_head, seed=3, n_strands=1000)
        region = hair_region_mask(render_ground_truth(cut, camera.P, 256,
                                                      head=diffusion_head).mask)
        layer = assess_scalp(region, camera, diffusion_head)["extent_m"]
        ranked = {}
        for weight in (0.0, 1.0):
            ranked[weight] = {c.index: c.score for c in rank_hairstyles(
                lib, diffusion_head, camera, region, length_tolerance=9, work_side=128,
                hidden_weight=weight, hidden_layer_m=layer)}
        return [ranked[1.0][i] - ranked[0.0][i] - _hidden_length(
            lib.points[i], camera, occluder, diffusion_head, layer) / 0.1
            for i in range(len(lib))]

    full = bare_charges("shaved")
    assert min(full) >= -1e-9
    recession = [e["params"]["recession"] + e["params"]["temple_recession"]
                 if e["family"] == "receding" else 0.0 for e in lib.entries]
    deepest = int(np.argmax(recession))
    shaved = [i for i, e in enumerate(lib.entries) if e["family"] == "shaved"]
    assert full[deepest] > max(full[i] for i in shaved) + 0.02
    assert max(bare_charges("bald_sides")) < 0.02


def _landmarks_for_curl_tests():
    """Eye corners 60 px apart at row 40, nose tip at row 80 (the rest unused)."""
    lm = np.zeros((68, 2))
    lm[36], lm[45], lm[30] = (70, 40), (130, 40), (100, 80)
    return lm


def _curl_field(shape, period):
    """Orientation of concentric rings round centres ``period`` px apart: a curl turns
    through every direction within one period."""
    v, u = np.mgrid[:shape[0], :shape[1]].astype(np.float64)
    du = (u % period) - period / 2
    dv = (v % period) - period / 2
    return (np.arctan2(dv, du) + np.pi / 2) % np.pi


def test_photo_curliness_tells_curls_from_straight_and_wavy_hair():
    from struct2hair.retrieval import (
        CURL_INCOHERENCE,
        CURL_WHOLE_INCOHERENCE,
        curled_probability,
        photo_curliness,
    )

    lm = _landmarks_for_curl_tests()
    shape = (240, 200)
    region = np.zeros(shape, bool)
    region[20:230, 20:180] = True
    v = np.mgrid[:shape[0], :shape[1]][0].astype(np.float64)
    straight = np.full(shape, 1.4)
    wavy = 1.4 + 0.3 * np.sin(2 * np.pi * v / 40.0)  # ±17° waves of 40 px
    curls = _curl_field(shape, 8.0)  # curls of 8 px, an eighth of the eye span
    assert photo_curliness(straight, region, lm) == pytest.approx(0.0, abs=1e-6)
    assert photo_curliness(wavy, region, lm) < CURL_INCOHERENCE[0]
    assert photo_curliness(curls, region, lm) > CURL_INCOHERENCE[1]
    # Only the hair below the nose counts: curls above it, straight hair below (the
    # window reaches a few pixels over the nose line).
    mixed = np.where(v < 80, curls, straight)
    assert photo_curliness(mixed, region, lm) < CURL_INCOHERENCE[0]
    # Hair ending above the nose: nothing to tell below it; over the whole region the
    # curls read as curls and straight hair as straight.
    short = region & (v < 80)
    assert np.isnan(photo_curliness(curls, short, lm))
    assert photo_curliness(curls, short, lm, below_nose=False) > CURL_WHOLE_INCOHERENCE[1]
    assert photo_curliness(straight, short, lm, below_nose=False) == pytest.approx(
        0.0, abs=1e-6)
    assert (photo_curliness(mixed, region, lm, below_nose=False)
            > photo_curliness(mixed, region, lm) + 0.2)  # measured 0.27 against 0.0x
    assert curled_probability(0.40) == 1.0 and curled_probability(0.40,
                                                                  CURL_WHOLE_INCOHERENCE) == 0.0
    assert curled_probability(float("nan"), CURL_WHOLE_INCOHERENCE) == 0.0
    with pytest.raises(InputError, match="landmarks_uv"):
        photo_curliness(straight, region, lm[:10])
    with pytest.raises(InputError, match="orientation map"):
        photo_curliness(straight[None], region, lm)


def test_curl_prior_charges_straight_candidates_for_curls_only(small_library,
                                                                diffusion_head):
    """The same region with a curled and with a straight orientation map: with curls
    every candidate that grows none pays the curl weight and the curly one nothing; a
    straight map charges nobody (a coherent map is no evidence against curls)."""
    from struct2hair.retrieval import CURL_WEIGHT, is_curled

    camera = eval_camera(256)
    curly = FAMILIES.index("curly")
    truth = render_ground_truth(small_library.strands(curly), camera.P, 256,
                                head=diffusion_head)
    region = hair_region_mask(truth.mask)
    ocular = np.linalg.norm(np.subtract(*camera.project(diffusion_head.landmarks)[[36, 45]]))
    fields = {"curled": _curl_field(region.shape, 0.12 * ocular),
              "straight": np.full(region.shape, np.pi / 2)}
    for name, theta in fields.items():
        scores = {}
        for weight in (0.0, CURL_WEIGHT):
            scores[weight] = {c.index: c.score for c in rank_hairstyles(
                small_library, diffusion_head, camera, region, theta=theta,
                length_tolerance=9, n_fine=len(small_library), curl_weight=weight)}
        for i, score in scores[CURL_WEIGHT].items():
            curled = is_curled(small_library.entries[i]["params"])
            expected = CURL_WEIGHT if name == "curled" and not curled else 0.0
            assert score - scores[0.0][i] == pytest.approx(expected, abs=1e-9), (name, i)
    assert not is_curled({"wave_amplitude": 0.01}) and is_curled({"curl_radius": 0.004})
    with pytest.raises(InputError, match="curl_weight"):
        rank_hairstyles(small_library, diffusion_head, camera, region, curl_weight=-1.0)
    # A probability decided already (fit_hairstyle's whole-region reading) overrides the
    # straight map's own measure: the straight candidates pay it in full.
    given = {c.index: c.score for c in rank_hairstyles(
        small_library, diffusion_head, camera, region, theta=fields["straight"],
        length_tolerance=9, n_fine=len(small_library), curl_probability=1.0)}
    for i, score in given.items():
        curled = is_curled(small_library.entries[i]["params"])
        assert score - scores[0.0][i] == pytest.approx(0.0 if curled else CURL_WEIGHT,
                                                       abs=1e-9)
    for bad in (float("nan"), -0.1, 1.5):
        with pytest.raises(InputError, match="curl_probability"):
            rank_hairstyles(small_library, diffusion_head, camera, region,
                            curl_probability=bad)
    from struct2hair.retrieval import curled_probability

    for ramp in ((0.5, 0.5), (0.6, 0.4), (0.3, float("nan"))):
        with pytest.raises(InputError, match="curl ramp"):
            curled_probability(0.45, ramp)


def test_occluder_hides_the_back_of_the_head_at_every_pixel_of_the_face():
    """At 512² the standard head's vertices lie ~2 px apart in the image: a pixel of the
    face that no front vertex lands on must still have the face's depth, not the depth
    of a back-of-skull vertex that lands there (a point just behind the skull, seen
    through the face, would otherwise count as in front of it)."""
    from struct2hair.head import standard_head
    from struct2hair.retrieval import HeadOccluder, project_points

    head = standard_head()
    camera = eval_camera(512, yaw_deg=-6.8, pitch_deg=4.9)
    occ = HeadOccluder(head, camera, (512, 512), 1.0)
    verts = np.asarray(head.vertices, np.float64)
    back = verts[verts[:, 2] < verts[:, 2].min() + 0.02]  # the back of the skull
    uv, depth = project_points(camera, back * 1.02)  # 2 % outside it
    face = (uv[:, 1] > 200) & (uv[:, 1] < 320)
    assert face.sum() > 100
    assert occ.hidden(uv[face], depth[face]).all()
    # Nothing in front of the face is hidden.
    front = verts[verts[:, 2] > verts[:, 2].max() - 0.02]
    uv, depth = project_points(camera, front + np.array([0.0, 0.0, 0.01]))
    assert not occ.hidden(uv, depth).any()


def test_a_part_scalp_hairstyle_fills_its_library_slot_on_a_head_with_few_roots(
        diffusion_head):
    """A horseshoe grows from about 40 % of a 1,000-root head: asked for 600 strands it
    has fewer, and the library repeats them instead of failing to stack them."""
    lib = build_retrieval_library(diffusion_head, count=2, n_strands=600, n_points=8,
                                  families=("bald_sides", "bob"), progress=False)
    assert lib.points.shape == (2, 600, 8, 3) and np.isfinite(lib.points).all()
    horseshoe_roots = np.unique(lib.points[0][:, 0], axis=0)
    assert 100 < len(horseshoe_roots) < 600
    assert len(np.unique(lib.points[1][:, 0], axis=0)) == 600


def test_flow_support_leaves_out_the_outline_band_and_keeps_a_thin_bands_middle():
    """Known answers: a disk of radius 25 px read more than 8 px inside is the disk of
    radius about 17; a band 7 px thick keeps its middle rows (the margin is capped at
    half its depth); no margin keeps the whole region."""
    import cv2

    from struct2hair.retrieval import flow_support

    yy, xx = np.mgrid[-30:31, -30:31]
    disk = np.hypot(yy, xx) <= 25
    kept = flow_support(disk, 8.0)
    depth = cv2.distanceTransform(disk.astype(np.uint8), cv2.DIST_L2, 3)
    assert kept.any() and (depth[kept] > 8.0).all() and (kept <= disk).all()
    assert 16.0 < np.hypot(yy, xx)[kept].max() < 18.0 and kept[30, 30]
    band = np.zeros((40, 60), bool)
    band[10:17] = True
    middle = flow_support(band, 8.0)
    assert middle.any() and middle[13, 10:50].all() and not middle[10].any()
    assert (flow_support(disk, 0.0) == disk).all()
    with pytest.raises(InputError, match="margin_px"):
        flow_support(disk, -1.0)


def test_flow_margin_keeps_the_outline_band_out_of_the_flow_term(small_library,
                                                                 diffusion_head):
    """A map that reads the outline's tangent in a band along it (an orientation filter
    seeing the edge between hair and background) moves the flow term of every candidate
    without the margin; with the margin the band is not read: the flow terms are those
    of the clean map to the last digit, and the source still ranks first."""
    import cv2

    camera = eval_camera(256)
    source = FAMILIES.index("tied_back")
    truth = render_ground_truth(small_library.strands(source), camera.P, 256,
                                head=diffusion_head)
    region = hair_region_mask(truth.mask)
    depth = cv2.distanceTransform(region.astype(np.uint8), cv2.DIST_L2, 3)
    gy, gx = np.gradient(depth)
    band = min(4.0, 0.4 * float(depth.max()))  # within the margin's cap
    edged = np.where(region & (depth <= band), np.arctan2(gx, -gy) % np.pi,
                     truth.orientation)  # the tangent: across the depth gradient

    def flow_terms(theta, margin):
        return {c.index: c.orientation_deg for c in rank_hairstyles(
            small_library, diffusion_head, camera, region, theta=theta,
            length_tolerance=9, n_fine=len(small_library), flow_margin_px=margin)}

    clean, corrupted = flow_terms(truth.orientation, 4.0), flow_terms(edged, 4.0)
    assert corrupted == clean
    assert flow_terms(edged, 0.0)[source] > flow_terms(truth.orientation, 0.0)[source] + 1.0
    ranked = rank_hairstyles(small_library, diffusion_head, camera, region, theta=edged,
                             length_tolerance=9, n_fine=len(small_library),
                             flow_margin_px=4.0)
    assert ranked[0].index == source
    with pytest.raises(InputError, match="flow_margin_px"):
        rank_hairstyles(small_library, diffusion_head, camera, region, flow_margin_px=-2.0)
