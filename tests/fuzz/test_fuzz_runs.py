"""Fuzzing run folders: foreign or damaged Parquet parts in ``results/`` and ``meta.json``.

Property: ``summary``'s reading (and a resuming ``evaluate``'s) either refuses with a
TralignError naming the part or meta.json, or gives statistics that are finite and strict
JSON; never a crash, hang or unbounded memory.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz.fuzzing import fuzz_settings, sample_run
from tralign.evaluation.store import COLUMNS


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    return sample_run(tmp_path_factory.mktemp("fuzz-run"), 3, ["orb", "phase-correlation"])


column_values = st.one_of(
    st.lists(st.one_of(st.none(), st.text(max_size=5)), min_size=3, max_size=3),
    st.lists(st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)), min_size=3, max_size=3),
    st.lists(st.integers(-(2**62), 2**62), min_size=3, max_size=3),
    st.lists(st.booleans(), min_size=3, max_size=3),
    st.lists(st.lists(st.integers(0, 3), max_size=2), min_size=3, max_size=3),
)


@st.composite
def parts(draw):
    columns = draw(st.lists(st.sampled_from([*COLUMNS, "foreign", "a"]), max_size=10, unique=True))
    if draw(st.booleans()):
        columns = list(dict.fromkeys(["dataset", "method", "pair_id", "status", "finished_at", *columns]))
    frame = {c: draw(column_values) for c in columns}
    if draw(st.booleans()) and "pair_id" in frame:  # plausible keys, so the rows meet the real ones
        frame["dataset"], frame["method"], frame["pair_id"] = (
            ["stromovka"] * 3,
            ["orb"] * 3,
            [f"season_00-season_01/{i:09d}" for i in range(3)],
        )
    return frame, draw(st.sampled_from(["parquet", "truncated", "garbage", "empty"]))


@fuzz_settings(15)
@given(parts())
def test_foreign_and_damaged_result_parts(sandbox, finished_run, part):
    frame, form = part
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        shutil.copytree(finished_run, run)
        target = run / "results" / "part-9999999999999999999-1-fuzz.parquet"
        try:
            pd.DataFrame(frame).to_parquet(target, index=False)
        except Exception:  # pyarrow cannot write this mix of types at all: write bytes instead
            form = "garbage"
        if form == "truncated" and target.exists():
            target.write_bytes(target.read_bytes()[: max(1, target.stat().st_size // 2)])
        elif form == "garbage":
            target.write_bytes(b"PAR1" + np.random.default_rng(0).integers(0, 256, 200, dtype=np.uint8).tobytes())
        elif form == "empty":
            target.write_bytes(b"")
        outcome = sandbox.run("read_run", str(run))
        assert outcome.clean(), str(outcome)
        if outcome.kind == "tralign":
            assert "part-9999999999999999999-1-fuzz.parquet" in outcome.message or "results" in outcome.message, outcome.message


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False), st.text(max_size=6)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.dictionaries(
            st.sampled_from(["datasets", "methods", "invocations", "options", "stromovka", "ncc", "x"]), inner, max_size=3
        ),
    ),
    max_leaves=8,
)


@fuzz_settings(8)
@given(
    st.one_of(
        json_values.map(json.dumps), st.sampled_from(["[" * 100_000, '{"datasets": {"stromovka": {"options": 3}}}', "\xff", ""])
    )
)
def test_meta_json_of_any_shape(sandbox, finished_run, text):
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        shutil.copytree(finished_run, run)
        (run / "meta.json").write_text(text, errors="surrogateescape") if text != "\xff" else (run / "meta.json").write_bytes(
            b"\xff\xfe"
        )
        outcome = sandbox.run("read_run", str(run))
        assert outcome.clean(), str(outcome)
        if outcome.kind == "tralign":
            assert "meta.json" in outcome.message, outcome.message
        from tralign.datasets import sample_path

        resumed = sandbox.run("cli", ["evaluate", str(sample_path()), "-m", "orb", "-o", str(run), "-q", "--limit", "3"])
        assert resumed.clean(), str(resumed)
        assert resumed.value["code"] in (0, 2) and "Traceback" not in resumed.value["err"], resumed.value["err"][-2000:]
