"""Hair colour estimate (struct2hair.hair_color) on synthetic portraits of known colour."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from struct2hair.errors import InputError, NoHairError
from struct2hair.formats.color import color_to_hex, parse_color
from struct2hair.hair_color import (
    delta_e76,
    estimate_hair_color,
    linear_to_srgb,
    srgb_to_linear,
)

COLOURS = {"black": (0.06, 0.05, 0.05), "brown": (0.36, 0.24, 0.15),
           "blonde": (0.85, 0.7, 0.45), "red": (0.6, 0.2, 0.08), "grey": (0.7, 0.7, 0.7)}


@pytest.fixture(scope="module")
def scene():
    from struct2hair.eval_set import eval_camera
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle
    from struct2hair.render import render_ground_truth

    head, size = standard_head(), 320
    camera = eval_camera(size)
    strands, _ = generate_hairstyle("shoulder_length", head, seed=5, n_strands=3000)
    strand_pixels = render_ground_truth(strands, camera.P, size, head=head).mask
    return head, camera, strands, strand_pixels, size


@pytest.mark.parametrize("name", list(COLOURS))
def test_estimate_matches_the_rendered_hair(scene, name):
    """The estimate from the automatic region's confident pixels is within CIE76 ΔE 10 of
    the rendered hair's colour (median linear RGB of the strand pixels inside the true
    hair, away from anti-aliased edges)."""
    from struct2hair.hair_region import hair_region
    from struct2hair.render import render_strands

    head, camera, strands, strand_pixels, size = scene
    image = render_strands(strands, camera.P, size, head=head, seed=1, face_features=True,
                           background=np.array([190, 200, 210], np.uint8),
                           hair_color=COLOURS[name])
    core = cv2.erode(strand_pixels.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    rendered = linear_to_srgb(np.median(srgb_to_linear(image[core] / 255.0), axis=0))
    estimate = estimate_hair_color(image, hair_region(image))
    assert delta_e76(rendered, parse_color(estimate.hex)) < 10.0
    assert estimate["n_pixels"] > 1000


def test_highlight_and_shadow_bracket_the_diffuse_colour():
    rng = np.random.default_rng(0)
    base = np.array([0.4, 0.25, 0.1])
    shade = rng.uniform(0.2, 1.0, (40, 40, 1))
    image = (linear_to_srgb(srgb_to_linear(base) * shade) * 255 + 0.5).astype(np.uint8)
    est = estimate_hair_color(image, np.ones((40, 40), bool))
    lum = [np.mean(parse_color(est[k])) for k in ("shadow", "hex", "highlight")]
    assert lum[0] < lum[1] < lum[2]
    # Shading keeps the chromaticity: the diffuse colour has the base's hue.
    r, g, b = srgb_to_linear(parse_color(est.hex))
    assert abs(g / r - 0.25 ** 2.2 / 0.4 ** 2.2) < 0.05


def test_hex_round_trip_and_errors():
    assert color_to_hex(parse_color("#1A2b3C")) == "#1a2b3c"
    for bad in ("#12345", "blue", 12, "#gggggg", (1, 2, 3)):
        with pytest.raises(InputError):
            parse_color(bad)
    with pytest.raises(NoHairError):
        estimate_hair_color(np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10), bool))
    with pytest.raises(InputError):
        estimate_hair_color(np.zeros((10, 10), np.uint8), np.ones((10, 10), bool))


def test_pipeline_option_overrides_and_validates():
    from struct2hair.pipeline import PipelineOptions

    assert PipelineOptions(hair_color="#AA3300").hair_color == "#aa3300"
    with pytest.raises(InputError, match="hair_color"):
        PipelineOptions.parse({"hair_color": "red"})
