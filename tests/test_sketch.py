"""The 2D hair sketch (§4.3.2), the chapter-4 pipeline and the ``struct2hair sketch`` CLI."""

from __future__ import annotations

import json
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from struct2hair.errors import FormatError, InputError, NoHairError
from struct2hair.sketch import (
    SKETCH_STEPS,
    Sketch,
    draw_strands,
    extract_sketch,
    stages_figure,
    stroke_colors,
)

H, W = 150, 170
CENTRE = np.array([85.0, -30.0])  # hair falls radially from above the image


def _falling_hair():
    """Radial flow from CENTRE (hair falling from a crown), inside a band of 'hair'."""
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    theta = np.mod(np.arctan2(vv - CENTRE[1], uu - CENTRE[0]), np.pi).astype(np.float32)
    r = np.hypot(uu - CENTRE[0], vv - CENTRE[1])
    mask = (r > 50) & (r < 170) & (vv > 5) & (vv < H - 5) & (uu > 5) & (uu < W - 5)
    theta[~mask] = np.nan
    return SimpleNamespace(theta=theta, confidence=mask.astype(np.float32)), mask


@pytest.fixture(scope="module")
def falling_sketch():
    field, mask = _falling_hair()
    return extract_sketch(None, mask, field, n_strokes=12, seed=3,
                          scalp_center_uv=CENTRE), field, mask


def test_sketch_strokes_are_cluster_centres_root_first(falling_sketch):
    sk, field, mask = falling_sketch
    assert 1 <= len(sk.strokes) <= 12
    assert len(sk.connected) >= len(sk.strokes)
    clustered = sk.connected.lengths() >= sk.params["clustering"]["min_length"]
    assert sk.member_count.sum() == clustered.sum() == sk.params["clustering"]["clustered"]
    assert np.all(np.diff(sk.member_count) <= 0)  # most populous stroke first
    # every stroke is one of the connected strands (a medoid), root end first
    connected = {tuple(np.round(s[0], 3)) + tuple(np.round(s[-1], 3)) for s in sk.connected}
    for stroke in sk.strokes:
        assert tuple(np.round(stroke[0], 3)) + tuple(np.round(stroke[-1], 3)) in connected
        assert np.linalg.norm(stroke[0] - CENTRE) < np.linalg.norm(stroke[-1] - CENTRE)
    # strokes follow the radial flow: direction root -> tip points away from the centre
    for stroke in sk.strokes:
        chord = stroke[-1] - stroke[0]
        radial = stroke[0] - CENTRE
        cos = chord @ radial / (np.linalg.norm(chord) * np.linalg.norm(radial))
        assert cos > 0.95
    # strokes spread over the hair rather than sitting in one place
    angles = np.arctan2(*(sk.strokes.roots - CENTRE).T[::-1])
    assert np.ptp(angles) > 0.6


def test_sketch_is_deterministic_and_fewer_strokes_when_few_strands(falling_sketch):
    sk, field, mask = falling_sketch
    calls = []
    again = extract_sketch(None, mask, field, n_strokes=12, seed=3, scalp_center_uv=CENTRE,
                           progress=lambda step, fraction: calls.append((step, fraction)))
    assert again.strokes == sk.strokes
    # the one progress protocol: (step, fraction of this call), each step as it starts
    assert calls == [("tracing", 0.0), ("connection", pytest.approx(1 / 3)),
                     ("clustering", pytest.approx(2 / 3)), ("clustering", 1.0)]
    # the strokes are exactly the CHS clustering's centres (run here with numba's default
    # threads; extract_sketch runs it on one thread)
    from struct2hair.chs import cluster_strands

    pool = sk.connected.subset(sk.connected.lengths() >= sk.params["clustering"]["min_length"])
    direct = cluster_strands(pool, len(sk.strokes), seed=3)
    order = np.argsort(-direct.member_count, kind="stable")
    assert direct.centres.subset(order) == sk.strokes
    many = extract_sketch(None, mask, field, n_strokes=10_000, seed=3)
    assert len(many.strokes) == many.params["clustering"]["clustered"] < 10_000
    assert np.all(many.strokes.lengths() >= 20.0)


def test_sketch_json_round_trip(falling_sketch, tmp_path):
    sk, _, _ = falling_sketch
    doc = sk.to_json()
    assert json.loads(json.dumps(doc)) == doc
    assert doc["image_size"] == {"width": W, "height": H}
    back = Sketch.from_json(json.dumps(doc))
    assert back.strokes.allclose(sk.strokes, atol=0.006)
    assert back.member_count.tolist() == sk.member_count.tolist()
    assert len(back.traced) == 0  # strands are only stored on request
    full = Sketch.load(sk.save(tmp_path / "s.json", include_strands=True))
    assert full.connected.allclose(sk.connected, atol=0.006)
    assert full.params["tracing"]["seed_spacing"] == 5.0


@pytest.mark.parametrize("doc, match", [
    ("not json", "JSON"),
    ({"format": "other"}, "not a sketch"),
    ({"format": "struct2hair.sketch", "version": 9}, "version"),
    ({"format": "struct2hair.sketch", "version": 1, "image_size": {"width": 3}}, "image_size"),
    ({"format": "struct2hair.sketch", "version": 1, "image_size": {"width": 3, "height": 3},
      "strokes": [[[0, 1, 2]]]}, "u, v"),
    ({"format": "struct2hair.sketch", "version": 1, "image_size": {"width": 3, "height": 3},
      "strokes": [[[0, "x"]]]}, "non-numeric"),
])
def test_sketch_json_rejects_malformed(doc, match):
    with pytest.raises(FormatError, match=match):
        Sketch.from_json(doc if isinstance(doc, str) else json.dumps(doc))


def test_extract_sketch_errors():
    field, mask = _falling_hair()
    with pytest.raises(NoHairError):
        extract_sketch(None, np.zeros_like(mask), field)
    with pytest.raises(InputError, match="does not match"):
        extract_sketch(np.zeros((10, 10, 3), np.uint8), mask, field)
    with pytest.raises(InputError, match="strokes"):
        extract_sketch(None, mask, field, n_strokes=0)
    with pytest.raises(InputError, match="unknown tracing option"):
        extract_sketch(None, mask, field, tracing={"seed_spacin": 3})
    with pytest.raises(InputError, match="scalp_center_uv"):
        extract_sketch(None, mask, field, scalp_center_uv="top")
    flat = SimpleNamespace(theta=field.theta, confidence=np.zeros_like(field.confidence))
    with pytest.raises(NoHairError, match="c_low"):  # no confidence anywhere: nothing traced
        extract_sketch(None, mask, flat, tracing={"seed_min_confidence": True})


def test_pictures_draw_each_stroke_in_its_colour(falling_sketch):
    sk, field, mask = falling_sketch
    image = np.full((H, W, 3), 200, np.uint8)
    colors = stroke_colors(len(sk.strokes))
    assert len({tuple(c) for c in colors}) == len(colors)
    pic = draw_strands(image, sk.strokes, mark_roots=True, thickness=2)
    assert pic.shape == image.shape and pic.dtype == np.uint8
    for stroke, col in zip(sk.strokes, colors, strict=True):
        mid = np.rint(stroke[len(stroke) // 2]).astype(int)
        patch = pic[mid[1] - 1:mid[1] + 2, mid[0] - 1:mid[0] + 2].reshape(-1, 3).astype(int)
        assert np.abs(patch - col).sum(axis=1).min() < 90
    fig = stages_figure(image, field, sk, height=100)
    assert fig.shape[0] == 100 and fig.shape[1] > 4 * 100


# ---------------------------------------------------------------------------- pipeline + CLI
@pytest.fixture(scope="module")
def astronaut_sketch_dir(tmp_path_factory, astronaut):
    from struct2hair.cli import main

    folder = tmp_path_factory.mktemp("sketch")
    portrait = folder / "astronaut.png"
    cv2.imwrite(str(portrait), cv2.cvtColor(astronaut, cv2.COLOR_RGB2BGR))
    out = folder / "out"
    assert main(["sketch", str(portrait), "--out", str(out), "--strokes", "20"]) == 0
    return out


def test_cli_sketch_writes_every_file(astronaut_sketch_dir, astronaut):
    out = astronaut_sketch_dir
    theta = np.load(out / "orientation.npy")
    conf = np.load(out / "confidence.npy")
    assert theta.shape == conf.shape == astronaut.shape[:2]
    assert theta.dtype == conf.dtype == np.float32
    hair = np.isfinite(theta)
    assert 0.01 < hair.mean() < 0.6  # some hair, not the whole picture
    assert np.all((theta[hair] >= 0) & (theta[hair] < np.pi))
    assert np.all(conf[~hair] == 0)
    doc = json.loads((out / "sketch.json").read_text())
    sk = Sketch.from_json(doc)
    assert 1 <= len(sk.strokes) <= 20
    assert doc["image_size"] == {"width": 512, "height": 512}
    assert set(doc["params"]["timings_s"]) == set(SKETCH_STEPS)
    # strokes lie in the hair and run root -> tip away from the scalp centre
    pix = np.rint(sk.strokes.points).astype(int)
    assert hair[pix[:, 1], pix[:, 0]].mean() > 0.95
    centre = sk.scalp_center_uv
    d_root = np.linalg.norm(sk.strokes.roots - centre, axis=1)
    d_tip = np.linalg.norm(sk.strokes.tips - centre, axis=1)
    assert np.all(d_root <= d_tip + 1.0)
    for name in ("orientation.png", "confidence.png", "traced.png", "sketch.png"):
        pic = cv2.imread(str(out / name))
        assert pic is not None and pic.shape == (512, 512, 3), name


def test_cli_sketch_bad_inputs_exit_2(tmp_path, astronaut, capsys):
    from struct2hair.cli import main

    portrait = tmp_path / "p.png"
    cv2.imwrite(str(portrait), cv2.cvtColor(astronaut[:128, :128], cv2.COLOR_RGB2BGR))
    not_image = tmp_path / "x.png"
    not_image.write_bytes(b"this is not an image")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((64, 64), 255, np.uint8))
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), np.zeros((128, 128), np.uint8))
    out = str(tmp_path / "out")
    cases = [
        ([str(not_image)], "invalid_image"),
        ([str(portrait), "--trimap", str(small)], "invalid_image"),
        ([str(portrait), "--trimap", str(empty)], "no_hair"),
        ([str(portrait), "--trimap", str(small), "--mask", str(small)], "invalid_input"),
        ([str(portrait), "--strokes", "0"], "invalid_input"),
        ([str(portrait), "--out", str(not_image)], "invalid_input"),  # --out is a file
    ]
    for args, code in cases:
        capsys.readouterr()
        assert main(["sketch", *args] + ([] if "--out" in args else ["--out", out])) == 2, args
        assert f"error[{code}]" in capsys.readouterr().err, args
