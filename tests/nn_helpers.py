"""Small helpers shared by the tests of tralign.nn (synthetic GRIEF-seasons folders)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from conftest import shifted_pair, textured_image


def write_shifted_seasons(root: Path, shifts: list[int], seed: int = 0) -> Path:
    """A grief-seasons folder whose season_01 image i is season_00's shifted by shifts[i]."""
    for season in ("season_00", "season_01"):
        (root / season).mkdir(parents=True, exist_ok=True)
    for i, shift in enumerate(shifts):
        base = textured_image(seed=seed + i)
        map_img, live_img = shifted_pair(shift, base=base)
        cv2.imwrite(str(root / "season_00" / f"{i:09d}.png"), map_img)
        cv2.imwrite(str(root / "season_01" / f"{i:09d}.png"), live_img)
    (root / "season_00" / "displacements.txt").write_text("".join("0 0\n" for _ in shifts))
    (root / "season_01" / "displacements.txt").write_text("".join(f"{s} 0\n" for s in shifts))
    return root


def tiny_model_dir(folder: Path, seed: int = 0, **config: object) -> Path:
    """An untrained (random, seeded) small model saved as a model folder."""
    import torch

    from tralign.nn.model import ModelConfig, SiameseModel

    torch.manual_seed(seed)
    SiameseModel(ModelConfig(**config)).save(folder)  # type: ignore[arg-type]
    return folder


def rand_gray(h: int = 384, w: int = 1024, seed: int = 0) -> np.ndarray:
    return textured_image(width=w, height=h, seed=seed)
