"""The metrics themselves, on cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.errors import InputError
from struct2hair.evaluation import (
    chamfer_mm,
    hair_sale,
    mask_iou,
    mask_precision_recall,
    point_f1,
    score_2d,
    score_3d,
    strand_length_error_mm,
)
from struct2hair.strands import Strands


def _comb(spacing=0.02, n=6, length=0.2, points=101) -> Strands:
    """Straight vertical strands hanging from a row of roots ``spacing`` apart (metres)."""
    t = np.linspace(0.0, length, points)
    return Strands.from_list(
        [np.stack([np.full_like(t, i * spacing), 0.1 - t, np.zeros_like(t)], 1) for i in range(n)]
    )


def _shift(s: Strands, offset) -> Strands:
    return s.with_points(s.points + np.asarray(offset, np.float32))


def test_self_scores_are_perfect():
    s = _comb()
    scores = score_3d(s, s)
    assert scores["chamfer_mm"]["mean"] == pytest.approx(0.0, abs=1e-9)
    assert all(m["f1"] == 1.0 for m in scores["point_f1"])
    assert scores["strand_length_error_mm"]["mean_abs"] == pytest.approx(0.0, abs=1e-6)
    theta = np.full((8, 8), 0.3)
    mask = np.zeros((8, 8), bool)
    mask[2:6] = True
    assert score_2d(mask, theta, mask, theta) == {"iou": 1.0, "precision": 1.0, "recall": 1.0,
                                                  "hair_sale_deg": 0.0}


def test_one_centimetre_shift_drops_as_expected():
    gt = _comb(spacing=0.03)
    pred = _shift(gt, [0.01, 0.0, 0.0])  # perpendicular to the strands, 1 cm
    ch = chamfer_mm(gt, pred)
    assert ch["gt_to_pred"] == pytest.approx(10.0, abs=0.05)
    assert ch["pred_to_gt"] == pytest.approx(10.0, abs=0.05)
    # Every threshold (2-4 mm) is far below 1 cm: nothing matches.
    assert all(m.f1 == 0.0 for m in point_f1(gt, pred))
    # A 1 mm shift matches everything at 2 mm.
    near = point_f1(gt, _shift(gt, [0.001, 0, 0]))
    assert near[0].f1 == pytest.approx(1.0)
    # Lengths are untouched by a shift.
    assert strand_length_error_mm(gt, pred)["mean_abs"] == pytest.approx(0.0, abs=1e-4)


def test_shift_along_strands_keeps_orientation_but_not_position():
    gt = _comb(spacing=0.03, length=0.2)
    pred = _shift(gt, [0.0, -0.01, 0.0])  # 1 cm down along the strands
    # The overlapping 19 cm of each strand still matches: recall and precision ~ 19/20.
    m = point_f1(gt, pred)[0]
    assert m.precision == pytest.approx(0.95, abs=0.02)
    assert m.recall == pytest.approx(0.95, abs=0.02)


def test_angle_gate_rejects_crossing_points():
    gt = _comb(n=1)
    t = np.linspace(-0.1, 0.1, 101)
    horizontal = Strands.from_list([np.stack([t, np.zeros_like(t), np.zeros_like(t)], 1)])
    # They cross at one point, but the tangents are perpendicular.
    assert all(m.precision < 0.02 for m in point_f1(gt, horizontal))


def test_empty_prediction():
    gt = _comb()
    empty = Strands.empty()
    s = score_3d(gt, empty)
    assert s["chamfer_mm"]["mean"] is None
    assert all(m["f1"] == 0.0 for m in s["point_f1"])
    mask = np.ones((4, 4), bool)
    assert mask_iou(mask, np.zeros((4, 4), bool)) == 0.0
    assert hair_sale(np.zeros((4, 4)), np.zeros((4, 4)), mask, np.zeros((4, 4), bool)) == 90.0


def test_mask_iou_of_shifted_rectangles():
    a = np.zeros((20, 20), bool)
    a[5:15, 5:15] = True
    b = np.roll(a, 2, axis=1)
    # 10x8 overlap, 10x12 union.
    assert mask_iou(a, b) == pytest.approx(80 / 120)
    with pytest.raises(InputError):
        mask_iou(a, np.zeros((3, 3), bool))


def test_mask_precision_recall_separate_spill_from_holes():
    ref = np.zeros((20, 20), bool)
    ref[5:15, 5:15] = True  # 100 pixels
    spill = ref.copy()
    spill[5:15, 15:20] = True  # 50 extra pixels on the background
    assert mask_precision_recall(ref, spill) == pytest.approx((100 / 150, 1.0))
    holes = ref.copy()
    holes[5:10, 5:15] = False  # half of the hair missing
    assert mask_precision_recall(ref, holes) == pytest.approx((1.0, 0.5))
    # Empty prediction: no credit; both empty: perfect.
    assert mask_precision_recall(ref, np.zeros_like(ref)) == (0.0, 0.0)
    assert mask_precision_recall(np.zeros_like(ref), np.zeros_like(ref)) == (1.0, 1.0)
    with pytest.raises(InputError):
        mask_precision_recall(ref, np.zeros((3, 3), bool))


def test_hair_sale_is_undirected_and_bounded():
    m = np.ones((5, 5), bool)
    a = np.full((5, 5), 0.1)
    assert hair_sale(a, a + np.pi, m, m) == pytest.approx(0.0, abs=1e-9)
    assert hair_sale(a, a + np.pi / 2, m, m) == pytest.approx(90.0)
    assert hair_sale(a, a + np.radians(10), m, m) == pytest.approx(10.0)


# ---------------------------------------------------------------- end-to-end scoring


@pytest.fixture(scope="module")
def small_case():
    from struct2hair.eval_set import eval_camera
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    head = standard_head()
    strands, _ = generate_hairstyle("bob", head, seed=3, n_strands=600)
    return head, strands, eval_camera(192)


def test_score_prediction_refuses_a_size_the_camera_was_not_made_for(small_case):
    from struct2hair.camera import AffineCamera
    from struct2hair.errors import InputError
    from struct2hair.eval_set import score_prediction

    head, gt, camera = small_case
    sized = AffineCamera(getattr(camera, "P", camera), image_size=(192, 192))
    with pytest.raises(InputError, match="disagrees with the camera's image_size"):
        score_prediction(gt, gt, sized, 384, head=head)
    with pytest.raises(InputError, match="disagrees"):
        score_prediction(gt, gt, AffineCamera(sized.P, image_size=(160, 192)), 192, head=head)
    # (height, width) against image_size (width, height): a portrait-shaped frame is fine
    wide = AffineCamera(sized.P, image_size=(160, 192))
    assert score_prediction(gt, gt, wide, (192, 160), head=head)["2d"]["iou"] == 1.0


def test_score_prediction_against_itself_shifted_and_empty(small_case):
    from struct2hair.eval_set import score_prediction

    head, gt, camera = small_case
    same = score_prediction(gt, gt, camera, 192, head=head)
    assert same["2d"]["iou"] == 1.0
    assert same["2d"]["hair_sale_deg"] == pytest.approx(0.0, abs=1e-6)
    assert [m["f1"] for m in same["3d"]["point_f1"]] == [1.0, 1.0, 1.0]

    shifted = score_prediction(gt, _shift(gt, [0.01, 0.0, 0.0]), camera, 192, head=head)
    assert 0.5 < shifted["2d"]["iou"] < 0.99  # 1 cm is ~6 px at this scale
    assert shifted["3d"]["chamfer_mm"]["mean"] > 3.0
    f1 = [m["f1"] for m in shifted["3d"]["point_f1"]]
    assert f1[0] < 0.5 and f1 == sorted(f1)  # looser thresholds never score lower

    empty = score_prediction(gt, Strands.empty(), camera, 192, head=head)
    assert empty["2d"] == {"iou": 0.0, "precision": 0.0, "recall": 0.0, "hair_sale_deg": 90.0,
                           "side_iou": 0.0, "side_precision": 0.0, "side_recall": 0.0}
    assert [m["f1"] for m in empty["3d"]["point_f1"]] == [0.0, 0.0, 0.0]


def test_side_view_sees_depth_the_front_view_cannot(small_case):
    from struct2hair.eval_set import score_prediction

    head, gt, camera = small_case
    same = score_prediction(gt, gt, camera, 192, head=head)["2d"]
    assert same["side_iou"] == 1.0 and same["side_precision"] == same["side_recall"] == 1.0
    # 1 cm sideways (along the side view's axis): the front drops, the side does not.
    sideways = score_prediction(gt, _shift(gt, [0.01, 0.0, 0.0]), camera, 192, head=head)["2d"]
    assert sideways["iou"] < 0.8 and sideways["side_iou"] > 0.98
    # 2 cm backwards (along the front view's axis): the side view sees it; from the
    # front the hair only slides behind the head, i.e. holes (recall) and no spill.
    back = score_prediction(gt, _shift(gt, [0.0, 0.0, -0.02]), camera, 192, head=head)["2d"]
    assert back["side_iou"] < 0.8
    assert back["precision"] > 0.98 and back["recall"] < 0.85


def test_front_precision_and_recall_on_a_partial_prediction(small_case):
    from struct2hair.eval_set import score_prediction

    head, gt, camera = small_case
    left = gt.subset(np.flatnonzero(gt.roots[:, 0] < 0))  # only the left half of the scalp
    half = score_prediction(gt, left, camera, 192, head=head)["2d"]
    assert half["precision"] > 0.97 and half["recall"] < 0.75
    assert half["iou"] == pytest.approx(half["recall"], abs=0.03)  # no spill: IoU = recall


def test_eval_set_files_round_trip(tmp_path, small_case):
    from struct2hair.eval_set import load_eval_case, make_eval_set, score_files

    head, _, _ = small_case
    index = make_eval_set(tmp_path, count=1, seed=0, size=128, n_strands=400, head=head,
                          progress=False)
    case = load_eval_case(tmp_path / index[0]["case"])
    assert case.portrait.shape == (128, 128, 3)
    assert set(np.unique(case.trimap)) <= {0, 128, 255} and (case.trimap == 255).any()
    assert np.isnan(case.gt_orientation[~case.gt_mask]).all()
    result = score_files(case.directory / "gt.data", case.directory / "gt.data",
                         case.directory / "camera.json", head=head)
    assert result["2d"]["iou"] == 1.0
