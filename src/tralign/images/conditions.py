"""Synthetic appearance conditions rendered on real images: night, dusk, fog, blur, glare, JPEG.

Each renderer is registered in :data:`TRANSFORMS` with the signature
``fn(img, rng, severity=..., **params) -> img``: uint8 in, uint8 out, same shape, grayscale
``(H, W)`` or BGR ``(H, W, 3)``. ``severity`` is a float in ``[0, 1]`` (0 = the mildest
rendition, 1 = the hardest). Severity 0 is not the clean image: night is still 1.7 stops
under-exposed in the torch's spot (a photo's mean brightness falls by half), fog keeps 67 % of
the far field, glare over-exposes by 0.4 stops, motion blur is a 3 px streak and JPEG has
quality 60; only ``transition`` is then close to a no-op (sensor noise). Every random choice
comes from ``rng``, so a seed gives the same pixels every time;
``tralign.types.ImageRef.transforms`` name them.

The transforms only change intensities or blur with kernels symmetric about their centre,
so they never move the scene: the ground truth ``x_live - x_map`` of a pair is unchanged.

The renditions are physically motivated, not learned:

* ``night``: an under-exposed scene lit by ambient light plus an on-board LED torch whose
  irradiance falls off radially from a spot below the image centre; the camera raises gain,
  so photon (Poisson) and read (Gaussian) noise grow; slight lens/motion blur.
* ``transition`` (dusk): moderate exposure loss, warmer white balance (BGR), lower contrast,
  mild sensor noise.
* ``fog``: Koschmieder's law ``I = J t + A (1 - t)`` with transmission ``t = exp(-beta d)``;
  without depth, the distance ``d`` grows towards the top of the image (the far field of a
  forward-looking ground camera).
* ``motion-blur``: a line kernel of random small angle around horizontal (a turning robot).
* ``glare``: over-exposure with highlight clipping plus veiling glare around a bright source.
* ``jpeg``: JPEG re-encoding at a quality that falls with severity.

Pairs of a data set are given a condition by ``tralign.datasets.conditions``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from tralign.errors import ConfigError
from tralign.images import condition_params
from tralign.images.condition_params import (
    fog_params,
    glare_params,
    jpeg_quality,
    motion_blur_params,
    night_params,
    transition_params,
)
from tralign.registry import Registry

if TYPE_CHECKING:
    import numpy as np

DEFAULT_SEVERITY = 0.6
GAMMA = condition_params.GAMMA  # sRGB-like encoding: noise and light add in linear intensity, not in pixel values

#: name -> renderer ``fn(img, rng, severity=..., **params)``; ``ImageRef.transforms`` look names up here
TRANSFORMS: Registry[Callable[..., np.ndarray]] = Registry("image transform")


def _check(img: np.ndarray, severity: float) -> None:
    import numpy as np

    # (H, W, 1), BGRA or an empty array got through before: glare turned (H, W, 1) into a
    # broadcasting traceback, jpeg returned it as (H, W, 3), night as (H, W): never what came in.
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3) or img.size == 0:
        raise ConfigError(f"condition transforms take uint8 grayscale or BGR images, not {img.dtype} with shape {img.shape}")
    if not 0.0 <= float(severity) <= 1.0:
        raise ConfigError(f"severity must be in [0, 1], not {severity}")


def _finite(name: str, value: float, low: float = -math.inf, high: float = math.inf) -> float:
    """An explicit renderer parameter as a float in ``[low, high]``, else a ConfigError naming it."""
    v = float(value)
    if not (math.isfinite(v) and low <= v <= high):
        raise ConfigError(f"{name} must be a finite number in [{low:g}, {high:g}], not {value}")
    return v


def _to_linear(img: np.ndarray) -> np.ndarray:
    import numpy as np

    return (img.astype(np.float32) / 255.0) ** GAMMA


def _to_uint8(linear: np.ndarray) -> np.ndarray:
    import numpy as np

    encoded = np.clip(linear, 0.0, 1.0) ** (1.0 / GAMMA)
    return np.clip(np.rint(encoded * 255.0), 0, 255).astype(np.uint8)


def _per_pixel(field: np.ndarray, img: np.ndarray) -> np.ndarray:
    """Broadcast an (H, W) field over the channels of ``img``."""
    return field[..., None] if img.ndim == 3 else field


def _sensor_noise(linear: np.ndarray, rng: np.random.Generator, full_well: float, read_sigma: float) -> np.ndarray:
    """Poisson photon noise for a sensor collecting ``full_well`` electrons at white, plus
    Gaussian read noise (in units of white)."""
    import numpy as np

    electrons = rng.poisson(np.clip(linear, 0.0, None) * full_well).astype(np.float32)
    return electrons / full_well + rng.normal(0.0, read_sigma, size=linear.shape).astype(np.float32)


def _gaussian_blur(linear: np.ndarray, sigma: float) -> np.ndarray:
    import cv2  # on use: listing the conditions (the CLI's --condition choices) imports no OpenCV

    if sigma < 0.05:
        return linear
    return cv2.GaussianBlur(linear, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)


def night(
    img: np.ndarray,
    rng: np.random.Generator,
    severity: float = DEFAULT_SEVERITY,
    torch: float = 1.0,
    target_mean: float | None = None,
) -> np.ndarray:
    """Night with an on-board LED torch: dark, radial fall-off, gain noise, slight blur.

    ``torch`` scales the LED's brightness (0 = no torch); ``target_mean`` is the mean encoded
    brightness the camera's auto-gain aims for (default ``0.2 - 0.1 severity``); the gain is
    what amplifies the noise.
    """
    import numpy as np

    _check(img, severity)
    torch = _finite("night: torch", torch, 0.0)
    p = night_params(severity, None if target_mean is None else _finite("night: target_mean", target_mean, 0.0, 1.0))
    h, w = img.shape[:2]
    linear = _to_linear(img)
    if img.ndim == 3:
        # Little light, little colour: the low-SNR chroma is what cameras suppress first.
        gray = linear.mean(axis=2, keepdims=True)
        linear = linear * (1.0 - p.desaturation) + gray * p.desaturation
    # The torch is mounted on the robot: its spot sits a little below the optical centre,
    # and jitters from image to image as the robot pitches.
    cx = w * (0.5 + rng.uniform(-0.05, 0.05))
    cy = h * (0.6 + rng.uniform(-0.05, 0.05))
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r = np.hypot(xx - cx, yy - cy) / (0.5 * np.hypot(w, h))
    # Inverse-square-like fall-off of a wide LED beam, flattened near the spot centre.
    beam = 1.0 / (1.0 + (r / p.beam_radius) ** 2) ** 2
    illumination = p.ambient + torch * beam
    lit = linear * _per_pixel(illumination.astype(np.float32), img) * p.exposure
    # Few photons at night: the smaller the full well used, the stronger the shot noise.
    noisy = _sensor_noise(lit, rng, full_well=p.full_well, read_sigma=p.read_sigma)
    # Auto-gain: raise the (noisy) signal so its mean encoded brightness reaches the target.
    mean_encoded = float(np.mean(np.clip(noisy, 0, 1) ** (1 / GAMMA)))
    gain = (p.target_mean / max(mean_encoded, 1e-3)) ** GAMMA
    out = _gaussian_blur(noisy * min(gain, p.max_gain), p.blur_sigma)
    return _to_uint8(out)


def transition(
    img: np.ndarray,
    rng: np.random.Generator,
    severity: float = DEFAULT_SEVERITY,
    warmth: float = 1.0,
) -> np.ndarray:
    """Dusk/dawn: less light (so more gain noise), warmer colour (BGR), lower contrast."""
    import numpy as np

    _check(img, severity)
    p = transition_params(severity)
    linear = _to_linear(img)
    mean_before = float(np.mean(img)) / 255.0
    lit = linear * p.exposure
    if img.ndim == 3:
        # Low sun: blue falls, red rises (channel order is BGR).
        lit = lit * np.array(p.tint(_finite("transition: warmth", warmth)), np.float32)
    # Scattered skylight lifts the shadows: contrast drops.
    lit = lit * p.contrast + p.lift * float(np.mean(lit))
    noisy = _sensor_noise(lit, rng, full_well=p.full_well, read_sigma=p.read_sigma)
    # Auto-exposure recovers part of the loss (and amplifies the noise with it).
    target = mean_before * p.target_ratio
    mean_encoded = float(np.mean(np.clip(noisy, 0, 1) ** (1 / GAMMA)))
    gain = (target / max(mean_encoded, 1e-3)) ** GAMMA
    return _to_uint8(noisy * min(gain, p.max_gain))


def fog(
    img: np.ndarray,
    rng: np.random.Generator,
    severity: float = DEFAULT_SEVERITY,
    airlight: float | None = None,
) -> np.ndarray:
    """Fog by Koschmieder's law, denser towards the top of the image (the far field)."""
    import cv2
    import numpy as np

    _check(img, severity)
    p = fog_params(severity)
    h, w = img.shape[:2]
    a = _finite("fog: airlight", airlight, 0.0, 1.0) if airlight is not None else float(rng.uniform(*p.airlight))
    rows = np.linspace(1.0, 0.0, h, dtype=np.float32)  # 1 at the top row (far), 0 at the bottom (near)
    distance = p.near_distance + (1.0 - p.near_distance) * rows
    t = np.exp(-p.beta * distance)[:, None].repeat(w, axis=1)
    clear = img.astype(np.float32) / 255.0  # fog mixes in display space well enough and keeps darks visible
    foggy = clear * _per_pixel(t, img) + a * (1.0 - _per_pixel(t, img))
    foggy = cv2.GaussianBlur(foggy, (0, 0), p.blur_sigma)
    foggy = foggy + rng.normal(0.0, p.noise_sigma, size=foggy.shape).astype(np.float32)
    return np.clip(np.rint(foggy * 255.0), 0, 255).astype(np.uint8)


def motion_blur(
    img: np.ndarray,
    rng: np.random.Generator,
    severity: float = DEFAULT_SEVERITY,
    length: float | None = None,
    angle: float | None = None,
) -> np.ndarray:
    """Linear motion blur: a line kernel centred on the pixel, so the image does not move.

    ``length`` in px (default ``3 + 30 severity``); ``angle`` in degrees from horizontal
    (default random within +-10 degrees).
    """
    import cv2
    import numpy as np

    _check(img, severity)
    p = motion_blur_params(severity)
    # NaN or a negative length was a numpy ValueError, 1e6 px a 58 TiB kernel canvas: a streak
    # longer than twice the image is all border reflection anyway
    length = _finite("motion-blur: length", length, 0.0, 2.0 * max(img.shape[:2])) if length is not None else p.length
    angle = _finite("motion-blur: angle", angle) if angle is not None else float(rng.uniform(-p.max_angle, p.max_angle))
    size = int(np.ceil(length)) | 1  # odd, so the kernel has a centre pixel
    c = size // 2
    theta = np.deg2rad(angle)
    dx, dy = np.cos(theta) * (length - 1) / 2, np.sin(theta) * (length - 1) / 2
    # Anti-aliased line drawn at 8x and averaged down, symmetric about the centre.
    big = np.zeros((size * 8, size * 8), np.uint8)
    p0 = (int(round((c - dx) * 8 + 4)), int(round((c - dy) * 8 + 4)))
    p1 = (int(round((c + dx) * 8 + 4)), int(round((c + dy) * 8 + 4)))
    cv2.line(big, p0, p1, 255, thickness=8, lineType=cv2.LINE_AA)
    kernel = cv2.resize(big.astype(np.float32), (size, size), interpolation=cv2.INTER_AREA)
    kernel = (kernel + kernel[::-1, ::-1]) / 2  # exact point symmetry: zero net displacement
    kernel /= kernel.sum()
    linear = _to_linear(img)
    blurred = cv2.filter2D(linear, -1, kernel, borderType=cv2.BORDER_REFLECT)
    return _to_uint8(blurred)


def glare(
    img: np.ndarray,
    rng: np.random.Generator,
    severity: float = DEFAULT_SEVERITY,
) -> np.ndarray:
    """Over-exposure: highlights clip, and a bright source (low sun) veils its surroundings."""
    import numpy as np

    _check(img, severity)
    p = glare_params(severity)
    h, w = img.shape[:2]
    linear = _to_linear(img) * p.exposure
    cx, cy = rng.uniform(*p.source_x) * w, rng.uniform(*p.source_y) * h
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r = np.hypot(xx - cx, yy - cy) / np.hypot(w, h)
    veil = p.veil_peak * np.exp(-((r / p.veil_radius) ** 2)) + p.veil_floor
    out = linear + _per_pixel(veil.astype(np.float32), img)
    # Bloom: clipped light bleeds into neighbouring pixels.
    excess = np.clip(out - 1.0, 0.0, None)
    out = out + _gaussian_blur(excess, p.bloom_sigma) * p.bloom_strength
    return _to_uint8(out)


def jpeg(
    img: np.ndarray,
    rng: np.random.Generator,
    severity: float = DEFAULT_SEVERITY,
    quality: int | None = None,
) -> np.ndarray:
    """JPEG re-encoding; ``quality`` defaults to ``round(60 - 55 severity)`` (5..60)."""
    import cv2

    _check(img, severity)
    q = int(_finite("jpeg: quality", quality)) if quality is not None else jpeg_quality(severity)
    ok, data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, max(1, min(100, q))])
    if not ok:
        raise ConfigError("JPEG encoding failed")
    flag = cv2.IMREAD_COLOR if img.ndim == 3 else cv2.IMREAD_GRAYSCALE
    return cv2.imdecode(data, flag)


CONDITIONS: dict[str, Callable[..., np.ndarray]] = {
    "night": night,
    "transition": transition,
    "fog": fog,
    "motion-blur": motion_blur,
    "glare": glare,
    "jpeg": jpeg,
}
ALIASES = {"dusk": "transition", "blur": "motion-blur", "overexposure": "glare"}

for _name, _fn in CONDITIONS.items():
    TRANSFORMS.register(_name, _fn)


__all__ = [
    "ALIASES",
    "CONDITIONS",
    "DEFAULT_SEVERITY",
    "TRANSFORMS",
    "fog",
    "glare",
    "jpeg",
    "motion_blur",
    "night",
    "transition",
]
