"""The Siamese scorer and its two similarity curves.

Both images go through one shared backbone; features are L2-normalised per position, so
the Euclidean distance between a map window and a live window of the same size is
``d = sqrt(mean_p |a_p - b_p|^2) = sqrt(2 - 2 mean_p <a_p, b_p>)``, and a learned sigmoid
turns it into a similarity ``sigmoid(exp(log_scale) * (bias - d))`` (thesis §3.3).

The map window is the centre ``window``-px-wide crop (the thesis's Height x Height square);
the live window slides over the live image. With ``x0`` the map window's left edge, a live
window at ``x`` matches when the scene moved by ``x - x0``, so the curve's shifts follow
tralign's convention ``x_live - x_map``. (The thesis's displacement bins in Algorithm 2 are
the same positions with the opposite sign.)

* sliding window (the thesis): crop every live window and embed each one;
* dense (BearNav2-style): embed both whole images once and get the distance at every
  shift of one feature column by a single correlation (a grouped 1-D convolution).
For a padding-free backbone and live windows that start at multiples of the stride, the
two give the same numbers (tests check this).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.nn.backbones import BACKBONES, Backbone, build_backbone

WEIGHTS_FILE = "weights.pt"
CONFIG_FILE = "config.json"


@dataclass
class ModelConfig:
    backbone: str = "small"
    backbone_args: dict[str, Any] = field(default_factory=dict)
    #: map window width in backbone-input pixels; None: the input height (a square, as in the thesis)
    window: int | None = None


def read_model_config(path: Path) -> ModelConfig:
    """The ``model`` entry of a model folder's ``config.json`` as a :class:`ModelConfig`, or a
    ConfigError naming the file: a nested, foreign or wrongly typed file must not reach the code."""
    from dataclasses import fields

    from tralign.errors import DataError
    from tralign.files import read_json

    try:
        meta = read_json(path, what="model configuration")
    except DataError as err:
        raise ConfigError(str(err)) from None
    entry = meta.get("model") if isinstance(meta, dict) else None
    known = {f.name for f in fields(ModelConfig)}
    problem = None
    if not isinstance(entry, dict):
        problem = "has no 'model' mapping"
    elif set(entry) - known:
        problem = f"has unknown model key(s) {sorted(set(entry) - known)}"
    elif not isinstance(entry.get("backbone", "small"), str):
        problem = "names no backbone"
    elif not isinstance(entry.get("backbone_args", {}), dict):
        problem = "has backbone_args that are not a mapping"
    elif entry.get("window") is not None and (
        not isinstance(entry["window"], int) or isinstance(entry["window"], bool) or not 0 < entry["window"] <= 4096
    ):
        problem = f"has a window of {entry['window']!r} px, not a whole number from 1 to 4096"
    # the isinstance repeats the first test above (problem is set then) for mypy
    if problem or not isinstance(entry, dict):
        raise ConfigError(f"{path}: model configuration {problem}")
    return ModelConfig(**entry)


def image_stats(small: np.ndarray) -> tuple[float, float]:
    """Mean and standard deviation (0..1 scale) of a resized uint8 image."""
    x = small.astype(np.float32) / 255.0
    return float(x.mean()), max(float(x.std()), 1e-3)


def standardize(small: np.ndarray, stats: tuple[float, float] | None = None) -> np.ndarray:
    """Zero mean / unit variance with the WHOLE image's statistics: removes global
    brightness and contrast change (summer vs winter), and because crops of an image reuse
    the whole image's statistics, a crop's input is a slice of the whole image's input."""
    mean, std = stats or image_stats(small)
    return (small.astype(np.float32) / 255.0 - mean) / std


class SiameseModel(nn.Module):
    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = config or ModelConfig()
        try:
            self.backbone: Backbone = build_backbone(self.config.backbone, **self.config.backbone_args)
        except (TypeError, ValueError) as err:  # backbone_args from a config file that do not fit
            raise ConfigError(f"backbone {self.config.backbone!r}: {err}") from None
        self.log_scale = nn.Parameter(torch.tensor(1.5))
        self.bias = nn.Parameter(torch.tensor(0.8))
        self._window_cols: int | None = None

    # -- geometry ---------------------------------------------------------------------
    @property
    def input_height(self) -> int:
        return self.backbone.input_height

    @property
    def stride(self) -> int:
        return self.backbone.stride

    @property
    def window(self) -> int:
        return int(self.config.window or self.input_height)

    def window_cols(self) -> int:
        """Feature columns of one window (run once on a dummy window)."""
        if self._window_cols is None:
            with torch.no_grad():
                was = self.training
                self.eval()
                dummy = torch.zeros(1, 1, self.input_height, self.window)
                self._window_cols = int(self.backbone(dummy).shape[-1])
                self.train(was)
        return self._window_cols

    def map_window_start(self, width: int, window: int | None = None) -> int:
        """Left edge (input px, a multiple of the stride) of the map's centre window (``window`` input px wide;
        default the model's own)."""
        window = self.window if window is None else window
        if width < window + 2 * self.stride:
            raise ConfigError(f"image {width} px wide is too narrow for a {window}-px window")
        return ((width - window) // 2 // self.stride) * self.stride

    # -- preprocessing ----------------------------------------------------------------
    def input_hw(self, image_hw: tuple[int, int]) -> tuple[int, int]:
        """``(height, width)`` of the backbone's input made from an image of ``image_hw``: the input height, aspect
        kept, width rounded to a multiple of the stride."""
        h, w = image_hw
        return self.input_height, max(self.stride, int(round(w * self.input_height / h / self.stride)) * self.stride)

    def resize(self, img: np.ndarray) -> np.ndarray:
        """Grayscale uint8 resized to the backbone's input (:meth:`input_hw`)."""
        gray = to_gray(img)
        height, width = self.input_hw(gray.shape[:2])
        return cv2.resize(gray, (width, height), interpolation=cv2.INTER_AREA)

    def preprocess(self, img: np.ndarray) -> tuple[torch.Tensor, float]:
        """Resized and standardised; returns ``(tensor (1, 1, h, w), input_px_per_image_px)``."""
        small = self.resize(img)
        return torch.from_numpy(standardize(small))[None, None], small.shape[1] / img.shape[1]

    # -- scoring ----------------------------------------------------------------------
    def embed(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.backbone(x), dim=1, eps=1e-6)

    def logit_from_meandot(self, mean_dot: torch.Tensor) -> torch.Tensor:
        distance = torch.sqrt(torch.clamp(2.0 - 2.0 * mean_dot, min=1e-6))
        return torch.exp(self.log_scale) * (self.bias - distance)

    def pair_logits(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Logits of window pairs: embedded ``a`` (1 or N, C, h, n) against ``b`` (N, C, h, n)."""
        positions = a.shape[-2] * a.shape[-1]
        return self.logit_from_meandot((a * b).sum(dim=(1, 2, 3)) / positions)

    def dense_logits(
        self, map_feats: torch.Tensor, live_feats: torch.Tensor, input_width: int, window_cols: int | None = None
    ) -> tuple[torch.Tensor, np.ndarray]:
        """Logits ``(B, K)`` of the map's centre window (``window_cols`` feature columns; default the model's own
        window) against the live image at every shift of one feature column, and the shifts ``(K,)`` in
        backbone-input px."""
        n = self.window_cols() if window_cols is None else window_cols
        c0 = self.map_window_start(input_width, None if window_cols is None else n * self.stride) // self.stride
        batch, channels, rows, cols = live_feats.shape
        weight = map_feats[..., c0 : c0 + n].reshape(batch, channels * rows, n)
        corr = F.conv1d(live_feats.reshape(1, batch * channels * rows, cols), weight, groups=batch)[0]
        shifts = (np.arange(corr.shape[-1]) - c0) * self.stride
        return self.logit_from_meandot(corr / (rows * n)), shifts.astype(np.float64)

    def forward(self, map_x: torch.Tensor, live_x: torch.Tensor) -> torch.Tensor:
        """Dense logits for a batch of same-size image pairs (used in training)."""
        logits, _ = self.dense_logits(self.embed(map_x), self.embed(live_x), map_x.shape[-1])
        return logits

    # -- persistence ------------------------------------------------------------------
    def save(self, folder: str | Path, extra: dict[str, Any] | None = None) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        state = {k: v for k, v in self.state_dict().items() if not k.startswith("backbone.xfeat.")}
        torch.save(state, folder / WEIGHTS_FILE)
        (folder / CONFIG_FILE).write_text(json.dumps({"model": asdict(self.config), **(extra or {})}, indent=2, default=str))

    @classmethod
    def load(cls, folder: str | Path) -> SiameseModel:
        """Load a model folder; weights are read with ``weights_only=True`` (no pickles)."""
        folder = Path(folder)
        for name in (CONFIG_FILE, WEIGHTS_FILE):
            if not (folder / name).is_file():
                raise ConfigError(f"model folder {folder} has no {name}")
        config = read_model_config(folder / CONFIG_FILE)
        # A VGG16 trained from an ImageNet file named that file in its config: loading the folder
        # read it again (only to be overwritten by weights.pt), and failed once it was moved away.
        skip = getattr(BACKBONES.get(config.backbone), "init_args", ())
        model = cls(replace(config, backbone_args={k: v for k, v in config.backbone_args.items() if k not in skip}))
        model.config = config  # the folder's record of how it was made, as written
        try:
            state = torch.load(folder / WEIGHTS_FILE, map_location="cpu", weights_only=True)
        except Exception as err:  # truncated, foreign, a pickle: say which file (torch may say only "Invalid argument")
            first = str(err).splitlines()[0] if str(err) else ""
            raise ConfigError(f"{folder / WEIGHTS_FILE}: cannot load the weights ({type(err).__name__}: {first})") from None
        if not isinstance(state, dict):
            raise ConfigError(f"{folder / WEIGHTS_FILE}: not a state dict of weights ({type(state).__name__})")
        # frozen pretrained parts (XFeat) come from their own package, not from our file
        missing, unexpected = model.load_state_dict(state, strict=False)
        missing = [m for m in missing if not m.startswith("backbone.xfeat.")]
        if missing or unexpected:
            raise ConfigError(
                f"{folder / WEIGHTS_FILE}: weights do not fit the model (missing {missing[:3]}, unexpected {unexpected[:3]})"
            )
        model.eval()
        return model
