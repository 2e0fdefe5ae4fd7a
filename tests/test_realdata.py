"""Checks on the full annotated sets (TRALIGN_DATA, default ../shared/data); skipped without them."""

from __future__ import annotations

import numpy as np
import pytest

from tralign.datasets import open_dataset
from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import evaluate, load_results


@pytest.mark.slow  # evaluates real Michigan pairs
def test_ground_truth_sign_on_michigan(data_root, tmp_path):
    """SIFT agrees with gt = d_live - d_map; with the sign flipped the errors are large."""
    ds = open_dataset(data_root / "michigan", protocol="first-session")
    assert len(ds) == 55
    evaluate([ds], ["sift"], tmp_path / "run")
    frame = load_results(tmp_path / "run")
    ok = frame[frame["status"] == "ok"]
    right = np.median(np.abs(ok["estimate"] - ok["gt"]))
    wrong = np.median(np.abs(ok["estimate"] + ok["gt"]))
    assert right < 20 < 40 < wrong, (right, wrong)


def test_michigan_counts_match_the_grief_protocol(data_root):
    ds = open_dataset(data_root / "michigan", protocol="all-pairs")
    assert len(ds) == 330 and len({p.id for p in ds}) == 330
    assert [str(p) for p in ds.problems] == [
        f"{data_root / 'michigan' / 'ground_truth' / 'angles.txt'}:2: warning: 13 values, using the first 12"
    ]
    stromovka = open_dataset(data_root / "stromovka")
    assert len(stromovka) == 101 and not stromovka.problems


@pytest.mark.slow
def test_grief_star_brief_reproduces_the_published_michigan_failure_rate(data_root, tmp_path):
    """GRIEF (RAS 2016) reports 4.5 % for STAR/BRIEF at N = 1600 on Michigan; within 5 points."""
    ds = open_dataset(data_root / "michigan", protocol="all-pairs")
    evaluate([ds], ["grief-star-brief"], tmp_path / "run")
    row = summarize(load_results(tmp_path / "run"), threshold=35).iloc[0]
    assert row["n"] == 330
    assert abs(100 * row["fail_rate"] - 4.5) <= 5
