"""2D hair orientation fields from image filters (thesis §4.1.2–4.2).

Four filters estimate, per pixel, the direction of the hair strand through it:

* ``sobel``: the 3x3 Sobel gradient (eq. 4.2–4.3);
* ``dog``: derivatives of a Gaussian (eq. 4.4–4.7);
* ``steerable``: the first-order steerable filter ``cos θ Ix + sin θ Iy`` sampled
  at N orientations, arg-max (eq. 4.8–4.9);
* ``gabor``: a bank of N even Gabor kernels, arg-max of the response magnitude
  (eq. 4.10–4.14, Chai et al. 2012).

The three gradient filters measure the *gradient* direction, across the strand; their
angle is rotated by π/2 so that every method returns the **hair direction**.

Angle convention (``docs/ARCHITECTURE.md``): θ in [0, π), measured in the image frame
from +u (right) toward +v (down); the direction vector is ``(cos θ, sin θ)`` in
(u, v).  A kernel is sampled on the pixel grid with x = column offset (u) and
y = row offset (v).

Every method produces a stack of responses R(θ_i) over N orientations in [0, π) from
which the confidence of eq. 4.15 is computed the same way, so confidences compare
across methods.  Stacks too large for memory are streamed in chunks of orientations
and reduced in two passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.fft

from .errors import ImageError, InputError
from .masks import as_mask
from .threads import worker_threads

__all__ = [
    "METHODS",
    "OrientationField",
    "gabor_sigma_ratio",
    "gabor_kernel",
    "gabor_bank",
    "gabor_envelope_bank",
    "gaussian_derivative_kernels",
    "apply_bank",
    "sobel_orientation",
    "dog_orientation",
    "steerable_orientation",
    "gabor_orientation",
    "confidence_map",
    "refine_orientation",
    "orientation_map",
    "orientation_to_rgb",
    "angular_difference",
    "to_gray",
    "synthetic_circles",
]

METHODS = ("gabor", "steerable", "dog", "sobel")

DEFAULT_WAVELENGTH = 8.0
"""Gabor wavelength λ in pixels, chosen by ``benchmarks/orientation_filters.py``."""

DEFAULT_SIGMA = 1.5
"""Gaussian σ (pixels) of the ``dog`` and ``steerable`` filters (see docs/orientation.md)."""

MAX_ORIENTATIONS = 180

# Largest response stack kept in memory at once (float32 elements); beyond it the
# orientations are streamed in chunks and reduced in two passes.
_STACK_BUDGET = 48_000_000
_MAX_PIXELS = 40_000_000
# Up to this many pixels one batched FFT beats OpenCV's per-kernel filter2D
# (docs/orientation.md, "FFT or filter2D").
_FFT_MAX_PIXELS = 600_000


@dataclass
class OrientationField:
    """Per-pixel hair orientation and its confidence.

    Attributes
    ----------
    theta : ndarray, shape (H, W), float32
        Hair direction in radians, in [0, π); NaN outside the mask.
    confidence : ndarray, shape (H, W), float32
        Eq. 4.15 confidence divided by its mean over the mask (so the mean over the
        hair is 1.0 and the tracer's ``c_low = 1.0`` keeps the better half-ish of the
        pixels); 0 outside the mask.
    response : ndarray, shape (H, W), float32
        The filtered image: the maximum response magnitude over the orientations
        (gradient magnitude for ``sobel`` / ``dog``), 0 outside the mask.
    method : str
        ``"gabor"``, ``"steerable"``, ``"dog"`` or ``"sobel"``.
    params : dict
        The parameters used (``n_orientations``, ``wavelength`` or ``sigma``,
        ``refine_passes``, ``confidence_scale`` = the divisor applied...).
    """

    theta: np.ndarray
    confidence: np.ndarray
    response: np.ndarray
    method: str
    params: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.theta.shape

    @property
    def mask(self) -> np.ndarray:
        """Pixels where the orientation is defined."""
        return np.isfinite(self.theta)

    def direction(self) -> np.ndarray:
        """Unit hair directions (H, W, 2) as (du, dv); NaN outside the mask."""
        return np.stack([np.cos(self.theta), np.sin(self.theta)], axis=-1)


# ----------------------------------------------------------------------------- helpers


def angular_difference(a, b) -> np.ndarray:
    """Unsigned difference of two orientation angles modulo π, in [0, π/2].

    Examples
    --------
    >>> float(angular_difference(0.1, np.pi - 0.1))
    0.2
    """
    d = np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) % np.pi
    return np.round(np.minimum(d, np.pi - d), 12)


def to_gray(image) -> np.ndarray:
    """Luminance of an image as float32 in [0, 1] (uint8 divided by 255).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3|4)
        uint8, bool or float (assumed already in [0, 1]) pixels.

    Returns
    -------
    ndarray, shape (H, W), float32
    """
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        arr = arr[:, :, :3]
    elif arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim not in (2, 3) or min(arr.shape[:2]) < 3:
        raise ImageError(
            f"orientation filters need an (H, W) or (H, W, 3) image of at least 3x3 pixels, "
            f"got shape {arr.shape}"
        )
    if arr.shape[0] * arr.shape[1] > _MAX_PIXELS:
        raise ImageError(f"image of {arr.shape[1]}x{arr.shape[0]} pixels is too large")
    if arr.dtype == np.uint8:
        arr = arr.astype(np.float32) / 255.0
    elif arr.dtype == bool:
        arr = arr.astype(np.float32)
    elif np.issubdtype(arr.dtype, np.number):
        arr = arr.astype(np.float32)
        if not np.all(np.isfinite(arr)):
            raise ImageError("the image contains NaN or infinite values")
    else:
        raise ImageError(f"unsupported image dtype {arr.dtype}")
    if arr.ndim == 3:
        arr = cv2.cvtColor(np.ascontiguousarray(arr), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(arr, dtype=np.float32)


def _check_mask(mask, shape) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != tuple(shape):
        raise ImageError(
            f"the mask is {m.shape[1] if m.ndim > 1 else '?'}x{m.shape[0]} pixels but the image "
            f"is {shape[1]}x{shape[0]}",
        )
    return as_mask(m)


def _check_n_orientations(n) -> int:
    if not isinstance(n, (int, np.integer)) or not 2 <= n <= MAX_ORIENTATIONS:
        raise InputError(
            f"n_orientations must be an integer in [2, {MAX_ORIENTATIONS}], got {n!r}"
        )
    return int(n)


def _check_positive(name: str, value, lo: float, hi: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not (lo <= v <= hi):
        raise InputError(f"{name} must lie in [{lo}, {hi}], got {value!r}")
    return v


def _orientations(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.float64) * (np.pi / n)


# ----------------------------------------------------------------------------- kernels


def gabor_sigma_ratio(bandwidth: float = 1.0) -> float:
    """σ/λ of a Gabor kernel with half-response bandwidth ``b`` octaves.

    Solving eq. 4.13, ``b = log2((σ/λ·π + √(ln2/2)) / (σ/λ·π − √(ln2/2)))``, for σ/λ:
    ``σ/λ = (1/π) √(ln 2 / 2) (2^b + 1) / (2^b − 1)``; b = 1 gives 0.5622.

    References
    ----------
    Thesis eq. 4.13 (Petkov, 1995).

    Examples
    --------
    >>> round(gabor_sigma_ratio(1.0), 4)
    0.5622
    """
    b = _check_positive("bandwidth", bandwidth, 0.1, 5.0)
    two_b = 2.0**b
    return math.sqrt(math.log(2.0) / 2.0) / math.pi * (two_b + 1.0) / (two_b - 1.0)


def _gabor_radius(wavelength: float, bandwidth: float, gamma: float) -> int:
    sigma = gabor_sigma_ratio(bandwidth) * wavelength
    # The envelope is widest along the strand, with std σ/√γ; 3 std keep 99.7 %.
    return max(1, int(math.ceil(3.0 * sigma / math.sqrt(gamma))))


def gabor_kernel(
    wavelength: float,
    theta: float,
    *,
    bandwidth: float = 1.0,
    gamma: float = 0.5,
    phase: float = 0.0,
    radius: int | None = None,
    zero_mean: bool = True,
) -> np.ndarray:
    """An even Gabor kernel tuned to strands running along ``theta``.

    Eq. 4.10 ``K = exp(−(x_θ'² + γ y_θ'²) / 2σ²) cos(2π x_θ'/λ + φ)`` with the rotated
    coordinates of eq. 4.11–4.12 taken at θ' = θ + π/2: the cosine carrier varies
    *across* the strand and the envelope (std σ across, σ/√γ along) is elongated
    along it, so the arg-max over θ (eq. 4.14) is the hair direction itself.

    Parameters
    ----------
    wavelength : float
        λ, period of the carrier, in pixels (2–64).
    theta : float
        Hair direction the kernel responds to, in radians, from +u toward +v.
    bandwidth : float, optional
        Half-response spatial-frequency bandwidth b in octaves (eq. 4.13); b = 1
        gives σ = 0.56 λ.
    gamma : float, optional
        Spatial aspect ratio γ of eq. 4.10.
    phase : float, optional
        Phase offset φ of the carrier, in radians (0 = even, symmetric kernel).
    radius : int, optional
        Half-size of the kernel in pixels; default ``ceil(3 σ / √γ)``.
    zero_mean : bool, optional
        Subtract the mean so that the response ignores the local brightness.

    Returns
    -------
    kernel : ndarray, shape (2 radius + 1, 2 radius + 1), float32
        Indexed ``[row (v), column (u)]``.

    References
    ----------
    Thesis eq. 4.10–4.13; Petkov (1995); Chai et al. (2012).

    Examples
    --------
    >>> k = gabor_kernel(8.0, 0.0)
    >>> k.shape, bool(abs(k.sum()) < 1e-4)
    ((41, 41), True)
    """
    lam = _check_positive("wavelength", wavelength, 2.0, 64.0)
    g = _check_positive("gamma", gamma, 0.05, 1.0)
    sigma = gabor_sigma_ratio(bandwidth) * lam
    r = _gabor_radius(lam, bandwidth, g) if radius is None else int(radius)
    if r < 1 or r > 256:
        raise InputError(f"radius must be in [1, 256] pixels, got {radius!r}")
    y, x = np.mgrid[-r : r + 1, -r : r + 1].astype(np.float64)
    across = -math.sin(theta) * x + math.cos(theta) * y  # x_θ' of eq. 4.11 at θ + π/2
    along = math.cos(theta) * x + math.sin(theta) * y  # y_θ' of eq. 4.12 (up to sign)
    envelope = np.exp(-(across**2 + g * along**2) / (2.0 * sigma**2))
    kern = envelope * np.cos(2.0 * np.pi * across / lam + phase)
    if zero_mean:
        kern -= envelope * (kern.sum() / envelope.sum())
    # Unit L1 norm makes responses comparable across wavelengths.
    kern /= np.abs(kern).sum()
    return kern.astype(np.float32)


def gabor_bank(
    wavelength: float = DEFAULT_WAVELENGTH,
    n_orientations: int = 32,
    **kwargs,
) -> tuple[np.ndarray, np.ndarray]:
    """The N Gabor kernels of eq. 4.10 at hair directions ``i π / N``.

    Parameters
    ----------
    wavelength : float, optional
        λ in pixels.
    n_orientations : int, optional
        N, 2 to 180.
    **kwargs
        Passed to :func:`gabor_kernel` (``bandwidth``, ``gamma``, ``phase``, ``radius``).

    Returns
    -------
    kernels : ndarray, shape (N, k, k), float32
    thetas : ndarray, shape (N,), float64
        Hair direction of each kernel, radians in [0, π).

    References
    ----------
    Thesis eq. 4.10–4.14.

    Examples
    --------
    >>> kernels, thetas = gabor_bank(6.0, 4)
    >>> kernels.shape, [round(float(t), 3) for t in thetas]
    ((4, 31, 31), [0.0, 0.785, 1.571, 2.356])
    """
    n = _check_n_orientations(n_orientations)
    thetas = _orientations(n)
    kernels = np.stack([gabor_kernel(wavelength, t, **kwargs) for t in thetas])
    return kernels, thetas


def gabor_envelope_bank(
    wavelength: float = DEFAULT_WAVELENGTH,
    n_orientations: int = 32,
    *,
    bandwidth: float = 1.0,
    gamma: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """The Gaussian envelopes of :func:`gabor_bank` (unit sum), used by the refinement.

    Returns
    -------
    kernels : ndarray, shape (N, k, k), float32
    thetas : ndarray, shape (N,), float64
    """
    n = _check_n_orientations(n_orientations)
    lam = _check_positive("wavelength", wavelength, 2.0, 64.0)
    sigma = gabor_sigma_ratio(bandwidth) * lam
    r = _gabor_radius(lam, bandwidth, gamma)
    y, x = np.mgrid[-r : r + 1, -r : r + 1].astype(np.float64)
    thetas = _orientations(n)
    out = []
    for t in thetas:
        across = -math.sin(t) * x + math.cos(t) * y
        along = math.cos(t) * x + math.sin(t) * y
        env = np.exp(-(across**2 + gamma * along**2) / (2.0 * sigma**2))
        out.append(env / env.sum())
    return np.stack(out).astype(np.float32), thetas


def gaussian_derivative_kernels(sigma: float = DEFAULT_SIGMA) -> tuple[np.ndarray, np.ndarray]:
    """1-D Gaussian and Gaussian-derivative kernels for separable filtering.

    ``∂G/∂x = g'(x) g(y)`` (eq. 4.4–4.6): filtering rows with ``derivative`` and
    columns with ``gaussian`` gives ``Ix``.

    Parameters
    ----------
    sigma : float
        Standard deviation in pixels (0.5–20).

    Returns
    -------
    gaussian, derivative : ndarray, shape (2 ceil(3σ) + 1,), float32

    References
    ----------
    Thesis eq. 4.4–4.7.

    Examples
    --------
    >>> g, dg = gaussian_derivative_kernels(1.0)
    >>> round(float(g.sum()), 6), round(float((dg * np.arange(-3, 4)).sum()), 3)
    (1.0, 1.0)
    """
    s = _check_positive("sigma", sigma, 0.5, 20.0)
    r = max(1, int(math.ceil(3.0 * s)))
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-(x**2) / (2 * s * s))
    g /= g.sum()
    # Correlation kernel of d/dx: response = Σ k[i] I[x + i] ≈ I'(x) when Σ k[i] i = 1.
    dg = x / (s * s) * g
    dg /= (dg * x).sum()
    return g.astype(np.float32), dg.astype(np.float32)


# ----------------------------------------------------------------------------- filtering


# One bank's kernel spectra, kept between calls on images of the same size (the
# pipeline filters each portrait more than once); at most _SPECTRA_CACHE_LIMIT values.
_SPECTRA_CACHE: dict = {}
_SPECTRA_CACHE_LIMIT = 16_000_000


def _fft_correlate_chunks(gray: np.ndarray, kernels: np.ndarray, chunk: int):
    """Yield correlations of ``gray`` with the kernels (reflect border) by one FFT."""
    import hashlib

    h, w = gray.shape
    r = kernels.shape[1] // 2
    padded = cv2.copyMakeBorder(gray, r, r, r, r, cv2.BORDER_REFLECT_101)
    shape = (scipy.fft.next_fast_len(h + 2 * r, real=True),
             scipy.fft.next_fast_len(w + 2 * r, real=True))
    workers = worker_threads()
    image_ft = scipy.fft.rfft2(padded, s=shape, workers=workers)
    key = (shape, chunk, hashlib.blake2b(np.ascontiguousarray(kernels).tobytes(),
                                         digest_size=16).hexdigest())
    cacheable = kernels.shape[0] * shape[0] * (shape[1] // 2 + 1) <= _SPECTRA_CACHE_LIMIT
    cached = _SPECTRA_CACHE.get(key) if cacheable else None
    blocks = []
    for n_block, start in enumerate(range(0, kernels.shape[0], chunk)):
        if cached is not None:
            kernel_ft = cached[n_block]
        else:
            block = kernels[start : start + chunk, ::-1, ::-1]  # correlation = flipped conv.
            kernel_ft = scipy.fft.rfft2(block, s=shape, axes=(1, 2), workers=workers)
            if cacheable:
                blocks.append(kernel_ft)
        out = scipy.fft.irfft2(kernel_ft * image_ft[None], s=shape, axes=(1, 2),
                               workers=workers)
        yield start, np.ascontiguousarray(out[:, 2 * r : 2 * r + h, 2 * r : 2 * r + w],
                                          dtype=np.float32)
    if cacheable and cached is None:
        _SPECTRA_CACHE.clear()
        _SPECTRA_CACHE[key] = blocks


def _filter2d_chunks(gray: np.ndarray, kernels: np.ndarray, chunk: int):
    for start in range(0, kernels.shape[0], chunk):
        block = kernels[start : start + chunk]
        yield start, np.stack(
            [cv2.filter2D(gray, cv2.CV_32F, k, borderType=cv2.BORDER_REFLECT_101) for k in block]
        )


def apply_bank(image, kernels, *, backend: str = "auto", chunk: int | None = None):
    """Correlate an image with every kernel of a bank (reflected border).

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Grey image (float32).
    kernels : ndarray, shape (N, k, k)
        The bank, e.g. from :func:`gabor_bank`.
    backend : {"auto", "fft", "filter2d"}, optional
        ``fft``: one FFT of the image times the FFT of every kernel; ``filter2d``:
        OpenCV per kernel.  ``auto`` picks the faster by the rule measured in
        ``benchmarks/orientation_filters.py`` (FFT up to ``_FFT_MAX_PIXELS``
        pixels, filter2D for larger images).
    chunk : int, optional
        Orientations computed at once (bounds the memory).

    Yields
    ------
    start : int
        Index of the first kernel of the block.
    responses : ndarray, shape (n, H, W), float32

    References
    ----------
    Thesis eq. 4.14 (``I * K_θ``).
    """
    gray = np.ascontiguousarray(image, dtype=np.float32)
    kernels = np.asarray(kernels, dtype=np.float32)
    if kernels.ndim != 3 or kernels.shape[1] != kernels.shape[2] or kernels.shape[1] % 2 == 0:
        raise InputError(f"kernels must have shape (N, k, k) with k odd, got {kernels.shape}")
    if backend == "auto":
        backend = "fft" if gray.size <= _FFT_MAX_PIXELS else "filter2d"
    if chunk is None:
        chunk = max(1, min(kernels.shape[0], 16_000_000 // max(1, gray.size)))
    if backend == "fft":
        return _fft_correlate_chunks(gray, kernels, chunk)
    if backend == "filter2d":
        return _filter2d_chunks(gray, kernels, chunk)
    raise InputError(f"backend must be 'auto', 'fft' or 'filter2d', got {backend!r}")


def _steered_fft_chunks(wc, ws, kernels, cos_t, sin_t, spectra: dict, chunk: int = 8):
    """``cos 2θ_i (E_i * wc) + sin 2θ_i (E_i * ws)`` per orientation, by FFT.

    The combination is linear, so it is formed in the frequency domain: one inverse
    FFT per orientation, and the kernels' spectra are computed once and kept in
    ``spectra`` (when they fit ``_STACK_BUDGET``) for the next refinement pass.
    """
    h, w = wc.shape
    r = kernels.shape[1] // 2
    shape = (scipy.fft.next_fast_len(h + 2 * r, real=True),
             scipy.fft.next_fast_len(w + 2 * r, real=True))
    pads = [cv2.copyMakeBorder(np.ascontiguousarray(f, dtype=np.float32), r, r, r, r,
                               cv2.BORDER_REFLECT_101) for f in (wc, ws)]
    workers = worker_threads()
    fc, fs = (scipy.fft.rfft2(p, s=shape, workers=workers) for p in pads)
    n = kernels.shape[0]
    keep = n * shape[0] * (shape[1] // 2 + 1) <= _STACK_BUDGET
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        kernel_ft = spectra.get(start)
        if kernel_ft is None:
            kernel_ft = scipy.fft.rfft2(kernels[start:stop, ::-1, ::-1], s=shape, axes=(1, 2),
                                        workers=workers)
            if keep:
                spectra[start] = kernel_ft
        mix = (cos_t[start:stop, None, None] * fc[None]
               + sin_t[start:stop, None, None] * fs[None]) * kernel_ft
        out = scipy.fft.irfft2(mix, s=shape, axes=(1, 2), workers=workers)
        yield start, out[:, 2 * r:2 * r + h, 2 * r:2 * r + w].astype(np.float32)


def _gradient_response_chunks(ix: np.ndarray, iy: np.ndarray, thetas: np.ndarray, chunk: int):
    """|G_I(θ − π/2)| of eq. 4.8 indexed by hair direction θ (gradient across the strand)."""
    for start in range(0, thetas.size, chunk):
        t = thetas[start : start + chunk, None, None].astype(np.float32)
        yield start, np.abs(np.sin(t) * ix[None] - np.cos(t) * iy[None])


# ----------------------------------------------------------------------------- reduction


def _reduce_stack(chunk_factory, thetas: np.ndarray, shape, *, want_confidence: bool,
                  subbin: bool):
    """Arg-max orientation, max response and eq. 4.15 confidence of a response stack.

    ``chunk_factory()`` returns a fresh iterator of ``(start, block)``.  Pass 1 finds
    the arg-max and, on the fly, the responses of its two neighbouring orientations
    (for the sub-bin parabola); pass 2, only for the confidence, needs the arg-max
    and reuses the blocks when the stack fits ``_STACK_BUDGET``, or filters again.
    """
    n = thetas.size
    h, w = shape
    keep = want_confidence and n * h * w <= _STACK_BUDGET
    kept = []
    best = np.full(shape, -np.inf, np.float32)
    arg = np.zeros(shape, np.int32)
    prev = np.zeros(shape, np.float32)
    nxt = np.zeros(shape, np.float32)
    first = last = None
    for start, block in chunk_factory():
        if keep:
            kept.append((start, block))
        for j in range(block.shape[0]):
            i = start + j
            resp = block[j]
            if subbin:
                if last is not None:
                    np.copyto(nxt, resp, where=arg == i - 1)
                else:
                    first = resp.copy()
            better = resp > best
            np.copyto(best, resp, where=better)
            arg[better] = i
            if subbin and last is not None:
                np.copyto(prev, last, where=better)
            last = resp
    if subbin and last is not None:
        # The orientations wrap around: θ_0 follows θ_{N−1}.
        np.copyto(prev, last, where=arg == 0)
        np.copyto(nxt, first, where=arg == n - 1)
    conf2 = None
    if want_confidence:
        conf2 = np.zeros(shape, np.float32)
        best_theta = thetas[arg].astype(np.float32)
        for start, block in (kept if keep else chunk_factory()):
            for j in range(block.shape[0]):
                d = np.abs(np.float32(thetas[start + j]) - best_theta)
                d = np.minimum(d, np.float32(np.pi) - d)
                conf2 += d * (block[j] - best) ** 2
    theta = thetas[arg].astype(np.float64)
    if subbin:
        theta = theta + _parabolic_offset(prev, best, nxt) * (np.pi / n)
    theta = np.mod(theta, np.pi).astype(np.float32)
    confidence = np.sqrt(conf2) if want_confidence else None
    return theta, best, confidence


def _parabolic_offset(left: np.ndarray, centre: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Sub-bin peak offset (in bins, within ±0.5) of the parabola through 3 samples."""
    denom = left.astype(np.float64) - 2.0 * centre + right
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(denom < 0, 0.5 * (left - right) / denom, 0.0)
    return np.clip(off, -0.5, 0.5)


def confidence_map(responses, thetas=None) -> np.ndarray:
    """Eq. 4.15 confidence of a response stack (unnormalised).

    ``conf = sqrt(Σ_i D(θ_i, θ̃) (R(θ_i) − R(θ̃))²)`` with θ̃ the arg-max orientation
    and D the angular distance modulo π: high where the response is sharply peaked.

    Parameters
    ----------
    responses : ndarray, shape (N, H, W)
        Response magnitude per orientation.
    thetas : ndarray, shape (N,), optional
        Orientation of each response, radians; default ``i π / N``.

    Returns
    -------
    ndarray, shape (H, W), float32

    References
    ----------
    Thesis eq. 4.15; Paris et al. (2004); Chai et al. (2012).

    Examples
    --------
    >>> r = np.zeros((4, 1, 1), np.float32); r[0] = 1
    >>> round(float(confidence_map(r)[0, 0]), 4)  # sqrt((π/4 + π/2 + π/4) * 1)
    1.7725
    """
    stack = np.asarray(responses, dtype=np.float32)
    if stack.ndim != 3 or stack.shape[0] < 2:
        raise InputError(f"responses must have shape (N >= 2, H, W), got {stack.shape}")
    n = stack.shape[0]
    thetas = _orientations(n) if thetas is None else np.asarray(thetas, dtype=np.float64)
    _, _, conf = _reduce_stack(lambda: iter([(0, stack)]), thetas, stack.shape[1:],
                               want_confidence=True, subbin=False)
    return conf


# ----------------------------------------------------------------------------- methods


def _finish(theta, confidence, response, mask, method, params) -> OrientationField:
    theta = np.asarray(theta, np.float32)
    response = np.asarray(response, np.float32)
    if mask is not None:
        theta = np.where(mask, theta, np.float32(np.nan))
        response = np.where(mask, response, np.float32(0.0))
    if confidence is None:
        confidence = np.zeros(theta.shape, np.float32)
        scale = 0.0
    else:
        values = confidence if mask is None else confidence[mask]
        scale = float(values.mean()) if values.size else 0.0
        confidence = np.asarray(confidence / scale if scale > 0 else confidence * 0, np.float32)
        if mask is not None:
            confidence = np.where(mask, confidence, np.float32(0.0))
    params = dict(params, confidence_scale=scale)
    return OrientationField(theta, confidence, response, method, params)


def sobel_orientation(image, mask=None, *, n_orientations: int = 32,
                      confidence: bool = True) -> OrientationField:
    """Hair orientation from the 3x3 Sobel gradient, rotated by π/2.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        The portrait (uint8, or float in [0, 1]).
    mask : ndarray, shape (H, W), optional
        Hair region; orientation is NaN outside.
    n_orientations : int, optional
        Orientations of the response stack used for the eq. 4.15 confidence.
    confidence : bool, optional
        Compute the confidence (skipped for pure timing).

    Returns
    -------
    OrientationField

    References
    ----------
    Thesis eq. 4.2–4.3, Fig. 4.3 (Kanopoulos et al., 1988).

    Examples
    --------
    >>> x = np.tile(np.sin(np.arange(32) * 2 * np.pi / 8), (32, 1))  # vertical stripes
    >>> f = sobel_orientation(x)
    >>> round(float(np.degrees(np.nanmedian(f.theta))))
    90
    """
    gray = to_gray(image)
    m = _check_mask(mask, gray.shape)
    n = _check_n_orientations(n_orientations)
    ix = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REFLECT_101)
    iy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REFLECT_101)
    return _gradient_field(ix, iy, m, n, "sobel", {}, confidence)


def _gradient_field(ix, iy, mask, n, method, params, want_confidence) -> OrientationField:
    theta = np.mod(np.arctan2(iy, ix) + np.pi / 2, np.pi).astype(np.float32)
    magnitude = np.hypot(ix, iy)
    conf = None
    if want_confidence:
        _, _, conf = _reduce_gradient_stack(ix, iy, n, want_confidence=True, subbin=False)
    return _finish(theta, conf, magnitude, mask, method, dict(params, n_orientations=n))


def _reduce_gradient_stack(ix, iy, n: int, *, want_confidence: bool, subbin: bool):
    """:func:`_reduce_stack` of the steered-gradient responses at ``n`` orientations.

    The stack is built in chunks of at most ``_STACK_BUDGET`` values.
    """
    thetas = _orientations(n)
    chunk = max(1, min(n, _STACK_BUDGET // ix.size))
    return _reduce_stack(lambda: _gradient_response_chunks(ix, iy, thetas, chunk), thetas,
                         ix.shape, want_confidence=want_confidence, subbin=subbin)


def _gaussian_gradient(gray: np.ndarray, sigma: float):
    g, dg = gaussian_derivative_kernels(sigma)
    ix = cv2.sepFilter2D(gray, cv2.CV_32F, dg, g, borderType=cv2.BORDER_REFLECT_101)
    iy = cv2.sepFilter2D(gray, cv2.CV_32F, g, dg, borderType=cv2.BORDER_REFLECT_101)
    return ix, iy


def _checked_gaussian_gradient(image, mask, n_orientations, sigma):
    """The validated inputs of a Gaussian-derivative method and the image gradient.

    Returns
    -------
    mask : ndarray of bool or None
    n : int
        Number of orientations.
    sigma : float
    ix, iy : ndarray, float32
        Horizontal and vertical derivative of the grey image at scale ``sigma``.
    """
    gray = to_gray(image)
    m = _check_mask(mask, gray.shape)
    n = _check_n_orientations(n_orientations)
    s = _check_positive("sigma", sigma, 0.5, 20.0)
    return (m, n, s, *_gaussian_gradient(gray, s))


def dog_orientation(image, mask=None, *, sigma: float = DEFAULT_SIGMA, n_orientations: int = 32,
                    confidence: bool = True) -> OrientationField:
    """Hair orientation from Gaussian-derivative gradients, rotated by π/2.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
    mask : ndarray, shape (H, W), optional
    sigma : float, optional
        Gaussian σ in pixels (the thesis used 3.0; see docs/orientation.md).
    n_orientations : int, optional
        Orientations of the stack used for the confidence.
    confidence : bool, optional

    Returns
    -------
    OrientationField

    References
    ----------
    Thesis eq. 4.4–4.7 (Kennedy and Basu, 1999).

    Examples
    --------
    >>> x = np.tile(np.sin(np.arange(32) * 2 * np.pi / 8), (32, 1)).T  # horizontal stripes
    >>> round(float(np.degrees(np.nanmedian(dog_orientation(x).theta))))
    0
    """
    m, n, s, ix, iy = _checked_gaussian_gradient(image, mask, n_orientations, sigma)
    return _gradient_field(ix, iy, m, n, "dog", {"sigma": s}, confidence)


def steerable_orientation(image, mask=None, *, sigma: float = DEFAULT_SIGMA,
                          n_orientations: int = 32, subbin: bool = True,
                          confidence: bool = True) -> OrientationField:
    """Hair orientation as the arg-max of the steered first-order Gaussian derivative.

    ``G_I(θ) = cos θ Ix + sin θ Iy`` (eq. 4.8) is evaluated at N gradient directions
    in [0, π); the arg-max of its magnitude (eq. 4.9), refined by a parabola through
    the neighbouring orientations, is rotated by π/2.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
    mask : ndarray, shape (H, W), optional
    sigma : float, optional
        Gaussian σ in pixels.
    n_orientations : int, optional
        N, 2 to 180.
    subbin : bool, optional
        Parabolic interpolation of the peak between orientations.
    confidence : bool, optional

    Returns
    -------
    OrientationField

    References
    ----------
    Thesis eq. 4.8–4.9 (Freeman and Adelson, 1991).

    Examples
    --------
    >>> x = np.tile(np.sin(np.arange(32) * 2 * np.pi / 8), (32, 1))
    >>> round(float(np.degrees(np.nanmedian(steerable_orientation(x).theta))))
    90
    """
    m, n, s, ix, iy = _checked_gaussian_gradient(image, mask, n_orientations, sigma)
    theta, best, conf = _reduce_gradient_stack(ix, iy, n, want_confidence=confidence,
                                               subbin=subbin)
    return _finish(theta, conf, best, m, "steerable",
                   {"sigma": s, "n_orientations": n, "subbin": subbin})


def _gabor_stack_chunks(gray, kernels, backend, odd_kernels=None):
    """|I * K_θ| per orientation, or the quadrature energy with the odd kernels."""
    def factory():
        if odd_kernels is None:
            for start, block in apply_bank(gray, kernels, backend=backend):
                yield start, np.abs(block, out=block)
            return
        for (start, even), (_, odd) in zip(apply_bank(gray, kernels, backend=backend),
                                           apply_bank(gray, odd_kernels, backend=backend),
                                           strict=True):
            yield start, np.hypot(even, odd, out=even)
    return factory


def gabor_orientation(image, mask=None, *, wavelength: float = DEFAULT_WAVELENGTH,
                      n_orientations: int = 32, bandwidth: float = 1.0, gamma: float = 0.5,
                      phase: float = 0.0, quadrature: bool = False, backend: str = "auto",
                      subbin: bool = True, confidence: bool = True) -> OrientationField:
    """Hair orientation as the arg-max of a Gabor bank's response magnitude.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        The portrait (uint8, or float in [0, 1]).
    mask : ndarray, shape (H, W), optional
        Hair region; orientation is NaN outside.
    wavelength : float, optional
        λ in pixels (eq. 4.10); σ = 0.56 λ for b = 1 (eq. 4.13).
    n_orientations : int, optional
        N kernels over [0, π), 2 to 180.
    bandwidth, gamma, phase : float, optional
        b (octaves), γ and φ of eq. 4.10 / 4.13.
    quadrature : bool, optional
        Use the energy ``sqrt(even² + odd²)`` of the kernel pair φ and φ + π/2
        instead of ``|even|`` alone: phase-invariant, so the response does not vanish
        on the flanks of a strand, at twice the cost (see docs/orientation.md).
    backend : {"auto", "fft", "filter2d"}, optional
        See :func:`apply_bank`.
    subbin : bool, optional
        Parabolic interpolation of the peak between orientations.
    confidence : bool, optional
        Compute the eq. 4.15 confidence.

    Returns
    -------
    OrientationField

    References
    ----------
    Thesis eq. 4.10–4.15; Chai et al. (2012).

    Examples
    --------
    >>> x = np.tile(np.sin(np.arange(48) * 2 * np.pi / 6), (48, 1))
    >>> round(float(np.degrees(np.nanmedian(gabor_orientation(x).theta))))
    90
    """
    gray = to_gray(image)
    m = _check_mask(mask, gray.shape)
    kernels, thetas = gabor_bank(wavelength, n_orientations, bandwidth=bandwidth, gamma=gamma,
                                 phase=phase)
    odd = None
    if quadrature:
        odd, _ = gabor_bank(wavelength, n_orientations, bandwidth=bandwidth, gamma=gamma,
                            phase=phase + np.pi / 2)
    theta, best, conf = _reduce_stack(_gabor_stack_chunks(gray, kernels, backend, odd), thetas,
                                      gray.shape, want_confidence=confidence, subbin=subbin)
    params = {"wavelength": float(wavelength), "n_orientations": int(thetas.size),
              "bandwidth": float(bandwidth), "gamma": float(gamma), "phase": float(phase),
              "quadrature": bool(quadrature), "subbin": subbin}
    return _finish(theta, conf, best, m, "gabor", params)


# ----------------------------------------------------------------------------- refinement


def refine_orientation(field_: OrientationField, passes: int = 2, *,
                       wavelength: float | None = None, n_orientations: int | None = None,
                       backend: str = "auto") -> OrientationField:
    """Iteratively re-filter a confidence-weighted orientation field with the bank.

    Each pass builds the doubled-angle field ``w (cos 2θ, sin 2θ)`` weighted by the
    confidence ``w`` and filters it with the Gabor bank's oriented envelopes ``E_i``:
    ``R'(θ_i) = cos 2θ_i (E_i * w cos 2θ) + sin 2θ_i (E_i * w sin 2θ)``, the
    confidence-weighted agreement of the neighbourhood *along* θ_i with θ_i.  The
    arg-max of R' is the new orientation and eq. 4.15 on R' the new confidence, so
    isolated unreliable pixels take the orientation of the confident strand they lie
    on (Chai et al. 2012 refine by re-filtering the confidence map with the same
    bank; filtering the weighted field keeps the hair direction of the strands
    instead of re-detecting it from the confidence's texture).

    Parameters
    ----------
    field_ : OrientationField
        The field to refine (any method).
    passes : int, optional
        Number of passes (0 returns the field unchanged), at most 5.
    wavelength : float, optional
        λ of the bank whose envelopes are used; default the field's own λ (Gabor) or
        the default λ.
    n_orientations : int, optional
        Default: the field's own N.
    backend : str, optional
        See :func:`apply_bank`.

    Returns
    -------
    OrientationField
        Same method, with ``params['refine_passes']`` set.

    References
    ----------
    Thesis §4.2 (eq. 4.15 and the iterative refinement); Chai et al. (2012).
    """
    if not isinstance(field_, OrientationField):
        raise InputError("refine_orientation needs an OrientationField")
    if not isinstance(passes, (int, np.integer)) or not 0 <= passes <= 5:
        raise InputError(f"refine passes must be an integer in [0, 5], got {passes!r}")
    params = dict(field_.params)
    if passes == 0:
        params.setdefault("refine_passes", 0)
        return OrientationField(field_.theta, field_.confidence, field_.response,
                                field_.method, params)
    lam = float(wavelength or params.get("wavelength", DEFAULT_WAVELENGTH))
    box = _mask_box(field_.mask, _support_radius("gabor", lam, DEFAULT_SIGMA))
    if box is not None:
        # The weights are zero off the mask: refining its box plus the envelopes'
        # radius gives the whole image's result (see orientation_map).
        r0, c0, r1, c1 = box
        inner = OrientationField(field_.theta[r0:r1, c0:c1], field_.confidence[r0:r1, c0:c1],
                                 field_.response[r0:r1, c0:c1], field_.method, params)
        inner = refine_orientation(inner, passes, wavelength=lam,
                                   n_orientations=n_orientations, backend=backend)
        return _paste_field(inner, box, field_.theta.shape)
    n = _check_n_orientations(n_orientations or params.get("n_orientations", 32))
    envelopes, thetas = gabor_envelope_bank(lam, n, gamma=params.get("gamma", 0.5),
                                            bandwidth=params.get("bandwidth", 1.0))
    inside = field_.mask
    theta = np.where(inside, field_.theta, 0.0).astype(np.float32)
    weight = np.where(inside, field_.confidence, 0.0).astype(np.float32)
    cos_t = np.cos(2 * thetas).astype(np.float32)
    sin_t = np.sin(2 * thetas).astype(np.float32)
    spectra: dict = {}  # envelope spectra, shared by the passes
    conf = None
    for _ in range(int(passes)):
        wc = weight * np.cos(2 * theta)
        ws = weight * np.sin(2 * theta)

        if backend == "filter2d":
            def factory(wc=wc, ws=ws):
                for (start, bc), (_, bs) in zip(apply_bank(wc, envelopes, backend=backend),
                                                 apply_bank(ws, envelopes, backend=backend),
                                                 strict=True):
                    k = bc.shape[0]
                    yield start, (cos_t[start:start + k, None, None] * bc
                                  + sin_t[start:start + k, None, None] * bs)
        else:
            def factory(wc=wc, ws=ws):
                return _steered_fft_chunks(wc, ws, envelopes, cos_t, sin_t, spectra)

        theta, _, conf = _reduce_stack(factory, thetas, theta.shape, want_confidence=True,
                                       subbin=True)
        scale = float(conf[inside].mean()) if inside.any() else 0.0
        weight = np.where(inside, conf / scale if scale > 0 else 0.0, 0.0).astype(np.float32)
    params["refine_passes"] = int(passes) + int(field_.params.get("refine_passes", 0))
    out = _finish(theta, conf, field_.response, inside if not inside.all() else None,
                  field_.method, params)
    out.params["confidence_scale_raw"] = field_.params.get("confidence_scale")
    return out


# ----------------------------------------------------------------------------- test image


def synthetic_circles(size: int = 256, period: float = 8.0, noise: float = 0.1, *,
                      seed: int = 0, min_radius: float | None = None,
                      margin: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The §4.1.3 test image: quarter concentric circles of known edge direction.

    Rings ``0.5 + 0.4 cos(2π r / period)`` centred on the top-left corner, plus
    Gaussian noise; the true hair direction is tangent to the circles.

    Parameters
    ----------
    size : int
        Side in pixels (16–4096).
    period : float
        Ring period in pixels.
    noise : float
        Standard deviation of the additive Gaussian noise (intensity in [0, 1]).
    seed : int
        Seed of the noise.
    min_radius : float, optional
        Pixels closer to the centre are excluded from ``valid`` (the rings' curvature
        is too high there); default 3 periods.
    margin : int
        Border pixels excluded from ``valid``.

    Returns
    -------
    image : ndarray, shape (size, size), float32 in [0, 1]
    truth : ndarray, shape (size, size), float32
        Tangent direction in [0, π).
    valid : ndarray, shape (size, size), bool
        Pixels over which errors are measured.

    References
    ----------
    Thesis §4.1.3, Fig. 4.7(a).

    Examples
    --------
    >>> img, truth, valid = synthetic_circles(64)
    >>> img.shape, round(float(np.degrees(truth[10, 10])))
    ((64, 64), 135)
    """
    if not isinstance(size, (int, np.integer)) or not 16 <= size <= 4096:
        raise InputError(f"size must be an integer in [16, 4096], got {size!r}")
    v, u = np.mgrid[0:size, 0:size].astype(np.float64)
    r = np.hypot(u, v)
    image = 0.5 + 0.4 * np.cos(2.0 * np.pi * r / float(period))
    image += np.random.default_rng(seed).normal(0.0, float(noise), image.shape)
    truth = np.mod(np.arctan2(v, u) + np.pi / 2, np.pi)
    valid = r > (3.0 * period if min_radius is None else min_radius)
    valid[:margin] = valid[-margin:] = False
    valid[:, :margin] = valid[:, -margin:] = False
    return (np.clip(image, 0.0, 1.0).astype(np.float32), truth.astype(np.float32), valid)


# ----------------------------------------------------------------------------- public API


def orientation_map(image, mask=None, method: str = "gabor", n_orientations: int = 32,
                    wavelength: float = DEFAULT_WAVELENGTH, refine_passes: int = 2, *,
                    sigma: float = DEFAULT_SIGMA, backend: str = "auto") -> OrientationField:
    """The hair orientation field of a portrait (thesis §4.1.2–4.2).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        The portrait (uint8 RGB, or float grey in [0, 1]).
    mask : ndarray, shape (H, W), optional
        Hair region (bool, or alpha > 0.5); the field is NaN / 0 outside it.  Only
        the mask's bounding box plus the filters' radius is filtered (the same field
        as a whole-image pass, at a fraction of the cost for a small region).
    method : {"gabor", "steerable", "dog", "sobel"}, optional
        The filter.
    n_orientations : int, optional
        N orientations over [0, π) (2–180).
    wavelength : float, optional
        Gabor λ in pixels.
    refine_passes : int, optional
        Passes of :func:`refine_orientation` (0–5).
    sigma : float, optional
        Gaussian σ (pixels) of ``dog`` / ``steerable``.
    backend : {"auto", "fft", "filter2d"}, optional
        How the Gabor bank is applied.

    Returns
    -------
    OrientationField

    Raises
    ------
    InputError
        For an unknown method or out-of-range parameter.
    ImageError
        For an image that is not (H, W) / (H, W, 3), or a mask of another size.

    References
    ----------
    Thesis eq. 4.2–4.15; Chai et al. (2012).

    Examples
    --------
    >>> x = np.tile(np.sin(np.arange(48) * 2 * np.pi / 6), (48, 1))
    >>> f = orientation_map(x, refine_passes=1)
    >>> f.theta.shape, round(float(np.degrees(np.nanmedian(f.theta))))
    ((48, 48), 90)
    """
    if method not in METHODS:
        raise InputError(f"unknown orientation method {method!r}; choose one of {METHODS}")
    gray = to_gray(image)
    m = _check_mask(mask, gray.shape)
    box = None if m is None else _mask_box(m, _support_radius(method, wavelength, sigma))
    if box is not None:
        # Every output is zero / NaN off the mask and a pixel of the mask sees only
        # the pixels within the filters' radius, so filtering the mask's box plus that
        # margin gives the full image's field there at a fraction of the cost.
        r0, c0, r1, c1 = box
        inner = orientation_map(gray[r0:r1, c0:c1], m[r0:r1, c0:c1], method, n_orientations,
                                wavelength, refine_passes, sigma=sigma, backend=backend)
        return _paste_field(inner, box, gray.shape)
    image, mask = gray, m
    if method == "gabor":
        result = gabor_orientation(image, mask, wavelength=wavelength,
                                   n_orientations=n_orientations, backend=backend)
    elif method == "steerable":
        result = steerable_orientation(image, mask, sigma=sigma, n_orientations=n_orientations)
    elif method == "dog":
        result = dog_orientation(image, mask, sigma=sigma, n_orientations=n_orientations)
    else:
        result = sobel_orientation(image, mask, n_orientations=n_orientations)
    return refine_orientation(result, refine_passes, wavelength=wavelength, backend=backend)


def _support_radius(method: str, wavelength: float, sigma: float) -> int:
    """Radius in pixels of the widest kernel the method and its refinement apply."""
    lam = float(wavelength or DEFAULT_WAVELENGTH)
    radius = gabor_bank(lam, 2)[0].shape[1] // 2  # the refinement's envelopes too
    if method in ("steerable", "dog"):
        radius = max(radius, int(math.ceil(4.0 * float(sigma))))
    return radius + 2


def _mask_box(mask: np.ndarray, margin: int):
    """Bounding box of the mask plus ``margin``, or None when it is most of the image."""
    if not mask.any():
        return None
    h, w = mask.shape
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    r0, r1 = max(0, rows[0] - margin), min(h, rows[-1] + 1 + margin)
    c0, c1 = max(0, cols[0] - margin), min(w, cols[-1] + 1 + margin)
    if (r1 - r0) * (c1 - c0) > 0.8 * h * w or min(r1 - r0, c1 - c0) < 3:
        return None
    return int(r0), int(c0), int(r1), int(c1)


def _paste_field(field_: OrientationField, box, shape) -> OrientationField:
    r0, c0, r1, c1 = box
    theta = np.full(shape, np.nan, np.float32)
    confidence = np.zeros(shape, np.float32)
    response = np.zeros(shape, np.float32)
    theta[r0:r1, c0:c1] = field_.theta
    confidence[r0:r1, c0:c1] = field_.confidence
    response[r0:r1, c0:c1] = field_.response
    return OrientationField(theta, confidence, response, field_.method, dict(field_.params))


def orientation_to_rgb(theta, confidence=None) -> np.ndarray:
    """Colour-code an orientation field: hue = angle (thesis Fig. 4.9).

    Parameters
    ----------
    theta : ndarray, shape (H, W)
        Radians in [0, π); NaN pixels are drawn black.
    confidence : ndarray, shape (H, W), optional
        Brightness: ``clip(confidence / 2, 0, 1)`` (with the mean-1 normalisation a
        pixel of twice the mean confidence is full brightness).

    Returns
    -------
    ndarray, shape (H, W, 3), uint8 RGB

    Examples
    --------
    >>> orientation_to_rgb(np.array([[0.0, np.nan]]))[0].tolist()
    [[255, 0, 0], [0, 0, 0]]
    """
    t = np.asarray(theta, dtype=np.float32)
    if t.ndim != 2:
        raise InputError(f"theta must be an (H, W) array, got shape {t.shape}")
    valid = np.isfinite(t)
    hue = np.where(valid, np.mod(t, np.pi) / np.pi * 180.0, 0.0)
    value = np.where(valid, 255.0, 0.0)
    if confidence is not None:
        c = np.asarray(confidence, dtype=np.float32)
        if c.shape != t.shape:
            raise InputError(f"confidence shape {c.shape} differs from theta shape {t.shape}")
        value = value * np.clip(np.nan_to_num(c) / 2.0, 0.0, 1.0)
    hsv = np.dstack([np.minimum(hue, 179.0), np.full(t.shape, 255.0), value]).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
