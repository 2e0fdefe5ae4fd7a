"""ONNX export: onnxruntime and torch give the same embeddings and the same estimate."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import shifted_pair
from nn_helpers import tiny_model_dir
from tralign.errors import ConfigError
from tralign.methods.snn import SNNAligner
from tralign.nn.export import export_onnx, onnx_session
from tralign.nn.model import SiameseModel

pytest.importorskip("onnxruntime", reason="onnxruntime not installed (pip install 'tralign[nn]')")
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tiny_model_dir(tmp_path_factory.mktemp("onnx"), seed=3)
    export_onnx(folder)
    return folder


def test_onnx_and_torch_embeddings_agree_at_any_width(exported):
    model = SiameseModel.load(exported)
    session = onnx_session(exported / "embed.onnx")
    for width in (256, 320):
        x = torch.randn(1, 1, 96, width)
        with torch.no_grad():
            ref = model.embed(x).numpy()
        got = session.run(None, {"image": x.numpy()})[0]
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, atol=1e-4)


def test_onnx_runtime_aligner_matches_torch(exported, texture):
    map_img, live_img = shifted_pair(-64, base=texture)
    a = SNNAligner(str(exported), runtime="torch").align(map_img, live_img)
    b = SNNAligner(str(exported), runtime="onnx").align(map_img, live_img)
    np.testing.assert_allclose(a.curve[1], b.curve[1], atol=1e-4)
    assert a.shift == pytest.approx(b.shift, abs=0.5)


def test_missing_onnx_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="export"):
        onnx_session(tmp_path / "embed.onnx")


def test_an_export_older_than_the_weights_is_refused_not_run(tmp_path, texture):
    folder = tiny_model_dir(tmp_path / "m", seed=3)
    export_onnx(folder)
    tiny_model_dir(folder, seed=4)  # trained again into the same folder: embed.onnx is the old network
    with pytest.raises(ConfigError, match=r"exported from other weights.*tralign export"):
        SNNAligner(str(folder), runtime="onnx")
    export_onnx(folder)
    SNNAligner(str(folder), runtime="onnx").prepare(texture)


def test_runtime_onnx_without_an_export_is_refused_when_the_method_is_made(tmp_path):
    folder = tiny_model_dir(tmp_path / "m")
    with pytest.raises(ConfigError, match=r"embed\.onnx not found.*tralign export"):
        SNNAligner(str(folder), runtime="onnx")
