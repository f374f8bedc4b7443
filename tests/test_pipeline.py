"""The whole reconstruction on real portraits: options, stages, progress, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from struct2hair.camera import AffineCamera
from struct2hair.errors import CameraError, InputError, NoFaceError
from struct2hair.evaluation import mask_iou, mask_precision_recall
from struct2hair.pipeline import (
    CROP_HIDDEN_WEIGHT,
    FITTED_STAGES,
    STAGES,
    Pipeline,
    PipelineOptions,
    stages_for,
)


@pytest.fixture(scope="module")
def small_chs(diffusion_head, gravity_hsd_factory):
    """A CHS database of two procedural hairstyles (short and long) on the test head."""
    from struct2hair.chs import build_chs_database

    short = gravity_hsd_factory(diffusion_head, 300, seed=1, front_length=0.06,
                                back_length=0.12).strokes
    long = gravity_hsd_factory(diffusion_head, 300, seed=2, front_length=0.1,
                               back_length=0.3).strokes
    return build_chs_database([("short", short), ("long", long)], k=25, m=50, seed=0,
                              progress=False)


@pytest.fixture(scope="module")
def pipeline(diffusion_head, small_chs):
    return Pipeline(head=diffusion_head, chs=small_chs,
                    options={"n_strands": 1000, "n_strokes": 20, "method": "thesis"})


@pytest.fixture(scope="module")
def astronaut_run(pipeline, astronaut):
    calls = []
    result = pipeline.run(astronaut, progress=lambda stage, f: calls.append((stage, f)))
    return result, calls


# ---------------------------------------------------------------------- options
def test_options_defaults_and_validation():
    opts = PipelineOptions()
    assert (opts.n_strands, opts.n_strokes, opts.patch_size, opts.formats, opts.method) == \
        (10_000, 50, 25, ["glb"], "fitted")
    again = PipelineOptions.parse(opts.model_dump_json())
    assert again == opts
    assert PipelineOptions.parse(formats=[".GLB", "data", "glb"]).formats == ["glb", "data"]
    for bad in ({"n_strands": 999}, {"n_strands": 100_001}, {"fringe_ratio": 1.0},
                {"formats": ["png"]}, {"formats": []}, {"unknown": 1},
                {"orientation_method": "fft"}, {"face_index": -1}):
        with pytest.raises(InputError, match="invalid pipeline options"):
            PipelineOptions.parse(bad)


# ---------------------------------------------------------------------- full run
def _drawn_region(strands, camera, shape, head):
    """The hair region of ``strands`` rendered through ``camera`` (closed strand pixels)."""
    from struct2hair.eval_set import hair_region_mask
    from struct2hair.render import render_ground_truth

    return hair_region_mask(render_ground_truth(strands, camera.P, shape, head=head).mask)


def test_astronaut_reconstruction(astronaut_run, diffusion_head, pipeline):
    result, calls = astronaut_run
    assert len(result.strands) == 1000 and result.strands.dim == 3
    # Every strand grows from a scalp root of the head.
    d = np.linalg.norm(result.strands.roots[:, None] - diffusion_head.roots[None], axis=2)
    assert d.min(axis=1).max() < 0.02
    # A frontal portrait: the camera looks at the face (+Z) within 30 degrees.
    angle = np.degrees(np.arccos(result.camera.view_direction @ [0, 0, 1]))
    assert angle < 30
    ocular = np.linalg.norm(result.landmarks[36] - result.landmarks[45])
    assert result.residual_px < 0.1 * ocular
    # HSD strokes start at head roots and project onto the portrait near the hair.
    hsd = result.hsd
    roots = np.array([p["root"] for p in hsd.provenance])
    assert np.array_equal(hsd.strokes.roots, diffusion_head.roots[roots])
    # Strokes with no close CHS are left out (at most a quarter), and said so.
    dropped = hsd.meta["dropped_strokes"]
    assert len(hsd) + len(dropped) == len(result.sketch.strokes) <= 20
    assert len(dropped) <= 0.25 * len(result.sketch.strokes)
    kept = {p["stroke"] for p in hsd.provenance}
    assert kept.isdisjoint(d["stroke"] for d in dropped)
    assert bool(dropped) == any("left out of the HSD" in w for w in result.warnings)
    # No kept stroke is much longer in the image than the centre that gave its depth.
    scale = result.camera.decompose()[1]
    flat = result.camera.project(hsd.strokes.points)
    for i, p in enumerate(hsd.provenance):
        lo, hi = hsd.strokes.offsets[i], hsd.strokes.offsets[i + 1]
        in_plane = np.linalg.norm(np.diff(flat[lo:hi], axis=0), axis=1).sum() / scale
        centre = np.asarray(pipeline.chs.points[p["centre"]], np.float64)
        assert in_plane <= 2.0 * np.linalg.norm(np.diff(centre, axis=0), axis=1).sum() + 0.01
    # Projected back through the camera, the strokes lie on the hair region and the
    # hairstyle covers it (measured: stroke precision 1.00; strands IoU 0.54, recall 0.91;
    # with the camera moved 120 px sideways the IoU is 0.05).
    region = result.region.mask
    strokes_drawn = _drawn_region(hsd.strokes, result.camera, region.shape, diffusion_head)
    assert mask_precision_recall(region, strokes_drawn)[0] > 0.95
    drawn = _drawn_region(result.strands, result.camera, region.shape, diffusion_head)
    assert mask_iou(region, drawn) > 0.4
    assert mask_precision_recall(region, drawn)[1] > 0.8
    assert set(result.timings) == set(STAGES) | {"total"}
    assert result.timings["total"] >= sum(result.timings[s] for s in STAGES) - 1e-6


def test_progress_reports_every_stage_in_order(astronaut_run):
    _, calls = astronaut_run
    stages = [s for s, _ in calls]
    first_seen = sorted(set(stages), key=stages.index)
    assert first_seen == list(STAGES)
    fractions = [f for _, f in calls]
    assert all(b >= a - 1e-9 for a, b in zip(fractions, fractions[1:], strict=False))
    assert fractions[0] == 0.0 and fractions[-1] == pytest.approx(1.0)


def test_given_camera_skips_landmarks_and_is_validated(pipeline, astronaut_run, astronaut):
    result, _ = astronaut_run
    small = np.asarray(Image.fromarray(astronaut).resize((256, 256)))
    with pytest.raises(CameraError, match="512x512"):
        pipeline.run(small, camera=result.camera)
    with pytest.raises(CameraError):
        pipeline.run(astronaut, camera={"P": [[1, 0, 0]]})


def test_no_face_fails_before_the_image_stages(pipeline):
    from skimage import data

    calls = []
    with pytest.raises(NoFaceError) as info:
        pipeline.run(data.coffee(), progress=lambda s, f: calls.append(s))
    assert info.value.code == "no_face"
    assert "hair_region" not in calls


def test_trimap_and_mask_together_are_refused(pipeline, astronaut):
    with pytest.raises(InputError, match="not both"):
        pipeline.run(astronaut, trimap=np.zeros((512, 512), np.uint8),
                     mask=np.zeros((512, 512), np.float32))


# ---------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def chs_file(tmp_path_factory, small_chs):
    path = tmp_path_factory.mktemp("chs") / "small.npz"
    small_chs.save(path)
    return path


def test_cli_reconstruct_writes_outputs(tmp_path, astronaut, astronaut_run, chs_file, capsys):
    from struct2hair.cli import main
    from struct2hair.formats import read_strands
    from struct2hair.hsd import HSD

    # The automatic hair region is tested above; a mask and a half-size portrait keep
    # these runs short.
    portrait, mask = tmp_path / "astronaut.png", tmp_path / "mask.png"
    Image.fromarray(astronaut).resize((256, 256), Image.LANCZOS).save(portrait)
    hair = Image.fromarray(astronaut_run[0].region.mask.astype(np.uint8) * 255)
    hair.resize((256, 256), Image.NEAREST).save(mask)
    out = tmp_path / "out"
    rc = main(["reconstruct", str(portrait), "--mask", str(mask),
               "--out", str(out / "hair.glb"), "--out", str(out / "hair.data"),
               "--strands", "1000", "--strokes", "12", "--chs", str(chs_file),
               "--method", "thesis"])
    assert rc == 0, capsys.readouterr().err
    glb, data = read_strands(out / "hair.glb"), read_strands(out / "hair.data")
    assert len(glb) == len(data) == 1000
    assert np.allclose(glb.points, data.points, atol=1e-5)
    hsd = HSD.load(out / "hsd.json")
    assert 1 <= len(hsd) <= 12 and hsd.meta["kind"] == "portrait"
    camera = AffineCamera.load(out / "camera.json")
    assert camera.image_size == (256, 256)
    preview = Image.open(out / "preview.png")
    assert preview.height == 512 and preview.width > 1024

    # The written camera can be fed back in; the landmarks stage is then skipped.
    rc = main(["reconstruct", str(portrait), "--mask", str(mask),
               "--out", str(tmp_path / "b.obj"),
               "--strands", "1000", "--strokes", "12", "--chs", str(chs_file),
               "--camera", str(out / "camera.json"), "--no-preview", "--method", "thesis"])
    assert rc == 0
    assert AffineCamera.load(tmp_path / "camera.json") == camera


def test_cli_errors(tmp_path, chs_file, capsys):
    from skimage import data

    from struct2hair.cli import main

    coffee = tmp_path / "coffee.png"
    Image.fromarray(data.coffee()).save(coffee)
    rc = main(["reconstruct", str(coffee), "--out", str(tmp_path / "h.glb"),
               "--chs", str(chs_file), "--strands", "1000", "--method", "thesis"])
    assert rc == 2 and "error[no_face]" in capsys.readouterr().err

    bad = tmp_path / "camera.json"
    bad.write_text(json.dumps({"P": [[1, 0, 0, 0]], "image_size": [1, 1]}))
    rc = main(["reconstruct", str(coffee), "--out", str(tmp_path / "h.glb"),
               "--camera", str(bad), "--chs", str(chs_file), "--method", "thesis"])
    assert rc == 2 and "error[invalid_camera]" in capsys.readouterr().err

    rc = main(["reconstruct", str(coffee), "--out", str(tmp_path / "h.png")])
    assert rc == 2 and "unknown hair format" in capsys.readouterr().err

    rc = main(["reconstruct", str(coffee), "--out", str(tmp_path / "h.glb"),
               "--strands", "50"])
    assert rc == 2 and "n_strands" in capsys.readouterr().err

    rc = main(["reconstruct", str(coffee), "--out", str(tmp_path / "h.glb"),
               "--method", "magic"])
    assert rc == 2 and "method" in capsys.readouterr().err


def test_run_options_override_only_what_they_name(pipeline):
    """A dict of run options overrides the pipeline's options field by field."""
    merged = pipeline.options_for({"n_strokes": 5})
    assert merged.n_strands == 1000 and merged.n_strokes == 5
    assert pipeline.options_for(None) is pipeline.options
    assert pipeline.options_for(PipelineOptions()).n_strands == 10_000
    with pytest.raises(InputError, match="n_strokes"):
        pipeline.options_for({"n_strokes": 0})


def test_chs_is_moved_into_the_head_frame(diffusion_head, small_chs):
    """A head in another frame (scaled, rotated, moved up 1.7 m like the USC head)."""
    from dataclasses import replace
    from types import SimpleNamespace

    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from struct2hair.pipeline import align_chs_to_head

    scale, rot = 1.2, Rotation.from_euler("y", 0.1).as_matrix()
    shift = np.array([0.01, 1.7, -0.02])

    def move(x):
        return np.asarray(x, np.float64) @ (scale * rot).T + shift

    moved = SimpleNamespace(roots=move(diffusion_head.roots),
                            landmarks=move(diffusion_head.landmarks))
    same, info = align_chs_to_head(small_chs, diffusion_head)
    assert same is small_chs and info["method"] == "none"

    on_standard = replace(small_chs, meta={**small_chs.meta, "library": {"head": "standard"}},
                          _version=None)
    aligned, info = align_chs_to_head(on_standard, moved)
    assert info["method"] == "landmarks"
    assert info["scale"] == pytest.approx(scale, rel=1e-6)
    assert np.allclose(aligned.points, move(small_chs.points), atol=1e-5)
    assert np.allclose(aligned.lengths, small_chs.lengths * scale, rtol=1e-5)

    fallback, info = align_chs_to_head(small_chs, moved)
    assert info["method"] == "roots"
    offsets = cKDTree(moved.roots).query(fallback.roots)[0]
    assert np.median(offsets) < 0.02


def test_result_records_how_the_face_was_found(astronaut_run):
    result, _ = astronaut_run
    assert result.face["detector"] == "dlib" and result.face["other_faces"] == []
    left, top, right, bottom = result.face["box"]
    assert left < result.landmarks[30, 0] < right and top < result.landmarks[30, 1] < bottom
    assert result.hsd.meta["face"] == result.face
    assert result.summary()["face"] == result.face


def test_result_carries_the_hair_colour(astronaut_run, pipeline, astronaut):
    result, _ = astronaut_run
    from struct2hair.formats.color import parse_color

    r, g, b = parse_color(result.hair_color)
    assert r > b and max(r, g, b) < 0.6  # the astronaut's hair is a mid brown
    assert result.hsd.meta["hair_color"] == result.hair_color
    assert result.summary()["hair_color"] == result.hair_color


def _rendered(head, strands, size=384):
    from struct2hair.eval_set import eval_camera
    from struct2hair.render import render_strands

    return render_strands(strands, eval_camera(size).P, size, head=head, seed=1,
                          background=np.array([190, 200, 210], np.uint8), face_features=True)


def _strand_lengths(strands) -> np.ndarray:
    return np.array([float(np.linalg.norm(np.diff(s, axis=0), axis=1).sum()) for s in strands])


def test_a_shaved_head_is_bald_not_an_error(pipeline, diffusion_head):
    from struct2hair.strands import Strands

    result = pipeline.run(_rendered(diffusion_head, Strands.empty(3)))
    assert any(w.startswith("bald:") for w in result.warnings)
    crown = [s for s in result.strands if s[0, 1] > np.median(diffusion_head.roots[:, 1])]
    assert all(length <= 0.02 for length in _strand_lengths(crown))
    assert result.hsd.meta["scalp"]["kind"] == "bald"


def test_a_shaved_head_with_the_fitted_method_is_bald_too(diffusion_head):
    """The fitted method never loads the CHS database; the bald / buzz path once read its
    alignment anyway (TypeError)."""
    from struct2hair.strands import Strands

    pipe = Pipeline(head=diffusion_head, options={"n_strands": 1000, "method": "fitted"})
    result = pipe.run(_rendered(diffusion_head, Strands.empty(3)))
    assert result.hsd.meta["scalp"]["kind"] == "bald"
    assert result.hsd.meta["chs_alignment"] is None
    # The result names the method asked for, with that method's stages.
    assert result.method == "fitted"
    assert set(result.timings) >= set(stages_for("fitted"))


def test_hair_combed_sleek_to_a_bun_is_found_not_taken_for_a_hat():
    """A bun of the seed-3 renders (512 px, the evaluation set's scene): its hair is
    combed sleek to the knot, so the temples show thin strands over skin, far more
    contrasted than the dense crown.  The headwear test took the crown for a cap by
    that texture ratio alone and the automatic path ended ``no_hair`` ("excluded as
    headwear"): a photo of a person with hair gave no hair.  The crown has strand
    texture of its own, so it is hair: the region is found and the pipeline, camera
    from the landmarks, grows hair."""
    from struct2hair.eval_set import EVAL_SEED_BASE, eval_camera, hair_region_mask
    from struct2hair.hair_region import hair_region
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands

    head, size, seed = standard_head(), 512, EVAL_SEED_BASE + 30_001
    bun, _ = generate_hairstyle("bun", head, seed=seed, n_strands=4000)
    camera = eval_camera(size, yaw_deg=-12.18, pitch_deg=-0.67)
    image = render_strands(bun, camera.P, size, head=head, seed=seed, face_features=True,
                           background=np.array([199, 202, 190], np.uint8))
    truth = hair_region_mask(render_ground_truth(bun, camera.P, size, head=head).mask)
    region = hair_region(image)
    assert not region.headwear.any() and not region.warnings
    assert mask_iou(region.mask, truth) > 0.8  # measured 0.92; before: no_hair
    result = Pipeline(head=head, options={"n_strands": 1000, "method": "fitted"}).run(image)
    assert result.hsd.meta["scalp"]["kind"] != "bald" and len(result.strands) >= 500


def test_a_buzz_cut_gets_uniform_short_strands(pipeline, diffusion_head):
    from struct2hair.library import generate_hairstyle

    buzz, _ = generate_hairstyle("buzz", diffusion_head, seed=5, n_strands=1000)
    result = pipeline.run(_rendered(diffusion_head, buzz))
    assert any(w.startswith("buzz:") for w in result.warnings)
    lengths = _strand_lengths(result.strands)
    assert len(lengths) > 300 and lengths.max() <= 0.015 and np.ptp(lengths) < 1e-3


def test_a_large_photo_works_on_the_head_crop_and_maps_back(pipeline, astronaut_run, astronaut):
    """A 1536 px photo: the image stages run on a 768 px head crop; camera, landmarks,
    hair region and sketch come back in the photo's pixels and agree with the 512 px run."""
    import cv2

    from struct2hair.evaluation import mask_iou

    small, _ = astronaut_run
    big = cv2.resize(astronaut, (1536, 1536), interpolation=cv2.INTER_CUBIC)
    result = pipeline.run(big)
    frame = result.hsd.meta["work_frame"]
    assert frame["scale"] < 1.0 and result.camera.image_size == (1536, 1536)
    assert result.region.mask.shape == (1536, 1536) and result.image.shape == big.shape
    np.testing.assert_allclose(result.camera.P, 3 * np.asarray(small.camera.P),
                               atol=0.03 * np.abs(3 * np.asarray(small.camera.P)).max())
    assert np.abs(result.landmarks - 3 * small.landmarks).mean() < 3.0
    down = cv2.resize(result.region.mask.astype(np.uint8), (512, 512),
                      interpolation=cv2.INTER_AREA) > 0
    assert mask_iou(down, small.region.mask) > 0.9
    strokes = result.sketch.strokes.points
    assert strokes[:, 0].max() > 512 and result.sketch.image_size == (1536, 1536)


# ---------------------------------------------------------------------- methods
def test_method_option_and_stages():
    assert PipelineOptions.parse(method="fitted").method == "fitted"
    with pytest.raises(InputError, match="method"):
        PipelineOptions.parse(method="magic")
    assert stages_for("thesis") == STAGES and stages_for("fitted") == FITTED_STAGES
    with pytest.raises(InputError):
        stages_for("magic")


def test_thesis_path_is_the_thesis_stages_unchanged(astronaut_run, pipeline):
    """The thesis run is exactly the chapter 4-5 stages composed by hand (what
    Pipeline.run did before the fitted method existed)."""
    from struct2hair import orientation as orient
    from struct2hair.diffusion import DiffusionOptions, diffuse_hairstyle
    from struct2hair.lifting import CHSIndex, build_hsd
    from struct2hair.sketch import extract_sketch

    result, _ = astronaut_run
    assert result.method == "thesis" and result.fitted is None
    opts = pipeline.options
    hair = result.region.mask.astype(bool)
    fld = orient.orientation_map(result.image, hair, method=opts.orientation_method,
                                 n_orientations=opts.n_orientations,
                                 wavelength=orient.DEFAULT_WAVELENGTH,
                                 refine_passes=opts.refine_passes)
    scalp = np.asarray(pipeline.head.roots, np.float64).mean(axis=0)
    sketch = extract_sketch(result.image, hair, fld, n_strokes=opts.n_strokes, seed=opts.seed,
                            scalp_center_uv=result.camera.project(scalp)[0])
    hsd = build_hsd(sketch.strokes, pipeline.chs, result.camera, pipeline.head,
                    index=CHSIndex(pipeline.chs, result.camera),
                    k_candidates=opts.k_candidates)
    strands = diffuse_hairstyle(hsd, pipeline.head, DiffusionOptions(
        n_strands=opts.n_strands, patch_size=opts.patch_size, fringe_ratio=opts.fringe_ratio,
        fringe_length=opts.fringe_length, seed=opts.seed))
    assert strands.allclose(result.strands, atol=0.0)


@pytest.fixture(scope="module")
def small_retrieval(diffusion_head):
    from struct2hair.retrieval import build_retrieval_library

    return build_retrieval_library(diffusion_head, count=8, n_strands=120, n_points=16,
                                   families=("buzz", "bob", "long_straight", "side_part"),
                                   progress=False)


def test_fitted_method_on_a_photo(diffusion_head, small_retrieval, astronaut):
    pipe = Pipeline(head=diffusion_head, retrieval=small_retrieval,
                    options={"n_strands": 1000, "n_strokes": 12, "method": "fitted"})
    calls = []
    result = pipe.run(astronaut, progress=lambda stage, f: calls.append((stage, f)))
    stages = [s for s, _ in calls]
    assert sorted(set(stages), key=stages.index) == list(FITTED_STAGES)
    fractions = [f for _, f in calls]
    assert all(b >= a - 1e-9 for a, b in zip(fractions, fractions[1:], strict=False))
    assert fractions[-1] == pytest.approx(1.0)
    assert result.method == "fitted" and result.sketch is None
    assert 500 <= len(result.strands) <= 1000
    sd = diffusion_head.signed_distance(result.strands.points)
    assert sd.min() > -1e-3
    # The HSD is made of deformed guides rooted on the head, with their source named.
    assert 1 <= len(result.hsd) <= 12 and result.hsd.meta["kind"] == "portrait"
    roots = [p["root"] for p in result.hsd.provenance]
    assert np.allclose(result.hsd.strokes.roots, diffusion_head.roots[roots], atol=1e-6)
    assert result.hsd.meta["candidates"][0]["family"] in ("bob", "side_part", "long_straight",
                                                           "buzz")
    assert set(FITTED_STAGES) | {"total"} <= set(result.timings)
    # The fitted method never needed the CHS database.
    assert pipe._chs is None
    summary = result.summary()
    assert summary["method"] == "fitted" and summary["n_strands"] == len(result.strands)


def test_hair_hidden_under_headwear_is_no_hair_with_the_reason():
    """A hat that leaves a few pixels of hair (grace_hopper's cap on the default head) is a
    clear ``no_hair`` naming the headwear for every method, not a tracing failure (thesis)
    or a crash in retrieval (fitted); enough hair passes."""
    from struct2hair.errors import NoHairError
    from struct2hair.hair_region import HairRegion
    from struct2hair.pipeline import _require_visible_hair

    landmarks = np.array([[100, 100], [200, 100], [200, 200], [100, 200]], float)  # 10^4 px
    hair = np.zeros((300, 300), bool)
    hair[60:65, 100:110] = True  # 50 px, 0.5 % of the face
    headwear = np.zeros_like(hair)
    headwear[20:60, 90:210] = True
    region = HairRegion(alpha=hair.astype(np.float32), mask=hair,
                        trimap=hair.astype(np.uint8) * 255, source="auto", headwear=headwear)
    with pytest.raises(NoHairError, match="only 50 px .*4800 px were excluded as headwear"):
        _require_visible_hair(hair, region, landmarks)
    hair[30:60, 100:200] = True  # 3,000 px: a short haircut's share of the face
    _require_visible_hair(hair, region, landmarks)


def test_thin_hair_is_measured_against_the_face_the_camera_places(tmp_path):
    """The too-little-hair threshold compares the region with the head's landmarks
    through the camera, not with the detected ones: a bald_sides horseshoe thinned to a
    size between the two hulls' 3 % (the detected jaw contour, which the camera fit
    leaves out, lies wider) is retrieved from the library with the landmark camera, as
    it is with the true one, instead of falling to the bald pre-step's few strands
    (with the detected hull: 27 strands and no retrieval)."""
    import cv2

    from struct2hair.camera import camera_from_landmarks
    from struct2hair.eval_set import load_eval_case, make_eval_set
    from struct2hair.head import standard_head
    from struct2hair.landmarks import find_face
    from struct2hair.pipeline import MIN_HAIR_FACE_RATIO

    head = standard_head()
    index = make_eval_set(tmp_path, count=1, seed=3, size=512, n_strands=2000, head=head,
                          families=("bald_sides",), progress=False)
    case = load_eval_case(tmp_path / index[0]["case"])

    def hull(points):
        return cv2.contourArea(cv2.convexHull(np.asarray(points, np.float32)[:, None]))

    detected = find_face(case.portrait).landmarks
    camera, _ = camera_from_landmarks(detected, head)
    placed, seen = hull(camera.project(head.landmarks)), hull(detected)
    # The render is deterministic: the detected jaw lies wider (1.12 times the area
    # when written), so some sizes fall between the two thresholds.
    assert seen > placed * 1.04, (seen, placed)
    # Keep the horseshoe's deepest pixels, as many as lie between the two thresholds.
    hair = case.trimap >= 128
    keep = int(round(MIN_HAIR_FACE_RATIO * np.sqrt(placed * seen)))
    assert hair.sum() > keep
    depth = cv2.distanceTransform(hair.astype(np.uint8), cv2.DIST_L2, 3)
    thin = np.zeros_like(hair)
    thin.flat[np.argsort(-depth, axis=None, kind="stable")[:keep]] = True
    result = Pipeline(head=head, options={"method": "fitted", "n_strands": 2000}).run(
        case.portrait, trimap=thin.astype(np.uint8) * 255)  # no band: exactly these pixels
    assert any("retrieved from the library" in w for w in result.warnings), result.warnings
    assert len(result.strands) == 2000


@pytest.fixture(scope="module")
def short_retrieval(diffusion_head):
    from struct2hair.retrieval import build_retrieval_library

    return build_retrieval_library(diffusion_head, count=9, n_strands=150, n_points=16,
                                   families=("shaved", "bun", "bob"), progress=False)


def test_fitted_method_retrieves_a_clipper_cut_instead_of_uniform_strands(
        diffusion_head, short_retrieval):
    """The scalp pre-step calls a clipper cut ``buzz``; the fitted method then retrieves it
    from the library (its lengths and flow), the near-tie with a bun (hair combed flat to
    a knot the front cannot see) going to the hairstyle with less hidden hair, instead of
    the thesis path's uniform 10 mm strands along the normals."""
    from struct2hair.library import generate_hairstyle

    shaved, _ = generate_hairstyle("shaved", diffusion_head, seed=11, n_strands=1000)
    pipe = Pipeline(head=diffusion_head, retrieval=short_retrieval,
                    options={"n_strands": 1500, "n_strokes": 12, "method": "fitted"})
    result = pipe.run(_rendered(diffusion_head, shaved))
    assert result.method == "fitted" and result.hsd.meta["scalp"]["kind"] == "buzz"
    assert any(w.startswith("buzz:") and "retrieved" in w for w in result.warnings)
    assert result.fitted.candidates[0]["family"] == "shaved"
    lengths = _strand_lengths(result.strands)
    assert len(lengths) > 300 and lengths.max() <= 0.03
    # Issue 11: a clipper cut is short strands, at most 15 mm (measured 13.5 mm at the
    # 95th percentile for a cut of 10 mm at most).
    assert np.percentile(lengths, 95) <= 0.015
    # Not the pre-step's uniform strands: lengths vary as the clipper cut's do.
    assert np.ptp(lengths) > 2e-3


def test_a_thick_buzz_cut_retrieves_no_hair_hidden_behind_the_head(diffusion_head):
    """A 3 cm buzz cut stands farther off the skull than the scalp step's buzz threshold
    (``hair``), but its region still ends above the ears: the fitted method weighs the
    hair hidden behind the head beyond the thickness the outline shows, so no bun (a
    cap from the front, its knot hidden) is retrieved or combined, and nothing grows
    longer than a crop."""
    from struct2hair.eval_set import eval_camera, hair_region_mask, trimap_from_mask
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth
    from struct2hair.retrieval import build_retrieval_library

    library = build_retrieval_library(diffusion_head, count=6, n_strands=150, n_points=16,
                                      families=("buzz", "bun", "shaved"), progress=False)
    buzz, _ = generate_hairstyle("buzz", diffusion_head, seed=6, n_strands=1000)
    camera = eval_camera(384)
    region = hair_region_mask(render_ground_truth(buzz, camera.P, 384,
                                                  head=diffusion_head).mask)
    pipe = Pipeline(head=diffusion_head, retrieval=library,
                    options={"n_strands": 1500, "n_strokes": 12, "method": "fitted"})
    result = pipe.run(_rendered(diffusion_head, buzz), trimap=trimap_from_mask(region),
                      camera=camera)
    scalp = result.hsd.meta["scalp"]
    assert scalp["kind"] == "hair" and scalp["extent_m"] > 0.015
    assert scalp["protrusion_m"] < 0.005  # an even crop: no knot stands off the outline
    assert result.hsd.meta["hidden_prior"] == {"weight": CROP_HIDDEN_WEIGHT,
                                              "layer_m": scalp["extent_m"],
                                              "orientation_weight": 0.5,
                                              "flow_margin_px": 0.0}
    assert "bun" not in {c["family"] for c in result.fitted.candidates}
    assert np.percentile(_strand_lengths(result.strands), 95) < 0.05
    # Hair thicker than a buzz cut and none below the nose: the curl prior reads the
    # whole region (a crop's flow: no curls).
    assert result.fitted.meta["curl"]["measured"] == "whole_region"
    assert result.fitted.meta["curl"]["probability"] == 0.0


def test_a_dense_buzz_cut_is_not_retrieved_as_a_crop_combed_flat():
    """A dense 16 mm buzz cut at 512 px: its 8 px orientation map follows the stubble's
    shading, and a crop combed flat fits it better than any buzz cut (the flow alone
    ranks ``short_straight`` first; not on the fitted method's 4 px map), but the scalp
    step says ``buzz``, so the silhouette
    and the hidden-hair prior decide: a buzz or clipper cut, its strands no longer than
    the photo's and none standing off the crown."""
    from struct2hair import orientation as orient
    from struct2hair.eval_set import eval_camera, hair_region_mask, trimap_from_mask
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth, render_strands
    from struct2hair.retrieval import build_retrieval_library, rank_hairstyles

    head, size = standard_head(), 512
    library = build_retrieval_library(head, count=12, n_strands=150, n_points=16,
                                      families=("buzz", "short_straight", "shaved"),
                                      progress=False)
    buzz, _ = generate_hairstyle("buzz", head, seed=3, n_strands=4000)
    camera = eval_camera(size)
    region = hair_region_mask(render_ground_truth(buzz, camera.P, size, head=head).mask)
    image = render_strands(buzz, camera.P, size, head=head, seed=1, face_features=True,
                           background=np.array([190, 200, 210], np.uint8))
    pipe = Pipeline(head=head, retrieval=library,
                    options={"n_strands": 1500, "n_strokes": 12, "method": "fitted"})
    result = pipe.run(image, trimap=trimap_from_mask(region), camera=camera)
    scalp, prior = result.hsd.meta["scalp"], result.hsd.meta["hidden_prior"]
    assert scalp["kind"] == "buzz" and prior["weight"] == 1.0
    assert prior["orientation_weight"] == 0.0
    # A buzz cut's map follows its shading: the curl prior does not read it.
    assert result.fitted.meta["curl"]["measured"] is None
    # On the thesis's 8 px map (where the rule was set) the photo's flow on its own would
    # have chosen the crop; on the fitted method's 4 px map the buzz cut's own flow
    # reads through the shading (17 deg against 42 at 8 px) and no crop leads.
    from struct2hair.fitted import ORIENTATION_WAVELENGTH

    by_flow = {}
    for lam in (orient.DEFAULT_WAVELENGTH, ORIENTATION_WAVELENGTH):
        field = orient.orientation_map(image, region, wavelength=lam)
        by_flow[lam] = rank_hairstyles(library, head, camera, region, theta=field.theta,
                                       confidence=field.confidence, hidden_weight=1.0,
                                       hidden_layer_m=scalp["extent_m"])
    assert by_flow[orient.DEFAULT_WAVELENGTH][0].family == "short_straight"
    assert by_flow[ORIENTATION_WAVELENGTH][0].family in ("buzz", "shaved")
    assert {c["family"] for c in result.fitted.candidates} <= {"buzz", "shaved"}
    lengths = _strand_lengths(result.strands)
    assert np.percentile(lengths, 95) <= 1.3 * buzz.lengths().max()
    # No crown strays: nothing stands farther off the scalp than the photo's hair does.
    crown = result.strands.points[:, 1] > np.median(head.roots[:, 1])
    truth_off = head.signed_distance(buzz.points).max()
    assert head.signed_distance(result.strands.points[crown]).max() <= truth_off + 0.005


def test_a_bun_whose_knot_the_outline_shows_keeps_it(diffusion_head):
    """A sparse (1,000-strand) sleek bun seen from the front is a cap (the scalp step
    says ``buzz``) too sparse for the hairline cue to read, so the prior against hidden
    hair retrieves a crop; turned 12°, its knot stands off beside the head, a bump in
    the outline's thickness no crop has, and the prior is off: the bun is retrieved with
    its knot and tail.  (A dense sleek bun seen from the front: the next tests.)"""
    from struct2hair.eval_set import eval_camera, hair_region_mask, trimap_from_mask
    from struct2hair.library import generate_hairstyle
    from struct2hair.pipeline import KNOT_PROTRUSION_M, SHORT_HAIR_HIDDEN_WEIGHT
    from struct2hair.render import render_ground_truth, render_strands
    from struct2hair.retrieval import build_retrieval_library

    library = build_retrieval_library(diffusion_head, count=6, n_strands=150, n_points=16,
                                      families=("buzz", "bun", "shaved"), progress=False)
    bun, _ = generate_hairstyle("bun", diffusion_head, seed=3, n_strands=1000,
                                params={"tie_height": 0.07, "bun_radius": 0.028,
                                        "tail_length": 0.26, "volume": 0.004})
    pipe = Pipeline(head=diffusion_head, retrieval=library,
                    options={"n_strands": 1500, "n_strokes": 12, "method": "fitted"})
    found = {}
    for yaw in (0.0, -12.0):
        camera = eval_camera(384, yaw_deg=yaw)
        region = hair_region_mask(render_ground_truth(bun, camera.P, 384,
                                                      head=diffusion_head).mask)
        image = render_strands(bun, camera.P, 384, head=diffusion_head, seed=1,
                               background=np.array([190, 200, 210], np.uint8),
                               face_features=True)
        found[yaw] = pipe.run(image, trimap=trimap_from_mask(region), camera=camera)
    front, turned = found[0.0], found[-12.0]
    assert front.hsd.meta["scalp"]["protrusion_m"] < KNOT_PROTRUSION_M
    assert front.hsd.meta["scalp"]["hairline_convergence"] is None
    assert front.hsd.meta["hidden_prior"]["weight"] == SHORT_HAIR_HIDDEN_WEIGHT
    assert front.fitted.candidates[0]["family"] != "bun"
    assert turned.hsd.meta["scalp"]["protrusion_m"] >= KNOT_PROTRUSION_M
    assert turned.hsd.meta["hidden_prior"]["weight"] == 0.0
    # With a knot on the outline the ranking reads the flow inside the outline's band.
    from struct2hair.fitted import ORIENTATION_WAVELENGTH
    from struct2hair.pipeline import KNOT_FLOW_MARGIN

    assert turned.hsd.meta["hidden_prior"]["flow_margin_px"] == (KNOT_FLOW_MARGIN
                                                                 * ORIENTATION_WAVELENGTH)
    assert front.hsd.meta["hidden_prior"]["flow_margin_px"] == 0.0
    assert turned.fitted.candidates[0]["family"] == "bun"
    assert np.percentile(_strand_lengths(turned.strands), 95) > 0.2  # the tail is kept


def _front_render(head, strands, size=512):
    """A front portrait of ``strands``, its exact hair region and its camera."""
    from struct2hair.eval_set import eval_camera, hair_region_mask
    from struct2hair.render import render_ground_truth, render_strands

    camera = eval_camera(size)
    region = hair_region_mask(render_ground_truth(strands, camera.P, size, head=head).mask)
    image = render_strands(strands, camera.P, size, head=head, seed=1, face_features=True,
                           background=np.array([190, 200, 210], np.uint8))
    return image, region, camera


@pytest.fixture(scope="module")
def sleek_caps():
    """A bun whose knot the front hides and a clipper cut, both within the buzz
    thickness of the skull seen from the front (standard head, 512 px)."""
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    head = standard_head()
    bun, _ = generate_hairstyle("bun", head, seed=3, n_strands=4000,
                                params={"tie_height": 0.03, "bun_radius": 0.028})
    shaved, _ = generate_hairstyle("shaved", head, seed=11, n_strands=4000)
    return head, {"bun": (bun, *_front_render(head, bun)),
                  "shaved": (shaved, *_front_render(head, shaved))}


def test_hair_drawn_to_a_tie_converges_from_the_hairline(sleek_caps):
    """Hair combed flat to a knot behind the head converges on its way up, so the skin
    shows between its strands at the hairline and not over the top; a clipper cut
    covers its scalp as evenly as the top's foreshortening lets it."""
    from struct2hair.pipeline import GATHERED_CONVERGENCE
    from struct2hair.scalp import hairline_convergence

    head, cases = sleek_caps
    found = {}
    for name, (_, image, region, camera) in cases.items():
        found[name] = hairline_convergence(image, region, camera.project(head.landmarks))
    assert 1.0 <= found["shaved"] < GATHERED_CONVERGENCE < found["bun"]
    # Hair the colour of the forehead cannot be told from it: no evidence either way.
    _, image, region, camera = cases["bun"]
    lm = camera.project(head.landmarks)
    flat = np.empty_like(image)
    flat[:] = image[int(lm[27, 1]), int(lm[27, 0])]  # the skin between the eyes
    assert hairline_convergence(flat, region, lm) is None
    with pytest.raises(InputError):
        hairline_convergence(image[:100], region, lm)


def _pipeline_orientation(image, region):
    """The fitted method's refined orientation map of ``region``, as Pipeline.run
    filters it."""
    from struct2hair import orientation as orient
    from struct2hair.fitted import ORIENTATION_WAVELENGTH
    from struct2hair.pipeline import PipelineOptions

    opts = PipelineOptions(method="fitted")
    raw = orient.orientation_map(image, region, method=opts.orientation_method,
                                 n_orientations=opts.n_orientations,
                                 wavelength=ORIENTATION_WAVELENGTH, refine_passes=0)
    return orient.refine_orientation(raw, opts.refine_passes, wavelength=ORIENTATION_WAVELENGTH)


def test_hair_drawn_to_a_tie_flows_up_to_the_top(sleek_caps):
    """Seen from the front, hair gathered to a hidden knot runs from the hairline up to
    the top of the head; a clipper cut's orientation map follows its shading, across
    that direction."""
    from struct2hair.pipeline import GATHERED_FLOW
    from struct2hair.scalp import hairline_flow

    head, cases = sleek_caps
    found = {}
    for name, (_, image, region, camera) in cases.items():
        field = _pipeline_orientation(image, region)
        found[name] = hairline_flow(field.theta, field.confidence, region,
                                    camera.project(head.landmarks))
    assert 0.0 < found["shaved"] < GATHERED_FLOW < found["bun"] < 1.0
    _, image, region, camera = cases["bun"]
    lm = camera.project(head.landmarks)
    assert hairline_flow(np.zeros(region.shape), None, np.zeros_like(region), lm) is None
    with pytest.raises(InputError, match="hair mask's size"):
        hairline_flow(np.zeros((10, 10)), None, region, lm)


def test_a_clipper_cut_whose_top_reads_converging_keeps_the_prior(sleek_caps, monkeypatch):
    """A clipper cut's foreshortened top can read as dense as a tie's over its hairline
    (one at 3.24 on the spare renders); its flow does not go up to the top, so the prior
    against hidden hair stays on and no knot is retrieved, while the bun keeps its knot.
    Here the ratio's floor is lowered until the clipper cut passes it, leaving the flow
    to decide."""
    import struct2hair.pipeline as pipeline_module
    from struct2hair.eval_set import trimap_from_mask
    from struct2hair.pipeline import GATHERED_FLOW
    from struct2hair.retrieval import build_retrieval_library

    head, cases = sleek_caps
    monkeypatch.setattr(pipeline_module, "GATHERED_CONVERGENCE", 1.0)
    library = build_retrieval_library(head, count=6, n_strands=150, n_points=16,
                                      families=("buzz", "bun", "shaved"), progress=False)
    pipe = Pipeline(head=head, retrieval=library,
                    options={"n_strands": 1500, "n_strokes": 12, "method": "fitted"})
    results = {name: pipe.run(image, trimap=trimap_from_mask(region), camera=camera)
               for name, (_, image, region, camera) in cases.items()}
    shaved, bun = results["shaved"].hsd.meta, results["bun"].hsd.meta
    assert shaved["scalp"]["hairline_convergence"] >= 1.0
    assert shaved["scalp"]["hairline_flow"] < GATHERED_FLOW
    assert shaved["hidden_prior"]["weight"] == 1.0
    assert "bun" not in {c["family"] for c in results["shaved"].fitted.candidates}
    assert bun["scalp"]["hairline_flow"] >= GATHERED_FLOW
    assert bun["hidden_prior"]["weight"] == 0.0


def test_a_sleek_bun_seen_from_the_front_keeps_its_knot(sleek_caps):
    """A bun seen from the front is a cap within the buzz thickness, its knot hidden;
    its strands converge from the hairline as hair drawn to a tie does, so the prior
    against hidden hair is off and the bun is retrieved with its coiled length, while a
    clipper cut of the same thickness keeps the prior and retrieves no knot."""
    from struct2hair.eval_set import trimap_from_mask
    from struct2hair.retrieval import build_retrieval_library

    head, cases = sleek_caps
    library = build_retrieval_library(head, count=6, n_strands=150, n_points=16,
                                      families=("buzz", "bun", "shaved"), progress=False)
    pipe = Pipeline(head=head, retrieval=library,
                    options={"n_strands": 1500, "n_strokes": 12, "method": "fitted"})
    results = {}
    for name, (_, image, region, camera) in cases.items():
        results[name] = pipe.run(image, trimap=trimap_from_mask(region), camera=camera)
    bun, shaved = results["bun"], results["shaved"]
    assert bun.hsd.meta["scalp"]["kind"] == "buzz"
    assert bun.hsd.meta["scalp"]["protrusion_m"] < 0.01  # the outline shows no knot
    assert bun.hsd.meta["scalp"]["hairline_flow"] is not None
    assert bun.hsd.meta["hidden_prior"]["weight"] == 0.0
    # A sleek cap is mostly the outline's band: the ranking reads all of its flow.
    assert bun.hsd.meta["hidden_prior"]["flow_margin_px"] == 0.0
    assert bun.fitted.candidates[0]["family"] == "bun"
    # The knot's coiled length is kept: with this small library the bun is blended with
    # the caps nearest it (each winner grows its share of the strands), and the bun's
    # share is as long as the truth's strands.
    truth = np.median(cases["bun"][0].lengths())
    lengths = _strand_lengths(bun.strands)
    assert np.mean(np.abs(lengths - truth) < 0.25 * truth) > 0.3
    assert shaved.hsd.meta["hidden_prior"]["weight"] == 1.0
    assert "bun" not in {c["family"] for c in shaved.fitted.candidates}
    assert np.percentile(_strand_lengths(shaved.strands), 95) <= 0.03


def test_fitted_method_keeps_a_bald_head_bald(diffusion_head, short_retrieval):
    from struct2hair.strands import Strands

    pipe = Pipeline(head=diffusion_head, retrieval=short_retrieval,
                    options={"n_strands": 1000, "n_strokes": 12, "method": "fitted"})
    result = pipe.run(_rendered(diffusion_head, Strands.empty(3)))
    assert any(w.startswith("bald:") for w in result.warnings)
    assert all(length <= 0.02 for length in _strand_lengths(result.strands))


def test_buzz_strands_leave_no_bald_stripe_round_the_head(diffusion_head):
    """With the whole picture under hair, a buzz cut's short strands grow on every root:
    the roots seen at a grazing angle (neither counted visible nor facing away) once made
    a bald stripe between the visible hair and the back."""
    from struct2hair.eval_set import eval_camera
    from struct2hair.scalp import short_hair_strands

    camera = eval_camera(256)
    everywhere = np.ones((256, 256), bool)
    strands = short_hair_strands(diffusion_head, camera, everywhere, kind="buzz",
                                 n_strands=len(diffusion_head.roots))
    assert len(strands) == len(diffusion_head.roots)


def test_sleek_caps_through_the_automatic_region(sleek_caps):
    """What a user gets (no trimap, camera from the landmarks): the automatic region of
    the sleek bun's strands still converge from its hairline, so the prior against
    hidden hair is off and the bun is retrieved; the clipper cut keeps the prior and
    gets no knot."""
    from struct2hair.pipeline import GATHERED_CONVERGENCE, GATHERED_FLOW
    from struct2hair.retrieval import build_retrieval_library

    head, cases = sleek_caps
    library = build_retrieval_library(head, count=6, n_strands=150, n_points=16,
                                      families=("buzz", "bun", "shaved"), progress=False)
    pipe = Pipeline(head=head, retrieval=library,
                    options={"n_strands": 1500, "n_strokes": 12, "method": "fitted"})
    results = {name: pipe.run(image) for name, (_, image, _, _) in cases.items()}
    bun, shaved = results["bun"], results["shaved"]
    assert bun.region.source == "auto"
    assert bun.hsd.meta["scalp"]["kind"] == shaved.hsd.meta["scalp"]["kind"] == "buzz"
    assert bun.hsd.meta["scalp"]["hairline_convergence"] >= GATHERED_CONVERGENCE
    assert bun.hsd.meta["hidden_prior"]["weight"] == 0.0
    assert bun.fitted.candidates[0]["family"] == "bun"
    # The clipper cut's automatic region reads about as converging as a tie's (2.88):
    # its flow, across the way to the top, keeps it a cut.
    scalp = shaved.hsd.meta["scalp"]
    assert (scalp["hairline_convergence"] < GATHERED_CONVERGENCE
            or scalp["hairline_flow"] < GATHERED_FLOW)
    assert shaved.hsd.meta["hidden_prior"]["weight"] == 1.0
    assert "bun" not in {c["family"] for c in shaved.fitted.candidates}
