"""Per-pair member weights of a fusion from the members' own confidence: ``fuse:...,weighting=RULE``.

Under degradation a member's evidence can turn to noise while it still holds its full share of
the fused sum (each member's evidence sums to one window share, however unsure it is). The rules
here scale each member's fixed weight ``w_i`` (``weights=``) by a function of its
``Estimate.confidence`` ``c_i`` on *this pair*, so a member whose confidence collapses (at night,
say) weighs less than one that stays sure:

* ``fixed`` (default): ``w_i`` — the fusion as it was, confidence unused;
* ``confidence``: ``w_i c_i``;
* ``confidence2``: ``w_i c_i ** 2`` (a sharper preference for the sure member).

A member without a confidence (``None``) keeps ``w_i``; a member with "no estimate" contributes
nothing whatever its weight. If every member's confidence is 0 the fixed weights are used, so a
weighting never turns evidence into "no estimate". The rules have no fitted parameter; which one
a preset uses is chosen on one data set and reported on the other (docs/night.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from tralign.errors import ConfigError
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np

Rule = Callable[["np.ndarray"], "np.ndarray"]


def _fixed(c: np.ndarray) -> np.ndarray:
    import numpy as np

    return np.ones_like(c)


RULES: dict[str, Rule] = {
    "fixed": _fixed,
    "confidence": lambda c: c,
    "confidence2": lambda c: c**2,
}


def check_rule(name: str) -> str:
    if name not in RULES:
        raise ConfigError(f"fuse: weighting must be one of {', '.join(RULES)}, not {name!r}")
    return name


def member_weights(rule: str, fixed: np.ndarray, estimates: Sequence[Estimate]) -> np.ndarray:
    """The weights of the members on one pair (see the module docstring)."""
    import numpy as np

    if rule == "fixed":
        return fixed
    conf = np.array(
        [1.0 if e.evidence_confidence is None else float(np.clip(e.evidence_confidence, 0.0, 1.0)) for e in estimates],
        dtype=np.float64,
    )
    found = np.array([e.has_evidence for e in estimates])
    weights = fixed * RULES[rule](conf)
    if not np.any(weights[found] > 0):
        return fixed
    return weights
