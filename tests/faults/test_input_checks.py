"""Issue 25, items 6, 7, 12 and 13: numbers and shapes are checked where they enter. Images
of different sizes and tiny images are input errors; non-finite odometry and map distances
are refused; options out of range are refused instead of giving a silently wrong number; and
every hostile input below ends in one ``error:`` line (or an input error), never a traceback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from helpers import sample_images, tralign, write_csv

from tralign.datasets import open_dataset, sample_path
from tralign.errors import ConfigError, DataError, TralignError
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.store import RunStore
from tralign.methods import make_method
from tralign.methods.snn import SHIPPED


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A finished run of ncc on three real pairs (summary, nav and part tests read copies of it)."""
    tmp = tmp_path_factory.mktemp("run")
    pairs = sample_images(tmp / "data", n=3, scale=0.5)
    manifest = write_csv(tmp / "data" / "m.csv", [{"map": a, "live": b, "gt": 1} for a, b in pairs])
    evaluate([open_dataset(manifest)], ["ncc"], tmp / "run")
    return tmp / "run"


def _copy(run: Path, tmp_path: Path) -> Path:
    shutil.copytree(run, tmp_path / "run")
    return tmp_path / "run"


# --- item 6: image sizes in evaluate -------------------------------------------------------


def test_evaluate_refuses_pairs_of_different_sizes_and_tiny_images(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2)
    live = cv2.imread(str(tmp_path / b))
    cv2.imwrite(str(tmp_path / "half.png"), cv2.resize(live, (512, 192), interpolation=cv2.INTER_AREA))
    for size in (4, 1):
        cv2.imwrite(str(tmp_path / f"tiny{size}.png"), live[:size, :size])
    rows = [
        {"id": "good", "map": a, "live": b, "gt": 0},
        {"id": "half", "map": a, "live": "half.png", "gt": 0},  # sift said "ok -47.7 px": a shift in other units
        {"id": "tiny4", "map": "tiny4.png", "live": "tiny4.png", "gt": 0},  # were method failures
        {"id": "tiny1", "map": "tiny1.png", "live": "tiny1.png", "gt": 0},
    ]
    report = evaluate([open_dataset(write_csv(tmp_path / "m.csv", rows))], ["sift"], tmp_path / "run")
    frame = load_results(tmp_path / "run").set_index("pair_id")
    assert frame.loc["good", "status"] == "ok"
    assert (frame.loc[["half", "tiny4", "tiny1"], "status"] == "error").all()
    assert "512x192" in frame.loc["half", "reason"] and "1024x384" in frame.loc["half", "reason"]
    assert "half.png" in frame.loc["half", "reason"]
    assert "smaller than 16x16" in frame.loc["tiny4", "reason"] and "tiny4.png" in frame.loc["tiny4", "reason"]
    assert len(report.errors) == 3
    from tralign.cli.validate import validate_dataset  # validate says the same before a run

    checked = validate_dataset(open_dataset(tmp_path / "m.csv"))
    assert any("tiny1.png" in e and "smaller than 16x16" in e for e in checked.errors)
    assert any("half" in e and "512x192" in e for e in checked.errors)


# --- item 7: non-finite odometry and map distances ------------------------------------------


def test_nan_odometry_is_left_out_and_every_distance_stays_finite(tmp_path):
    pytest.importorskip("rosbags")
    from bag_helpers import open_bag, write_events
    from test_rosbag import SEC, T0, _msgs, frame
    from tralign.datasets.rosbag import import_bag

    ts, writer, serialize = open_bag(tmp_path / "bag", ros1=False)
    raw, _, odom = _msgs(ts, False)
    events = [
        (T0 + k * SEC // 2, "/camera/image", raw(T0 + k * SEC // 2, frame(k), "mono8"), "sensor_msgs/msg/Image") for k in range(8)
    ]
    for k in range(41):
        x = float("nan") if k == 7 else (float("inf") if k == 9 else 0.1 * k)
        events.append((T0 + k * SEC // 10, "/odom", odom(T0 + k * SEC // 10, x), "nav_msgs/msg/Odometry"))
    write_events(writer, ts, serialize, events)
    info = import_bag(tmp_path / "bag", "/camera/image", tmp_path / "out", every="0.5m")
    rows = pd.read_csv(info["csv"])
    assert rows["distance_m"].notna().all() and np.isfinite(rows["distance_m"]).all()
    assert len(rows) >= 4 and rows["distance_m"].is_monotonic_increasing
    assert any("non-finite" in p and "2 odometry" in p for p in info["problems"])


@pytest.mark.parametrize("name", ["nan.jpg", "inf.png", "-inf.png", "1e999.jpg"])
def test_map_places_need_finite_distances(tmp_path, name):
    from tralign.api import Map

    source = next(sample_path().rglob("*.jpg"))
    for stem in ("0.0", "0.75"):
        shutil.copy(source, tmp_path / f"{stem}.jpg")
    shutil.copy(source, tmp_path / name)
    with pytest.raises(DataError, match=name.replace(".", r"\.")):
        Map.from_folder(tmp_path)


# --- item 12: numeric options out of range ---------------------------------------------------


@pytest.mark.parametrize("threshold", ["nan", "-5", "0", "inf"])
def test_summary_refuses_a_threshold_that_is_not_a_positive_number(monkeypatch, capsys, small_run, threshold):
    code, _, err = tralign(monkeypatch, capsys, "summary", small_run, "--threshold", threshold, "--format", "json")
    assert code == 2 and "threshold" in err


def test_summary_at_a_valid_threshold_counts_every_failure(monkeypatch, capsys, small_run):
    code, out, _ = tralign(monkeypatch, capsys, "summary", small_run, "--threshold", "2.5", "--format", "json")
    frame = load_results(small_run)
    expected = ((frame["status"] != "ok") | ~(frame["abs_error"] <= 2.5)).mean()
    assert code == 0 and json.loads(out)[0]["fail_rate"] == pytest.approx(expected)


@pytest.mark.parametrize(
    "command",
    [
        ("summary", "--ci", "--resamples", "9"),
        ("compare", "-a", "ncc", "-b", "ncc", "--resamples", "9"),
        ("report", "--no-figures", "--resamples", "9"),
    ],
)
def test_a_negative_bootstrap_seed_gives_an_error_line(monkeypatch, capsys, small_run, tmp_path, command):
    # numpy seeds a generator with a non-negative integer only: -1 was a ValueError traceback
    extra = ("-o", str(tmp_path / "report")) if command[0] == "report" else ()
    code, _, err = tralign(monkeypatch, capsys, command[0], small_run, *command[1:], *extra, "--seed", "-1")
    assert code == 2 and "--seed" in err and "Traceback" not in err


def test_simulate_refuses_a_zero_field_of_view(monkeypatch, capsys, tmp_path):
    args = ["simulate", sample_path(), "-m", "ncc", "--runs", "1", "--places-per-run", "2", "-o", tmp_path / "sim"]
    code, _, err = tralign(monkeypatch, capsys, *args, "--hfov-deg", "0")  # wrote Infinity to summary.json
    assert code == 2 and "hfov_deg" in err and not (tmp_path / "sim" / "summary.json").exists()


def test_nav_refuses_a_zero_step(monkeypatch, capsys, small_run):
    code, _, err = tralign(monkeypatch, capsys, "nav", small_run, "--step-m", "0")  # reported 0 offsets
    assert code == 2 and "step_m" in err


def test_flush_seconds_must_be_a_finite_number(monkeypatch, capsys, tmp_path):
    args = ["evaluate", sample_path(), "-m", "ncc", "-o", tmp_path / "run", "-q", "--limit", "1", "--flush-seconds", "nan"]
    code, _, err = tralign(monkeypatch, capsys, *args)  # never flushed
    assert code == 2 and "flush" in err.lower() and not (tmp_path / "run").exists()


def test_snn_slide_refuses_a_nan_offset_size():
    with pytest.raises(ConfigError, match="offset_size"):
        make_method("snn-slide:offset_size=nan")  # made every pair "no estimate"


def test_grief_comparisons_far_outside_the_patch_are_refused(tmp_path):
    lines = [f"{i % 20 - 10} {i % 7 - 3} {i % 11 - 5} {i % 13 - 6}" for i in range(256)]
    lines[100] = "5000 0 -5000 3"  # every keypoint fell off the border: every pair "no estimate"
    (tmp_path / "far.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"far\.txt:101: offset 5000 px"):
        make_method(f"star-grief:comparisons={tmp_path / 'far.txt'}")


# --- item 13: error lines, not tracebacks ---------------------------------------------------


def _comparisons(tmp_path: Path, bad: bytes) -> Path:
    path = tmp_path / "c.txt"
    path.write_bytes(b"".join(b"1 2 3 4\n" for _ in range(256)) + bad)
    return path


@pytest.mark.parametrize(("bad", "message"), [(b"99999999999 0 0 0\n", "offset 99999999999"), (b"1 2 \xff\xfe 4\n", "UTF-8")])
def test_bad_comparisons_files_give_an_error_line(monkeypatch, capsys, tmp_path, bad, message):
    path = _comparisons(tmp_path, bad)
    args = ["evaluate", sample_path(), "-m", f"star-grief:comparisons={path}", "-o", tmp_path / "run", "-q", "--limit", "1"]
    code, _, err = tralign(monkeypatch, capsys, *args)
    assert code == 2 and "c.txt" in err and message in err


def _model(tmp_path: Path, config: str) -> Path:
    folder = tmp_path / "model"
    shutil.copytree(SHIPPED["small"], folder)
    (folder / "config.json").write_text(config)
    return folder


@pytest.mark.parametrize("config", ['{"model": 5}', "[" * 100_000 + "]" * 100_000, '{"model": {"backbone": 7}}'])
def test_a_malformed_model_config_is_named(monkeypatch, capsys, tmp_path, config):
    folder = _model(tmp_path, config)
    args = ["evaluate", sample_path(), "-m", f"snn:model={folder}", "-o", tmp_path / "run", "-q", "--limit", "1"]
    code, _, err = tralign(monkeypatch, capsys, *args)
    assert code in (2, 3) and "config.json" in err  # refused up front, or every pair an input error


def test_a_truncated_model_gives_its_path_on_export(monkeypatch, capsys, tmp_path):
    folder = _model(tmp_path, (SHIPPED["small"] / "config.json").read_text())
    data = (folder / "weights.pt").read_bytes()
    (folder / "weights.pt").write_bytes(data[: len(data) // 3])
    code, _, err = tralign(monkeypatch, capsys, "export", folder)  # said only "Invalid argument"
    assert code == 2 and "weights.pt" in err and "cannot load the weights" in err


def test_a_thousand_modifiers_give_an_error_line(monkeypatch, capsys, tmp_path):
    spec = "ncc" + "+abstain" * 1000
    code, _, err = tralign(monkeypatch, capsys, "evaluate", sample_path(), "-m", spec, "-o", tmp_path / "run", "-q")
    assert code == 2 and "modifiers" in err


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("conditions: [[night]]", "conditions"),
        ("severity: abc", "severity"),
        ("flush_seconds: .nan", "flush_seconds"),
        ("seed: x", "seed"),
    ],
)
def test_experiment_values_of_the_wrong_type_give_an_error_line(monkeypatch, capsys, tmp_path, text, key):
    (tmp_path / "exp.yaml").write_text(
        f"datasets: [{sample_path()}]\nmethods: [ncc]\nout: {tmp_path / 'run'}\nlimit: 1\n{text}\n"
    )
    code, _, err = tralign(monkeypatch, capsys, "evaluate", "--config", tmp_path / "exp.yaml")
    assert code == 2 and key in err and "exp.yaml" in err


@pytest.mark.parametrize("option", [["--max-pixels", "inf"], ["--max-pixels", "nan"], ["--dask", "nonsense"]])
def test_evaluate_options_give_an_error_line(monkeypatch, capsys, tmp_path, option):
    code, _, err = tralign(monkeypatch, capsys, "evaluate", sample_path(), "-m", "ncc", "-o", tmp_path / "run", "-q", *option)
    assert code == 2 and option[0].lstrip("-").split("-")[0] in err.lower()


def test_a_hundred_thousand_threads_are_refused_not_a_hang(tmp_path):
    from helpers import tralign_bounded

    run = tralign_bounded("evaluate", sample_path(), "-m", "ncc", "-o", tmp_path / "run", "-q", "--threads", "100000", timeout=60)
    assert run.returncode == 2 and "threads" in run.stderr and "Traceback" not in run.stderr


@pytest.mark.parametrize("gain", ["1e308", "2.5"])
def test_nav_refuses_a_gain_above_two(monkeypatch, capsys, small_run, gain):
    # 1e308 ended in a ValueError from math.sin; above 2 even right estimates diverge
    code, _, err = tralign(monkeypatch, capsys, "nav", small_run, "--gain", gain)
    assert code == 2 and "gain" in err and "<= 2" in err


def test_nav_zero_field_of_view_and_width_give_an_error_line(monkeypatch, capsys, small_run):
    code, _, err = tralign(monkeypatch, capsys, "nav", small_run, "--hfov-deg", "0", "--width-px", "0")
    assert code == 2 and ("hfov_deg" in err or "width_px" in err)


@pytest.mark.parametrize(
    "option",
    [
        ["--places-per-run", "0"],
        ["--frame-step-m", "0"],
        ["--gain", "inf"],
        ["--gain", "1e308"],  # finite, but omega overflowed to inf: ValueError from math.cos
        ["--odom-noise-m", "-1"],
        ["--place-spacing-m", "nan"],
    ],
)
def test_simulate_settings_give_an_error_line(monkeypatch, capsys, tmp_path, option):
    args = ["simulate", sample_path(), "-m", "ncc", "--runs", "1", "-o", tmp_path / "sim", *option]
    code, _, err = tralign(monkeypatch, capsys, *args)
    assert code == 2 and option[0].lstrip("-").replace("-", "_") in err


@pytest.mark.parametrize("column", ["pair_id", "estimate", "status"])
def test_a_result_part_with_wrong_column_types_is_named(monkeypatch, capsys, small_run, tmp_path, column):
    run = _copy(small_run, tmp_path)
    store = RunStore(run)
    frame = load_results(run)
    frame[column] = [[1, 2]] * len(frame) if column != "estimate" else ["not a number"] * len(frame)
    frame.to_parquet(store.parts_dir / "part-9999999999999999999-1-bad.parquet", index=False)
    code, _, err = tralign(monkeypatch, capsys, "summary", run)
    assert code == 2 and "part-9999999999999999999-1-bad.parquet" in err and "unreadable result part" in err
    if column != "estimate":  # resuming reads the key and status columns only
        with pytest.raises(TralignError, match="unreadable result part"):
            store.finished_keys()


@pytest.mark.parametrize(
    "meta",
    [
        "[" * 100_000 + "]" * 100_000,
        '{"datasets": [1, 2]}',
        '{"methods": [], "datasets": {}}',
        '{"datasets": {"stromovka": {"options": 3}}}',
    ],
)
def test_a_nested_or_misshapen_meta_json_is_named(monkeypatch, capsys, small_run, tmp_path, meta):
    run = _copy(small_run, tmp_path)
    (run / "meta.json").write_text(meta)
    code, _, err = tralign(monkeypatch, capsys, "evaluate", sample_path(), "-m", "ncc", "-o", run, "-q", "--limit", "1")
    assert code == 2 and "meta.json" in err


@pytest.mark.parametrize(
    ("where", "value", "message"),
    [
        (("methods", "ncc"), "x", "malformed 'methods' entry"),  # report: AttributeError 'str' has no 'get'
        (("datasets", "*", "problems"), 5, "problems for data set"),  # report: TypeError 'int' is not iterable
        (("invocations", 0, "experiment"), [], "invocation (number 1) whose 'experiment' is a list"),  # evaluate: AttributeError
        (("invocations", 0, "versions"), [], "invocation (number 1) whose 'versions' is a list"),
        (("invocations", 0, "methods"), 5, "invocation (number 1) whose 'methods' is a number"),
    ],
)
@pytest.mark.parametrize("command", ["report", "evaluate"])
def test_a_meta_json_entry_of_the_wrong_type_is_named(monkeypatch, capsys, small_run, tmp_path, where, value, message, command):
    run = _copy(small_run, tmp_path)
    meta = json.loads((run / "meta.json").read_text())
    inner = meta
    for key in where[:-1]:
        inner = inner[key] if key != "*" else next(iter(inner.values()))
    inner[where[-1]] = value
    (run / "meta.json").write_text(json.dumps(meta))
    args = ["report", run, "--no-figures"] if command == "report" else ["evaluate", sample_path(), "-m", "ncc", "-o", run, "-q"]
    code, _, err = tralign(monkeypatch, capsys, *args)
    assert code == 2 and f"{run / 'meta.json'}: run metadata has" in err and message in err and not (run / "report").exists()


def test_a_method_recorded_without_a_configuration_is_still_read(small_run, tmp_path):
    run = _copy(small_run, tmp_path)
    meta = json.loads((run / "meta.json").read_text())
    meta["methods"]["ncc"] = None
    (run / "meta.json").write_text(json.dumps(meta))
    assert RunStore(run).read_meta()["methods"] == {"ncc": None}


def test_simulate_refuses_a_frame_step_that_would_never_end_a_run(tmp_path):
    from helpers import tralign_bounded

    args = ["simulate", sample_path(), "-m", "phase-correlation", "--runs", "1", "--places-per-run", "3", "-o", tmp_path / "sim"]
    run = tralign_bounded(*args, "--frame-step-m", "1e-9", timeout=60)  # 3e9 frames per run
    assert run.returncode == 2 and "frame_step_m" in run.stderr and "Traceback" not in run.stderr
