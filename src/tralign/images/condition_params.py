"""The parameters of each synthetic condition at a severity, and what they mean physically.

Each ``*_params(severity)`` returns the numbers the renderer of :mod:`tralign.images.conditions`
uses (the renderer calls it, so the two cannot disagree); :func:`physical_table` turns them into
quantities a reader can judge (exposure in stops, photo-electrons, blur in px, visibility...),
and ``tralign robustness parameters --json`` writes that table for the docs, so the page is
generated from the same functions as the pixels.

Intensities are in units of *white* (the brightest value the clean image can hold) in linear
light (the pixel values decoded with gamma 2.2); a stop is a factor of 2 of light.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from tralign.errors import ConfigError

#: Koschmieder: the meteorological visibility is the distance at which contrast falls to 2 %
KOSCHMIEDER_CONTRAST = 0.02
#: a mid-grey surface reflects 18 % of what white does
MID_GREY = 0.18
#: the encoding the renderers assume (``tralign.images.conditions.GAMMA``)
GAMMA = 2.2


@dataclass(frozen=True)
class NightParams:
    desaturation: float  # share of each pixel's colour replaced by its gray
    beam_radius: float  # torch beam scale r0, as a share of the half-diagonal
    ambient: float  # irradiance of ambient light relative to the torch's spot centre
    exposure: float  # linear scale of the light reaching the sensor
    full_well: float  # photo-electrons of white at exposure 1 (the signal is exposure x illumination x this)
    read_sigma: float  # Gaussian read noise, in units of white
    target_mean: float  # mean encoded brightness the auto-gain aims for
    max_gain: float  # the auto-gain's limit (linear)
    blur_sigma: float  # Gaussian lens/motion blur, px


def night_params(severity: float, target_mean: float | None = None) -> NightParams:
    s = float(severity)
    return NightParams(
        desaturation=0.6 * s,
        beam_radius=0.4 - 0.2 * s,
        ambient=0.03 * (1.0 - s) + 0.002,
        exposure=0.3 - 0.25 * s,
        full_well=3000.0 * (1.0 - s) + 120.0,
        read_sigma=0.002 + 0.004 * s,
        target_mean=0.2 - 0.1 * s if target_mean is None else float(target_mean),
        max_gain=400.0,
        blur_sigma=0.5 + 1.0 * s,
    )


@dataclass(frozen=True)
class TransitionParams:
    severity: float
    exposure: float  # linear scale of the light before auto-exposure
    tint_slopes: tuple[float, float, float]  # white balance of the low sun: gain 1 + slope x severity x warmth (BGR)
    contrast: float  # multiplier of the scene's contrast (skylight lifts the shadows)
    lift: float  # added light, as a share of the mean
    full_well: float
    read_sigma: float
    target_ratio: float  # auto-exposure target: this share of the clean image's mean brightness
    max_gain: float

    def tint(self, warmth: float = 1.0) -> tuple[float, float, float]:
        b, g, r = (1.0 + c * self.severity * warmth for c in self.tint_slopes)
        return b, g, r


def transition_params(severity: float) -> TransitionParams:
    s = float(severity)
    return TransitionParams(
        severity=s,
        exposure=1.0 - 0.9 * s,
        tint_slopes=(-0.5, -0.1, 0.3),
        contrast=1.0 - 0.3 * s,
        lift=0.03 * s,
        full_well=6000.0 * (1.0 - 0.8 * s) + 300.0,
        read_sigma=0.001 + 0.002 * s,
        target_ratio=1.0 - 0.45 * s,
        max_gain=100.0,
    )


@dataclass(frozen=True)
class FogParams:
    beta: float  # extinction coefficient per unit of distance (the top row is at distance 1)
    near_distance: float  # distance of the bottom row
    airlight: tuple[float, float]  # range of the fog's brightness A (drawn per image)
    blur_sigma: float
    noise_sigma: float  # Gaussian noise, in units of white (display space)


def fog_params(severity: float) -> FogParams:
    s = float(severity)
    return FogParams(beta=0.4 + 3.0 * s, near_distance=0.35, airlight=(0.75, 0.9), blur_sigma=0.3 + 0.7 * s, noise_sigma=0.004)


@dataclass(frozen=True)
class MotionBlurParams:
    length: float  # px
    max_angle: float  # degrees from horizontal, drawn uniformly in +-max_angle


def motion_blur_params(severity: float) -> MotionBlurParams:
    return MotionBlurParams(length=3.0 + 30.0 * float(severity), max_angle=10.0)


@dataclass(frozen=True)
class GlareParams:
    exposure: float  # linear over-exposure factor
    veil_peak: float  # veiling glare added at the source, units of white
    veil_floor: float  # veiling glare added everywhere
    veil_radius: float  # Gaussian radius of the veil, share of the diagonal
    bloom_sigma: float  # px
    bloom_strength: float
    source_x: tuple[float, float]  # share of the width the source is drawn in
    source_y: tuple[float, float]  # share of the height (from the top)


def glare_params(severity: float) -> GlareParams:
    s = float(severity)
    return GlareParams(
        exposure=1.3 + 4.0 * s,
        veil_peak=0.9 * s,
        veil_floor=0.05 * s,
        veil_radius=0.12 + 0.2 * s,
        bloom_sigma=6.0 + 10.0 * s,
        bloom_strength=0.5,
        source_x=(0.15, 0.85),
        source_y=(0.0, 0.35),
    )


def jpeg_quality(severity: float) -> int:
    return round(60 - 55 * float(severity))


# --- what the numbers mean -----------------------------------------------------------------


def _snr(electrons: float, read_e: float) -> float:
    """Signal over shot and read noise."""
    return electrons / math.sqrt(electrons + read_e**2)


def _stops(factor: float) -> float:
    return math.log2(factor) if factor > 0 else -math.inf


def _night(s: float) -> list[tuple[str, str, float]]:
    p = night_params(s)
    spot, away = p.exposure * (1.0 + p.ambient), p.exposure * p.ambient
    white_spot = p.full_well * spot  # photo-electrons of a white surface in the torch's spot
    read_e = p.read_sigma * p.full_well
    # the beam 1 / (1 + (r / r0)^2)^2 falls to half at (r / r0)^2 = sqrt(2) - 1
    half_radius = p.beam_radius * math.sqrt(math.sqrt(2.0) - 1.0)
    return [
        ("light in the torch's spot", "stops", _stops(spot)),
        ("light away from the torch (ambient only)", "stops", _stops(away)),
        ("torch beam: half irradiance at", "% of half-diagonal", 100 * half_radius),
        ("white surface in the spot", "photo-electrons", white_spot),
        ("white surface away from the torch", "photo-electrons", p.full_well * away),
        ("read noise", "electrons", read_e),
        ("SNR of white in the spot", "", _snr(white_spot, read_e)),
        ("SNR of mid-grey (18 %) in the spot", "", _snr(MID_GREY * white_spot, read_e)),
        ("auto-gain target (mean brightness)", "% of white", 100 * p.target_mean),
        ("auto-gain limit", "stops", _stops(p.max_gain)),
        ("blur (Gaussian sigma)", "px", p.blur_sigma),
        ("colour removed", "%", 100 * p.desaturation),
    ]


def _transition(s: float) -> list[tuple[str, str, float]]:
    p = transition_params(s)
    signal = p.full_well * p.exposure * p.contrast
    return [
        ("light before auto-exposure", "stops", _stops(p.exposure)),
        ("white balance: blue / red gain", "ratio", p.tint()[0] / p.tint()[2]),
        ("contrast", "% of clean", 100 * p.contrast),
        ("white surface", "photo-electrons", signal),
        ("read noise", "electrons", p.read_sigma * p.full_well),
        ("auto-exposure target (mean brightness)", "% of clean mean", 100 * p.target_ratio),
        ("auto-exposure limit", "stops", _stops(p.max_gain)),
    ]


def _fog(s: float) -> list[tuple[str, str, float]]:
    p = fog_params(s)
    return [
        ("extinction beta", "per far-field distance", p.beta),
        ("transmission at the bottom row (near)", "%", 100 * math.exp(-p.beta * p.near_distance)),
        ("transmission at the top row (far)", "%", 100 * math.exp(-p.beta)),
        ("visibility (2 % contrast)", "far-field distances", -math.log(KOSCHMIEDER_CONTRAST) / p.beta),
        ("blur (Gaussian sigma)", "px", p.blur_sigma),
    ]


def _motion_blur(s: float) -> list[tuple[str, str, float]]:
    p = motion_blur_params(s)
    return [("blur length", "px", p.length), ("direction", "+- degrees from horizontal", p.max_angle)]


def _glare(s: float) -> list[tuple[str, str, float]]:
    p = glare_params(s)
    return [
        ("over-exposure", "stops", _stops(p.exposure)),
        ("clipped: clean pixel values above (before the veil)", "grey level of 255", 255 * (1 / p.exposure) ** (1 / GAMMA)),
        ("veiling glare at the source", "% of white", 100 * (p.veil_peak + p.veil_floor)),
        ("veil radius", "% of diagonal", 100 * p.veil_radius),
        ("bloom (Gaussian sigma)", "px", p.bloom_sigma),
    ]


def _jpeg(s: float) -> list[tuple[str, str, float]]:
    return [("JPEG quality", "1-100", float(jpeg_quality(s)))]


PHYSICAL = {"night": _night, "transition": _transition, "fog": _fog, "motion-blur": _motion_blur, "glare": _glare, "jpeg": _jpeg}


def physical_table(severities: Sequence[float] = (0.3, 0.6, 0.9)) -> list[dict[str, Any]]:
    """One row per (condition, quantity): its unit and its value at each severity (keys ``"0.3"``...).

    Values that hold for every image; what is drawn at random per image (torch jitter, fog
    airlight, blur angle, glare source) is a range stated in ``docs/robustness.md``.
    """
    for s in severities:
        # The formulas run on outside [0, 1] (a JPEG quality of -22 at 1.5) and NaN has no
        # JPEG quality at all: a table of renditions the renderers refuse would be fiction.
        if not 0.0 <= float(s) <= 1.0:
            raise ConfigError(f"severity must be in [0, 1], not {s}")
    rows: list[dict[str, Any]] = []
    for condition, quantities in PHYSICAL.items():
        per_severity = [quantities(float(s)) for s in severities]
        for k, (name, unit, _) in enumerate(per_severity[0]):
            values = {f"{float(s):g}": round(per_severity[j][k][2], 4) for j, s in enumerate(severities)}
            rows.append({"condition": condition, "quantity": name, "unit": unit, "values": values})
    return rows
