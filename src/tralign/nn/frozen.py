"""Training only the head of a Siamese model whose backbone is frozen (XFeat), from cached features.

A frozen backbone gives the same features for the same input every epoch, so each training
image goes through it once per *view* (the image, ``copies - 1`` randomly perturbed copies, and
the mirror of each) and the epochs then touch only the 1x1 projection and the similarity's
scale/bias: minutes on a CPU instead of hours. The price: no fresh appearance change per epoch
and no synthetic shifted-copy pairs (a shift of the input is not a shift of the cached features
at the borders); the training pairs are the annotated ones, both directions, mirrored at random.

The output folder has the same files as ``tralign.nn.train.train`` writes (weights.pt holding
only the trained part, config.json, training.json, history.csv, curves.png).
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from collections.abc import Callable, Collection
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
import torch.nn.functional as F

from tralign.errors import ConfigError
from tralign.files import refuse_to_replace
from tralign.images import load_image
from tralign.nn.augment import ConditionAugment, render
from tralign.nn.data import ImageBank, TrainPair, labels, pairs_from_datasets, perturb
from tralign.nn.model import ModelConfig, SiameseModel, standardize
from tralign.nn.train import (
    CHECKPOINT,
    MODEL_FILES,
    TrainConfig,
    _batches,
    _seed_everything,
    _write_csv,
    evaluate_batches,
    finish_curves,
    resume_from,
    save_checkpoint,
    save_with_info,
    say_problems,
    say_resumed,
    split_for_training,
    train_epoch,
    training_info,
)

#: (image path, copy index, mirrored)
ViewKey = tuple[Path, int, bool]
#: the augmented views' generator is ``default_rng([seed, image index, AUGMENT_STREAM])``
AUGMENT_STREAM = 1


def cache_views(
    model: SiameseModel, bank: ImageBank, paths: list[Path], copies: int, seed: int,
    progress: Callable[[str, int, int], None] | None = None,
    augment: ConditionAugment | None = None, augment_paths: Collection[Path] = (),
    rendered: list[tuple[str, float]] | None = None,
) -> dict[ViewKey, torch.Tensor]:  # fmt: skip
    """Frozen features ``(C, h, w)`` of every view of every image: copy 0 is the image itself,
    the others are perturbed as in ``tralign.nn.train`` (strength 0.5); each also mirrored.

    With ``augment``, each image of ``augment_paths`` gets ``augment.copies`` more views (copies
    ``copies ..``): the image under a random synthetic condition (``tralign.nn.augment``), from a
    generator of its own, so the plain views are exactly those without augmentation. The
    ``(condition, severity)`` of every rendition is appended to ``rendered`` when given."""
    frozen = getattr(model.backbone, "frozen_features", None)
    if frozen is None:
        raise ConfigError(f"backbone {model.config.backbone!r} is not frozen: its features cannot be cached")
    cache: dict[ViewKey, torch.Tensor] = {}
    augment_paths = set(augment_paths)
    model.eval()
    for i, path in enumerate(paths):
        img, _ = bank.get(path)
        rng = np.random.default_rng([seed, i])  # per image: the cache does not depend on the order
        views = [img] + [perturb(img, rng, 0.5) for _ in range(copies - 1)]
        if augment is not None and path in augment_paths:
            views += _condition_views(bank, path, augment, np.random.default_rng([seed, i, AUGMENT_STREAM]), rendered)
        with torch.inference_mode():
            for c, view in enumerate(views):
                for mirrored in (False, True):
                    x = view[:, ::-1] if mirrored else view
                    cache[(path, c, mirrored)] = frozen(torch.from_numpy(standardize(np.ascontiguousarray(x)))[None, None])[0]
        if progress:
            progress("caching frozen features", i + 1, len(paths))
    return cache


def _condition_views(
    bank: ImageBank, path: Path, augment: ConditionAugment, rng: np.random.Generator, rendered: list[tuple[str, float]] | None
) -> list[np.ndarray]:
    gray = load_image(path)
    views = []
    for _ in range(augment.copies):
        img, name, severity = render(gray, augment, rng)
        views.append(bank.resize(img))
        if rendered is not None:
            rendered.append((name, round(severity, 4)))
    return views


def _embed(model: SiameseModel, feats: torch.Tensor) -> torch.Tensor:
    # what SiameseModel.embed does after the frozen part; a frozen backbone (one with
    # frozen_features, cache_views checks) has a projection module, which Backbone does not declare
    project = cast(torch.nn.Module, model.backbone.project)
    return F.normalize(project(feats), dim=1, eps=1e-6)


def _head_batch(
    model: SiameseModel, batch: list[tuple[torch.Tensor, torch.Tensor, float, float, int]], cfg: TrainConfig
) -> tuple[torch.Tensor, dict[str, Any]]:
    """Loss and stats of ``(map_feats, live_feats, gt_input_px, input_px_per_image_px, input_width)`` items."""
    map_f = _embed(model, torch.stack([b[0] for b in batch]))
    live_f = _embed(model, torch.stack([b[1] for b in batch]))
    logits, shifts = model.dense_logits(map_f, live_f, batch[0][4])
    scales = np.array([b[3] for b in batch])
    gts = np.array([b[2] for b in batch]) / scales
    target = torch.from_numpy(np.stack([labels(shifts / s, g, cfg.threshold) for s, g in zip(scales, gts, strict=False)]))
    loss = F.binary_cross_entropy_with_logits(logits, target, pos_weight=torch.tensor(cfg.pos_weight))
    with torch.no_grad():
        acc = float(((logits > 0).float() == target).float().mean())
        err = np.abs(shifts[logits.argmax(dim=1).numpy()] / scales - gts)
    return loss, {"acc": acc, "n": len(batch), "errs": err.tolist()}


def _items(
    pairs: list[TrainPair], bank: ImageBank, cache: dict[ViewKey, torch.Tensor], copies: int, rng: np.random.Generator | None,
    live_copies: int | None = None,
) -> list[Any]:  # fmt: skip
    """Training items; ``rng`` None: the plain views (validation). The live image's view is drawn
    from ``live_copies`` (default ``copies``: more when its condition-rendered views are cached)."""
    out = []
    for p in pairs:
        _, scale = bank.get(p.map_path)
        mirrored = bool(rng is not None and rng.random() < 0.5)  # mirroring both images negates the shift
        n_live = live_copies or copies
        c_map, c_live = (0, 0) if rng is None else (int(rng.integers(copies)), int(rng.integers(n_live)))
        m, live = cache[(p.map_path, c_map, mirrored)], cache[(p.live_path, c_live, mirrored)]
        if m.shape != live.shape:
            raise ConfigError(f"{p.map_path} and {p.live_path} differ in size")
        gt = p.gt_shift * scale * (-1 if mirrored else 1)
        out.append((m, live, gt, scale, bank.images[p.map_path].shape[1]))
    return out


def _augment_info(augment: ConditionAugment, train_live: set[Path], rendered: list[tuple[str, float]]) -> dict[str, Any]:
    counts = {name: sum(1 for n, _ in rendered if n == name) for name in augment.conditions}
    severities = [s for _, s in rendered]
    return {
        **augment.as_dict(),
        "images": len(train_live),  # the live images of the training pairs; validation pairs are not rendered
        "renditions": counts,
        "severity_mean": round(float(np.mean(severities)), 4) if severities else None,
    }


def _same_shape_batches(items: list[Any], size: int) -> list[list[Any]]:
    groups: dict[tuple[int, ...], list[Any]] = defaultdict(list)
    for item in items:
        groups[tuple(item[0].shape)].append(item)
    return [b for key in sorted(groups) for b in _batches(groups[key], size)]


def evaluate_items(model: SiameseModel, items: list[Any], cfg: TrainConfig) -> dict[str, float]:
    return evaluate_batches(model, _same_shape_batches(items, cfg.batch_size) if items else [], len(items), _head_batch, cfg)


def train_head(
    cfg: TrainConfig,
    out: str | Path,
    copies: int = 2,
    command: str = "",
    progress: Callable[[str, int, int], None] | None = None,
    augment: ConditionAugment | None = None,
    resume: bool = True,
    notify: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train the projection head (and similarity scale/bias) of a frozen-backbone model into ``out``.

    ``augment``: the live images of the *training* pairs also get condition-rendered views
    (``cache_views``), drawn for the live side as often as each plain view; validation is unchanged.
    A checkpoint (the trained part only) is written after every epoch; with ``resume``, one of the
    same configuration in ``out`` is continued (the features are cached again: they are the same),
    one of another is refused, as ``tralign.nn.train.train`` does."""
    if copies < 1:
        raise ConfigError("copies must be >= 1")
    cfg = replace(cfg, synthetic_ratio=0.0)  # not used here (see the module docstring): say so in training.json
    out = Path(out)
    if resume and not (out / CHECKPOINT).is_file():
        refuse_to_replace(out, MODEL_FILES, "a model")
    out.mkdir(parents=True, exist_ok=True)
    _seed_everything(cfg.seed)
    model = SiameseModel(ModelConfig(backbone=cfg.backbone, backbone_args=cfg.backbone_args))
    params = [p for p in model.parameters() if p.requires_grad]
    if not any(p.requires_grad for p in model.backbone.parameters()):
        raise ConfigError("the model has no head to train: give the frozen backbone a projection (e.g. --channels 32)")
    optim = torch.optim.Adam(params, lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(optim, T_max=max(1, cfg.epochs))
    # the views and the augmentation decide the items: a checkpoint of other ones is another training
    ckpt_config = {**asdict(cfg), "head_only": {"copies": copies, "augment": augment.as_dict() if augment else None}}
    ckpt_config = json.loads(json.dumps(ckpt_config))
    ckpt_path = out / CHECKPOINT
    history, start_epoch = resume_from(ckpt_path if resume else None, ckpt_config, model, optim, sched)
    say_resumed(notify, ckpt_path, start_epoch, cfg.epochs)

    problems: list[str] = []
    pairs = pairs_from_datasets([Path(d) for d in cfg.datasets], protocol=cfg.protocol, problems=problems)
    say_problems(notify, problems)
    train_pairs, val_pairs = split_for_training(pairs, cfg)
    bank = ImageBank(model.input_height, model.stride)
    started = time.time()
    paths = sorted({p.map_path for p in pairs} | {p.live_path for p in pairs}, key=str)
    rendered: list[tuple[str, float]] = []
    train_live = {p.live_path for p in train_pairs} if augment is not None else set()
    cache = cache_views(model, bank, paths, copies, cfg.seed, progress, augment, train_live, rendered)
    cache_seconds = time.time() - started
    live_copies = copies + augment.copies if augment is not None else copies
    val_items = _items(val_pairs, bank, cache, copies, None)
    for epoch in range(start_epoch, cfg.epochs):
        rng = np.random.default_rng([cfg.seed, epoch])
        items = _items(train_pairs, bank, cache, copies, rng, live_copies)
        batches = _same_shape_batches([items[i] for i in rng.permutation(len(items))], cfg.batch_size)
        train_loss, train_acc = train_epoch(model, batches, _head_batch, optim, cfg, epoch, progress)
        sched.step()
        history.append(
            {"epoch": epoch + 1, "train_loss": train_loss, "train_acc": train_acc, **evaluate_items(model, val_items, cfg)}
        )
        trained = {k: v for k, v in model.state_dict().items() if not k.startswith("backbone.xfeat.")}
        save_checkpoint(
            ckpt_path,
            {
                "model": trained,
                "optim": optim.state_dict(),
                "sched": sched.state_dict(),
                "epoch": epoch,
                "history": history,
                "config": ckpt_config,
            },
        )
        _write_csv(out, history)
    finish_curves(out, history)
    model.eval()
    final = history[-1] if history else evaluate_items(model, val_items, cfg)
    feature_cache = {
        "copies": copies,
        "mirrored": True,
        "synthetic_pairs": 0,
        "cache_seconds": round(cache_seconds, 1),
        **({"condition_augment": _augment_info(augment, train_live, rendered)} if augment is not None else {}),
    }
    info = training_info(
        command,
        cfg,
        pairs,
        train_pairs,
        val_pairs,
        problems,
        final,
        history,
        start_epoch,
        started,
        extra={"feature_cache": feature_cache},
    )
    save_with_info(model, out, info)
    return info
