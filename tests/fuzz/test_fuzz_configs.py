"""Fuzzing what configures a run: method specs, experiment files, GRIEF comparisons files and
model folders.

Property: a ConfigError/DataError naming what is wrong, or a method that runs on a pair the
way the runner runs it (a row of status ok, no-estimate or error) with a configuration that
holds no NaN or infinity (a non-finite parameter accepted silently gives wrong numbers), or an
experiment whose values have their types; never a crash, hang or unbounded memory, and a
pickle payload in a model file is never run.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import tempfile
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from fuzz.fuzzing import LONG, fuzz_settings
from fuzz.inputs import number_tokens
from tralign.datasets import sample_path
from tralign.methods import METHODS
from tralign.methods.features.grief import MAX_OFFSET
from tralign.methods.snn import SHIPPED

#: methods that build and run in well under a second (the fast profile); the long one takes all
CHEAP = ["ncc", "phase-correlation", "orb", "sift", "star-brief", "star-grief", "akaze", "brisk", "grief-orb", "bearnav"]
NAMES = METHODS.names() if LONG else CHEAP


def _parameters(name: str) -> list[str]:
    try:
        return sorted(METHODS.get(name).parameter_types()) or ["n_features"]
    except Exception:
        return ["n_features"]


values = st.one_of(
    number_tokens,
    st.sampled_from(["true", "no", "none", "1e9", "-1", "0", "2", "0.5", "grief-michigan", "x" * 300, "a=b", "dense", "slide"]),
)


@st.composite
def specs(draw):
    name = draw(st.sampled_from([*NAMES, "sfit", "", "ncc:", ":x=1"]))
    params = draw(st.lists(st.tuples(st.sampled_from([*_parameters(name), "min_confidence", "bogus"]), values), max_size=3))
    spec = name + (":" + ",".join(f"{k}={v}" for k, v in params) if params else "")
    mods = draw(
        st.lists(
            st.sampled_from(["sky", "abstain", "abstain:min_confidence=nan", "abstain:min_confidence=0.2", "skyy"]), max_size=2
        )
    )
    if draw(st.integers(0, 20)) == 0:
        mods = ["abstain"] * draw(st.integers(17, 1000))
    spec = "+".join([spec, *mods])
    if draw(st.integers(0, 2)) == 2:  # nested in multi / fuse, sometimes thousands deep (a RecursionError once)
        wrapper = draw(st.sampled_from(["multi:inner=", "fuse:members=", "multi:inner=fuse:members=", "multi:k=1e18,inner="]))
        spec = wrapper * draw(st.sampled_from([1, 9, 5000, 2])) + spec
    return spec


def _no_non_finite(value: object) -> bool:
    text = json.dumps(value, default=str)
    return "NaN" not in text and "Infinity" not in text


@fuzz_settings(15)
@given(specs())
def test_method_specs(sandbox, spec):
    outcome = sandbox.run("run_method", spec)
    assert outcome.clean(), str(outcome)
    if outcome.kind == "ok":
        value = outcome.value
        assert value["status"] in ("ok", "no-estimate", "error"), value
        assert _no_non_finite(value["config"]), (spec, value["config"])
        if value["status"] == "ok":
            assert math.isfinite(value["estimate"])


# --- experiment files -------------------------------------------------------------------------

anything = st.recursive(
    st.one_of(
        st.none(), st.booleans(), st.integers(-5, 10**12), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8)
    ),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=6,
)
FIELDS = [
    "datasets",
    "methods",
    "out",
    "conditions",
    "severity",
    "condition_seed",
    "limit",
    "sample",
    "seed",
    "jobs",
    "threads",
    "flush_seconds",
]


@st.composite
def experiments(draw, tmp: str):
    data: dict = {"datasets": [str(sample_path())], "methods": ["ncc"], "out": f"{tmp}/run"}
    for key in draw(st.lists(st.sampled_from([*FIELDS, "unknown"]), max_size=4, unique=True)):
        data[key] = draw(anything)
    if draw(st.booleans()):
        data["datasets"] = [
            {
                "path": str(sample_path()),
                draw(st.sampled_from(["loader", "protocol", "reference", "name", "include_uncertain", "x"])): draw(anything),
            }
        ]
    return data


@fuzz_settings(15)
@given(st.data())
def test_experiment_files(sandbox, data):
    import yaml

    with tempfile.TemporaryDirectory() as tmp:
        experiment = data.draw(experiments(tmp))
        path = Path(tmp) / "exp.yaml"
        path.write_text(yaml.safe_dump(experiment))
        outcome = sandbox.run("load_experiment", str(path))
        assert outcome.clean(), str(outcome)
        if outcome.kind == "tralign":
            assert "exp.yaml" in outcome.message, outcome.message
            return
        loaded = outcome.value
        for key in ("limit", "sample"):
            assert loaded.get(key) is None or (type(loaded[key]) is int and loaded[key] >= 1)
        for key in ("jobs", "threads"):
            assert type(loaded.get(key, 1)) is int and 1 <= loaded.get(key, 1) <= 4 * (os.cpu_count() or 1) + 16
        assert loaded.get("severity") is None or 0 <= loaded["severity"] <= 1
        assert all(isinstance(c, str) for c in loaded.get("conditions", []))
        assert math.isfinite(loaded.get("flush_seconds", 2.0)) and loaded.get("flush_seconds", 2.0) >= 0
        assert all(isinstance(m, str) for m in loaded["methods"])


# --- GRIEF comparisons files ------------------------------------------------------------------

offsets = st.one_of(
    st.integers(-30, 30), st.integers(-(10**12), 10**12), st.sampled_from([MAX_OFFSET, MAX_OFFSET + 1, -MAX_OFFSET - 1])
)
comparison_lines = st.one_of(
    st.lists(offsets, min_size=4, max_size=4).map(lambda v: " ".join(map(str, v))),
    st.lists(offsets, max_size=6).map(lambda v: " ".join(map(str, v))),
    st.sampled_from(["# a comment", "", "1 2 3 4 # trailing", "1.5 2 3 4", "a b c d", "1,2,3,4"]),
)


@st.composite
def comparisons_files(draw):
    lines = [f"{i % 9 - 4} {i % 7 - 3} {i % 5 - 2} {i % 11 - 5}" for i in range(draw(st.sampled_from([255, 256, 300])))]
    for _ in range(draw(st.integers(0, 4))):
        lines.insert(draw(st.integers(0, len(lines))), draw(comparison_lines))
    data = "\n".join(lines).encode()
    if draw(st.integers(0, 8)) == 0:
        data += b"\n1 2 \xff 4\n"
    return data


def _oracle_offsets_ok(data: bytes) -> bool:
    for line in data.decode("utf-8", errors="replace").splitlines():
        fields = line.split("#", 1)[0].split()
        try:
            values = [int(f) for f in fields]
        except ValueError:
            continue
        if len(values) == 4 and max(abs(v) for v in values) > MAX_OFFSET:
            return False
    return True


@fuzz_settings(12)
@given(comparisons_files())
def test_grief_comparisons_files(sandbox, data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "comparisons.txt"
        path.write_bytes(data)
        outcome = sandbox.run("run_method", f"star-grief:comparisons={path}")
        assert outcome.clean(), str(outcome)
        if outcome.kind == "ok":
            assert _oracle_offsets_ok(data) and outcome.value["status"] in ("ok", "no-estimate")
        else:
            assert "comparisons.txt" in outcome.message


# --- model folders ----------------------------------------------------------------------------


class _Payload:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


json_texts = st.one_of(
    anything.map(json.dumps),
    st.sampled_from(
        [
            '{"model": 5}',
            '{"model": {"backbone": 7}}',
            '{"model": {"window": -3}}',
            '{"model": {"backbone_args": {"x": 1}}}',
            "[" * 50_000,
        ]
    ),
    st.just('{"model": {"backbone": "small"}}'),
)
weights = st.sampled_from(["keep", "truncate", "empty", "garbage", "pickle", "wrong-shapes"])


@fuzz_settings(2, long_factor=50)
@given(json_texts, weights, st.booleans())
def test_model_folders(sandbox, config, weights_kind, keep_config):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "model"
        shutil.copytree(SHIPPED["small"], folder)
        for extra in ("embed.onnx",):
            (folder / extra).unlink(missing_ok=True)
        if not keep_config:
            (folder / "config.json").write_text(config)
        marker = Path(tmp) / "pwned"
        target = folder / "weights.pt"
        if weights_kind == "truncate":
            target.write_bytes(target.read_bytes()[: len(target.read_bytes()) // 3])
        elif weights_kind == "empty":
            target.write_bytes(b"")
        elif weights_kind == "garbage":
            target.write_bytes(os.urandom(500))
        elif weights_kind == "pickle":
            target.write_bytes(pickle.dumps({"x": _Payload(str(marker))}))
        elif weights_kind == "wrong-shapes":  # torch is imported in the sandbox, not in the test process
            assert sandbox.run("save_weights_of_another_shape", str(target)).kind == "ok"
        outcome = sandbox.run("load_model", str(folder))
        assert outcome.clean(), str(outcome)
        assert not marker.exists()  # a pickle payload is never run
        if outcome.kind == "ok":
            assert outcome.value["status"] in ("ok", "no-estimate", "error")
            if weights_kind != "keep":  # weights that do not load are an input error naming the folder
                assert outcome.value["status"] == "error" and str(folder) in outcome.value["reason"], outcome.value
        else:
            assert str(folder) in outcome.message
