"""Synthetic-condition augmentation of training images (tralign.nn.augment)."""

from __future__ import annotations

import numpy as np
import pytest

from nn_helpers import rand_gray
from tralign.errors import ConfigError
from tralign.images.conditions import CONDITIONS
from tralign.nn.augment import ConditionAugment, parse_augment, render


def test_parse_names_all_aliases_and_a_severity_range():
    assert parse_augment("all").conditions == tuple(CONDITIONS)
    aug = parse_augment("night, dusk,blur,night", "0.2:0.8", copies=3)
    assert aug.conditions == ("night", "transition", "motion-blur")
    assert aug.severity == (0.2, 0.8) and aug.copies == 3
    assert parse_augment("fog", "0.9").severity == (0.9, 0.9)


@pytest.mark.parametrize(
    ("conditions", "severity", "match"),
    [("snow", "0.3:1", "unknown condition"), ("", "0.3:1", "at least one"), ("fog", "0.8:0.2", "LOW:HIGH"),
     ("fog", "0.3:1.5", "LOW:HIGH"), ("fog", "a:b", "LOW:HIGH"), ("fog", "0.1:0.2:0.3", "LOW:HIGH")],
)  # fmt: skip
def test_bad_options_are_refused(conditions, severity, match):
    with pytest.raises(ConfigError, match=match):
        parse_augment(conditions, severity)


def test_zero_copies_are_refused():
    with pytest.raises(ConfigError, match="copies"):
        ConditionAugment(("night",), copies=0)


def test_draws_stay_in_the_range_and_cover_every_condition():
    aug = ConditionAugment(("night", "fog", "glare"), (0.4, 0.7))
    rng = np.random.default_rng(0)
    draws = [aug.draw(rng) for _ in range(200)]
    assert {n for n, _ in draws} == {"night", "fog", "glare"}
    assert all(0.4 <= s <= 0.7 for _, s in draws)


def test_a_rendition_is_deterministic_per_seed_and_keeps_the_shape():
    gray = rand_gray(96, 256, seed=3)
    aug = ConditionAugment(tuple(CONDITIONS))
    a, name_a, sev_a = render(gray, aug, np.random.default_rng([0, 5]))
    b, name_b, sev_b = render(gray, aug, np.random.default_rng([0, 5]))
    assert (name_a, sev_a) == (name_b, sev_b) and np.array_equal(a, b)
    assert a.shape == gray.shape and a.dtype == np.uint8
    others = [render(gray, aug, np.random.default_rng([1, k]))[0] for k in range(3)]
    assert not all(np.array_equal(a, o) for o in others)


def test_night_darkens_the_image():
    gray = rand_gray(96, 256, seed=1)
    dark, _, _ = render(gray, ConditionAugment(("night",), (0.9, 0.9)), np.random.default_rng(0))
    assert dark.mean() < 0.6 * gray.mean()
