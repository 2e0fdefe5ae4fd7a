"""The settings of a closed-loop simulation (``tralign simulate``) and their checks.

Apart from the model in :mod:`tralign.nav.simulate` so that a setting's range is read in one
place; every setting is checked when a :class:`SimConfig` is made.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from tralign.errors import ConfigError


@dataclass(frozen=True)
class SimConfig:
    place_spacing_m: float = 1.0
    places_per_run: int = 40  # length of each run in places (the start place is random)
    frame_step_m: float = 0.5
    speed: float = 1.0  # taught forward speed, m/s
    turn_rate: float = 0.15  # rad/s, amplitude of the taught turns
    turn_period_m: float = 30.0
    hfov_deg: float = 70.0
    depth_m: float = 10.0
    corridor_m: float = 1.0
    y0_m: float = 0.5
    phi0_deg: float = 5.0
    odom_scale_sigma: float = 0.02
    odom_noise_m: float = 0.02
    angular_noise: float = 0.01
    pixel_turn_gain: float = 0.001
    min_confidence: float | None = None
    condition: str = "real"  # "real" or a registered transform (night, transition, fog...)
    severity: float = 0.6

    def __post_init__(self) -> None:
        check_sim_config(self)


#: camera frames a simulated run may take (places_per_run * place_spacing_m / frame_step_m)
MAX_FRAMES_PER_RUN = 100_000
#: (field, lowest value, whether the lowest is excluded, highest value or None)
_SIM_RANGES = (
    ("place_spacing_m", 0.0, True, None),
    ("places_per_run", 1, False, None),
    ("frame_step_m", 0.0, True, None),
    ("speed", 0.0, True, None),
    ("turn_rate", -math.inf, False, None),
    ("turn_period_m", 0.0, True, None),
    ("hfov_deg", 0.0, True, 360.0),
    ("depth_m", 0.0, True, None),
    ("corridor_m", 0.0, True, None),
    ("y0_m", 0.0, False, None),
    ("phi0_deg", 0.0, False, 180.0),
    ("odom_scale_sigma", 0.0, False, None),
    ("odom_noise_m", 0.0, False, None),
    ("angular_noise", 0.0, False, None),
    ("pixel_turn_gain", 0.0, False, 1.0),  # tralign.nav.controller.MAX_PIXEL_TURN_GAIN
    ("severity", 0.0, False, 1.0),
)


def check_sim_config(cfg: SimConfig) -> None:
    """A ConfigError naming the setting unless every number is finite and in its range: a zero
    field of view wrote ``Infinity`` to summary.json, a zero frame step never ended a run."""
    for name, low, open_low, high in _SIM_RANGES:
        value = getattr(cfg, name)
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
        ok = ok and (value > low if open_low else value >= low) and (high is None or value <= high)
        if name == "places_per_run":
            ok = ok and isinstance(value, numbers.Integral)
        if not ok:
            wanted = f"{'>' if open_low else '>='} {low:g}" + (f" and <= {high:g}" if high is not None else "")
            if low == -math.inf:
                wanted = "finite"
            raise ConfigError(f"simulation setting {name} must be a finite number {wanted}, not {value!r}")
    frames = cfg.places_per_run * cfg.place_spacing_m / cfg.frame_step_m
    if frames > MAX_FRAMES_PER_RUN:  # a frame step of 1e-9 m would never end a run
        raise ConfigError(
            f"a run of {cfg.places_per_run} places {cfg.place_spacing_m:g} m apart with a frame every {cfg.frame_step_m:g} m "
            f"is {frames:.3g} frames; at most {MAX_FRAMES_PER_RUN} (raise frame_step_m)"
        )
    if cfg.min_confidence is not None and not (isinstance(cfg.min_confidence, numbers.Real) and 0 <= cfg.min_confidence <= 1):
        raise ConfigError(f"simulation setting min_confidence must be a number from 0 to 1, not {cfg.min_confidence!r}")


__all__ = ["MAX_FRAMES_PER_RUN", "SimConfig", "check_sim_config"]
