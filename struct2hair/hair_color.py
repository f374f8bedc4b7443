"""The colour of the hair in a portrait, for the assets and previews.

The hair's pixels mix the strands' albedo with shading: dark in the shadows between
locks, near white on the specular highlights, blended with the background on the matte's
border.  The estimate therefore uses only *confident* hair pixels (matte α ≥ 0.95, away
from the border) and averages them in *linear* RGB (light adds linearly; averaging sRGB
codes would darken the result), after dropping the darkest and brightest
:data:`TRIM_FRACTION` by luminance (shadow and highlight).  The mean of the remaining
band is the diffuse colour; the highlight and shadow means are returned too.

Colours are ``'#rrggbb'`` sRGB hex strings (``hsd.meta['hair_color']``, the glTF / USD /
cyHair writers), see :func:`~struct2hair.formats.color.parse_color`.
"""

from __future__ import annotations

import cv2
import numpy as np

from .errors import InputError, NoHairError
from .formats.color import color_to_hex, linear_to_srgb, parse_color, srgb_to_linear
from .masks import as_mask

# The colour conversions live in one place, struct2hair.formats.color (re-exported here).
__all__ = ["TRIM_FRACTION", "HairColor", "estimate_hair_color", "parse_color",
           "color_to_hex", "srgb_to_linear", "linear_to_srgb", "delta_e76"]

#: Share of the confident hair pixels dropped at each end of the luminance range.
TRIM_FRACTION = 0.15
def delta_e76(srgb_a, srgb_b) -> float:
    """CIE76 colour difference of two sRGB colours in [0, 1] (D65 CIELAB)."""
    lab = cv2.cvtColor(np.array([[srgb_a, srgb_b]], np.float32), cv2.COLOR_RGB2LAB)[0]
    return float(np.linalg.norm(lab[0].astype(np.float64) - lab[1]))


class HairColor(dict):
    """``{'hex', 'srgb', 'highlight', 'shadow', 'n_pixels'}`` of a hair colour estimate."""

    @property
    def hex(self) -> str:
        return self["hex"]


def estimate_hair_color(image, region) -> HairColor:
    """Robust hair colour of a portrait from its confident hair pixels.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The portrait, sRGB.
    region : HairRegion or array_like (H, W)
        The hair: a :class:`~struct2hair.hair_region.HairRegion` (its matte's α ≥ 0.95
        pixels are used) or a mask (bool, 0/1, 0/255 or alpha; eroded by 2 pixels).

    Returns
    -------
    HairColor
        ``hex`` ('#rrggbb' sRGB, the diffuse colour), ``srgb`` (floats), ``highlight``
        and ``shadow`` ('#rrggbb', the means of the brightest / darkest trimmed parts),
        ``n_pixels`` (pixels used).

    Raises
    ------
    InputError
        If the image is not (H, W, 3) uint8 or the mask's size differs.
    NoHairError
        If fewer than 20 confident hair pixels remain.

    References
    ----------
    Thesis §4.1.1 (the matte α of eq. 4.1 gives the confident pixels); IEC 61966-2-1
    (sRGB transfer function).

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((20, 20, 3), np.uint8); img[:] = (120, 80, 40)
    >>> estimate_hair_color(img, np.ones((20, 20), bool)).hex
    '#785028'
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise InputError(f"the portrait must be an (H, W, 3) uint8 RGB array, got shape "
                         f"{img.shape} and dtype {img.dtype}")
    alpha = getattr(region, "alpha", None)
    if alpha is not None:
        confident = np.asarray(alpha) >= 0.95
        if confident.shape != img.shape[:2]:
            raise InputError("the hair region does not fit the portrait")
    else:
        mask = as_mask(region, img.shape, what="the hair mask").astype(np.uint8)
        confident = cv2.erode(mask, np.ones((5, 5), np.uint8)).astype(bool)
        if confident.sum() < 20:
            confident = mask.astype(bool)
    pixels = img[confident].astype(np.float64) / 255.0
    if pixels.shape[0] < 20:
        raise NoHairError(f"only {pixels.shape[0]} confident hair pixels: too few to tell "
                          "the hair's colour")
    linear = srgb_to_linear(pixels)
    luminance = linear @ np.array([0.2126, 0.7152, 0.0722])
    lo, hi = np.quantile(luminance, [TRIM_FRACTION, 1.0 - TRIM_FRACTION])
    body = linear[(luminance >= lo) & (luminance <= hi)]
    if body.shape[0] < 10:
        body = linear
    diffuse = linear_to_srgb(body.mean(axis=0))
    shadow = linear_to_srgb(linear[luminance <= lo].mean(axis=0))
    highlight = linear_to_srgb(linear[luminance >= hi].mean(axis=0))
    return HairColor(hex=_hex(diffuse), srgb=[round(float(v), 4) for v in diffuse],
                     highlight=_hex(highlight), shadow=_hex(shadow),
                     n_pixels=int(pixels.shape[0]))


def _hex(srgb) -> str:
    # linear_to_srgb's output is in [0, 1] up to rounding (1.055 - 0.055 may exceed 1 by an
    # ulp), which parse_color would refuse.
    return color_to_hex(np.clip(np.asarray(srgb, np.float64), 0.0, 1.0))
