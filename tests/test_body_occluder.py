"""The body below the chin hides long hair hanging behind the shoulders, not hair in
front of the chest: in the ranking, the deformation's silhouette and the clip."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.errors import InputError
from struct2hair.eval_set import eval_camera
from struct2hair.fitted import clip_to_region, fit_hairstyle
from struct2hair.image_io import padding_bars
from struct2hair.library import _ellipsoid_distance, _Frame, body_centre, generate_hairstyle
from struct2hair.retrieval import (
    _TUCK_ABOVE_CHIN_M,
    _TUCK_BODY_MARGIN_M,
    _TUCK_SIDE_BLEND_M,
    BodyOccluder,
    HeadOccluder,
    _score,
    body_behind_hair,
    body_mask,
    build_retrieval_library,
    hair_silhouette,
    project_points,
    rank_hairstyles,
    tuck_behind_shoulders,
)
from struct2hair.strands import Strands

SIDE = 256


@pytest.fixture(scope="module")
def library(diffusion_head):
    """Two long straight and two chin-length side-parted hairstyles."""
    return build_retrieval_library(diffusion_head, count=4, n_strands=200, n_points=20,
                                   families=("long_straight", "side_part"), progress=False)


def _person(camera, head, shape):
    """A person's body drawn below the chin: shoulders as wide as the frame from a
    third of an eye span below the chin down, and the neck between."""
    chin = project_points(camera, head.landmarks[8:9])[0][0]
    rows = np.arange(shape[0])[:, None]
    cols = np.arange(shape[1])[None, :]
    eye = float(np.linalg.norm(np.subtract(*camera.project(head.landmarks[[36, 45]]))))
    shoulders = rows > chin[1] + 0.35 * eye
    neck = (rows > chin[1]) & (np.abs(cols - chin[0]) < 0.6 * eye)
    return shoulders | neck


def _drawn_body(camera, head, shape, region):
    """The body of :func:`_person` as the selfie segmentation gives it (the hair the
    photo shows in front of it included), through :func:`body_mask`."""
    person = (_person(camera, head, shape) | region).astype(np.float32)
    return body_mask(person, region, camera, head)


def _long_portrait(library, head, camera):
    """The region a long hairstyle swept behind the shoulders shows above a body."""
    long_i = next(i for i, e in enumerate(library.entries) if e["family"] == "long_straight")
    truth = tuck_behind_shoulders(library.points[long_i], head, "both")
    shape = (SIDE, SIDE)
    # The hair's own silhouette with the head hiding what is behind it, then the body
    # drawn and the hair it hides taken off the region.
    behind = _person(camera, head, shape)
    chin_row = project_points(camera, head.landmarks[8:9])[0][0, 1]
    behind &= np.arange(shape[0])[:, None] > chin_row
    region = hair_silhouette(truth, camera, shape,
                             occluder=HeadOccluder(head, camera, shape, body=behind))
    body = _drawn_body(camera, head, shape, region)
    return long_i, region, body


def test_body_occluder_hides_hair_behind_the_body_plane_only(diffusion_head):
    """On the body's pixels, a point behind the plane through the shoulders' middle is
    hidden and one in front of the chest is not; above the chin nothing is."""
    camera = eval_camera(SIDE)
    body = np.zeros((SIDE, SIDE), bool)
    chin_row = int(np.ceil(camera.project(diffusion_head.landmarks[8:9])[0, 1]))
    body[chin_row + 1:] = True
    occ = BodyOccluder(body, diffusion_head, camera, (SIDE, SIDE))
    plane_z = body_centre(diffusion_head)[2]
    y_low = diffusion_head.landmarks[8, 1] - 0.15
    pts = np.array([[0.12, y_low, plane_z - 0.06],    # down the back
                    [0.12, y_low, plane_z + 0.12],    # over the chest
                    [0.12, 0.05, plane_z - 0.06]])    # beside the head, above the chin
    uv, depth = project_points(camera, pts)
    assert occ.hidden(uv, depth).tolist() == [True, False, False]
    # The plane is the body's: a camera looking down on the shoulders gives the same.
    tilted = eval_camera(SIDE, pitch_deg=15.0)
    occ = BodyOccluder(np.ones((SIDE, SIDE), bool), diffusion_head, tilted, (SIDE, SIDE))
    uv, depth = project_points(tilted, pts[:2])
    assert occ.hidden(uv, depth).tolist() == [True, False]
    with pytest.raises(InputError, match="camera is for a 256x256"):
        BodyOccluder(np.ones((10, 10), bool), diffusion_head, camera, (10, 10))


def test_body_mask_is_the_person_below_the_chin_without_the_hair(diffusion_head):
    camera = eval_camera(SIDE)
    region = np.zeros((SIDE, SIDE), bool)
    region[60:200, 40:70] = True
    body = body_mask(np.ones((SIDE, SIDE), np.float32), region, camera, diffusion_head)
    chin_row = camera.project(diffusion_head.landmarks[8:9])[0, 1]
    rows = np.flatnonzero(body.any(axis=1))
    assert rows.min() > chin_row and rows.max() == SIDE - 1
    assert not (body & region).any()
    with pytest.raises(InputError, match="person mask"):
        body_mask(np.ones((10, 10)), region, camera, diffusion_head)
    # Over a flat background, a "body" of the background's colour is the segmentation's
    # guess below a rendered neck, not a body; clothes of another colour stay.
    image = np.full((SIDE, SIDE, 3), (150, 200, 160), np.uint8)
    image[region] = (60, 40, 20)
    person = np.zeros((SIDE, SIDE), np.float32)
    person[int(chin_row) + 20:] = 1.0
    assert not body_mask(person, region, camera, diffusion_head, image=image).any()
    image[int(chin_row) + 20:, 150:] = (30, 30, 120)
    clothes = body_mask(person, region, camera, diffusion_head, image=image)
    assert clothes[int(chin_row) + 30:, 160:].all() and not clothes[:, :140].any()


def test_body_mask_fills_holes_in_the_clothes_not_the_background_the_hair_encloses(
        diffusion_head):
    """Long hair, the jaw, the neck and the shoulders enclose a pocket of background:
    it is no body; a hole in the clothes away from the hair is."""
    camera = eval_camera(SIDE)
    chin = project_points(camera, diffusion_head.landmarks)[0][8]
    rows = np.arange(SIDE)[:, None]
    cols = np.arange(SIDE)[None, :]
    head_disc = (rows - 90) ** 2 / 60 ** 2 + (cols - 128) ** 2 / 45 ** 2 < 1
    neck = (rows > 120) & (np.abs(cols - 128) < 18)
    shoulders = rows > chin[1] + 45
    hair = ((rows > 60) & (rows < chin[1] + 47) & (np.abs(cols - 128) > 40)
            & (np.abs(cols - 128) < 60) & ~head_disc)
    pocket = ((rows > chin[1] + 2) & (rows < chin[1] + 40) & (np.abs(cols - 128) > 22)
              & (np.abs(cols - 128) < 38))
    dress_hole = (rows > chin[1] + 52) & (rows < chin[1] + 62) & (np.abs(cols - 128) < 8)
    person = (head_disc | neck | shoulders | hair) & ~dress_hole
    assert not (person & pocket).any()
    body = body_mask(person.astype(np.float32), hair, camera, diffusion_head)
    assert not (body & pocket).any()
    assert body[dress_hole].all()


def test_tuck_moves_only_the_hair_below_the_chin_behind_the_plane(library, diffusion_head):
    long_i = next(i for i, e in enumerate(library.entries) if e["family"] == "long_straight")
    pts = library.points[long_i]
    tucked = tuck_behind_shoulders(pts, diffusion_head, "both")
    chin = diffusion_head.landmarks[8, 1]
    plane_z = body_centre(diffusion_head)[2]
    np.testing.assert_array_equal(tucked[:, 0], pts[:, 0])       # roots
    # Nothing moves above the sweep's start (the chin in front of the face, a few
    # centimetres higher beside it).
    frame = _Frame(diffusion_head)
    above = pts[..., 1] > chin + _TUCK_ABOVE_CHIN_M * frame.scale
    np.testing.assert_array_equal(tucked[above], pts[above])
    in_front = ((pts[..., 1] > chin)
                & (np.abs(pts[..., 0] - frame.centre[0])
                   < frame.face_half_width - _TUCK_SIDE_BLEND_M * frame.scale))
    np.testing.assert_array_equal(tucked[in_front], pts[in_front])
    deep = pts[..., 1] < chin - 0.08
    assert (pts[deep][:, 2] > plane_z).mean() > 0.2               # the library's front drape
    assert (tucked[deep][:, 2] <= plane_z + 1e-6).all()
    # One side sweeps the strands that hang on that side where the sweep reaches them,
    # wherever they are rooted: a parting combs hair over to the other side.
    right = tuck_behind_shoulders(pts, diffusion_head, "right")
    reached = pts[..., 1] < chin + _TUCK_ABOVE_CHIN_M * frame.scale
    hang_x = np.array([p[r, 0].mean() if r.any() else p[0, 0]
                       for p, r in zip(pts, reached, strict=True)])
    hangs_left = hang_x >= frame.centre[0]
    np.testing.assert_array_equal(right[hangs_left], pts[hangs_left])
    moved = np.abs(right - pts).max(axis=(1, 2)) > 0
    drapes = ((pts[..., 1] < chin - 0.02) & (pts[..., 2] > plane_z)).any(axis=1)
    assert drapes[~hangs_left].sum() >= 10
    assert moved[~hangs_left & drapes].all()
    crossed = hangs_left != (pts[:, 0, 0] >= frame.centre[0])
    assert crossed.any()  # the fixture's parting combs some strands over the middle
    assert tuck_behind_shoulders(pts, diffusion_head, "none") is pts
    # One strand hanging in front of the chest, no hair behind the plane to bound the
    # sweep by: it goes behind the plane, every point finite (the bound was +inf).
    front = pts[[int(np.argmin(pts[:, -1, 1]))]].copy()  # the longest strand
    front[:, 1:, 2] = np.maximum(front[:, 1:, 2], plane_z + 0.01)
    alone = tuck_behind_shoulders(front, diffusion_head, "both")
    assert np.isfinite(alone).all()
    assert (alone[0][alone[0, :, 1] < chin - 0.12, 2] <= plane_z + 1e-6).all()
    with pytest.raises(InputError, match="side must be one of"):
        tuck_behind_shoulders(pts, diffusion_head, "front")


@pytest.mark.parametrize("family", ["long_straight", "shoulder_length", "very_long"])
def test_tucked_long_hair_falls_smoothly_down_the_back(diffusion_head, family):
    """Issue 10: swept behind the shoulders, long hair leaves the side of the neck for
    the back without a shelf.  Between the sweep's start and the shoulder ellipsoid's
    top no segment goes back more than 3.2 times as far as it drops (the 6 cm sweep
    from the chin went back 5-6.3 times as far: a near-horizontal shelf at shoulder
    height from the side, HairNet 1 and 2); no point lies inside the head or the
    shoulders, and none sticks out behind the hair grown down the back."""
    head = diffusion_head
    frame = _Frame(head)
    chin = float(frame.chin[1])
    plane_z = float(frame.body_centre[2])
    pts = generate_hairstyle(family, head, seed=1, n_strands=200,
                             n_points=24)[0].points.reshape(200, 24, 3).astype(np.float64)
    tucked = tuck_behind_shoulders(pts, head, "both")
    a, b = tucked[:, :-1], tucked[:, 1:]
    drop = a[..., 1] - b[..., 1]
    back = a[..., 2] - b[..., 2]
    band = ((b[..., 1] < chin + _TUCK_ABOVE_CHIN_M * frame.scale)
            & (a[..., 1] > chin - 0.09 * frame.scale) & (drop > 1e-4))
    assert band.sum() > 500
    assert (back[band] / drop[band]).max() < 3.2
    # Out of the head and of the shoulders the library drapes over.
    assert head.sdf_grid.query(tucked[:, 1:].reshape(-1, 3))[0].min() > 0.0009
    d_body = _ellipsoid_distance(tucked.reshape(-1, 3), frame.body_centre, frame.body_radii)[0]
    d_grown = _ellipsoid_distance(pts.reshape(-1, 3), frame.body_centre, frame.body_radii)[0]
    assert d_body.min() >= min(d_grown.min(), _TUCK_BODY_MARGIN_M) - 1e-4
    # Nothing sticks out behind the hair down the back: above the ellipsoid's top, at
    # every height, the swept-back hair lies at most 1.2 cm behind the rearmost hair
    # grown there (mirrored, the hair that hung far in front of the chest lay 3-4 cm
    # behind it).
    top = float(frame.body_centre[1] + frame.body_radii[1])
    flat_p, flat_t = pts.reshape(-1, 3), tucked.reshape(-1, 3)
    checked = 0
    for y in np.arange(top + 0.01, chin, 0.01):
        grown_back = (np.abs(flat_p[:, 1] - y) < 0.02) & (flat_p[:, 2] < plane_z)
        here = np.abs(flat_t[:, 1] - y) < 0.005
        if grown_back.any() and here.any():
            checked += 1
            assert (flat_t[here, 2].min()
                    >= flat_p[grown_back, 2].min() - 0.012 * frame.scale)
    assert checked >= 5


def test_long_candidate_is_not_charged_for_hair_behind_the_body(library, diffusion_head):
    """A portrait of long hair falling behind the shoulders onto a drawn body: with the
    body, its own hairstyle swept back is the best match and its outline distance
    is a fraction of what the head alone charges it; the chin-length hairstyles, which
    end where the region meets the body, rank below it."""
    camera = eval_camera(SIDE)
    long_i, region, body = _long_portrait(library, diffusion_head, camera)
    with_body = rank_hairstyles(library, diffusion_head, camera, region, body=body)
    head_only = rank_hairstyles(library, diffusion_head, camera, region)
    assert (with_body[0].index, with_body[0].tuck) == (long_i, "both")
    assert with_body[0].family == "long_straight"
    plain = next(c for c in head_only if c.index == long_i)
    assert with_body[0].boundary < 0.5 * plain.boundary
    short = min(c.score for c in with_body if c.family == "side_part")
    assert short > with_body[0].score
    # Without a body no swept-back variant is ranked: the synthetic set is unchanged.
    assert {c.tuck for c in head_only} == {"none"}


def test_hair_hanging_in_front_of_the_chest_beats_its_swept_back_variants(
        library, diffusion_head):
    """A portrait of long hair as grown, hanging in front over the chest: its outline
    meets the clothes where the hair ends over them, not where it goes behind the
    shoulders, so the hairstyle as grown ranks first with the body as without it (its
    swept-back variants used to take the first six places)."""
    camera = eval_camera(SIDE)
    shape = (SIDE, SIDE)
    long_i = next(i for i, e in enumerate(library.entries) if e["family"] == "long_straight")
    behind = _person(camera, diffusion_head, shape)
    chin_row = project_points(camera, diffusion_head.landmarks[8:9])[0][0, 1]
    behind &= np.arange(SIDE)[:, None] > chin_row
    region = hair_silhouette(library.points[long_i], camera, shape,
                             occluder=HeadOccluder(diffusion_head, camera, shape, body=behind))
    body = _drawn_body(camera, diffusion_head, shape, region)
    with_body = rank_hairstyles(library, diffusion_head, camera, region, body=body)
    assert with_body[0].tuck == "none" and with_body[0].family == "long_straight"


def test_clip_keeps_hair_behind_the_body_and_cuts_hair_over_the_chest(diffusion_head):
    """Two strands hang from beside the jaw, through the region, down over the body:
    the one behind the shoulders' plane stays whole with the body given (and is cut
    without it), the one in front of the chest is cut where it leaves the region."""
    camera = eval_camera(SIDE)
    chin = diffusion_head.landmarks[8, 1]
    plane_z = body_centre(diffusion_head)[2]
    y = chin + 0.01 - np.linspace(0.0, 0.2, 30)
    behind = np.column_stack([np.full(30, 0.09), y, np.where(y > chin - 0.04, 0.0,
                                                             plane_z - 0.07)])
    front = behind.copy()
    front[y <= chin - 0.04, 2] = plane_z + 0.14
    strands = Strands.from_array(np.stack([behind, front]).astype(np.float32))
    uv = project_points(camera, behind)[0]
    person = _person(camera, diffusion_head, (SIDE, SIDE))
    shoulder_row = int(np.flatnonzero(person.all(axis=1))[0])
    region = np.zeros((SIDE, SIDE), bool)
    cols = slice(int(uv[:, 0].min()) - 4, int(uv[:, 0].max()) + 5)
    region[int(uv[:, 1].min()) - 3:shoulder_row + 2, cols] = True
    body = _drawn_body(camera, diffusion_head, (SIDE, SIDE), region)
    kept, _ = clip_to_region(strands, camera, region, diffusion_head, body=body, snap_px=0)
    cut, _ = clip_to_region(strands, camera, region, diffusion_head, snap_px=0)
    # The region's last rows hold a point or two of each strand, or none (rounding).
    inside = int(np.count_nonzero(np.round(uv[:, 1]) < shoulder_row + 2))
    assert 2 <= inside < 20
    assert kept.counts[0] == 30 and abs(int(kept.counts[1]) - inside) <= 1
    assert np.all(np.abs(cut.counts - inside) <= 1)
    # The back strand kept is the hair as it was, not moved.
    np.testing.assert_allclose(kept.points[:30], behind, atol=1e-6)


def test_padding_bars_finds_a_letterbox_not_a_plain_background():
    rng = np.random.default_rng(4)
    photo = rng.integers(0, 256, (120, 100, 3), dtype=np.uint8)
    boxed = photo.copy()
    boxed[:12] = 0
    boxed[-9:] = 0
    bars = padding_bars(boxed)
    assert bars[:12].all() and bars[-9:].all() and not bars[12:-9].any()
    assert not padding_bars(photo).any()
    # A plain background round a head (a disc): one colour, but no straight edge.
    plain = np.full((120, 100, 3), 200, np.uint8)
    yy, xx = np.mgrid[:120, :100]
    plain[(yy - 70) ** 2 + (xx - 50) ** 2 < 40 ** 2] = (90, 60, 40)
    assert not padding_bars(plain).any()


def test_hair_behind_the_neck_goes_on_down_where_the_photo_hair_goes_behind_the_body(
        library, diffusion_head):
    """Where the photo's hair goes behind the shoulders, a strand hanging behind the
    neck below the hair beside it is not cut as hanging; with the head alone it is."""
    camera = eval_camera(SIDE)
    _, region, body = _long_portrait(library, diffusion_head, camera)
    chin = diffusion_head.landmarks[8, 1]
    y = np.linspace(chin + 0.05, chin - 0.105, 25)
    neck = np.column_stack([np.zeros(25), y, np.full(25, -0.07)]).astype(np.float32)
    strands = Strands.from_array(neck[None])
    kept, info = clip_to_region(strands, camera, region, diffusion_head, body=body)
    cut, info_cut = clip_to_region(strands, camera, region, diffusion_head)
    assert kept.counts.tolist() == [25] and info["hanging"] == 0
    assert info_cut["hanging"] > 0 and cut.counts.sum() < 25


def test_strands_past_the_body_drop_only_the_hair_the_body_hides(diffusion_head):
    """The real-portrait score's render past the body: the strand hanging behind the
    shoulders' plane loses exactly its points over the body, the one in front of the
    chest and the points above the chin stay as they were; without a body nothing
    changes."""
    from struct2hair.eval_set import strands_past_body

    camera = eval_camera(SIDE)
    chin = diffusion_head.landmarks[8, 1]
    plane_z = body_centre(diffusion_head)[2]
    y = chin + 0.03 - np.linspace(0.0, 0.2, 30)
    behind = np.column_stack([np.full(30, 0.09), y, np.where(y > chin, 0.0, plane_z - 0.07)])
    front = behind.copy()
    front[y <= chin, 2] = plane_z + 0.14
    strands = Strands.from_array(np.stack([behind, front]).astype(np.float32))
    body = np.zeros((SIDE, SIDE), bool)
    chin_row = int(np.ceil(camera.project(diffusion_head.landmarks[8:9])[0, 1]))
    body[chin_row + 1:] = True
    past = strands_past_body(strands, camera, body, diffusion_head)
    over_body = np.round(project_points(camera, behind)[0][:, 1]) > chin_row
    hidden = over_body & (behind[:, 2] < plane_z)
    assert 5 <= hidden.sum() < 30
    assert len(past) == 2
    np.testing.assert_allclose(past[0], behind[~hidden], atol=1e-6)
    np.testing.assert_allclose(past[1], front, atol=1e-6)
    assert strands_past_body(strands, camera, np.zeros_like(body), diffusion_head) is strands


def test_short_hair_above_the_body_ranks_as_with_the_head_alone(library, diffusion_head):
    """A chin-length region above visible shoulders: the photo's hair goes behind the
    body nowhere, so a long candidate's hair down the back is spill as without a body
    and the ranking is the head-alone one, score for score."""
    camera = eval_camera(SIDE)
    shape = (SIDE, SIDE)
    short_i = next(i for i, e in enumerate(library.entries) if e["family"] == "side_part")
    occ = HeadOccluder(diffusion_head, camera, shape)
    region = hair_silhouette(library.points[short_i], camera, shape, occluder=occ)
    body = _drawn_body(camera, diffusion_head, shape, region)
    assert body.any()
    with_body = rank_hairstyles(library, diffusion_head, camera, region, body=body)
    head_only = rank_hairstyles(library, diffusion_head, camera, region)
    assert ([(c.index, c.tuck, c.score) for c in with_body]
            == [(c.index, c.tuck, c.score) for c in head_only])
    # One decision for the whole fit: that body hides nothing in the deformation and
    # the clip either, so the fit is the head-alone one, point for point ...
    assert body_behind_hair(region, body, diffusion_head, camera) is None
    kwargs = dict(n_strands=300, n_guides=60, seed=3)
    fit_body = fit_hairstyle(region, camera, diffusion_head, library, body=body, **kwargs)
    fit_head = fit_hairstyle(region, camera, diffusion_head, library, **kwargs)
    np.testing.assert_array_equal(fit_body.strands.points, fit_head.strands.points)
    # ... while the body long hair goes behind is kept, without the region.
    _, long_region, long_body = _long_portrait(library, diffusion_head, camera)
    kept = body_behind_hair(long_region, long_body, diffusion_head, camera)
    np.testing.assert_array_equal(kept, long_body & ~long_region)


def test_body_inputs_are_checked_and_the_hidden_prior_counts_the_head_only(
        library, diffusion_head):
    from struct2hair.retrieval import _hidden_length

    camera = eval_camera(SIDE)
    shape = (SIDE, SIDE)
    region = np.zeros(shape, bool)
    region[60:200, 40:70] = True
    person = np.ones(shape, np.float32)
    with pytest.raises(InputError, match="uint8"):
        body_mask(person, region, camera, diffusion_head,
                  image=np.zeros(shape + (3,), np.float32))
    body = body_mask(person, region, camera, diffusion_head)
    # A 0/255 mask reads as the bool one.
    occ_bool = BodyOccluder(body, diffusion_head, camera, shape)
    occ_255 = BodyOccluder(body.astype(np.uint8) * 255, diffusion_head, camera, shape)
    np.testing.assert_array_equal(occ_bool.mask, occ_255.mask)
    # Hair hidden by the body is not hair the photo cannot confirm: the prior against
    # hidden hair is the head's alone.
    long_i = next(i for i, e in enumerate(library.entries) if e["family"] == "long_straight")
    tucked = tuck_behind_shoulders(library.points[long_i], diffusion_head, "both")
    head_occ = HeadOccluder(diffusion_head, camera, shape)
    body_occ = HeadOccluder(diffusion_head, camera, shape, body=body)
    uv, depth = project_points(camera, tucked.reshape(-1, 3))
    assert body_occ.hidden_by_body(uv, depth).any()
    assert (_hidden_length(tucked, camera, body_occ)
            == pytest.approx(_hidden_length(tucked, camera, head_occ)))


def test_the_fine_pass_refines_one_variant_per_hairstyle(library, diffusion_head):
    """The swept-back variants of a hairstyle rank side by side in the coarse pass:
    the fine pass's slots go to different library hairstyles."""
    camera = eval_camera(SIDE)
    _, region, body = _long_portrait(library, diffusion_head, camera)
    ranked = rank_hairstyles(library, diffusion_head, camera, region, body=body, n_fine=4)
    assert len({c.index for c in ranked[:4]}) == 4 == len(library)
    assert len(ranked) > len(library)  # the other variants still follow, unrefined


@pytest.mark.parametrize("side", ["right", "left"])
def test_hair_behind_one_shoulder_and_in_front_of_the_other_keeps_its_side(
        library, diffusion_head, side):
    """Long hair swept behind one shoulder and hanging in front of the other: the
    variant swept behind both pays where its hair goes on behind the body while the
    photo's hair ends over the chest, so the one-sided variant wins.  The sides are
    where the hair hangs: the fixture's side parting combs strands rooted on one side
    over to the other (a sweep of the strands by their roots left them hanging in
    front, and the photo's hair then went behind the body nowhere)."""
    camera = eval_camera(SIDE)
    shape = (SIDE, SIDE)
    long_i = next(i for i, e in enumerate(library.entries) if e["family"] == "long_straight")
    truth = tuck_behind_shoulders(library.points[long_i], diffusion_head, side)
    behind = _person(camera, diffusion_head, shape)
    chin_row = project_points(camera, diffusion_head.landmarks[8:9])[0][0, 1]
    behind &= np.arange(SIDE)[:, None] > chin_row
    region = hair_silhouette(truth, camera, shape,
                             occluder=HeadOccluder(diffusion_head, camera, shape, body=behind))
    body = _drawn_body(camera, diffusion_head, shape, region)
    assert body_behind_hair(region, body, diffusion_head, camera) is not None
    ranked = rank_hairstyles(library, diffusion_head, camera, region, body=body)
    assert (ranked[0].index, ranked[0].tuck) == (long_i, side)
    # Every variant swept behind both shoulders scores worse than the winner; the
    # hairstyle's own, scored as the fine pass scores (work side 128), by a margin.
    assert min(c.score for c in ranked if c.tuck == "both") > ranked[0].score
    own = {c.tuck: c.score for c in _score(
        library, [(long_i, t) for t in ("both", side)], diffusion_head, camera,
        region > 0, (None, None), 128, 0.5,
        body=body_behind_hair(region, body, diffusion_head, camera))["candidates"]}
    assert own[side] == pytest.approx(ranked[0].score)
    assert own["both"] > own[side] + 0.02


def test_a_neck_alone_is_no_body_the_shoulders_are(diffusion_head):
    """The body occluder models the shoulders: a neck column below the chin (what the
    synthetic renders show, or a portrait cropped above the shoulders) is not taken as
    a body, the drawn shoulders are."""
    from struct2hair.retrieval import _shows_shoulders

    camera = eval_camera(SIDE)
    person = _person(camera, diffusion_head, (SIDE, SIDE))
    chin = project_points(camera, diffusion_head.landmarks[8:9])[0][0]
    neck = np.zeros_like(person)
    neck[int(chin[1]) + 1:, int(chin[0]) - 20:int(chin[0]) + 20] = True
    assert _shows_shoulders(person, camera, diffusion_head)
    assert not _shows_shoulders(neck, camera, diffusion_head)
    assert not _shows_shoulders(np.zeros_like(person), camera, diffusion_head)


def test_volume_growth_keeps_the_hair_the_body_hides(library, diffusion_head):
    """``growth="volume"`` carves the prior's volume to the region: hair hanging down the
    back behind the shoulders projects onto the body, not the region, and used to be
    carved away (the strands ended at the chin); with the body the voxels it hides stay,
    as the head's do, and the strands grow down the back behind it."""
    camera = eval_camera(SIDE)
    _, region, body = _long_portrait(library, diffusion_head, camera)
    chin = diffusion_head.landmarks[8, 1]
    occluder = HeadOccluder(diffusion_head, camera, region.shape, body=body)
    kwargs = dict(growth="volume", n_strands=400, n_guides=60, seed=3)
    for given, reach in ((body, True), (None, False)):
        strands = fit_hairstyle(region, camera, diffusion_head, library, body=given,
                                **kwargs).strands
        low = strands.points[:, 1] < chin - 0.1
        uv, depth = project_points(camera, strands.points)
        if reach:  # down the back, behind the body (or the neck)
            assert low.sum() > 1000
            assert occluder.hidden(uv, depth)[low].all()
            assert occluder.hidden_by_body(uv, depth)[low].mean() > 0.9
        else:
            assert not low.any()


def test_fitted_hair_swept_behind_the_shoulders_stays_out_of_them(library, diffusion_head):
    """Fitted to a portrait of long hair falling behind the shoulders onto a drawn body,
    the swept-back result keeps out of the head and out of the shoulder ellipsoid its
    prior drapes over (the deformation moves the guides in the image plane and drew
    them into it; ``fitted._off_shoulders``), and seen from the side its hair goes back
    from the neck without a shelf: under 1 % of its length between the chin and the
    ellipsoid's top runs back flatter than 20° (2.6-9 % on HairNet 1 and 2 with the
    6 cm sweep)."""
    from struct2hair.fitted import fit_hairstyle

    head = diffusion_head
    camera = eval_camera(SIDE)
    _, region, body = _long_portrait(library, head, camera)
    result = fit_hairstyle(region, camera, head, library, body=body, n_strands=1500,
                           n_guides=300, seed=3)
    assert result.candidates[0]["tuck"] == "both"
    pts = result.strands.points.astype(np.float64)
    frame = _Frame(head)
    assert _ellipsoid_distance(pts, frame.body_centre, frame.body_radii)[0].min() > 0.002
    roots = np.zeros(len(pts), bool)
    roots[result.strands.offsets[:-1]] = True
    assert head.sdf_grid.query(pts[~roots])[0].min() > 0.0005
    last = np.zeros(len(pts), bool)
    last[result.strands.offsets[1:] - 1] = True
    a, b = pts[:-1][~last[:-1]], pts[1:][~last[:-1]]
    chin = float(frame.chin[1])
    top = float(frame.body_centre[1] + frame.body_radii[1])
    band = (a[:, 1] < chin) & (a[:, 1] > top)
    seg = b - a
    length = np.linalg.norm(seg, axis=1)
    flat = (seg[:, 2] < 0) & (-seg[:, 1] < np.tan(np.radians(20.0)) * np.hypot(seg[:, 0],
                                                                                seg[:, 2]))
    assert length[band].sum() > 1.0
    assert length[band & flat].sum() < 0.01 * length[band].sum()


def test_silhouettes_of_many_hairstyles_at_once_are_each_ones_own(library, diffusion_head,
                                                                  monkeypatch):
    """The ranking samples a few hundred hairstyles in one pass (``_silhouettes``): each
    one's mask, flow and hair behind the body are exactly what a call for it alone
    gives, whatever else shares the pass (other sample counts per segment, swept-back
    variants, an empty hairstyle), at the coarse and the fine size."""
    from struct2hair.retrieval import _silhouettes

    camera = eval_camera(SIDE)
    long_i, region, body = _long_portrait(library, diffusion_head, camera)
    hairstyles = [tuck_behind_shoulders(library.points[i], diffusion_head, tuck)
                  for i in range(len(library)) for tuck in ("none", "both")]
    # A short hairstyle beside long ones: a different number of samples per segment.
    hairstyles.append(library.points[long_i][:, :4])
    for scale in (0.25, 0.5):
        shape = (int(SIDE * scale), int(SIDE * scale))
        occluder = HeadOccluder(diffusion_head, camera, shape, scale, body=body)
        parts = [(np.asarray(h, np.float64).reshape(-1, 3),
                  np.arange(0, len(h) + 1) * h.shape[1]) for h in hairstyles]
        parts.append((np.zeros((1, 3)), None))
        together = _silhouettes(parts, camera, shape, scale, occluder, None, True, True)
        for h, (mask, theta, behind) in zip(hairstyles, together, strict=False):
            alone_mask, alone_theta, alone_behind = hair_silhouette(
                h, camera, shape, scale=scale, occluder=occluder, with_orientation=True,
                behind_body=True)
            assert np.array_equal(mask, alone_mask) and mask.any()
            assert np.array_equal(theta, alone_theta, equal_nan=True)
            assert np.array_equal(behind, alone_behind)
        assert any(b.any() for _, _, b in together)  # the body hides some long hair
        assert not together[-1][0].any() and not together[-1][2].any()
        # Hairstyles of one size (the library's, as the ranking passes them) share the
        # percentile of one array; a batch bound of one hairstyle splits every pass.
        same = parts[0:2 * len(library):2]  # each library hairstyle as grown
        for batch_points in (10**9, 1):
            monkeypatch.setattr("struct2hair.retrieval._SILHOUETTE_BATCH_POINTS",
                                batch_points)
            for (mask, theta, _), h in zip(
                    _silhouettes(same, camera, shape, scale, occluder, None, True, False),
                    hairstyles[0:2 * len(library):2], strict=True):
                alone_mask, alone_theta = hair_silhouette(h, camera, shape, scale=scale,
                                                          occluder=occluder,
                                                          with_orientation=True)
                assert np.array_equal(mask, alone_mask)
                assert np.array_equal(theta, alone_theta, equal_nan=True)
    with pytest.raises(InputError, match="finite"):
        hair_silhouette(np.full((2, 3, 3), np.nan), camera, (32, 32))


def _sampled_pixels(uv, starts, sub, hidden, near_body, h, w):
    """The sampling rule of ``retrieval._raster_segment_samples`` written out one sample
    at a time: ``sub`` float32 samples per segment, each hidden (or behind the body)
    as the segment end it is nearer to, rounded half to even to its pixel."""
    mask, behind = np.zeros((h, w), bool), np.zeros((h, w), bool)
    c, s = np.zeros((h, w)), np.zeros((h, w))
    uv32 = uv.astype(np.float32)
    for a in starts:
        d = uv[a + 1] - uv[a]
        ang = 2.0 * np.arctan2(d[1], d[0])
        for j in range(sub):
            t = np.float32((j + 0.5) / sub)
            p = uv32[a] * (np.float32(1) - t) + uv32[a + 1] * t
            if not (0 <= p[0] <= w - 1 and 0 <= p[1] <= h - 1):
                continue
            near = a if t < 0.5 else a + 1
            iu, iv = int(np.rint(p[0])), int(np.rint(p[1]))
            if not hidden[near]:
                mask[iv, iu] = True
                c[iv, iu] += np.cos(ang)
                s[iv, iu] += np.sin(ang)
            behind[iv, iu] |= near_body[near]
    theta = np.full((h, w), np.nan)
    hit = c * c + s * s > 1e-12
    theta[hit] = (0.5 * np.arctan2(s[hit], c[hit])) % np.pi
    return mask, theta, behind


def test_the_compiled_sampling_marks_what_each_sample_marks():
    """``_raster_segment_samples`` (the ranking's compiled sampling) marks exactly the
    pixels, flow and hair behind the body that the rule written out sample by sample
    gives: hidden samples leave no mark, samples off the raster none at all, the flow
    of a pixel is the mean doubled angle of the visible samples on it."""
    from struct2hair.retrieval import _raster_segment_samples

    rng = np.random.default_rng(7)
    h, w, n = 40, 50, 60
    # Six strands of 10 points, wandering across (and off) the raster.
    uv = np.cumsum(rng.normal(0.0, 2.5, (n, 2)), axis=0) + [25.0, 20.0]
    # One strand along a row on half pixels, its midpoints too: rounding half to even.
    uv[:10] = np.column_stack([3.5 + 2.0 * np.arange(10), np.full(10, 12.5)])
    hidden, near_body = rng.random(n) < 0.3, rng.random(n) < 0.3
    hidden[:10] = False
    starts = np.array([i for i in range(n - 1) if (i + 1) % 10])
    # Three hairstyles of two strands (18 segments) each; the pass takes the third and
    # the first, in that order: masks by hairstyle, flow sums by place in the pass.
    seg_first, n_seg = np.array([0, 18, 36]), np.array([18, 18, 18])
    group = np.array([2, 0])
    for sub in (1, 3, 8):
        t = ((np.arange(sub) + 0.5) / sub).astype(np.float32)
        masks, backs = np.zeros((3, h, w), bool), np.zeros((3, h, w), bool)
        c, s = np.zeros(2 * h * w), np.zeros(2 * h * w)
        d = uv[starts + 1] - uv[starts]
        ang = 2.0 * np.arctan2(d[:, 1], d[:, 0])
        _raster_segment_samples(uv.astype(np.float32), starts, seg_first, n_seg, group, t,
                                1 - t, hidden, near_body, np.cos(ang), np.sin(ang), masks,
                                backs, c, s)
        assert not masks[1].any() and not backs[1].any()  # not in the pass
        for gi, g in enumerate(group):
            mine = starts[seg_first[g]:seg_first[g] + n_seg[g]]
            mask, theta, behind = _sampled_pixels(uv, mine, sub, hidden, near_body, h, w)
            assert np.array_equal(masks[g], mask) and mask.any()
            assert np.array_equal(backs[g], behind) and behind.any()
            cg, sg = c[gi * h * w:(gi + 1) * h * w], s[gi * h * w:(gi + 1) * h * w]
            got = np.full(h * w, np.nan)
            hit = cg * cg + sg * sg > 1e-12
            got[hit] = (0.5 * np.arctan2(sg[hit], cg[hit])) % np.pi
            assert np.allclose(got.reshape(h, w), theta, equal_nan=True, atol=1e-12)
        assert (uv < 0).any() or (uv[:, 0] > w - 1).any()  # some samples fell off


def test_photo_body_takes_the_bars_the_caller_has_already(diffusion_head):
    """``photo_body(..., bars=padding_bars(image))`` is the body it finds itself (the
    fitted method passes the bars it also treats as unseen, read once); bars of another
    size are an input error."""
    from skimage import data

    from struct2hair.retrieval import photo_body

    image = np.ascontiguousarray(data.astronaut()[::2, ::2])  # 256², her shoulders below
    image[-24:] = (0, 255, 0)  # a letterbox bar over her shoulders, unlike the photo
    bars = padding_bars(image)
    assert bars[-24:].all() and bars.mean() < 0.15  # the bar, a few dark pixels over it
    camera = eval_camera(SIDE)
    region = np.zeros((SIDE, SIDE), bool)
    region[40:120, 80:180] = True
    own = photo_body(image, region, camera, diffusion_head)
    given = photo_body(image, region, camera, diffusion_head, bars=bars)
    np.testing.assert_array_equal(given, own)
    assert given.any() and not (given & bars).any()  # the bar shows no body
    # The bars given are the ones used: a patch of the body passed as a bar is left out.
    ys, xs = np.nonzero(own)
    patch = np.zeros_like(bars)
    cy, cx = int(np.median(ys)), int(np.median(xs))
    patch[cy - 8:cy + 8, cx - 8:cx + 8] = True
    assert (own & patch).sum() > 200
    patched = photo_body(image, region, camera, diffusion_head, bars=patch)
    assert patched.any() and not (patched & patch).any()
    with pytest.raises(InputError, match="bars of shape"):
        photo_body(image, region, camera, diffusion_head, bars=bars[:-1])
