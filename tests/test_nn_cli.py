"""`tralign train` and `tralign export` on the command line."""

from __future__ import annotations

import json
import sys

from typer.testing import CliRunner

from nn_helpers import tiny_model_dir, write_shifted_seasons
from tralign.cli.main import app

runner = CliRunner()


def test_train_help_lists_the_training_options():
    result = runner.invoke(app, ["train", "--help"])
    assert result.exit_code == 0
    for option in ("--dataset", "--out", "--epochs", "--batch-size", "--lr", "--val-split", "--seed", "--backbone"):
        assert option in result.output


def test_train_with_zero_epochs_saves_an_untrained_model_and_says_so(tmp_path, monkeypatch):
    data = write_shifted_seasons(tmp_path / "ds", [30, -40, 80])
    args = ["train", "--dataset", str(data), "--protocol", "reference", "--epochs", "0", "--out", str(tmp_path / "m")]
    # the command line is read from sys.argv, which CliRunner leaves as pytest's (a pytest-xdist worker has none)
    monkeypatch.setattr(sys, "argv", ["tralign", *args])
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    meta = json.loads((tmp_path / "m" / "training.json").read_text())
    assert meta["trained_on"].startswith("nothing") and meta["command"] == " ".join(["tralign", *args])
    out = " ".join(result.output.split())
    assert "not trained (epochs=0)" in out and "untrained, so no data set is its training data" in out
    assert "evaluate it on nothing" not in out and "trained on nothing" not in out


def test_export_writes_onnx(tmp_path):
    folder = tiny_model_dir(tmp_path / "m")
    result = runner.invoke(app, ["export", str(folder)])
    assert result.exit_code == 0, result.output
    assert (folder / "embed.onnx").stat().st_size > 1000


def test_train_on_a_missing_data_set_is_a_clear_error(tmp_path):
    result = runner.invoke(app, ["train", "--dataset", str(tmp_path / "nope"), "--out", str(tmp_path / "m")])
    assert result.exit_code != 0
    assert "nope" in (result.output + str(result.exception))


def test_condition_augmentation_needs_cached_features_and_known_conditions(tmp_path):
    data = write_shifted_seasons(tmp_path / "ds", [30, -40])
    base = ["train", "--dataset", str(data), "--epochs", "0", "--out", str(tmp_path / "m")]
    result = runner.invoke(app, [*base, "--condition-augment", "night"])
    assert result.exit_code != 0 and "--cache-features" in result.output
    result = runner.invoke(app, [*base, "--backbone", "xfeat", "--cache-features", "--condition-augment", "snow"])
    assert result.exit_code != 0 and "snow" in (result.output + str(result.exception))
    result = runner.invoke(
        app, [*base, "--backbone", "xfeat", "--cache-features", "--condition-augment", "fog", "--augment-severity", "2"]
    )
    assert result.exit_code != 0 and "severity" in (result.output + str(result.exception))
    assert not (tmp_path / "m").exists()  # refused before anything is written


def test_training_into_a_folder_holding_a_model_it_cannot_resume_is_refused(tmp_path, monkeypatch):
    data = write_shifted_seasons(tmp_path / "ds", [30, -40, 80])
    folder = tiny_model_dir(tmp_path / "m")  # a model without checkpoint.pt, e.g. a shipped one or epochs=0
    (folder / "embed.onnx").write_bytes(b"exported earlier")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    args = ["train", "--dataset", str(data), "--protocol", "reference", "--epochs", "0", "--out", str(folder)]
    for extra in ([], ["--backbone", "xfeat", "--channels", "4", "--cache-features"]):
        result = runner.invoke(app, [*args, *extra])
        assert result.exit_code != 0
        text = " ".join(f"{result.output}{result.exception}".split())
        assert "already holds weights.pt, config.json" in text and "--no-resume" in text, text
        assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    result = runner.invoke(app, [*args, "--no-resume"])  # asked: the folder is trained afresh
    assert result.exit_code == 0, result.output
    assert (folder / "training.json").is_file()


def test_an_option_the_chosen_training_does_not_read_is_refused(tmp_path):
    data = write_shifted_seasons(tmp_path / "ds", [30, -40])
    base = ["train", "--dataset", str(data), "--epochs", "0", "--out", str(tmp_path / "m")]
    weights = tmp_path / "vgg.pt"
    weights.write_bytes(b"")
    for extra, option in (
        (["--vgg16-weights", str(weights)], "--vgg16-weights"),  # the small backbone would train from scratch
        (["--copies", "4"], "--copies"),  # only the cached-feature training makes views
        (["--augment-copies", "5"], "--augment-copies"),  # without --condition-augment nothing is rendered
        (["--augment-severity", "0.9:1.0"], "--augment-severity"),
    ):
        result = runner.invoke(app, [*base, *extra])
        assert result.exit_code != 0 and option in result.output, result.output
        assert not (tmp_path / "m").exists()
