"""Hair colour as the writers take it: one parser for ``'#rrggbb'`` and (r, g, b) floats.

Every writer takes the colour in **sRGB** (what a colour picker, a hex code and the
photo give) and converts it to **linear** RGB where the format means linear light:
glTF ``baseColorFactor`` and ``COLOR_0`` (glTF 2.0 §3.9.2: "linear"), USD
``displayColor`` (rendering colour space, linear) and cyHair colour arrays (read by
path tracers as linear reflectance).
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import InputError

__all__ = ["parse_color", "srgb_to_linear", "linear_to_srgb", "color_to_hex"]

_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def parse_color(color, name: str = "color") -> tuple[float, float, float] | None:
    """An sRGB colour as three floats in [0, 1].

    Parameters
    ----------
    color : str, sequence of 3 floats, or None
        ``'#rrggbb'`` (the ``#`` optional) or ``(r, g, b)`` floats in [0, 1]; None passes
        through (the format's default colour is used).
    name : str, optional
        How error messages name the argument.

    Returns
    -------
    tuple of 3 float or None

    Raises
    ------
    InputError
        On anything else: a malformed hex string, the wrong number of components,
        values outside [0, 1] (0–255 integers are refused rather than guessed), NaN.

    Examples
    --------
    >>> parse_color("#ff8000")
    (1.0, 0.5019607843137255, 0.0)
    >>> parse_color((0.2, 0.1, 0.05))
    (0.2, 0.1, 0.05)
    """
    if color is None:
        return None
    if isinstance(color, str):
        match = _HEX.match(color.strip())
        if match is None:
            raise InputError(f"{name} {color!r} is not a '#rrggbb' hex colour")
        digits = match.group(1)
        return tuple(int(digits[i:i + 2], 16) / 255.0 for i in (0, 2, 4))
    try:
        arr = np.asarray(color, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be '#rrggbb' or 3 floats in [0, 1], "
                         f"got {color!r}") from None
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise InputError(f"{name} must be '#rrggbb' or 3 floats in [0, 1], got {color!r}")
    if arr.min() < 0 or arr.max() > 1:
        raise InputError(f"{name} components must be in [0, 1] (sRGB), got {arr.tolist()}; "
                         "divide 0-255 values by 255")
    return tuple(float(c) for c in arr)


def srgb_to_linear(c) -> np.ndarray:
    """IEC 61966-2-1 sRGB transfer function, inverted: sRGB [0, 1] -> linear [0, 1]."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c) -> np.ndarray:
    """IEC 61966-2-1 sRGB transfer function: linear [0, 1] (clipped) -> sRGB [0, 1]."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def color_to_hex(color) -> str:
    """``'#rrggbb'`` of an sRGB colour (anything :func:`parse_color` takes)."""
    rgb = parse_color(color)
    return "#" + "".join(f"{int(round(c * 255)):02x}" for c in rgb)
