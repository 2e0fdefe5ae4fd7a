"""Training the residual descriptor adapter of the XFeat keypoint member (issue 21):
``d' = normalize(d + W d)``, ``W`` 64 x 64 from 0, self-supervised under synthetic conditions.

For every image ``I`` of the training set (grey, as the member loads it) a few views ``C(I)``
are rendered with :mod:`tralign.images.conditions` (by default 3 night views at severity
0.6-1.0 and one mild JPEG view). The renderers never move the scene, so a keypoint of ``I`` is
at the same pixel in ``C(I)``: the member's own keypoints and descriptors on ``I`` (XFeat's
strongest ``n_features`` at ``scale``) are paired with ``C(I)``'s dense XFeat descriptor map
sampled at the same positions with XFeat's own interpolation. ``W`` is trained by a symmetric
InfoNCE (dual-softmax) loss over the keypoints of one (image, view): positives are the same
keypoint, negatives the other keypoints of the step. Every random choice comes from ``seed``,
and training runs on one CPU thread, so a seed gives the same weights.

With ``real_pairs`` (v2; off by default: v1's weights unchanged) every step also takes one annotated
pair of the training set (``gt = x_live - x_map``) and a multiple-instance softmax loss (:func:`mil`)
pulls each map keypoint towards its :func:`consistent` live keypoints, and the reverse.

Run it as ``python -m tralign.methods.features.adapter_train --dataset DIR --out FOLDER`` (``--help``); the folder
(``weights.npy``, ``training.json``) is what ``grief-xfeat:adapter=FOLDER`` loads
(:mod:`tralign.methods.features.adapter`). The recipe and results are in docs/night.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tralign.errors import ConfigError


@dataclass(frozen=True)
class AdapterRecipe:
    """Everything that decides the trained weights (with the training images)."""

    night_views: int = 3
    night_severity: tuple[float, float] = (0.6, 1.0)
    jpeg_views: int = 1
    jpeg_severity: tuple[float, float] = (0.0, 0.3)
    scale: float = 0.5  # the member's (grief-xfeat:scale=0.5)
    n_features: int = 1600  # the member's top-N
    detection_threshold: float = 0.05  # XFeat's default, the member's
    keypoints_per_step: int = 512
    temperature: float = 0.05
    lr: float = 1e-3
    epochs: int = 20
    seed: int = 0
    real_pairs: bool = False  # v2: also the MIL loss on the training set's annotated pairs
    pair_radius_x: float = 20.0  # px of the full image: the member's vote bin width
    pair_max_dy: float = 100.0  # px of the full image: the member's max_dy gate
    pair_weight: float = 1.0  # the MIL term's weight against InfoNCE's

    def __post_init__(self) -> None:
        if self.night_views + self.jpeg_views < 1:
            raise ConfigError("the adapter needs at least one rendered view per image")
        for lo, hi in (self.night_severity, self.jpeg_severity):
            if not 0.0 <= lo <= hi <= 1.0:
                raise ConfigError(f"severity ranges must be LOW <= HIGH in [0, 1], not {lo}:{hi}")
        if self.keypoints_per_step < 2 or self.temperature <= 0 or self.lr <= 0 or self.epochs < 0:
            raise ConfigError("keypoints_per_step >= 2, temperature > 0, lr > 0 and epochs >= 0 are needed")
        if self.pair_radius_x < 0 or self.pair_max_dy <= 0 or self.pair_weight < 0:
            raise ConfigError("pair_radius_x >= 0, pair_max_dy > 0 and pair_weight >= 0 are needed")

    def views(self) -> list[tuple[str, tuple[float, float]]]:
        return [("night", self.night_severity)] * self.night_views + [("jpeg", self.jpeg_severity)] * self.jpeg_views


def training_images(datasets: list[Path]) -> list[Path]:
    """Every distinct image (map and live side of every pair) of the data sets, sorted."""
    from tralign.datasets import open_dataset

    paths: set[Path] = set()
    for ds_path in datasets:
        for pair in open_dataset(ds_path, protocol="all-pairs"):
            paths.update((Path(pair.map_image.path), Path(pair.live_image.path)))
    if not paths:
        raise ConfigError(f"no images to train the adapter on in {', '.join(map(str, datasets))}")
    return sorted(paths)


def _small(gray: np.ndarray, scale: float) -> np.ndarray:
    """The member's network input, as ``LearnedFeatureAligner.prepare`` makes it."""
    from tralign.methods.features.learned import network_input

    return network_input(gray, scale)


def dense_descriptors(small: np.ndarray, recipe: AdapterRecipe) -> tuple[np.ndarray, np.ndarray, Any, tuple[int, int]]:
    """The member's ``(keypoints, descriptors)`` of ``small`` and XFeat's normalised dense
    descriptor map with the network's input size."""
    import torch.nn.functional as F

    from tralign.methods.features.networks import capture, detect

    with capture() as box:
        kpts, _, desc = detect("xfeat", recipe.detection_threshold, recipe.n_features, small, "torch")
    return kpts, desc, F.normalize(box["feats"], dim=1), box["input_hw"]


def sample(dense: Any, input_hw: tuple[int, int], kpts: np.ndarray, image_hw: tuple[int, int]) -> np.ndarray:
    """``dense`` sampled at ``kpts`` (pixels of the image of size ``image_hw``) exactly as
    XFeat's ``detectAndCompute`` samples its own keypoints, L2-normalised: ``(N, 64)``."""
    import torch
    import torch.nn.functional as F

    from tralign.methods.features.networks import _xfeat

    h, w = input_hw
    ratio = np.array([image_hw[1] / w, image_hw[0] / h])  # XFeat's (rw, rh)
    pos = torch.from_numpy((kpts / ratio).astype(np.float32))[None]
    with torch.inference_mode():
        out = _xfeat(0.05, "torch").interpolator(dense, pos, H=h, W=w)
        out = F.normalize(out, dim=-1)[0]
    return np.ascontiguousarray(out.float().numpy())


def build_views(
    images: list[Path], recipe: AdapterRecipe, log: Any = None
) -> tuple[list[tuple[int, int]], list[np.ndarray], list[tuple[str, float]]]:
    """The training material: ``pairs`` of (index of the plain descriptors, index of a view's) into
    ``descriptors`` (one ``(N, 64)`` array per image and per rendered view), and the (condition,
    severity) drawn for each pair."""
    from tralign.images import load_image
    from tralign.images.conditions import CONDITIONS

    descriptors: list[np.ndarray] = []
    pairs: list[tuple[int, int]] = []
    drawn: list[tuple[str, float]] = []
    for i, path in enumerate(images):
        gray = load_image(path)
        small = _small(gray, recipe.scale)
        kpts, desc, _, _ = dense_descriptors(small, recipe)
        if len(kpts) < 2:
            continue
        plain = len(descriptors)
        descriptors.append(desc)
        for v, (condition, (lo, hi)) in enumerate(recipe.views()):
            rng = np.random.default_rng([recipe.seed, i, v])
            severity = float(rng.uniform(lo, hi))
            view = _small(CONDITIONS[condition](gray, rng, severity=severity), recipe.scale)
            _, _, dense, input_hw = dense_descriptors(view, recipe)
            descriptors.append(sample(dense, input_hw, kpts, small.shape[:2]))
            pairs.append((plain, len(descriptors) - 1))
            drawn.append((condition, severity))
        if log is not None:
            log(f"image {i + 1}/{len(images)}: {len(kpts)} keypoints")
    return pairs, descriptors, drawn


@dataclass(frozen=True)
class RealPair:
    """One annotated pair's member keypoints (pixels of the full image) and descriptors."""

    map_xy: np.ndarray
    map_desc: np.ndarray
    live_xy: np.ndarray
    live_desc: np.ndarray
    gt: float  # x_live - x_map
    map_rows: np.ndarray  # map keypoints with at least one consistent live keypoint
    live_rows: np.ndarray  # live keypoints with at least one consistent map keypoint


def consistent(map_xy: np.ndarray, live_xy: np.ndarray, gt: float, recipe: AdapterRecipe) -> np.ndarray:
    """Whether the live keypoints lie where the map keypoints should be seen (``(..., 2)`` arrays,
    broadcast): ``|x_live - x_map - gt| <= pair_radius_x`` and ``|y_live - y_map| < pair_max_dy``."""
    d = live_xy - map_xy
    return (np.abs(d[..., 0] - gt) <= recipe.pair_radius_x) & (np.abs(d[..., 1]) < recipe.pair_max_dy)


def build_real_pairs(datasets: list[Path], recipe: AdapterRecipe) -> list[RealPair]:
    """The member's keypoints and descriptors on both images of every annotated pair of
    ``datasets`` (all-pairs protocol, clean); pairs without a consistent keypoint are left out."""
    from tralign.datasets import open_dataset
    from tralign.images import load_image
    from tralign.methods.features.learned import to_image_pixels

    cache: dict[Path, tuple[np.ndarray, np.ndarray]] = {}

    def features(path: Path) -> tuple[np.ndarray, np.ndarray]:
        if path not in cache:
            gray = load_image(path)
            small = _small(gray, recipe.scale)
            kpts, desc, _, _ = dense_descriptors(small, recipe)
            cache[path] = (to_image_pixels(kpts, gray.shape[:2], small.shape[:2]), desc)  # as the member maps them back
        return cache[path]

    out: list[RealPair] = []
    for ds_path in datasets:
        for pair in open_dataset(ds_path, protocol="all-pairs"):
            if (gt := pair.gt_shift) is None:
                continue
            (mxy, mdesc), (lxy, ldesc) = features(Path(pair.map_image.path)), features(Path(pair.live_image.path))
            ok = consistent(mxy[:, None], lxy[None], gt, recipe)
            rows, cols = np.flatnonzero(ok.any(1)), np.flatnonzero(ok.any(0))
            if len(rows):
                out.append(RealPair(mxy, mdesc, lxy, ldesc, float(gt), rows, cols))
    return out


def _adapt(w: Any, d: Any) -> Any:
    import torch.nn.functional as F

    return F.normalize(d + d @ w.T, dim=-1)


def infonce(w: Any, a: Any, b: Any, temperature: float) -> Any:
    """The symmetric InfoNCE (dual-softmax) loss of adapted ``a`` against adapted ``b``, row ``k``
    of one corresponding to row ``k`` of the other."""
    import torch
    import torch.nn.functional as F

    logits = _adapt(w, a) @ _adapt(w, b).T / temperature
    target = torch.arange(len(a))
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))


def mil(w: Any, a: Any, b: Any, mask: Any, temperature: float) -> Any:
    """The multiple-instance softmax loss of adapted rows ``a`` against all of adapted ``b``: the mean over
    rows of ``-log`` of the softmax mass on the row's consistent columns (``mask``, at least one per row)."""
    log_p = (_adapt(w, a) @ _adapt(w, b).T / temperature).log_softmax(dim=1)
    return -log_p.masked_fill(~mask, float("-inf")).logsumexp(dim=1).mean()


def pair_loss(w: Any, pair: RealPair, rng: np.random.Generator, recipe: AdapterRecipe) -> Any:
    """:func:`mil` map -> live and live -> map of one real pair (the mean of the two), each over up
    to ``keypoints_per_step`` rows with a consistent keypoint drawn by ``rng``."""
    import torch

    m, lv = torch.from_numpy(pair.map_desc), torch.from_numpy(pair.live_desc)
    rows, cols = (
        np.sort(rng.choice(r, min(len(r), recipe.keypoints_per_step), replace=False)) for r in (pair.map_rows, pair.live_rows)
    )
    fwd = torch.from_numpy(consistent(pair.map_xy[rows, None], pair.live_xy[None], pair.gt, recipe))
    back = torch.from_numpy(consistent(pair.map_xy[None], pair.live_xy[cols, None], pair.gt, recipe))
    t = recipe.temperature
    return 0.5 * (mil(w, m[torch.from_numpy(rows)], lv, fwd, t) + mil(w, lv[torch.from_numpy(cols)], m, back, t))


def _cycle(pairs: list[RealPair], rng: np.random.Generator) -> Iterator[RealPair]:
    """The real pairs in seeded permutations, a new one each pass."""
    while True:
        yield from (pairs[i] for i in rng.permutation(len(pairs)))


def consistent_mnn(w: np.ndarray, pairs: list[RealPair], recipe: AdapterRecipe) -> float:
    """The fraction of map keypoints whose mutual nearest neighbour in the live image is a
    consistent one (all keypoints of each real pair)."""
    hits = total = 0
    for pair in pairs:
        fwd, mutual = _mutual_nn(w, pair.map_desc, pair.live_desc)
        kept = np.flatnonzero(mutual)
        hits += int(np.sum(consistent(pair.map_xy[kept], pair.live_xy[fwd[kept]], pair.gt, recipe)))
        total += len(fwd)
    return hits / max(total, 1)


def _mutual_nn(w: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each adapted row of ``a``'s nearest row of adapted ``b``, and whether that is mutual."""
    from tralign.methods.features.adapter import apply_adapter

    sim = apply_adapter(a, w) @ apply_adapter(b, w).T
    fwd, back = sim.argmax(1), sim.argmax(0)
    return fwd, back[fwd] == np.arange(len(fwd))


def mnn_accuracy(w: np.ndarray, pairs: list[tuple[int, int]], descriptors: list[np.ndarray]) -> float:
    """The fraction of keypoints whose mutual nearest neighbour in the view is themselves (all
    keypoints of each image)."""
    hits = total = 0
    for p, v in pairs:
        fwd, mutual = _mutual_nn(w, descriptors[p], descriptors[v])
        hits += int(np.sum((fwd == np.arange(len(fwd))) & mutual))
        total += len(fwd)
    return hits / max(total, 1)


def fit(
    pairs: list[tuple[int, int]],
    descriptors: list[np.ndarray],
    recipe: AdapterRecipe,
    log: Any = None,
    real: list[RealPair] | None = None,
) -> tuple[np.ndarray, list[dict[str, float]]]:
    """``W`` trained by :func:`infonce` (Adam, ``recipe.epochs`` over every pair in a seeded
    order, ``keypoints_per_step`` random keypoints per step); the per-epoch mean loss. With
    ``recipe.real_pairs``, each step adds ``pair_weight`` x :func:`pair_loss` of the next of
    ``real`` (``history`` then also holds the epoch's mean MIL term)."""
    import torch

    torch.manual_seed(recipe.seed)
    rng = np.random.default_rng([recipe.seed, 1_000_003])
    w = torch.zeros(descriptors[0].shape[1], descriptors[0].shape[1], requires_grad=True)
    opt = torch.optim.Adam([w], lr=recipe.lr)
    tensors = [torch.from_numpy(d) for d in descriptors]
    history = []
    # the real pairs draw from their own generator, so the synthetic steps draw what they draw without them
    pair_rng = np.random.default_rng([recipe.seed, 2_000_003])
    cycle = _cycle(real, pair_rng) if recipe.real_pairs and real else None
    for epoch in range(recipe.epochs):
        losses, mils = [], []
        for k in rng.permutation(len(pairs)):
            p, v = pairs[k]
            n = len(tensors[p])
            pick = torch.from_numpy(np.sort(rng.choice(n, min(n, recipe.keypoints_per_step), replace=False)))
            loss = infonce(w, tensors[p][pick], tensors[v][pick], recipe.temperature)
            if cycle is not None:
                term = pair_loss(w, next(cycle), pair_rng, recipe)
                mils.append(float(term.detach()))
                loss = loss + recipe.pair_weight * term
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        history.append({"epoch": epoch + 1, "loss": float(np.mean(losses))})
        if mils:
            history[-1]["mil"] = float(np.mean(mils))
        if log is not None:
            log(f"epoch {epoch + 1}/{recipe.epochs}: loss {history[-1]['loss']:.4f}")
    return w.detach().numpy().astype(np.float32), history


def train_adapter(datasets: list[Path], out: Path, recipe: AdapterRecipe, command: str = "", log: Any = None) -> dict[str, Any]:
    """Train on the images of ``datasets`` and write ``out/weights.npy`` and ``out/training.json``."""
    import torch

    torch.set_num_threads(1)
    start = time.monotonic()
    images = training_images(datasets)
    pairs, descriptors, drawn = build_views(images, recipe, log)
    if not pairs:
        raise ConfigError("no training image has two XFeat keypoints")
    real = build_real_pairs(datasets, recipe) if recipe.real_pairs else []
    if recipe.real_pairs and not real:
        raise ConfigError(f"no annotated pair with a consistent keypoint in {', '.join(map(str, datasets))}")
    built = time.monotonic()
    zero = np.zeros((descriptors[0].shape[1],) * 2, np.float32)
    before = mnn_accuracy(zero, pairs, descriptors)
    w, history = fit(pairs, descriptors, recipe, log, real)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "weights.npy", w)
    info = {
        "command": command,
        "trained_on": [str(Path(d).resolve().name) for d in datasets],
        "n_images": len(images),
        "n_views": len(pairs),
        "views": {c: sum(1 for name, _ in drawn if name == c) for c, _ in recipe.views()},
        "recipe": asdict(recipe),
        "mnn_accuracy_train": {"identity": before, "trained": mnn_accuracy(w, pairs, descriptors)},
        "w_frobenius": float(np.linalg.norm(w)),
        "history": history,
        "seconds": {"views": round(built - start, 1), "training": round(time.monotonic() - built, 1)},
        "weights_sha256": hashlib.sha256((out / "weights.npy").read_bytes()).hexdigest(),
    }
    if real:
        info["n_real_pairs"] = len(real)
        info["consistent_mnn_train"] = {
            "identity": consistent_mnn(zero, real, recipe),
            "trained": consistent_mnn(w, real, recipe),
        }
    (out / "training.json").write_text(json.dumps(info, indent=2) + "\n")
    return info


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tralign.methods.features.adapter_train", description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", "-d", type=Path, action="append", required=True, help="training data set (repeat for several)")
    p.add_argument("--out", "-o", type=Path, required=True, help="folder for weights.npy and training.json")
    defaults = AdapterRecipe()
    p.add_argument("--epochs", type=int, default=defaults.epochs)
    p.add_argument("--seed", type=int, default=defaults.seed)
    p.add_argument("--night-views", type=int, default=defaults.night_views)
    p.add_argument("--jpeg-views", type=int, default=defaults.jpeg_views)
    p.add_argument("--keypoints-per-step", type=int, default=defaults.keypoints_per_step)
    p.add_argument("--real-pairs", action="store_true", help="v2: add the MIL loss on the training set's annotated pairs")
    args = p.parse_args(argv)
    recipe = AdapterRecipe(
        night_views=args.night_views,
        jpeg_views=args.jpeg_views,
        keypoints_per_step=args.keypoints_per_step,
        epochs=args.epochs,
        seed=args.seed,
        real_pairs=args.real_pairs,
    )
    command = " ".join(["python -m tralign.methods.features.adapter_train", *(argv if argv is not None else sys.argv[1:])])
    info = train_adapter(args.dataset, args.out, recipe, command, log=lambda m: print(m, flush=True))
    print(json.dumps({k: info[k] for k in ("n_images", "n_views", "mnn_accuracy_train", "w_frobenius", "seconds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
