"""The formats package: public names, codec table, colour, compact glTF, OBJ lines."""

import numpy as np
import pytest

from struct2hair import formats
from struct2hair.errors import FormatError, InputError
from struct2hair.strands import Strands

# Every name `from struct2hair.formats import ...` offered before it became a package.
OLD_PUBLIC = ["FORMATS", "CONTENT_TYPES", "HEAD_FORMATS", "read_strands", "write_strands",
              "strands_to_bytes", "strands_from_bytes", "read_data", "write_data", "read_hair",
              "write_hair", "read_glb", "write_glb", "read_obj", "write_obj", "read_usd",
              "write_usd", "head_arrays", "load_head_dir", "convert_file"]


def _wavy(n_strands=40, n_points=100, seed=0) -> Strands:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n_points)[:, None]
    out = []
    for _ in range(n_strands):
        root = rng.normal(0, 0.05, 3) + [0, 0.1, 0]
        phase, amp = rng.uniform(0, 6), rng.uniform(0.002, 0.01)
        out.append(root + np.hstack([amp * np.sin(20 * t + phase), -0.25 * t,
                                     amp * np.cos(17 * t + phase)]))
    return Strands.from_list(out)


def test_every_old_public_name_still_imports():
    for name in OLD_PUBLIC:
        assert name in formats.__all__
        exec(f"from struct2hair.formats import {name}", {})  # noqa: S102
    assert formats.FORMATS == (".data", ".hair", ".glb", ".obj", ".usda", ".usdc")


def test_codec_table_has_one_codec_per_format():
    assert set(formats.LOADERS) == set(formats.FORMATS)
    for ext, codec in formats.LOADERS.items():
        assert codec.ext == ext and codec.content_type == formats.CONTENT_TYPES[ext]
    assert {e for e, c in formats.LOADERS.items() if c.holds_head} == {".glb", ".usda", ".usdc"}


def test_stroke_json_is_public_and_used_by_hsd_and_sketch():
    from struct2hair import hsd, sketch
    from struct2hair.formats import strokes

    assert hsd.strokes_to_json is strokes.strokes_to_json
    assert sketch.strokes_from_json is strokes.strokes_from_json


@pytest.mark.parametrize("color, expected", [
    ("#ff8000", (1.0, 128 / 255, 0.0)), ("00ff00", (0.0, 1.0, 0.0)),
    ((0.2, 0.3, 0.4), (0.2, 0.3, 0.4)), (None, None)])
def test_parse_color(color, expected):
    assert formats.parse_color(color) == pytest.approx(expected) if expected else \
        formats.parse_color(color) is None


@pytest.mark.parametrize("bad", ["#ff80", "red", (255, 128, 0), (0.1, 0.2), (np.nan, 0, 0), 3])
def test_parse_color_refuses(bad):
    with pytest.raises(InputError, match="color"):
        formats.parse_color(bad)


@pytest.mark.parametrize("ext", [".glb", ".hair", ".usda", ".usdc"])
def test_color_round_trips(tmp_path, ext):
    strands = _wavy(5, 10)
    path = tmp_path / f"a{ext}"
    formats.write_strands(path, strands, color="#c8a050")
    assert formats.read_color(path) == pytest.approx((200 / 255, 160 / 255, 80 / 255), abs=1e-5)
    assert formats.read_strands(path) == strands  # geometry unchanged by the colour


def test_color_is_linear_in_gltf_and_usd(tmp_path):
    from pxr import Usd, UsdGeom

    strands = _wavy(3, 5)
    formats.write_strands(tmp_path / "a.glb", strands, color=(0.5, 0.5, 0.5))
    document, _ = formats.glb._glb_chunks((tmp_path / "a.glb").read_bytes())
    factor = document["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"]
    assert factor[:3] == pytest.approx([0.21404] * 3, abs=1e-4)  # sRGB 0.5 in linear light
    formats.write_strands(tmp_path / "a.usda", strands, color=(0.5, 0.5, 0.5))
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    prim = stage.GetPrimAtPath("/Hairstyle/Hair")
    assert list(UsdGeom.BasisCurves(prim).GetDisplayColorAttr().Get()[0]) == pytest.approx(
        [0.21404] * 3, abs=1e-4)
    formats.write_strands(tmp_path / "a.obj", strands, color="#ffffff")  # no place for it
    assert formats.read_color(tmp_path / "a.obj") is None


def test_tip_color_gives_root_to_tip_vertex_colours(tmp_path):
    strands = _wavy(4, 11)
    formats.write_glb(tmp_path / "a.glb", strands, color="#402010", tip_color="#c08040")
    document, binary = formats.glb._glb_chunks((tmp_path / "a.glb").read_bytes())
    primitive = document["meshes"][0]["primitives"][0]
    rgba = formats.glb._gltf_accessor(document, binary, primitive["attributes"]["COLOR_0"],
                                      ("VEC4",)).astype(float) / 255
    factor = np.array(document["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"][:3])
    linear = rgba[:, :3] * factor
    srgb = formats.linear_to_srgb(linear)
    assert srgb[0] == pytest.approx(np.array([0x40, 0x20, 0x10]) / 255, abs=3e-3)
    assert srgb[10] == pytest.approx(np.array([0xc0, 0x80, 0x40]) / 255, abs=3e-3)
    assert np.all(np.diff(srgb[:11, 0]) > 0)  # brighter along the strand
    formats.write_strands(tmp_path / "a.hair", strands, color="#402010", tip_color="#c08040")
    _, attrs = formats.read_hair(tmp_path / "a.hair", return_attributes=True)
    assert attrs["color"].shape == (strands.n_points, 3)
    assert formats.linear_to_srgb(attrs["color"][10]) == pytest.approx(
        np.array([0xc0, 0x80, 0x40]) / 255, abs=1e-3)


def test_writers_taper_the_width(tmp_path):
    from pxr import Usd, UsdGeom

    strands = _wavy(3, 10)
    formats.write_strands(tmp_path / "a.hair", strands)
    _, attrs = formats.read_hair(tmp_path / "a.hair", return_attributes=True)
    first = attrs["thickness"][:10]
    assert first[0] == pytest.approx(formats.DEFAULT_HAIR_WIDTH)
    assert first[-1] == pytest.approx(formats.DEFAULT_HAIR_WIDTH * formats.DEFAULT_TIP_RATIO)
    assert np.all(np.diff(first) < 0)
    formats.write_strands(tmp_path / "a.usda", strands)
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hairstyle/Hair"))
    assert curves.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    assert np.asarray(curves.GetWidthsAttr().Get()) == pytest.approx(attrs["thickness"])


def test_unknown_writer_option_is_an_error(tmp_path):
    with pytest.raises(InputError, match="option"):
        formats.write_strands(tmp_path / "a.data", _wavy(2, 3), compact=True)
    with pytest.raises(InputError, match="option"):
        formats.write_strands(tmp_path / "a.glb", _wavy(2, 3), bogus=1)
