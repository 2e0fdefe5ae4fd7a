"""Faults that already held before issue 11, pinned here so they keep holding.

Already covered elsewhere (not duplicated): SIGINT/SIGTERM mid-run then resume
(tests/test_runner.py::test_killed_cli_run_resumes), Ctrl-C in a parallel run
(test_runner.py::test_parallel_run_interrupted_keeps_results_and_resumes), a corrupt
image among good ones (test_runner.py::test_corrupt_image_is_reported_and_the_rest_go_on),
HTML and LaTeX escaping of hostile names (tests/test_report.py). Items 9-11 of the issue
(bounded cache, workers dying with the parent, two evaluate processes on one folder) belong
to the speed and newcomer branches and are tested there.
"""

from __future__ import annotations

import os
import pickle
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from helpers import sample_images, write_csv
from hypothesis import given, settings
from hypothesis import strategies as st

from tralign.datasets import open_dataset
from tralign.errors import TralignError
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.store import RunStore
from tralign.methods.peaks import vote_histogram
from tralign.methods.snn import SHIPPED
from tralign.reporting.tables import markdown_table

KEY = ["method", "pair_id"]


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_uninterrupted_results(tmp_path):
    pairs = sample_images(tmp_path / "data", n=6, scale=0.5)
    manifest = write_csv(tmp_path / "data" / "m.csv", [{"map": a, "live": b, "gt": 0} for a, b in pairs])
    cmd = [
        sys.executable,
        "-m",
        "tralign.cli.main",
        "evaluate",
        str(manifest),
        "-m",
        "orb",
        "-m",
        "phase-correlation",
        "-q",
        "--flush-seconds",
        "0",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([*cmd, "-o", str(tmp_path / "whole")], check=True, capture_output=True, timeout=300, env=env)
    killed = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "-o", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.time() + 120
    while proc.poll() is None and time.time() < deadline and not list(RunStore(killed).parts_dir.glob("part-*.parquet")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)  # no handler runs: only what was flushed survives
    proc.wait(timeout=60)
    subprocess.run([*cmd, "-o", str(killed)], check=True, capture_output=True, timeout=300, env=env)
    columns = [*KEY, "estimate", "status", "matches", "inliers"]
    whole = load_results(tmp_path / "whole").sort_values(KEY).reset_index(drop=True)[columns]
    resumed = load_results(killed).sort_values(KEY).reset_index(drop=True)[columns]
    assert len(whole) == 12 and whole.equals(resumed)
    assert list(RunStore(killed).parts_dir.glob(".*.tmp")) == []


def test_a_corrupt_parquet_part_is_named_not_skipped(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2, scale=0.25)
    evaluate([open_dataset(write_csv(tmp_path / "m.csv", [{"map": a, "live": b, "gt": 0}]))], ["ncc"], tmp_path / "run")
    bad = RunStore(tmp_path / "run").parts_dir / "part-0-0-bad.parquet"
    bad.write_bytes(b"PAR1 this is not parquet")
    with pytest.raises(TralignError, match=r"part-0-0-bad.parquet: unreadable result part"):
        load_results(tmp_path / "run")


class _Payload:
    """Unpickling this runs ``touch MARKER``: what a hostile model file would do."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_pickle_payload_in_a_model_file_is_not_executed(tmp_path):
    folder = tmp_path / "model"
    shutil.copytree(SHIPPED["small"], folder)
    marker = tmp_path / "pwned"
    import torch

    torch.save({"x": _Payload(str(marker))}, folder / "weights.pt")
    assert (
        pickle.loads(pickle.dumps(_Payload(str(tmp_path / "control")))) == 0 and (tmp_path / "control").exists()
    )  # the payload is live
    (a, b), _ = sample_images(tmp_path / "data", n=2, scale=0.25)
    ds = open_dataset(write_csv(tmp_path / "data" / "m.csv", [{"map": a, "live": b, "gt": 0}]))
    evaluate([ds], [f"snn:model={folder}"], tmp_path / "run")
    assert not marker.exists()
    frame = load_results(tmp_path / "run")
    assert frame.loc[0, "status"] == "error" and str(folder) in frame.loc[0, "reason"]


def test_markdown_tables_escape_pipes_and_newlines():
    frame = pd.DataFrame({"method": ["a|b", "line\nbreak"], "mean": [1.0, 2.0]})
    lines = markdown_table(frame).splitlines()
    assert len(lines) == 4  # header, rule, two rows: no row split by a newline
    assert all(line.count("|") - line.count("\\|") == 3 for line in lines)


def test_report_tables_md_escapes_pipes_and_newlines():
    from tralign.reporting.tables import Table, table_markdown

    frame = pd.DataFrame({"method": ["a|b", "line\nbreak"], "condition|x": ["n|ight", "day"]})
    rows = [line for line in table_markdown(Table("t", frame)).splitlines() if line.startswith("|")]
    assert len(rows) == 4 and all(line.count("|") - line.count("\\|") == 3 for line in rows)


# --- property-based: the histogram vote ---

_votes = st.lists(st.floats(-2000, 2000, allow_nan=False), max_size=60)


@settings(max_examples=200, deadline=None)
@given(_votes, st.sampled_from([5.0, 20.0, 33.0]), st.integers(1, 5))
def test_vote_answer_lies_in_the_winning_bin_and_beats_every_other_bin(dx, bin_width, n_offsets):
    vote = vote_histogram(np.array(dx), bin_width, 1000.0, n_offsets)
    in_range = [v for v in dx if -1000.0 <= v < 1000.0 - 1e-9]
    if vote.shift is None:
        assert not in_range
        return
    inliers = np.array(dx)[vote.inliers]
    slack = 1e-9 * max(1.0, abs(vote.shift))  # the mean of equal floats may round by one ulp
    assert inliers.size == max(vote.counts) and inliers.min() - slack <= vote.shift <= inliers.max() + slack
    assert inliers.max() - inliers.min() < bin_width
    # no bin of any tried offset holds more votes than the winner
    for k in range(n_offsets):
        edges = -1000.0 + k * bin_width / n_offsets + bin_width * np.arange(int(np.ceil(2000.0 / bin_width)) + 1)
        assert np.histogram(dx, edges)[0].max() <= inliers.size


@settings(max_examples=200, deadline=None)
@given(st.floats(-900, 900, allow_nan=False), st.lists(st.floats(-2000, 2000, allow_nan=False), max_size=20), st.booleans())
def test_a_strict_majority_of_identical_votes_wins_in_both_directions(value, others, negate):
    value = -value if negate else value
    others = [o for o in others if abs(o - value) > 40.0]  # two bins away: never shares the bin
    dx = np.array([value] * (len(others) + 1) + others)
    vote = vote_histogram(np.random.default_rng(0).permutation(dx), 20.0, 1000.0, 3)
    assert vote.shift == pytest.approx(value)
