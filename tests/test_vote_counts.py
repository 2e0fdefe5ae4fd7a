"""All-offsets vote counts equal np.histogram's, edge cases included."""

from __future__ import annotations

import numpy as np
import pytest

from tralign.methods.vote_counts import OffsetHistogram, vote_offsets


@pytest.mark.parametrize("n_offsets", [1, 3, 20])
def test_counts_equal_numpy_histogram_at_every_offset(n_offsets):
    edges, counter = vote_offsets(20.0, 1000.0, n_offsets)
    rng = np.random.default_rng(0)
    values = np.concatenate(
        [
            rng.normal(0, 300, 2000),
            edges.ravel(),  # every edge exactly: left-closed bins, the last one closed on the right
            [-1000.0, 1000.0, -1000.5, 1000.5, 1e9, -1e9],
            np.nextafter(edges.ravel(), np.inf),
            np.nextafter(edges.ravel(), -np.inf),
        ]
    )
    got = counter.counts(values)
    for k in range(n_offsets):
        want, _ = np.histogram(values, edges[k])
        assert np.array_equal(got[k], want)
        assert got.dtype == want.dtype


def test_empty_and_nan_values():
    edges, counter = vote_offsets(10.0, 50.0, 4)
    assert counter.counts(np.zeros(0)).sum() == 0
    got = counter.counts(np.array([np.nan, 1.0]))
    assert got.sum() == 4 and all(np.array_equal(got[k], np.histogram([1.0], edges[k])[0]) for k in range(4))


def test_the_edges_are_vote_histograms_own():
    # vote_histogram computed each offset's edges as start + width * arange: the same floats
    edges, _ = vote_offsets(20.0, 1000.0, 20)
    for k in range(20):
        assert np.array_equal(edges[k], (-1000.0 + k * 20.0 / 20) + 20.0 * np.arange(101))


def test_rows_must_increase():
    with pytest.raises(ValueError):
        OffsetHistogram(np.array([[0.0, 1.0, 1.0]]))
