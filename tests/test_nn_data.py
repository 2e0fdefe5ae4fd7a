"""Training pairs: the synthetic translation's sign, labels, perturbation, data-set pairs."""

from __future__ import annotations

import numpy as np

from nn_helpers import rand_gray, write_shifted_seasons
from tralign.nn.data import labels, pairs_from_datasets, perturb, synthetic_pair, translate


def test_translate_moves_content_right_by_the_shift():
    img = np.zeros((20, 100), np.uint8)
    img[:, 30] = 255
    assert int(np.argmax(translate(img, 12)[10])) == 42  # x_live = x_map + shift


def test_synthetic_pair_is_a_shifted_perturbed_copy():
    rng = np.random.default_rng(0)
    img = rand_gray(96, 256)
    m, lv = synthetic_pair(img, -7.0, rng)
    assert m.shape == lv.shape == img.shape and m.dtype == np.uint8 and not np.array_equal(m, img)
    m, lv = synthetic_pair(img, -7.0, rng, strength=0.0)  # no appearance change: exact copies
    # the best integer alignment of the two is the known shift
    errs = {s: np.mean(np.abs(m[:, 40:-40].astype(float) - translate(lv, -s)[:, 40:-40].astype(float))) for s in range(-12, 13)}
    assert min(errs, key=errs.get) == -7


def test_perturb_is_deterministic_for_a_seed_and_changes_the_image():
    img = rand_gray(96, 256)
    a = perturb(img, np.random.default_rng(3))
    b = perturb(img, np.random.default_rng(3))
    assert np.array_equal(a, b) and not np.array_equal(a, img)


def test_labels_follow_the_thesis_rule():
    shifts = np.array([-16, -8, 0, 8, 16, 24])
    assert labels(shifts, 5.0, 12.0).tolist() == [0, 0, 1, 1, 1, 0]


def test_pairs_from_a_data_set_include_swapped_copies(tmp_path):
    root = write_shifted_seasons(tmp_path / "ds", [10, -20])
    pairs = pairs_from_datasets([root], protocol="reference")
    assert sorted(p.gt_shift for p in pairs) == [-20, -10, 10, 20]
