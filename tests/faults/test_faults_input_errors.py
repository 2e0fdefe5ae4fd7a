"""Item 6: every input problem (empty or unreadable image, model folder that does not load)
is an input error naming its path: kept out of the method's statistics, retried next run,
and reported by ``validate`` without a traceback."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from helpers import sample_images, write_csv
from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.datasets import open_dataset
from tralign.errors import ConfigError, DataError
from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import evaluate, load_results
from tralign.images import load_image
from tralign.methods import make_method
from tralign.methods.snn import SHIPPED


@pytest.fixture
def two_pairs(tmp_path):
    (a, b), (c, d) = sample_images(tmp_path, n=2, scale=0.5)
    return (
        tmp_path,
        write_csv(
            tmp_path / "m.csv", [{"id": "good", "map": a, "live": b, "gt": 0}, {"id": "bad", "map": c, "live": d, "gt": 0}]
        ),
        d,
    )


def test_zero_byte_image_is_an_input_error_and_retried(two_pairs):
    root, manifest, bad = two_pairs
    original = (root / bad).read_bytes()
    (root / bad).write_bytes(b"")
    with pytest.raises(DataError, match="empty image file"):
        load_image(root / bad)
    report = evaluate([open_dataset(manifest)], ["ncc"], root / "run")
    assert len(report.errors) == 1 and bad in report.errors[0]
    frame = load_results(root / "run").set_index("pair_id")
    assert frame.loc["bad", "status"] == "error" and "empty image file" in frame.loc["bad", "reason"]
    summary = summarize(frame.reset_index())
    assert summary.loc[0, "n"] == 1 and summary.loc[0, "n_input_errors"] == 1
    (root / bad).write_bytes(original)
    again = evaluate([open_dataset(manifest)], ["ncc"], root / "run")
    assert again.attempted == 1 and again.skipped == 1


def test_unreadable_image_is_an_input_error(two_pairs, monkeypatch):
    # tests run as root, for whom chmod 000 changes nothing: make the read itself fail
    root, manifest, bad = two_pairs
    real_fromfile = np.fromfile

    def fromfile(path, *args, **kwargs):
        if str(path).endswith(bad.split("/")[-1]) and "season_01" in str(path):
            raise PermissionError(13, "Permission denied", str(path))
        return real_fromfile(path, *args, **kwargs)

    monkeypatch.setattr(np, "fromfile", fromfile)
    with pytest.raises(DataError, match="Permission denied"):
        load_image(root / bad)
    evaluate([open_dataset(manifest)], ["ncc"], root / "run")
    frame = load_results(root / "run").set_index("pair_id")
    assert frame.loc["bad", "status"] == "error" and frame.loc["good", "status"] == "ok"
    result = CliRunner().invoke(app, ["validate", str(manifest)])
    assert result.exit_code == 1 and "Permission denied" in result.output and "Traceback" not in result.output


def test_validate_reports_an_empty_image_without_a_traceback(two_pairs):
    root, manifest, bad = two_pairs
    (root / bad).write_bytes(b"")
    result = CliRunner().invoke(app, ["validate", str(manifest)])
    assert result.exit_code == 1 and "empty image file" in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def _model_copy(tmp_path):
    folder = tmp_path / "model"
    shutil.copytree(SHIPPED["small"], folder)
    return folder


def test_model_with_broken_weights_is_an_input_error_not_a_method_failure(two_pairs):
    root, manifest, _ = two_pairs
    folder = _model_copy(root)
    (folder / "weights.pt").write_bytes(b"not a torch file")
    spec = f"snn:model={folder}"
    evaluate([open_dataset(manifest)], [spec], root / "run")
    frame = load_results(root / "run")
    assert (frame["status"] == "error").all() and frame["reason"].str.contains(str(folder)).all()
    shutil.copy(SHIPPED["small"] / "weights.pt", folder / "weights.pt")
    again = evaluate([open_dataset(manifest)], [spec], root / "run")
    assert again.attempted == 2 and (load_results(root / "run")["status"] == "ok").all()


def test_model_with_broken_config_is_a_clear_error(tmp_path):
    folder = _model_copy(tmp_path)
    (folder / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match=r"config.json"):
        make_method(f"snn:model={folder}")
