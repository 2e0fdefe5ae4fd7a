"""Training: a few steps on synthetic shifted crops recover a known shift; a fixed seed
gives the same weights; an interrupted run resumes to exactly the same result."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from conftest import shifted_pair, textured_image
from nn_helpers import tiny_model_dir, write_shifted_seasons
from tralign.errors import ConfigError
from tralign.methods.snn import SNNAligner
from tralign.nn.train import TrainConfig, train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def seasons(tmp_path_factory):
    return write_shifted_seasons(tmp_path_factory.mktemp("seasons"), [-150, -60, 45, 160])


def config(seasons, **kw):
    base = dict(datasets=[str(seasons)], protocol="reference", epochs=2, batch_size=8, lr=3e-3, seed=0, synthetic_ratio=0.5)
    return TrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def trained(seasons, tmp_path_factory):
    out = tmp_path_factory.mktemp("trained")
    info = train(config(seasons), out)
    return out, info


def test_training_writes_model_curves_and_metadata(trained):
    out, _info = trained
    for name in ("weights.pt", "config.json", "training.json", "history.csv", "curves.png", "checkpoint.pt"):
        assert (out / name).is_file(), name
    meta = json.loads((out / "training.json").read_text())
    assert meta["trained_on"] and meta["epochs_done"] == 2 and "val_fail_rate" in meta["validation"]
    assert torch.load(out / "checkpoint.pt", weights_only=True)["epoch"] == 1


def _far_median(est, gt):
    shifts, sim = est.curve
    return float(np.median(sim[np.abs(shifts - gt) > 40]))


def test_trained_model_recovers_a_known_shift_on_an_unseen_texture(trained, tmp_path):
    out, _ = trained
    map_img, live_img = shifted_pair(-90, base=textured_image(seed=99))
    est = SNNAligner(str(out)).align(map_img, live_img)
    assert est.shift is not None and abs(est.shift - (-90)) < 20
    # Even random features find a clean shift by template matching; what training adds is a
    # calibrated similarity: high at the true shift, low elsewhere (the thesis's labels).
    assert est.score > 0.5 and _far_median(est, -90) < 0.3
    untrained = SNNAligner(str(tiny_model_dir(tmp_path, seed=0))).align(map_img, live_img)
    assert _far_median(untrained, -90) > 0.3


def test_same_seed_same_weights_and_interrupted_run_resumes_identically(seasons, trained, tmp_path):
    reference, _ = trained

    class Stop(Exception):
        pass

    def stop_in_epoch_2(what, done, total):
        if what.startswith("epoch 2/"):
            raise Stop

    with pytest.raises(Stop):
        train(config(seasons), tmp_path, progress=stop_in_epoch_2)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["epoch"] == 0
    train(config(seasons), tmp_path)  # resumes at epoch 2
    a = torch.load(reference / "weights.pt", weights_only=True)
    b = torch.load(tmp_path / "weights.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_resume_refuses_another_configuration(seasons, trained):
    out, _ = trained
    with pytest.raises(ConfigError, match="another training configuration"):
        train(config(seasons, lr=1e-2), out)


def test_a_damaged_checkpoint_is_a_clear_error_naming_it(seasons, trained, tmp_path):
    out, _ = trained
    (tmp_path / "checkpoint.pt").write_bytes((out / "checkpoint.pt").read_bytes()[:5000])
    with pytest.raises(ConfigError, match=r"checkpoint\.pt: cannot read the training checkpoint.*--no-resume"):
        train(config(seasons), tmp_path)
    torch.save({"epoch": 3}, tmp_path / "checkpoint.pt")  # another tool's file of the same name
    with pytest.raises(ConfigError, match="not a tralign training checkpoint"):
        train(config(seasons), tmp_path)


def test_a_run_killed_while_saving_a_checkpoint_keeps_the_previous_one(seasons, tmp_path, monkeypatch):
    import tralign.nn.train as nn_train

    real_save, calls = torch.save, []

    def save_then_die(obj, path, *args, **kwargs):
        calls.append(path)
        if len(calls) == 2:  # epoch 2's checkpoint: half written when the signal comes
            with open(path, "wb") as fh:
                fh.write(b"PK\x03\x04 half a zip")
            raise KeyboardInterrupt
        real_save(obj, path, *args, **kwargs)

    monkeypatch.setattr(nn_train.torch, "save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(config(seasons), tmp_path)
    monkeypatch.setattr(nn_train.torch, "save", real_save)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["epoch"] == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []


def test_a_bad_ground_truth_line_leaves_its_pair_out_and_is_reported_with_path_and_line(tmp_path):
    data = write_shifted_seasons(tmp_path / "ds", [-150, -60, 45, 160])
    gt = data / "season_01" / "displacements.txt"
    gt.write_text(gt.read_text().replace("-60 0\n", "-6O 0\n"))  # a letter O for a zero
    told: list[str] = []
    info = train(config(data, epochs=0), tmp_path / "m", notify=told.append)
    assert info["data_problems"] == [f"{gt}:2: non-numeric value '-6O'"]
    assert any("left out" in line and f"{gt}:2" in line for line in told)
    assert info["n_pairs"]["train"] + info["n_pairs"]["val"] == 2 * 3  # both directions of the 3 good pairs


def test_a_validation_split_that_leaves_no_training_pair_is_a_clear_error(tmp_path):
    data = write_shifted_seasons(tmp_path / "ds", [45])  # one image pair: 0.9 of it rounds to all of it
    with pytest.raises(ConfigError, match=r"no pairs left to train on.*val-split"):
        train(config(data, val_split=0.9, epochs=1), tmp_path / "m")
    info = train(config(data, val_split=0.9, epochs=0), tmp_path / "m0")  # validation only: nothing to train
    assert info["n_pairs"] == {"train": 0, "val": 2}


def test_no_resume_with_zero_epochs_over_a_trained_model_leaves_none_of_its_training_behind(seasons, trained, tmp_path):
    import shutil

    out, _ = trained
    shutil.copytree(out, tmp_path / "m")
    info = train(config(seasons, epochs=0), tmp_path / "m", resume=False)
    assert info["epochs_done"] == 0
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["config.json", "training.json", "weights.pt"]
    # the same command again is refused as any untrained folder is, not by the old training's checkpoint
    with pytest.raises(ConfigError, match="cannot resume"):
        train(config(seasons, epochs=0), tmp_path / "m")
