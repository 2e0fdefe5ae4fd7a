"""The cheap whole-image similarity behind ``multi``'s ``select``: shift-tolerant, appearance-sensitive, deterministic."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import textured_image
from tralign.methods.similarity import rank, similarity, thumbnail

WIDTH = 640


def crop(base: np.ndarray, x: int) -> np.ndarray:
    x0 = (base.shape[1] - WIDTH) // 2
    return base[:, x0 - x : x0 - x + WIDTH].copy()


@pytest.fixture(scope="module")
def base() -> np.ndarray:
    return textured_image(width=1200, height=240, seed=7)


def test_thumbnail_is_small_standardised_and_colour_blind(base: np.ndarray) -> None:
    grey = crop(base, 0)
    t = thumbnail(grey)
    assert t.shape == (24, 64) and t.dtype == np.float32
    assert abs(float(t.mean())) < 1e-4 and float(t.std()) == pytest.approx(1.0, abs=1e-3)
    colour = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    assert np.allclose(thumbnail(colour), t, atol=1e-4)
    assert np.array_equal(thumbnail(np.full((240, 640), 90, np.uint8)), np.zeros((24, 64), np.float32))  # flat: no NaN


@pytest.mark.parametrize("x", [-120, -40, 60, 130])
def test_a_heading_error_barely_changes_the_similarity_but_another_scene_does(base: np.ndarray, x: int) -> None:
    live = thumbnail(crop(base, 0))
    same_place = similarity(live, thumbnail(crop(base, x)))
    other_place = similarity(live, thumbnail(crop(textured_image(width=1200, height=240, seed=8), x)))
    assert similarity(live, live) == pytest.approx(1.0)
    assert same_place > 0.8 > 0.5 > other_place
    assert similarity(thumbnail(crop(base, x)), live) == pytest.approx(same_place)  # symmetric


def test_rank_keeps_the_most_similar_in_the_views_order_and_is_deterministic(base: np.ndarray) -> None:
    live = thumbnail(crop(base, 0))
    other = thumbnail(crop(textured_image(width=1200, height=240, seed=9), 0))
    dark = thumbnail((crop(base, 30) * 0.3).astype(np.uint8))  # the same scene darker: standardised away
    views = [other, thumbnail(crop(base, 50)), other, dark]
    assert rank(live, views, 2) == [1, 3]
    assert rank(live, views, 2) == rank(live, views, 2)
    assert rank(live, [other, other, other], 2) == [0, 1]  # ties: the earlier views
    assert rank(live, views, 0) == [] and rank(live, views, 9) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="shapes"):
        similarity(live, live[:, :32])
