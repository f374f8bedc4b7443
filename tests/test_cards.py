"""Hair cards: outside the head, covering the hair, textured with alpha, with LODs."""

import json
import struct

import numpy as np
import pytest

from struct2hair import cards as hc
from struct2hair.errors import InputError


@pytest.fixture(scope="module")
def scene():
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    head = standard_head()
    strands = generate_hairstyle("shoulder_length", head, seed=3, n_strands=2000)[0]
    built = hc.build_cards(strands, head, lod_cards=(400, 150, 60), color="#8a5a30",
                           texture_size=256, seed=0)
    return head, strands, built


def test_cards_never_enter_the_head(scene):
    head, _, built = scene
    rng = np.random.default_rng(0)
    for level in built.levels:
        tri = level.vertices[level.faces].astype(np.float64)
        w = rng.dirichlet([1, 1, 1], size=(len(tri), 6))  # 6 random points per triangle
        points = np.einsum("fkc,fcd->fkd", w, tri).reshape(-1, 3)
        assert head.signed_distance(points).min() > 0
        assert head.signed_distance(level.vertices).min() > 0


def test_cards_cover_the_hair_in_the_front_view(scene):
    head, strands, built = scene
    assert hc.card_coverage(built, strands, head, lod=0, size=256) >= 0.85


def test_uvs_run_root_to_tip_inside_the_atlas(scene):
    _, _, built = scene
    for level in built.levels:
        assert level.uvs.min() >= 0 and level.uvs.max() <= 1
        per_card = level.vertices.shape[0] // level.n_cards
        v = level.uvs[:, 1].reshape(level.n_cards, per_card)
        assert np.all(v[:, :2] == 0) and np.all(v[:, -2:] == 1)  # root row, tip row
        assert np.all(np.diff(v[:, ::2], axis=1) > 0)


def test_cards_face_away_from_the_head(scene):
    head, _, built = scene
    level = built.levels[0]
    tri = level.vertices[level.faces].astype(np.float64)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = head.sdf_gradient(tri.mean(axis=1))
    assert np.mean((normal * outward).sum(axis=1) > 0) > 0.9


def test_texture_has_alpha_in_the_hair_colour(scene):
    _, _, built = scene
    alpha = built.texture[..., 3]
    assert built.texture.dtype == np.uint8 and built.texture.shape == (256, 256, 4)
    assert (alpha < 90).mean() > 0.05 and (alpha > 200).mean() > 0.3  # gaps and strands
    opaque = built.texture[alpha > 200][:, :3].astype(float).mean(axis=0) / 255
    assert opaque == pytest.approx(np.array([0x8a, 0x5a, 0x30]) / 255, abs=0.12)


def test_lod_triangle_counts_decrease(scene):
    _, _, built = scene
    triangles = [lv.n_triangles for lv in built.levels]
    assert triangles == sorted(triangles, reverse=True) and len(set(triangles)) == 3
    assert [lv.n_cards for lv in built.levels] == [400, 150, 60]


def test_cards_glb_has_lods_texture_and_budgets(scene, tmp_path):
    import trimesh

    head, _, built = scene
    hc.write_cards(tmp_path / "cards.glb", built, head=head)  # validated at session end
    raw = (tmp_path / "cards.glb").read_bytes()
    (json_len,) = struct.unpack_from("<I", raw, 12)
    document = json.loads(raw[20:20 + json_len])
    lod0 = next(n for n in document["nodes"] if n["name"] == "hair_cards_lod0")
    assert len(lod0["extensions"]["MSFT_lod"]["ids"]) == 2
    material = document["materials"][0]
    assert material["alphaMode"] == "MASK" and material["doubleSided"] is True
    assert document["images"][0]["mimeType"] == "image/png"
    budgets = document["asset"]["extras"]["hair_cards"]
    assert [lv["triangles"] for lv in budgets["lods"]] == [lv.n_triangles for lv in built.levels]
    assert budgets["texture"]["width"] == 256 and budgets["hair_color"] == "#8a5a30"
    scene_mesh = trimesh.load(tmp_path / "cards.glb")
    names = set(scene_mesh.geometry)
    assert any("lod0" in n for n in names) and any("head" in n for n in names)


def test_cards_refuse_bad_input(scene):
    head, strands, _ = scene
    with pytest.raises(InputError, match="Head"):
        hc.build_cards(strands, (head.vertices, head.faces))
    with pytest.raises(InputError, match="decreasing"):
        hc.build_cards(strands, head, lod_cards=(10, 20))
    with pytest.raises(InputError, match="color"):
        hc.build_cards(strands, head, color="brownish")
    with pytest.raises(InputError, match=".glb"):
        hc.write_cards("cards.png", scene[2])


def test_cards_cli(scene, tmp_path):
    from struct2hair.cli import main
    from struct2hair.formats import write_data

    head, strands, _ = scene
    write_data(tmp_path / "hair.data", strands.subset(np.arange(300)))
    from struct2hair.head import save_head

    save_head(head, tmp_path / "head")
    assert main(["cards", str(tmp_path / "hair.data"), "--out", str(tmp_path / "c.glb"),
                 "--cards", "40", "--lods", "2", "--head", str(tmp_path / "head"),
                 "--texture", "128", "--color", "#202020"]) == 0
    assert (tmp_path / "c.glb").stat().st_size > 1000
    assert main(["cards", str(tmp_path / "hair.data"), "--out", str(tmp_path / "d.glb"),
                 "--lods", "9"]) == 2
