"""The scalp pre-step's thickness measure against a camera a few pixels off."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from struct2hair.camera import AffineCamera
from struct2hair.errors import InputError
from struct2hair.eval_set import eval_camera
from struct2hair.scalp import BUZZ_EXTENT_M, LANDMARK_CAMERA_SLACK, _skull_mask, assess_scalp

SIZE = 512


def _cut_mask(head, camera, thickness_m: float) -> np.ndarray:
    """Hair of even thickness round the projected skull outline, down to the eyebrows:
    the front view of a crop ``thickness_m`` thick."""
    skull = _skull_mask(camera, head, (SIZE, SIZE))
    r = int(round(thickness_m * camera.decompose()[1]))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    hair = cv2.dilate(skull, disc) > 0
    brow = camera.project(head.landmarks)[[19, 24], 1].min()
    hair[int(brow):] = False
    return hair


def _moved(camera, dx: float, dy: float) -> AffineCamera:
    """The camera with its image moved by (dx, dy) pixels: a landmark fit that is off."""
    P = np.array(camera.P, np.float64)
    P[:, 3] += (dx, dy)
    return AffineCamera(P, (SIZE, SIZE))


@pytest.mark.parametrize("offset", [(0, 3), (3, 0), (-3, 0), (2, 2)])
def test_a_buzz_cut_seen_through_a_camera_a_few_pixels_off_is_still_a_buzz_cut(
        diffusion_head, offset):
    """A 13.5 mm buzz cut through the true camera is ``buzz``; through a camera 3 px off
    (about 2 % of the 160 px skull outline, what the landmark camera misses by on the
    tuning renders) the side the outline moved away from looks 3 mm thicker and the plain
    measure calls it ``hair``; with the landmark camera's slack it is ``buzz`` again, and
    no thicker than through the true camera."""
    camera = eval_camera(SIZE)
    hair = _cut_mask(diffusion_head, camera, 0.0135)
    true = assess_scalp(hair, camera, diffusion_head)
    assert true["kind"] == "buzz"
    off = _moved(camera, *offset)
    assert assess_scalp(hair, off, diffusion_head)["kind"] == "hair"
    robust = assess_scalp(hair, off, diffusion_head, camera_slack=LANDMARK_CAMERA_SLACK)
    assert robust["kind"] == "buzz"
    assert robust["extent_m"] <= true["extent_m"] + 1e-4
    # The outline is moved back, not the hair thinned away: at most the slack's
    # 3 px (3.4 mm at 939 px/m) below the true thickness.
    assert robust["extent_m"] >= true["extent_m"] - 3.5 / camera.decompose()[1]


@pytest.mark.parametrize("offset", [(0, 0), (0, 3), (3, 0), (0, -3)])
def test_a_3cm_crop_stays_hair_with_the_camera_slack(diffusion_head, offset):
    """The slack takes back a few pixels, not centimetres: a crop standing 3 cm off the
    skull is ``hair`` through any camera within it, at least 2.5 cm thick."""
    camera = eval_camera(SIZE)
    hair = _cut_mask(diffusion_head, camera, 0.03)
    robust = assess_scalp(hair, _moved(camera, *offset), diffusion_head,
                          camera_slack=LANDMARK_CAMERA_SLACK)
    assert robust["kind"] == "hair"
    assert robust["extent_m"] > 0.025 > BUZZ_EXTENT_M


def test_camera_slack_is_checked(diffusion_head):
    camera = eval_camera(SIZE)
    hair = _cut_mask(diffusion_head, camera, 0.01)
    with pytest.raises(InputError, match="camera_slack"):
        assess_scalp(hair, camera, diffusion_head, camera_slack=-0.01)
    with pytest.raises(InputError, match="camera_slack"):
        assess_scalp(hair, camera, diffusion_head, camera_slack=0.5)


@pytest.mark.parametrize("offset", [(0, 3), (3, 0), (2, -2)])
def test_the_slack_measures_a_head_cut_by_the_frame_as_it_is(diffusion_head, offset):
    """A photo whose top edge cuts through the buzz cut (the crown out of frame): the
    outline moved by the slack near the frame's edge is measured on one padded distance
    map, so the moved outline comes in from outside like any other and the cut stays
    ``buzz``, no thicker than through the true camera."""
    camera = _moved(eval_camera(SIZE), 0, -142)  # the head 142 px higher: the hair cut off
    hair = _cut_mask(diffusion_head, camera, 0.0135)
    assert hair[0].any()  # the hair reaches the frame's top edge
    true = assess_scalp(hair, camera, diffusion_head)
    robust = assess_scalp(hair, _moved(camera, *offset), diffusion_head,
                          camera_slack=LANDMARK_CAMERA_SLACK)
    assert robust["kind"] == true["kind"]
    assert robust["extent_m"] <= true["extent_m"] + 1e-4
    assert robust["extent_m"] >= true["extent_m"] - 3.5 / camera.decompose()[1]
