"""The Siamese model and the snn aligners: dense vs sliding-window agreement, determinism,
save/load round trip, the shift's sign."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import shifted_pair
from nn_helpers import rand_gray, tiny_model_dir
from tralign.errors import ConfigError
from tralign.methods.snn import SNNAligner
from tralign.nn.model import ModelConfig, SiameseModel

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return tiny_model_dir(tmp_path_factory.mktemp("model"), seed=1)


def test_dense_logits_shapes_and_shift_grid():
    torch.manual_seed(0)
    model = SiameseModel().eval()
    x = torch.rand(3, 1, 96, 256)
    with torch.no_grad():
        logits, shifts = model.dense_logits(model.embed(x), model.embed(x), 256)
    assert logits.shape == (3, 81) and shifts[0] == -80 and shifts[-1] == 80 and shifts[40] == 0


def test_dense_and_sliding_curves_agree_for_a_padding_free_backbone(model_dir, texture):
    map_img, live_img = shifted_pair(40, base=texture)
    dense = SNNAligner(str(model_dir), variant="dense").align(map_img, live_img)
    # one feature column = stride 2 px of the 96-px-high input = 8 px of the 384-px image
    slide = SNNAligner(str(model_dir), variant="slide", offset_size=8).align(map_img, live_img)
    np.testing.assert_array_equal(dense.curve[0], slide.curve[0])
    np.testing.assert_allclose(dense.curve[1], slide.curve[1], atol=2e-5)
    assert dense.curve[0][0] == -320 and dense.curve[0][-1] == 320


def test_sliding_offsets_are_centred_on_zero(model_dir):
    aligner = SNNAligner(str(model_dir), variant="slide", offset_size=5)
    window, x0, starts = aligner.slide_windows(rand_gray())
    assert window == 384 and x0 == 320
    assert 320 in starts and np.allclose(np.diff(starts), 5) and starts[0] >= 0 and starts[-1] <= 1024 - 384


def test_same_seed_gives_the_same_model_and_output():
    x = torch.rand(1, 1, 96, 256)
    outs = []
    for _ in range(2):
        torch.manual_seed(5)
        model = SiameseModel().eval()
        with torch.no_grad():
            outs.append(model(x, x))
    torch.testing.assert_close(outs[0], outs[1], rtol=0, atol=0)


def test_save_load_round_trip(tmp_path):
    torch.manual_seed(2)
    model = SiameseModel(ModelConfig(window=64)).eval()
    model.save(tmp_path)
    again = SiameseModel.load(tmp_path)
    x = torch.rand(2, 1, 96, 256)
    with torch.no_grad():
        torch.testing.assert_close(model(x, x.flip(-1)), again(x, x.flip(-1)))
    assert again.window == 64


def test_load_refuses_a_folder_without_weights(tmp_path):
    with pytest.raises(ConfigError, match="has no"):
        SiameseModel.load(tmp_path)


def test_size_mismatch_gives_no_estimate(model_dir):
    est = SNNAligner(str(model_dir)).align(rand_gray(), rand_gray(w=900))
    assert est.shift is None and "differ" in est.reason
