"""Synthetic-condition augmentation of training images (issue 21): the live image of a training
pair rendered under a random condition of ``tralign.images.conditions`` (night, transition,
fog, motion-blur, glare, jpeg) at a random severity, so a head learns features that survive them.

Only the *live* side of *training* pairs is rendered (the map is what the robot taught, by day);
validation pairs keep their plain images. A rendition changes intensities only, never the scene,
so the pair's ground truth ``x_live - x_map`` is unchanged. Every random choice (condition,
severity, the renderer's own noise) comes from the ``rng`` given, so a seed gives the same
pixels every time. The condition is rendered on the full-size grey image, as an evaluation with
``--condition`` renders it before the aligner resizes, then resized like the plain image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tralign.errors import ConfigError
from tralign.images.conditions import ALIASES, CONDITIONS


@dataclass(frozen=True)
class ConditionAugment:
    """Which conditions, in what severity range, and how many rendered views per training live image."""

    conditions: tuple[str, ...]
    severity: tuple[float, float] = (0.3, 1.0)
    copies: int = 2

    def __post_init__(self) -> None:
        if not self.conditions:
            raise ConfigError("condition augmentation needs at least one condition")
        unknown = [c for c in self.conditions if c not in CONDITIONS]
        if unknown:
            raise ConfigError(f"unknown condition(s) {', '.join(unknown)}; known: {', '.join(CONDITIONS)}")
        lo, hi = self.severity
        if not 0.0 <= lo <= hi <= 1.0:
            raise ConfigError(f"augmentation severity must be LOW:HIGH with 0 <= LOW <= HIGH <= 1, not {lo}:{hi}")
        if self.copies < 1:
            raise ConfigError("augmentation copies must be >= 1")

    def draw(self, rng: np.random.Generator) -> tuple[str, float]:
        """One random ``(condition, severity)``."""
        name = self.conditions[int(rng.integers(len(self.conditions)))]
        lo, hi = self.severity
        return name, float(rng.uniform(lo, hi))

    def as_dict(self) -> dict[str, object]:
        return {"conditions": list(self.conditions), "severity": list(self.severity), "copies": self.copies}


def parse_augment(conditions: str, severity: str = "0.3:1.0", copies: int = 2) -> ConditionAugment:
    """``"night,fog"`` (or ``"all"``) and ``"0.3:1.0"`` (or one number) as given on the command line."""
    names = list(CONDITIONS) if conditions.strip() == "all" else [c.strip() for c in conditions.split(",") if c.strip()]
    names = [ALIASES.get(n, n) for n in names]
    try:
        parts = [float(v) for v in severity.split(":")]
    except ValueError:
        raise ConfigError(f"augmentation severity must be LOW:HIGH (e.g. 0.3:1.0), not {severity!r}") from None
    if len(parts) not in (1, 2):
        raise ConfigError(f"augmentation severity must be LOW:HIGH (e.g. 0.3:1.0), not {severity!r}")
    lo, hi = parts[0], parts[-1]
    return ConditionAugment(tuple(dict.fromkeys(names)), (lo, hi), copies)


def render(gray: np.ndarray, augment: ConditionAugment, rng: np.random.Generator) -> tuple[np.ndarray, str, float]:
    """``gray`` (uint8, full size) under a random condition of ``augment``; returns the image,
    the condition and the severity drawn."""
    name, severity = augment.draw(rng)
    return CONDITIONS[name](gray, rng, severity=severity), name, severity
