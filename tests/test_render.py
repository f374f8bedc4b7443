"""Strand renderer: projection, depth order, ground-truth orientation and mask, views."""

from __future__ import annotations

import numpy as np
import pytest

from struct2hair.errors import InputError
from struct2hair.render import (
    GroundTruth,
    front_side_preview,
    kajiya_kay,
    render_ground_truth,
    render_strands,
    standard_views,
    view_direction,
)
from struct2hair.strands import Strands

SCALE, CENTRE = 500.0, 64.0
FRONT = np.array([[SCALE, 0, 0, CENTRE], [0, -SCALE, 0, CENTRE]])  # u = s x + c, v = -s y + c
BLACK = (0, 0, 0)


def _line(a, b, n=20):
    return np.linspace(a, b, n)


def _sphere(radius=0.05, subdivisions=3):
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


class _Camera:  # the AffineCamera protocol: anything with a P attribute
    def __init__(self, P):
        self.P = P


def test_known_strand_projects_to_expected_pixels():
    strand = Strands.from_list([_line([-0.1, 0.02, 0], [0.1, 0.02, 0])])
    gt = render_ground_truth(strand, FRONT, 128)
    rows, cols = np.nonzero(gt.mask)
    assert set(rows.tolist()) == {54}  # v = -500 * 0.02 + 64
    assert cols.min() == 14 and cols.max() == 114 and cols.size == 101
    image = render_strands(strand, _Camera(FRONT), 128, background=BLACK, supersample=1)
    assert np.array_equal(image.any(axis=2), gt.mask)


def test_size_is_height_width_and_pixel_centres():
    strand = Strands.from_list([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.01]]])  # a dot at (64, 64)
    P = FRONT.copy()
    P[0, 3] = 80  # column 80
    gt = render_ground_truth(strand, P, (100, 150))
    assert gt.mask.shape == (100, 150)
    assert np.argwhere(gt.mask).tolist() == [[64, 80]]


@pytest.mark.parametrize("horizontal_near", [True, False])
def test_nearer_strand_occludes_farther(horizontal_near):
    z_h, z_v = (0.05, -0.05) if horizontal_near else (-0.05, 0.05)
    strands = Strands.from_list([_line([-0.1, 0, z_h], [0.1, 0, z_h]),
                                 _line([0, -0.1, z_v], [0, 0.1, z_v])])
    red_blue = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    image = render_strands(strands, FRONT, 128, colors=red_blue, background=BLACK,
                           supersample=1)
    pixel = image[64, 64].astype(int)
    assert (pixel[0] > pixel[2]) == horizontal_near
    gt = render_ground_truth(strands, FRONT, 128)
    expected_angle = 0.0 if horizontal_near else np.pi / 2
    assert gt.orientation[64, 64] == pytest.approx(expected_angle, abs=1e-6)
    assert gt.depth[64, 64] == pytest.approx(max(z_h, z_v), abs=1e-6)
    # Away from the crossing both strands are visible.
    assert gt.orientation[64, 30] == pytest.approx(0.0, abs=1e-6)
    assert gt.orientation[30, 64] == pytest.approx(np.pi / 2, abs=1e-6)


def test_head_hides_the_hair_behind_it():
    vertices, faces = _sphere(0.05)
    behind = Strands.from_list([_line([-0.1, 0, -0.08], [0.1, 0, -0.08])])
    gt = render_ground_truth(behind, FRONT, 128, head=(vertices, faces))
    cols = np.flatnonzero(gt.mask[64])
    # Hidden where the sphere (radius 25 px around column 64) covers it, visible outside.
    assert cols.size and np.all(np.abs(cols - 64) >= 24)
    in_front = Strands.from_list([_line([-0.1, 0, 0.08], [0.1, 0, 0.08])])
    assert render_ground_truth(in_front, FRONT, 128, head=(vertices, faces)).mask[64].sum() == 101


def test_head_silhouette_and_lambert_shading():
    vertices, faces = _sphere(0.05, subdivisions=4)
    image = render_strands(Strands.empty(), FRONT, 128, head=(vertices, faces),
                           background=BLACK, supersample=1)
    covered = image.any(axis=2)
    assert covered.sum() == pytest.approx(np.pi * (0.05 * SCALE) ** 2, rel=0.04)
    # Light above-left of the camera: the upper-left of the sphere is brighter.
    luminance = image.astype(float).sum(axis=2)
    assert luminance[50, 54] > luminance[78, 74] + 60


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_orientation_equals_known_angle_for_any_camera(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    P = np.c_[rng.uniform(300, 600) * q[:2], [64, 64]]
    directions = rng.normal(size=(5, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    strands = Strands.from_list([_line(-0.06 * d + 0.01 * i, 0.06 * d + 0.01 * i, 8)
                                 for i, d in enumerate(directions)])
    gt = render_ground_truth(strands, P, 128)
    assert gt.mask.sum() > 50
    duv = directions @ P[:, :3].T
    expected = np.mod(np.arctan2(duv[:, 1], duv[:, 0]), np.pi)
    found = np.unique(np.round(gt.orientation[gt.mask], 5))
    for angle in found:  # every labelled angle is one of the strands' angles
        assert np.min(np.abs(np.angle(np.exp(2j * (expected - angle))))) < 1e-4
    assert np.all((gt.orientation[gt.mask] >= 0) & (gt.orientation[gt.mask] < np.pi))
    assert np.isnan(gt.orientation[~gt.mask]).all() and np.isnan(gt.depth[~gt.mask]).all()


def test_screen_angle_convention():
    # A strand rising to the right on screen (u up, v down) has angle 180° - 30° = 150°.
    d = np.array([np.cos(np.radians(30)), np.sin(np.radians(30)), 0])
    gt = render_ground_truth(Strands.from_list([_line(-0.08 * d, 0.08 * d)]), FRONT, 128)
    assert np.degrees(np.nanmedian(gt.orientation)) == pytest.approx(150, abs=1e-3)


def test_mask_is_exactly_the_drawn_pixels(rng):
    pts = np.cumsum(rng.normal(scale=0.01, size=(30, 15, 3)), axis=1)
    strands = Strands.from_array(pts)
    for width in (1.0, 2.5):
        gt = render_ground_truth(strands, FRONT, 128, line_width=width)
        image = render_strands(strands, FRONT, 128, background=BLACK, supersample=1,
                               line_width=width)
        assert np.array_equal(image.any(axis=2), gt.mask)
        assert isinstance(gt, GroundTruth) and gt.image.shape == (128, 128, 3)
    thin = render_ground_truth(strands, FRONT, 128).mask.sum()
    assert render_ground_truth(strands, FRONT, 128, line_width=3).mask.sum() > 1.5 * thin


def test_deterministic_seeded_and_anti_aliased(rng):
    strands = Strands.from_array(np.cumsum(rng.normal(scale=0.01, size=(40, 12, 3)), axis=1))
    a = render_strands(strands, FRONT, 96)
    assert np.array_equal(a, render_strands(strands, FRONT, 96))
    assert not np.array_equal(a, render_strands(strands, FRONT, 96, seed=5))
    # A diagonal strand: anti-aliasing spreads it over more, partially covered pixels while
    # keeping its total (linear) brightness.
    diagonal = Strands.from_list([_line([-0.05, -0.03, 0], [0.05, 0.04, 0])])
    aliased = render_strands(diagonal, FRONT, 96, supersample=1, background=BLACK,
                             colors=(1.0, 1.0, 1.0))
    smooth = render_strands(diagonal, FRONT, 96, supersample=4, background=BLACK,
                            colors=(1.0, 1.0, 1.0))
    assert smooth.any(axis=2).sum() > 1.3 * aliased.any(axis=2).sum()

    def linear_total(img):
        c = img.astype(float) / 255
        return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).sum()

    assert linear_total(smooth) == pytest.approx(linear_total(aliased), rel=0.25)


def test_kajiya_kay_terms():
    light = np.array([0.0, 0.0, 1.0])
    tangents = np.array([[1.0, 0, 0], [0, 0, 1.0], [np.sqrt(0.5), 0, np.sqrt(0.5)]])
    diffuse, specular = kajiya_kay(tangents, light, light)
    assert diffuse == pytest.approx([1.0, 0.0, np.sqrt(0.5)])
    # Eye at the light: only the fibre across the view reflects back (mirror cylinder).
    assert specular == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    # Light 45° in front of a fibre: the reflection cone opens 45° behind it.
    t = np.array([[1.0, 0, 0]])
    to_light = np.array([np.sqrt(0.5), 0, np.sqrt(0.5)])
    on_cone = np.array([-np.sqrt(0.5), np.sqrt(0.5) * 0.6, np.sqrt(0.5) * 0.8])
    assert kajiya_kay(t, to_light, on_cone)[1][0] == pytest.approx(1.0)
    assert kajiya_kay(t, to_light, to_light)[1][0] == pytest.approx(0.0, abs=1e-12)


def test_standard_views_frame_the_bounds():
    vertices, faces = _sphere(0.1)
    views = standard_views((vertices, faces)[0], (200, 300))
    expected = {"front": [0, 0, 1], "side": [1, 0, 0], "back": [0, 0, -1],
                "three_quarter": [np.sqrt(0.5), 0, np.sqrt(0.5)]}
    assert set(views) == set(expected)
    for name, P in views.items():
        assert view_direction(P) == pytest.approx(expected[name], abs=1e-9)
        uv = vertices @ P[:, :3].T + P[:, 3]
        assert uv[:, 0].min() >= 0 and uv[:, 0].max() <= 299
        assert uv[:, 1].min() >= 0 and uv[:, 1].max() <= 199
        assert uv[:, 1].max() - uv[:, 1].min() > 0.8 * 200  # fills the height
        top = vertices[np.argmax(vertices[:, 1])] @ P[1, :3] + P[1, 3]
        assert top < 100  # +Y is up on screen


def test_front_side_preview_shape():
    vertices, faces = _sphere(0.08, subdivisions=2)
    strands = Strands.from_list([_line([0, 0.08, 0.0], [0.05, -0.1, 0.05])])
    preview = front_side_preview(strands, (vertices, faces), size=64)
    assert preview.shape == (64, 128, 3) and preview.dtype == np.uint8
    assert np.any(preview[:, :64] != preview[0, 0]) and np.any(preview[:, 64:] != preview[0, 0])


def test_background_image_and_off_screen_strands():
    portrait = np.full((64, 64, 3), 200, np.uint8)
    portrait[:, :32] = 10
    far_away = Strands.from_list([_line([50.0, 50, 0], [60.0, 50, 0])])
    image = render_strands(far_away, FRONT, 64, background=portrait)
    assert np.array_equal(image, portrait)


@pytest.mark.parametrize("kwargs, needle", [
    ({"camera": np.eye(3)}, "2x4"),
    ({"camera": np.zeros((2, 4))}, "degenerate"),
    ({"size": 0}, "size"),
    ({"size": (10, 10, 3)}, "size"),
    ({"colors": np.ones((5, 3))}, "colors"),
    ({"background": np.zeros((10, 10, 3))}, "background"),
    ({"supersample": 0}, "supersample"),
    ({"line_width": float("nan")}, "line_width"),
    ({"head": (np.zeros((3, 3)), [[0, 1, 7]])}, "head faces"),
    ({"strands": Strands.from_list([[[0, 0], [1, 1]]])}, "3-D"),
])
def test_bad_input_rejected(kwargs, needle):
    args = {"strands": Strands.from_list([_line([0, 0, 0], [0.1, 0, 0])]), "camera": FRONT,
            "size": 64}
    args.update(kwargs)
    with pytest.raises(InputError, match=needle):
        render_strands(args.pop("strands"), args.pop("camera"), args.pop("size"), **args)


def test_render_cli(tmp_path, capsys):
    from PIL import Image

    from struct2hair.cli import main
    from struct2hair.formats import write_data

    rng = np.random.default_rng(0)
    write_data(tmp_path / "h.data",
               Strands.from_array(np.cumsum(rng.normal(scale=0.01, size=(20, 10, 3)), axis=1)))
    assert main(["render", str(tmp_path / "h.data"), "--out", str(tmp_path / "a.png"),
                 "--view", "all", "--size", "48"]) == 0
    image = np.asarray(Image.open(tmp_path / "a.png"))
    assert image.shape == (96, 96, 3) and len(np.unique(image.reshape(-1, 3), axis=0)) > 10
    assert main(["render", str(tmp_path / "h.data"), "--out", str(tmp_path / "b.png"),
                 "--view", "top"]) == 2
    assert "--view" in capsys.readouterr().err
    (tmp_path / "bad.data").write_bytes(b"\x05\x00\x00\x00")
    assert main(["render", str(tmp_path / "bad.data"), "--out", str(tmp_path / "c.png")]) == 2
    # A .glb carries its head: the render shows it without --head.
    from struct2hair.formats import write_glb

    vertices, faces = _sphere(0.05, subdivisions=2)
    write_glb(tmp_path / "h.glb", Strands.empty(), head=(vertices, faces))
    assert main(["render", str(tmp_path / "h.glb"), "--out", str(tmp_path / "d.png"),
                 "--size", "32"]) == 0
    head_only = np.asarray(Image.open(tmp_path / "d.png"))
    assert (head_only != head_only[0, 0]).any(axis=2).mean() > 0.3


def test_runaway_zoom_rejected_not_hung():
    # 100,000 segments, each crossing the whole 4096² supersampled canvas many times over.
    zigzag = np.zeros((1000, 101, 3))
    zigzag[:, ::2, 0] = 1.0
    P = np.array([[1e5, 0, 0, -5e4], [0, -1e5, 0, 1024]])
    with pytest.raises(InputError, match="zooms"):
        render_strands(Strands.from_array(zigzag), P, 2048, line_width=2)
    with pytest.raises(InputError, match="size"):
        render_strands(Strands.from_array(zigzag), P, 4096)  # 8192² supersampled


def test_hair_behind_the_outer_layer_is_darker():
    back = _line([-0.1, 0, -0.01], [0.1, 0, -0.01])
    front = _line([-0.1, 0.004, 0.0], [0.1, 0.004, 0.0])  # 2 px above on screen, 1 cm nearer
    white = (1.0, 1.0, 1.0)
    alone = render_strands(Strands.from_list([back]), FRONT, 128, colors=white,
                           background=BLACK, supersample=1)
    both = render_strands(Strands.from_list([back, front]), FRONT, 128, colors=white,
                          background=BLACK, supersample=1)
    row = 64
    assert both[row, 40:90].mean() < 0.8 * alone[row, 40:90].mean()
    assert (both[row - 2, 40:90] > 0).all() and not alone[row - 2, 40:90].any()


# --- painted facial features (face_features=True) ---
@pytest.fixture(scope="module")
def face_scene(diffusion_head):
    from struct2hair.eval_set import eval_camera
    from struct2hair.library import generate_hairstyle

    strands, _ = generate_hairstyle("short_straight", diffusion_head, seed=900_123,
                                    n_strands=1000)
    return diffusion_head, strands, eval_camera(512, yaw_deg=12.0, pitch_deg=3.0)


def test_painted_face_is_found_by_dlib_at_the_true_landmarks(face_scene):
    from struct2hair.landmarks import detect_faces, detect_landmarks

    head, strands, camera = face_scene
    image = render_strands(strands, camera, 512, head=head, face_features=True,
                           background=(190, 200, 210))
    truth = camera.project(head.landmarks)
    boxes = detect_faces(image)
    assert len(boxes) == 1
    left, top, right, bottom = boxes[0]
    inner = truth[17:]  # brows, nose, eyes, mouth: the jaw line is a silhouette, not a point
    assert (left < inner[:, 0].min()) and (inner[:, 0].max() < right)
    assert (top < inner[:, 1].min()) and (inner[:, 1].max() < bottom)
    error = np.linalg.norm(detect_landmarks(image) - truth, axis=1)
    # Measured 2.5-3.5 px mean on 512² renders (the interocular distance is ~60 px).
    assert error[17:].mean() < 5.0
    assert np.median(error[36:48]) < 4.0  # the eyes, which fix the camera most


def test_face_features_paint_only_visible_head_pixels(face_scene):
    from struct2hair.eval_set import eval_camera

    head, strands, _ = face_scene
    camera = eval_camera(256, yaw_deg=12.0, pitch_deg=3.0)
    # A curtain of strands 4 cm in front of the subject's right eye.
    eye = head.landmarks[36:42].mean(axis=0)
    xs = np.linspace(eye[0] - 0.02, eye[0] + 0.02, 40)
    curtain = Strands.from_list([_line([x, eye[1] + 0.03, eye[2] + 0.04],
                                       [x, eye[1] - 0.03, eye[2] + 0.04]) for x in xs])
    scene = Strands.concat([strands, curtain])
    plain = render_strands(scene, camera, 256, head=head, supersample=1)
    painted = render_strands(scene, camera, 256, head=head, supersample=1, face_features=True)
    gt = render_ground_truth(scene, camera, 256, head=head)
    changed = (plain != painted).any(axis=2)
    assert changed.sum() > 200  # the features are there
    assert not (changed & gt.mask).any()  # never over hair, the curtain included
    uv = camera.project(head.landmarks)
    rows, cols = np.nonzero(changed)
    iod = np.linalg.norm(uv[42:48].mean(axis=0) - uv[36:42].mean(axis=0))
    assert cols.min() > uv[:, 0].min() - iod and cols.max() < uv[:, 0].max() + iod
    assert rows.min() > uv[:, 1].min() - iod and rows.max() < uv[:, 1].max() + iod
    # The curtain does cover the right eye (so the check above saw an occluded feature),
    # while the left eye is painted.
    right_eye, left_eye = (uv[e].mean(axis=0).round().astype(int)
                           for e in (slice(36, 42), slice(42, 48)))
    assert gt.mask[right_eye[1], right_eye[0]]
    assert changed[left_eye[1] - 1:left_eye[1] + 2, left_eye[0] - 1:left_eye[0] + 2].all()
    # Identical without features, as before the option existed.
    assert np.array_equal(plain, render_strands(scene, camera, 256, head=head, supersample=1,
                                                face_features=False))


def test_face_features_need_head_landmarks(face_scene):
    head, strands, camera = face_scene
    with pytest.raises(InputError, match="landmarks"):
        render_strands(strands, camera, 64, face_features=True)
    with pytest.raises(InputError, match="landmarks"):
        render_strands(strands, camera, 64, head=(head.vertices, head.faces),
                       face_features=True)


def test_face_features_are_not_painted_on_the_back_of_the_head(face_scene):
    from struct2hair.eval_set import eval_camera

    head, _, _ = face_scene
    back = eval_camera(128, yaw_deg=180.0)
    plain = render_strands(Strands.empty(), back, 128, head=head)
    assert np.array_equal(plain, render_strands(Strands.empty(), back, 128, head=head,
                                                face_features=True))
