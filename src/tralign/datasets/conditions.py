"""Data sets under synthetic appearance conditions (the renderers are in ``tralign.images.conditions``).

``with_condition(dataset, name)`` renders the live image of every pair under a condition and
labels the pair ``<name>(synthetic)``; ``apply_conditions`` merges several such variants (and
the clean pairs) into one data set with unique pair ids (``<id>@<name>``). No condition moves
the scene, so the ground truth ``x_live - x_map`` of every pair is kept.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

from tralign.datasets.base import Dataset
from tralign.errors import ConfigError
from tralign.images.conditions import ALIASES, CONDITIONS, DEFAULT_SEVERITY
from tralign.types import Pair

CLEAN_NAMES = ("clean", "none")


def _canonical(name: str) -> str:
    name = ALIASES.get(name, name)
    if name not in CONDITIONS:
        raise ConfigError(f"unknown condition {name!r}; known: {', '.join([*CONDITIONS, *CLEAN_NAMES])}")
    return name


def pair_seed(pair_id: str, condition: str, seed: int = 0) -> int:
    """A seed that depends only on the pair, the condition and ``seed`` (not on order or on
    Python's salted ``hash``), so every run renders the same pixels."""
    digest = hashlib.sha256(f"{seed}|{condition}|{pair_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def condition_label(name: str) -> str:
    return f"{_canonical(name)}(synthetic)"


def with_condition(
    dataset: Dataset,
    name: str,
    severity: float | None = None,
    seed: int = 0,
    **params: Any,
) -> Dataset:
    """A copy of ``dataset`` whose live images are rendered under condition ``name``.

    Map images are untouched (the map was taught in normal conditions). Each pair gets the
    id ``<id>@<name>`` (``@<name>-s<severity>`` for a non-default severity), the condition
    ``<name>(synthetic)``, the tag ``synthetic`` and ``from:<old condition>``; its ground
    truth is kept, since no transform moves the scene.
    """
    canonical = _canonical(name)
    severity = DEFAULT_SEVERITY if severity is None else float(severity)
    if not 0.0 <= severity <= 1.0:
        raise ConfigError(f"severity must be in [0, 1], not {severity}")
    suffix = canonical if severity == DEFAULT_SEVERITY else f"{canonical}-s{severity:g}"
    entry = (canonical, tuple(sorted({"severity": severity, **params}.items())))
    pairs: list[Pair] = []
    for pair in dataset.pairs:
        live = pair.live_image
        new_live = replace(  # path, crop and bits kept
            live,
            transforms=(*live.transforms, entry),
            seed=pair_seed(pair.id, suffix, seed) if not live.transforms else live.seed,
        )
        pairs.append(
            replace(
                pair,
                id=f"{pair.id}@{suffix}",
                live_image=new_live,
                condition=condition_label(canonical),
                tags=(*pair.tags, "synthetic", f"from:{pair.condition}"),
            )
        )
    options = {**dataset.options, "condition": suffix, "condition_seed": seed}
    return replace(dataset, pairs=pairs, options=options, problems=list(dataset.problems))


def apply_conditions(
    dataset: Dataset,
    conditions: Iterable[str],
    severity: float | None = None,
    seed: int = 0,
) -> Dataset:
    """One data set holding the variants of ``dataset`` under each of ``conditions``;
    ``clean``/``none`` keeps the pairs as they are. The name stays the same so results of
    all conditions group under one data set; pair ids stay unique."""
    conditions = list(conditions)
    if not conditions:
        return dataset
    pairs: list[Pair] = []
    seen: set[str] = set()
    for name in conditions:
        key = "clean" if name in CLEAN_NAMES else _canonical(name)
        if key in seen:
            continue
        seen.add(key)
        variant = dataset if key == "clean" else with_condition(dataset, key, severity=severity, seed=seed)
        pairs.extend(variant.pairs)
    options = {**dataset.options, "conditions": sorted(seen), "condition_seed": seed}
    if severity is not None:
        options["condition_severity"] = severity
    return replace(dataset, pairs=pairs, options=options, problems=list(dataset.problems))


__all__ = ["CLEAN_NAMES", "apply_conditions", "condition_label", "pair_seed", "with_condition"]
