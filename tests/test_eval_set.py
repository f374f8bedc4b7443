"""Held-out checks of the evaluation set: they must fire when a case leaks into the CHS
database, by name, by (family, seed) or by parameters."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.chs import build_chs_database, default_chs_database
from struct2hair.errors import InputError
from struct2hair.eval_set import (
    EVAL_SEED_BASE,
    check_held_out,
    eval_case_plan,
    leave_family_out,
)
from struct2hair.library import FAMILIES


@pytest.fixture(scope="module")
def tiny_default(tmp_path_factory):
    """The default database at seed 90 (sources ``fam_000`` grown from seed 900000, the
    seed of evaluation case 0) and at seed 0, tiny: one 40-strand hairstyle per family.

    ``default_chs_database`` now refuses seed 90 up front; the leaky one is built the way
    the unguarded code did, so that ``check_held_out`` is tested on a real leak."""
    from struct2hair.chs import _build_default

    folder = tmp_path_factory.mktemp("chs")
    kw = dict(per_family=1, n_strands=40, k=2, m=4, progress=False, jobs=1)
    leaky = _build_default(seed=90, **kw)
    return leaky, default_chs_database(folder, seed=0, **kw)


def test_plan_matches_the_rendered_set(tmp_path):
    from struct2hair.eval_set import make_eval_set

    index = make_eval_set(tmp_path, count=2, size=64, n_strands=30, progress=False)
    plan = eval_case_plan(2)
    for meta, planned in zip(index, plan, strict=True):
        assert (meta["family"], meta["seed"], meta["source"]) == (
            planned["family"], planned["seed"], planned["source"])
        assert meta["parameters"] == planned["parameters"]


def test_default_database_records_provenance(tiny_default):
    leaky, _ = tiny_default
    prov = leaky.meta["provenance"]
    assert set(prov) == set(leaky.sources.tolist())
    assert {p["family"] for p in prov.values()} == set(FAMILIES)
    assert prov[f"{FAMILIES[0]}_000"]["seed"] == EVAL_SEED_BASE


def test_check_fires_when_the_database_shares_a_seed_with_a_case(tiny_default):
    leaky, clean = tiny_default
    plan = eval_case_plan(len(FAMILIES) * 2)
    # Database source "buzz_000" (seed 900000) is evaluation case_000 under another name.
    with pytest.raises(InputError, match=f"seed {EVAL_SEED_BASE}"):
        check_held_out(leaky, plan)
    check_held_out(clean, plan)  # seeds 0..: held out, no error


def test_check_fires_on_same_parameters_and_same_name():
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    case = eval_case_plan(1)[0]
    strands, _ = generate_hairstyle(case["family"], standard_head(), seed=1, n_strands=30)
    copied = {k: v for k, v in case["parameters"].items() if k not in ("family", "seed")}
    db = build_chs_database([("mine", strands)], k=2, m=4, progress=False,
                            provenance={"mine": {"family": case["family"], "seed": 12345,
                                                 "parameters": copied}})
    with pytest.raises(InputError, match="same .* parameters"):
        check_held_out(db, [case])
    # Nudging one parameter makes it another hairstyle.
    other = dict(copied, length=copied["length"] * 1.01)
    db.meta["provenance"]["mine"]["parameters"] = other
    check_held_out(db, [case])
    named = build_chs_database([(case["source"], strands)], k=2, m=4, progress=False,
                               provenance={case["source"]: {"family": "bob", "seed": 1,
                                                            "parameters": {}}})
    with pytest.raises(InputError, match="same name"):
        check_held_out(named, [case["source"]])


def test_unknown_provenance_cannot_pass_silently():
    rng = np.random.default_rng(0)
    from struct2hair.strands import Strands

    roots = 0.09 * rng.normal(size=(20, 3))
    hair = Strands.from_list([r + np.outer(np.linspace(0, 0.1, 8), [0, -1, 0]) for r in roots])
    db = build_chs_database([("anon", hair)], k=2, m=4, progress=False)
    with pytest.raises(InputError, match="no recorded provenance"):
        check_held_out(db, eval_case_plan(2))
    check_held_out(db, eval_case_plan(2), allow_unknown=True)


def test_leave_family_out_drops_exactly_that_family(tiny_default):
    _, clean = tiny_default
    family = FAMILIES[3]
    rest = leave_family_out(clean, family)
    fams = {rest.meta["provenance"][s]["family"] for s in rest.sources.tolist()}
    assert fams == set(FAMILIES) - {family}
    assert len(rest) == len(clean) - len(clean.indices_of(f"{family}_000"))
    assert set(rest.meta["provenance"]) == set(rest.sources.tolist())


# ------------------------------------------------------------ real-portrait scoring
@pytest.fixture(scope="module")
def rendered_portrait():
    """A 128² portrait of a bob, its true strands, camera and exact hair region."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head = standard_head()
    strands, _ = generate_hairstyle("bob", head, seed=7, n_strands=1500)
    camera = eval_camera(128)
    image = render_strands(strands, camera.P, 128, head=head, background=(200, 210, 220),
                           seed=7)
    region = hair_region_mask(render_ground_truth(strands, camera.P, 128, head=head).mask)
    return head, strands, camera, image, region


def test_portrait_scores_truth_against_its_own_reference(rendered_portrait):
    from struct2hair.eval_set import score_portrait_2d, trimap_from_mask

    head, strands, camera, image, region = rendered_portrait
    # The exact region as a mask, in every encoding a user may hand in: perfect IoU.
    for ref in (region, region.astype(np.uint8), region.astype(np.uint8) * 250,
                region.astype(np.float32)):
        s = score_portrait_2d(image, ref, strands, camera, head=head)["2d"]
        assert s["iou"] == 1.0 and s["precision"] == s["recall"] == 1.0
    # As a trimap (sure hair eroded by 6 px, JPEG-ish 250 for hair): the matted band
    # counts as hair, so the truth scores close to 1, not the ~0.05 of the eroded core
    # at this size.
    tri = trimap_from_mask(region, band=6)
    tri[tri == 255] = 250
    s = score_portrait_2d(image, tri, strands, camera, head=head)["2d"]
    assert s["iou"] > 0.85 and s["recall"] > 0.85
    assert "hair_sale_deg" not in s  # no independent orientation reference by default
    with_flow = score_portrait_2d(image, tri, strands, camera, head=head, orientation=True)
    assert 0.0 < with_flow["2d"]["hair_sale_deg"] < 45.0


def test_portrait_score_failures_and_bad_references(rendered_portrait):
    from struct2hair.errors import ImageError, NoHairError
    from struct2hair.eval_set import score_portrait_2d
    from struct2hair.strands import Strands

    head, strands, camera, image, region = rendered_portrait
    empty = score_portrait_2d(image, region, Strands.empty(), camera, head=head,
                              orientation=True)["2d"]
    assert empty["iou"] == 0.0 and empty["hair_sale_deg"] == 90.0 and empty["recall"] == 0.0
    with pytest.raises(NoHairError, match="no pixel as hair"):
        score_portrait_2d(image, np.zeros(region.shape, bool), strands, camera, head=head)
    with pytest.raises(NoHairError):
        score_portrait_2d(image, np.full(region.shape, 128, np.uint8), strands, camera,
                          head=head, kind="trimap")
    with pytest.raises(ImageError, match="pixels"):
        score_portrait_2d(image, region[:64], strands, camera, head=head)


def test_portrait_score_hides_the_render_under_covered_pixels(rendered_portrait):
    """Headwear in front of the hair: against a reference that marks only the hair below
    a hat, the render's hair under the hat is spill until the hat's pixels are given as
    covered, and then the truth scores perfectly again; reference hair under covered
    pixels still counts, as a miss."""
    from struct2hair.errors import ImageError
    from struct2hair.eval_set import score_portrait_2d

    head, strands, camera, image, region = rendered_portrait
    rows = np.flatnonzero(region.any(axis=1))
    hat = np.zeros_like(region)
    hat[: rows[0] + (rows[-1] - rows[0]) // 3] = True
    below_hat = region & ~hat
    plain = score_portrait_2d(image, below_hat, strands, camera, head=head)["2d"]
    seen = score_portrait_2d(image, below_hat, strands, camera, head=head, covered=hat)["2d"]
    assert plain["precision"] < 0.9 and plain["recall"] == 1.0
    assert seen["iou"] == 1.0 and seen["precision"] == seen["recall"] == 1.0
    # The whole region as the reference: its hair under the hat is missed, not dropped.
    missed = score_portrait_2d(image, region, strands, camera, head=head, covered=hat)["2d"]
    assert missed["precision"] == 1.0
    assert missed["recall"] == pytest.approx(below_hat.sum() / region.sum())
    with pytest.raises(ImageError, match="covered pixels is 128x64"):
        score_portrait_2d(image, region, strands, camera, head=head, covered=hat[:64])


def test_trimap_keeps_sure_hair_in_a_piece_too_thin_for_its_band():
    """A horseshoe of stubble thinner than twice the band keeps its middle as sure hair
    (the seed-3 bald_sides renders had none and every method failed on them), while a
    thick piece is the plain erosion and a speck stays unknown."""
    import cv2

    from struct2hair.eval_set import trimap_from_mask

    mask = np.zeros((128, 128), np.uint8)
    mask[10:18, 10:110] = 1                       # 8 px band: the 6 px erosion empties it
    mask[40:100, 20:80] = 1                       # a thick piece
    mask[110:115, 110:115] = 1                    # a 25 px speck
    mask[105:120, 10:60] = 1                      # 15 px: the erosion leaves a line
    tri = trimap_from_mask(mask, band=6)
    band_rows = tri[10:18, 30:90]
    assert (band_rows[2:6] == 255).all() and (band_rows[[0, 1, 6, 7]] == 128).all()
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (13, 13))
    thick = np.zeros_like(mask)
    thick[40:100, 20:80] = 1
    np.testing.assert_array_equal(tri[30:110, 10:90] == 255,
                                  cv2.erode(thick, kernel)[30:110, 10:90] > 0)
    assert (tri[110:115, 110:115] == 128).all()
    strip = np.zeros_like(mask)
    strip[105:120, 10:60] = 1
    np.testing.assert_array_equal(tri[100:125, 5:65] == 255,
                                  cv2.erode(strip, kernel)[100:125, 5:65] > 0)
    assert ((tri == 128) | (tri == 255))[mask > 0].all()
