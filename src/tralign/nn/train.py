"""Training loop for the Siamese aligner: deterministic for a fixed seed, resumable,
a checkpoint per epoch (loaded with ``weights_only=True``), loss/accuracy curves as CSV and PNG."""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from tralign.errors import ConfigError
from tralign.files import refuse_to_replace
from tralign.nn.data import ImageBank, TrainPair, labels, pairs_from_datasets, perturb, synthetic_pair
from tralign.nn.model import ModelConfig, SiameseModel, standardize

CHECKPOINT = "checkpoint.pt"
#: what a training writes besides the checkpoint (and what ``tralign export`` adds)
MODEL_FILES = ("weights.pt", "config.json", "training.json", "history.csv", "curves.png", "embed.onnx")


@dataclass
class TrainConfig:
    datasets: list[str]
    protocol: str = "all-pairs"
    backbone: str = "small"
    backbone_args: dict[str, Any] = field(default_factory=dict)
    epochs: int = 10
    batch_size: int = 16
    lr: float = 2e-3
    val_split: float = 0.2
    seed: int = 0
    threshold: float = 12.0  # px of the image: positive when |gt - offset| < threshold
    pos_weight: float = 8.0  # positives are ~3 of ~80 offsets; the thesis did not balance
    synthetic_ratio: float = 1.0  # synthetic exact-gt pairs per annotated training pair
    max_synthetic_shift: float = 300.0  # px of the image
    fail_px: float = 35.0


def _split(pairs: list[TrainPair], val_split: float, seed: int) -> tuple[list[TrainPair], list[TrainPair]]:
    # Split by unordered image pair so a pair and its swapped copy stay on the same side.
    keys = sorted({tuple(sorted((str(p.map_path), str(p.live_path)))) for p in pairs})
    rng = np.random.default_rng(seed)
    rng.shuffle(keys)
    n_val = int(round(len(keys) * val_split))
    val_keys = set(keys[:n_val])
    train = [p for p in pairs if tuple(sorted((str(p.map_path), str(p.live_path)))) not in val_keys]
    val = [p for p in pairs if tuple(sorted((str(p.map_path), str(p.live_path)))) in val_keys]
    return train, val


def split_for_training(pairs: list[TrainPair], cfg: TrainConfig) -> tuple[list[TrainPair], list[TrainPair]]:
    """``_split``, or a ConfigError when epochs are asked for and the hold-out left no pair to train on."""
    train, val = _split(pairs, cfg.val_split, cfg.seed)
    # an empty training set ended the first epoch in a ZeroDivisionError
    if cfg.epochs > 0 and not train:
        raise ConfigError(
            f"no pairs left to train on: --val-split {cfg.val_split:g} holds out all {len(val)} annotated pairs "
            "for validation; lower it, or give more data"
        )
    return train, val


def _batches(items: list[Any], size: int) -> list[list[Any]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def _samples(
    bank: ImageBank, pairs: list[TrainPair], cfg: TrainConfig, rng: np.random.Generator | None
) -> list[tuple[np.ndarray, np.ndarray, float, float, bool]]:
    """``(map, live, gt_input_px, input_px_per_image_px, synthetic)``; ``rng`` None: no augmentation."""
    out = []
    for p in pairs:
        m, scale = bank.get(p.map_path)
        lv, _scale_l = bank.get(p.live_path)
        if m.shape != lv.shape:
            raise ConfigError(f"{p.map_path} and {p.live_path} differ in size")
        gt = p.gt_shift * scale
        if rng is not None:
            m, lv = perturb(m, rng, 0.5), perturb(lv, rng, 0.5)
            if rng.random() < 0.5:  # mirroring both images negates the shift
                m, lv, gt = m[:, ::-1].copy(), lv[:, ::-1].copy(), -gt
        out.append((m, lv, gt, scale, False))
    if rng is not None and cfg.synthetic_ratio > 0:
        images = sorted({p.map_path for p in pairs} | {p.live_path for p in pairs}, key=str)
        for _ in range(int(round(len(pairs) * cfg.synthetic_ratio))):
            img, scale = bank.get(images[int(rng.integers(len(images)))])
            shift = float(rng.uniform(-cfg.max_synthetic_shift, cfg.max_synthetic_shift)) * scale
            m, lv = synthetic_pair(img, shift, rng)
            out.append((m, lv, shift, scale, True))
    return out


def _run_batch(model: SiameseModel, batch: list[Any], cfg: TrainConfig) -> tuple[torch.Tensor, dict[str, float]]:
    map_x = torch.from_numpy(np.stack([standardize(b[0]) for b in batch]))[:, None]
    live_x = torch.from_numpy(np.stack([standardize(b[1]) for b in batch]))[:, None]
    logits, shifts = model.dense_logits(model.embed(map_x), model.embed(live_x), map_x.shape[-1])
    target = torch.from_numpy(np.stack([labels(shifts / b[3], b[2] / b[3], cfg.threshold) for b in batch]))
    loss = F.binary_cross_entropy_with_logits(logits, target, pos_weight=torch.tensor(cfg.pos_weight))
    with torch.no_grad():
        acc = float(((logits > 0).float() == target).float().mean())
        best = shifts[logits.argmax(dim=1).numpy()]
        err = np.abs(best / np.array([b[3] for b in batch]) - np.array([b[2] / b[3] for b in batch]))
    return loss, {"acc": acc, "n": len(batch), "errs": err.tolist()}


def _seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)


def train(
    cfg: TrainConfig,
    out: str | Path,
    command: str = "",
    progress: Callable[[str, int, int], None] | None = None,
    resume: bool = True,
    notify: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train into ``out``; an existing checkpoint there (same config) is resumed. ``notify`` is told
    whether the run resumes (and after which epoch) or starts afresh."""
    out = Path(out)
    if resume and not (out / CHECKPOINT).is_file():
        refuse_to_replace(out, MODEL_FILES, "a model")
    out.mkdir(parents=True, exist_ok=True)
    # CPU kernels on one thread are deterministic; torch.use_deterministic_algorithms would
    # import the compiler stack (~20 s) for nothing. The resume test checks bit-identity.
    _seed_everything(cfg.seed)
    model = SiameseModel(ModelConfig(backbone=cfg.backbone, backbone_args=cfg.backbone_args))
    params = [p for p in model.parameters() if p.requires_grad]
    optim = torch.optim.Adam(params, lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(optim, T_max=max(1, cfg.epochs))
    ckpt_path = out / CHECKPOINT
    history, start_epoch = resume_from(ckpt_path if resume else None, json.loads(json.dumps(asdict(cfg))), model, optim, sched)
    say_resumed(notify, ckpt_path, start_epoch, cfg.epochs)

    problems: list[str] = []
    pairs = pairs_from_datasets([Path(d) for d in cfg.datasets], protocol=cfg.protocol, problems=problems)
    say_problems(notify, problems)
    train_pairs, val_pairs = split_for_training(pairs, cfg)
    bank = ImageBank(model.input_height, model.stride)
    val_samples = _samples(bank, val_pairs, cfg, None)
    started = time.time()
    for epoch in range(start_epoch, cfg.epochs):
        # every epoch's randomness comes from (seed, epoch): a resumed run repeats it exactly
        rng = np.random.default_rng([cfg.seed, epoch])
        samples = _samples(bank, train_pairs, cfg, rng)
        order = rng.permutation(len(samples))
        batches = _batches([samples[i] for i in order], cfg.batch_size)
        train_loss, train_acc = train_epoch(model, batches, _run_batch, optim, cfg, epoch, progress)
        sched.step()
        row = {"epoch": epoch + 1, "train_loss": train_loss, "train_acc": train_acc, **evaluate_samples(model, val_samples, cfg)}
        history.append(row)
        save_checkpoint(
            ckpt_path,
            {
                "model": model.state_dict(),
                "optim": optim.state_dict(),
                "sched": sched.state_dict(),
                "epoch": epoch,
                "history": history,
                "config": asdict(cfg),
            },
        )
        _write_csv(out, history)
    finish_curves(out, history)
    model.eval()
    # epochs=0 saves the initial model (a frozen pretrained backbone needs no training);
    # its validation numbers are still measured
    final = history[-1] if history else evaluate_samples(model, val_samples, cfg)
    info = training_info(command, cfg, pairs, train_pairs, val_pairs, problems, final, history, start_epoch, started)
    save_with_info(model, out, info)
    return info


#: what every checkpoint holds (``save_checkpoint``)
CHECKPOINT_KEYS = ("model", "optim", "sched", "epoch", "history", "config")


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """``payload`` in ``path`` whole or not at all: a run killed while saving keeps the previous epoch's."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def say_resumed(notify: Callable[[str], None] | None, ckpt_path: Path, start_epoch: int, epochs: int) -> None:
    if notify is None:
        return
    if start_epoch:
        notify(f"resuming from {ckpt_path}: {start_epoch} of {epochs} epochs already done")
    else:
        notify(
            f"training from the start ({epochs} epoch{'' if epochs == 1 else 's'}; a checkpoint goes to {ckpt_path} after each)"
        )


def say_problems(notify: Callable[[str], None] | None, problems: list[str]) -> None:
    if notify is not None:
        for problem in problems:
            notify(f"data problem (left out of the training): {problem}")


def resume_from(
    ckpt_path: Path | None, config: dict[str, Any], model: SiameseModel, optim: Any, sched: Any
) -> tuple[list[dict[str, float]], int]:
    """The history so far and the first epoch to run: from the checkpoint at ``ckpt_path`` when there is one (its
    model, optimiser and schedule loaded in place), else an empty history and epoch 0. A checkpoint made with another
    ``config`` is a ConfigError."""
    if ckpt_path is None or not ckpt_path.is_file():
        return [], 0
    ckpt = load_checkpoint(ckpt_path)
    if ckpt.get("config") != config:
        raise ConfigError(f"{ckpt_path} was made with another training configuration; use a new --out or --no-resume")
    model.load_state_dict(ckpt["model"], strict=False)  # a frozen backbone is not in it: it comes from the wheel
    optim.load_state_dict(ckpt["optim"])
    sched.load_state_dict(ckpt["sched"])
    return list(ckpt["history"]), int(ckpt["epoch"]) + 1


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint written by ``save_checkpoint``, or a ConfigError naming the file (truncated, foreign, a pickle)."""
    hint = "move it away, or pass --no-resume to start over"
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch says "failed finding central directory" or worse; the user needs the file
        first = str(err).splitlines()[0] if str(err) else ""
        raise ConfigError(f"{path}: cannot read the training checkpoint ({type(err).__name__}: {first}); {hint}") from None
    if not isinstance(ckpt, dict) or any(k not in ckpt for k in CHECKPOINT_KEYS):
        raise ConfigError(f"{path}: not a tralign training checkpoint; {hint}")
    return ckpt


def train_epoch(
    model: SiameseModel,
    batches: list[Any],
    run_batch: Callable[..., Any],
    optim: Any,
    cfg: TrainConfig,
    epoch: int,
    progress: Callable[[str, int, int], None] | None,
) -> tuple[float, float]:
    """One optimisation pass over ``batches``; returns the epoch's mean loss and label accuracy.
    Shared by full training and head-only training on cached features."""
    model.train()
    tot_loss = tot_acc = n = 0.0
    for i, batch in enumerate(batches):
        loss, stats = run_batch(model, batch, cfg)
        optim.zero_grad()
        loss.backward()
        optim.step()
        tot_loss += loss.item() * stats["n"]
        tot_acc += stats["acc"] * stats["n"]
        n += stats["n"]
        if progress:
            progress(f"epoch {epoch + 1}/{cfg.epochs} loss {tot_loss / n:.4f}", i + 1, len(batches))
    return tot_loss / n, tot_acc / n


def finish_curves(out: Path, history: list[dict[str, float]]) -> None:
    """``curves.png`` of ``history``; without one (epochs=0), what an earlier training left in ``out``
    is removed: --no-resume replaces a trained model, and its history.csv, curves.png and checkpoint.pt
    stayed beside the untrained weights, telling of epochs this model never had (and a rerun then
    resumed, or was refused by, the old training's checkpoint)."""
    if history:
        _plot_curves(out, history)
        return
    for name in (CHECKPOINT, "history.csv", "curves.png"):
        (out / name).unlink(missing_ok=True)


def training_info(
    command: str,
    cfg: TrainConfig,
    pairs: list[TrainPair],
    train_pairs: list[TrainPair],
    val_pairs: list[TrainPair],
    problems: list[str],
    final: dict[str, float],
    history: list[dict[str, float]],
    start_epoch: int,
    started: float,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """What ``training.json`` says of a training (``extra`` after the configuration), for both trainers."""
    sources = ", ".join(sorted({p.source for p in pairs}))
    return {
        "command": command,
        "training": asdict(cfg),
        **(extra or {}),
        "trained_on": sources if history else f"nothing (epochs=0; {sources} used for validation only)",
        "n_pairs": {"train": len(train_pairs), "val": len(val_pairs)},
        "data_problems": problems,
        "validation": {k: v for k, v in final.items() if k.startswith("val")},
        "epochs_done": len(history),
        "resumed_after_epoch": start_epoch,
        "train_seconds_this_run": round(time.time() - started, 1),
        "torch": torch.__version__,
    }


def save_with_info(model: SiameseModel, out: Path, info: dict[str, Any]) -> None:
    """The model folder: weights plus ``training.json`` (with the weights' checksum)."""
    model.save(out)
    info["weights_sha256"] = hashlib.sha256((out / "weights.pt").read_bytes()).hexdigest()
    (out / "training.json").write_text(json.dumps(info, indent=2, default=str))


def evaluate_samples(model: SiameseModel, samples: list[Any], cfg: TrainConfig) -> dict[str, float]:
    """Validation loss, label accuracy (thesis metric), and the peak's error on whole pairs."""
    return evaluate_batches(model, _batches(samples, cfg.batch_size), len(samples), _run_batch, cfg)


def evaluate_batches(
    model: SiameseModel, batches: Any, n_items: int, run_batch: Callable[..., Any], cfg: TrainConfig
) -> dict[str, float]:
    """The validation metrics over ``batches`` scored by ``run_batch(model, batch, cfg) -> (loss, stats)``;
    shared by full training and head-only training on cached features."""
    if not n_items:
        return {}
    model.eval()
    tot_loss = tot_acc = 0.0
    errs: list[float] = []
    with torch.no_grad():
        for batch in batches:
            loss, stats = run_batch(model, batch, cfg)
            tot_loss += loss.item() * stats["n"]
            tot_acc += stats["acc"] * stats["n"]
            errs += stats["errs"]
    e = np.asarray(errs)
    return {
        "val_loss": tot_loss / n_items,
        "val_acc": tot_acc / n_items,
        "val_median_err_px": float(np.median(e)),
        "val_fail_rate": float(np.mean(e > cfg.fail_px)),
    }


def _write_csv(out: Path, history: list[dict[str, float]]) -> None:
    with open(out / "history.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)


def _plot_curves(out: Path, history: list[dict[str, float]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] for h in history]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3))
    for key in ("train_loss", "val_loss"):
        axes[0].plot(epochs, [h.get(key, math.nan) for h in history], marker=".", label=key)
    for key in ("train_acc", "val_acc"):
        axes[1].plot(epochs, [h.get(key, math.nan) for h in history], marker=".", label=key)
    axes[2].plot(epochs, [h.get("val_fail_rate", math.nan) for h in history], marker=".", label="val failure rate (>35 px)")
    for ax, title in zip(axes, ("BCE loss", "label accuracy", "peak failure rate"), strict=False):
        ax.set_title(title)
        ax.set_xlabel("epoch")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=80)
    plt.close(fig)
