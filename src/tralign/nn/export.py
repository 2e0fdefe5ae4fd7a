"""ONNX export of the Siamese aligner's embedding network, and an onnxruntime session.

Only the per-image embedding (backbone + per-position L2 normalisation) is exported: it is
where the time goes, and the per-pair correlation is a cheap 1-D convolution done in torch.
The exported graph takes ``image`` (1, 1, H, W) float 0..1 with any width W.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from tralign.errors import ConfigError

ONNX_FILE = "embed.onnx"
#: metadata entry of an exported graph: the SHA-256 of the weights.pt it was exported from
WEIGHTS_KEY = "tralign_weights_sha256"


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


class _Embed(nn.Module):
    def __init__(self, model: Any):
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.model.embed(image)


def export_onnx(model_dir: str | Path, out: str | Path | None = None, opset: int = 17) -> Path:
    """Write ``embed.onnx`` next to the model's weights (or to ``out``)."""
    from tralign.nn.model import SiameseModel

    model_dir = Path(model_dir)
    model = SiameseModel.load(model_dir)
    out = Path(out) if out else model_dir / ONNX_FILE
    dummy = torch.zeros(1, 1, model.input_height, 4 * model.window)
    # The TorchScript exporter (dynamo=False) needs no onnxscript; width stays dynamic.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            _Embed(model).eval(), (dummy,), str(out), input_names=["image"], output_names=["features"],
            dynamic_axes={"image": {3: "width"}, "features": {3: "columns"}}, opset_version=opset, dynamo=False,
        )  # fmt: skip
    # a model trained again into the same folder must not run through the old graph (onnx_session checks it)
    import onnx

    graph = onnx.load(str(out))
    entry = graph.metadata_props.add()
    entry.key, entry.value = WEIGHTS_KEY, _sha256(model_dir / "weights.pt")
    onnx.save(graph, str(out))
    return out


def onnx_session(path: str | Path, weights: str | Path | None = None) -> Any:
    """An onnxruntime session of ``path``; with ``weights``, a ConfigError when the graph records that it
    was exported from another weights file (graphs exported before the record existed are not checked)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path} not found: export the model first (tralign export MODEL_DIR)")
    try:
        import onnxruntime as ort
    except ImportError as err:
        raise ConfigError("runtime=onnx needs onnxruntime (pip install 'tralign[nn]')") from err
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1  # one thread per worker, like torch in the runner
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    recorded = session.get_modelmeta().custom_metadata_map.get(WEIGHTS_KEY)
    if weights is not None and recorded is not None and recorded != _sha256(Path(weights)):
        raise ConfigError(
            f"{path} was exported from other weights than {weights} (trained again since?): "
            f"export it again with `tralign export {path.parent}`"
        )
    return session
