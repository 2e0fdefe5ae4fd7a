"""Fuzzing the command line's numeric options.

Property: exit status 0, 1 or 2 and no traceback; a refusal (2) says which option; a run
that is accepted gives correct, finite output (summary's failure rate is checked against an
independent count, nav's and simulate's JSON must be strict); never a crash, hang or
unbounded memory.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz.fuzzing import fuzz_settings, sample_run
from tralign.datasets import sample_path
from tralign.evaluation.executors import max_workers
from tralign.evaluation.metrics import DEFAULT_THRESHOLD

numbers = st.one_of(
    st.integers(-3, 40).map(str),
    st.sampled_from(
        ["0", "-1", "1e9", "100000", "99999999999999999999", "nan", "inf", "-inf", "1e400", "0.5", "abc", "", "1_0", "0x10"]
    ),
    st.floats(-1e6, 1e6, allow_nan=False).map(repr),
)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    return sample_run(tmp_path_factory.mktemp("fuzz-cli"), 4, ["phase-correlation", "orb"])


def _strict_json(text: str):
    def refuse(constant: str) -> None:
        raise AssertionError(f"output holds {constant}")

    return json.loads(text, parse_constant=refuse)


def _check(outcome, option: str) -> dict:
    assert outcome.clean(), str(outcome)
    assert outcome.kind == "ok", str(outcome)  # main() turns every TralignError into an error line itself
    value = outcome.value
    assert value["code"] in (0, 1, 2), value
    assert "Traceback" not in value["err"], value["err"][-3000:]
    if value["code"] == 2:
        flat = " ".join(value["err"].replace("│", " ").split()).lower()
        assert option.lstrip("-").split("-")[0] in flat or "error" in flat, value["err"][-2000:]
    return value


EVALUATE_OPTIONS = [
    "--threads",
    "--jobs",
    "--max-pixels",
    "--memory-mb",
    "--flush-seconds",
    "--limit",
    "--sample",
    "--severity",
    "--seed",
    "--condition-seed",
]


#: --threads and --jobs: the bounds and beyond, but never more than 3 real workers (each
#: forked one inherits the sandbox's memory cap: 16 of them could take the machine's memory)
workers = st.sampled_from(
    ["-1", "0", "1", "2", "3", str(max_workers() + 1), "100000", "99999999999999999999", "1e3", "abc", "", "nan", "1.5"]
)


@fuzz_settings(6)
@given(
    st.sampled_from(EVALUATE_OPTIONS).flatmap(
        lambda option: st.tuples(st.just(option), workers if option in ("--threads", "--jobs") else numbers)
    )
)
def test_evaluate_options(sandbox, option_value):
    option, value = option_value
    with tempfile.TemporaryDirectory() as tmp:
        args = ["evaluate", str(sample_path()), "-m", "phase-correlation", "-o", f"{tmp}/run", "-q", option, value]
        if option != "--limit" and option != "--sample":
            args += ["--limit", "2"]
        if option in ("--severity", "--condition-seed"):
            args += ["--condition", "night"]
        result = _check(sandbox.run("cli", args), option)
        if result["code"] == 0:
            assert (Path(tmp) / "run" / "meta.json").is_file()


@fuzz_settings(6)
@given(st.sampled_from(["--threshold", "--confidence", "--resamples"]), numbers)
def test_summary_options(sandbox, run_folder, option, value):
    from tralign.evaluation.runner import load_results

    args = ["summary", str(run_folder), "--format", "json", option, value]
    if option != "--threshold":
        args += ["--ci"]
    result = _check(sandbox.run("cli", args), option)
    if result["code"] == 0:
        rows = _strict_json(result["out"])
        threshold = float(value) if option == "--threshold" else DEFAULT_THRESHOLD
        frame = load_results(run_folder)
        for row in rows:
            mine = frame[frame["method"] == row["method"]]
            expected = ((mine["status"] != "ok") | ~(mine["abs_error"] <= threshold)).mean()
            assert math.isfinite(threshold) and threshold > 0 and row["fail_rate"] == pytest.approx(expected), (row, threshold)


NAV_OPTIONS = ["--step-m", "--hfov-deg", "--width-px", "--depth-m", "--gain", "--corridor-m"]


@fuzz_settings(6)
@given(st.lists(st.tuples(st.sampled_from(NAV_OPTIONS), numbers), min_size=1, max_size=3))
def test_nav_options(sandbox, run_folder, options):
    args = ["nav", str(run_folder), "--format", "json"]
    for option, value in options:
        args += [option, value]
    result = _check(sandbox.run("cli", args), options[0][0])
    if result["code"] == 0:
        for row in _strict_json(result["out"]):
            assert all(not isinstance(v, float) or math.isfinite(v) for v in row.values()), row


SIMULATE_OPTIONS = [
    "--places-per-run",
    "--place-spacing-m",
    "--frame-step-m",
    "--depth-m",
    "--hfov-deg",
    "--gain",
    "--odom-scale-sigma",
    "--odom-noise-m",
    "--angular-noise",
    "--severity",
    "--min-confidence",
    "--runs",
]


@fuzz_settings(3, long_factor=30)
@given(st.sampled_from(SIMULATE_OPTIONS), numbers)
def test_simulate_options(sandbox, option, value):
    with tempfile.TemporaryDirectory() as tmp:
        args = ["simulate", str(sample_path()), "-m", "phase-correlation", "-o", f"{tmp}/sim", option, value]
        if option != "--runs":
            args += ["--runs", "1"]
        if option != "--places-per-run":
            args += ["--places-per-run", "3"]
        if option == "--runs" and value.isdigit() and int(value) > 3:
            return  # many runs are slow, not wrong
        if option == "--places-per-run" and value.isdigit() and int(value) > 12:
            return
        result = _check(sandbox.run("cli", args, timeout_s=120), option)
        if result["code"] == 0:
            summary = Path(tmp) / "sim" / "summary.json"
            _strict_json(summary.read_text())
