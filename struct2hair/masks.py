"""One convention for hair masks and mattes, used by every loader and stage.

A hair mask reaches the library in many shapes: a ``bool`` array, a ``uint8`` image of
0/1 (as ``cv2`` and ``numpy`` comparisons produce) or of 0/255 (as painted and saved),
a soft matte of 0–255, or a float alpha in [0, 1] (eq. 4.1).  Before this module,
stages disagreed: some cut ``uint8`` at 127 (a 0/1 mask was *empty*), others at 0.5
(a 0–255 matte was cut at 1), and ``np.asarray(x, bool)`` counted a 0.01 haze as hair.

Here every form is first read as a *coverage* in [0, 1]:

==================  =========================================================
input dtype         coverage
==================  =========================================================
bool                ``False`` → 0, ``True`` → 1
integer, max ≤ 1    the values themselves (a 0/1 mask)
integer, max > 1    ``value / 255`` (a 0/255 mask or a 0–255 matte; max ≤ 255)
float               the values, clipped to [0, 1]; resampling overshoot up to
                    :data:`FLOAT_OVERSHOOT` outside [0, 1] is tolerated, larger
                    values are an error (a 0–255 float image is not a matte)
==================  =========================================================

and a pixel is hair when its coverage is at least :data:`MASK_THRESHOLD` (0.5), the
hard region of a matte (thesis §4.1.1).  A 0–255 matte whose maximum happens to be 1
would be read as 0/1; a real matte always reaches well above 1.
"""

from __future__ import annotations

import numpy as np

from .errors import ImageError

__all__ = ["MASK_THRESHOLD", "FLOAT_OVERSHOOT", "mask_coverage", "as_mask"]

#: Coverage at or above which a pixel is hair.
MASK_THRESHOLD = 0.5
#: Float values this far outside [0, 1] are clipped (a bicubic resize overshoots by a
#: few per cent); farther out the array is not a coverage and is rejected.
FLOAT_OVERSHOOT = 0.5


def mask_coverage(mask, shape=None, *, what: str = "the hair mask") -> np.ndarray:
    """Hair coverage in [0, 1] of a mask in any of the accepted forms.

    Parameters
    ----------
    mask : array_like, shape (H, W)
        ``bool``, integer 0/1, integer 0–255 or float alpha in [0, 1] (see the module
        docstring for the exact rule).
    shape : tuple of int, optional
        ``(H, W)`` (or a longer shape whose first two entries are used) the mask must
        have.
    what : str, optional
        Name of the mask in error messages.

    Returns
    -------
    coverage : ndarray, shape (H, W), float32

    Raises
    ------
    ImageError
        Not 2-D, empty, the wrong size, non-finite, negative integers, integers above
        255, or floats outside [−0.5, 1.5].

    Examples
    --------
    >>> import numpy as np
    >>> mask_coverage(np.array([[0, 1]], np.uint8)).tolist()
    [[0.0, 1.0]]
    >>> mask_coverage(np.array([[0, 255]], np.uint8)).tolist()
    [[0.0, 1.0]]
    """
    m = np.asarray(mask)
    if m.ndim != 2 or m.size == 0:
        raise ImageError(f"{what} must be a non-empty (H, W) array, got shape {m.shape}")
    if shape is not None:
        want = tuple(int(s) for s in tuple(shape)[:2])
        if m.shape != want:
            raise ImageError(
                f"{what} is {m.shape[1]}x{m.shape[0]} pixels but the image is "
                f"{want[1]}x{want[0]}; they must have the same size",
                details={"expected": list(want), "got": list(m.shape)},
            )
    if m.dtype == bool:
        return m.astype(np.float32)
    if np.issubdtype(m.dtype, np.integer):
        lo, hi = int(m.min()), int(m.max())
        if lo < 0 or hi > 255:
            raise ImageError(f"{what}: integer values must lie in 0..255, got {lo}..{hi}")
        return m.astype(np.float32) / (1.0 if hi <= 1 else 255.0)
    if np.issubdtype(m.dtype, np.floating):
        if not np.all(np.isfinite(m)):
            raise ImageError(f"{what} contains NaN or infinite values")
        lo, hi = float(m.min()), float(m.max())
        if lo < -FLOAT_OVERSHOOT or hi > 1.0 + FLOAT_OVERSHOOT:
            raise ImageError(
                f"{what}: a float mask is a coverage in [0, 1], got values {lo:g}..{hi:g} "
                "(give a 0-255 mask as uint8)")
        return np.clip(m, 0.0, 1.0).astype(np.float32)
    raise ImageError(f"{what}: unsupported mask type {m.dtype}")


def as_mask(mask, shape=None, *, what: str = "the hair mask") -> np.ndarray:
    """The boolean hair mask of a mask or matte: coverage ≥ :data:`MASK_THRESHOLD`.

    Parameters
    ----------
    mask : array_like, shape (H, W)
        ``bool``, integer 0/1, integer 0–255 or float alpha (see :func:`mask_coverage`).
    shape : tuple of int, optional
        ``(H, W)`` the mask must have.
    what : str, optional
        Name of the mask in error messages.

    Returns
    -------
    mask : ndarray, shape (H, W), bool

    Raises
    ------
    ImageError
        As :func:`mask_coverage`.

    References
    ----------
    Thesis §4.1.1 (the hair region is the matte's α ≥ 0.5).

    Examples
    --------
    >>> import numpy as np
    >>> forms = [np.array([[False, True]]), np.array([[0, 1]], np.uint8),
    ...          np.array([[0, 255]], np.uint8), np.array([[0.01, 0.9]])]
    >>> [as_mask(f).tolist() for f in forms]
    [[[False, True]], [[False, True]], [[False, True]], [[False, True]]]
    """
    m = np.asarray(mask)
    if m.dtype == bool and m.ndim == 2 and m.size and shape is None:
        return m
    return mask_coverage(m, shape, what=what) >= MASK_THRESHOLD
