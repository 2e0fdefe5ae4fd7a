"""Evolving GRIEF comparisons (Krajník et al., ECMR 2015 / RAS 2016), ``tralign evolve``.

A population of 256 pixel-pair comparisons (the bits of a GRIEF descriptor) is rated on
training image pairs whose shift is known. Each generation:

1. every training image is described with the current comparisons (the smoothed image
   and the STAR keypoints are computed once, before the first generation);
2. each pair is matched as ``grief-star-grief`` matches (mutual nearest neighbours in
   Hamming distance, ties rejected, ``|dy| < max_dy``); a match is *correct* when its
   ``dx = x_live - x_map`` is within ``tolerance_px`` of the ground truth and
   ``|dy| < correct_dy``;
3. every comparison is rated as GRIEF's tool rates it: +1 for each correct match whose two
   descriptors agree on its bit and each incorrect match whose descriptors differ on it,
   -1 otherwise;
4. the ``replace`` lowest-rated comparisons are replaced by random ones (both points
   uniform in the ``(2 * window + 1)``-px square patch).

The population's fitness is the mean number of correct matches per training pair (what
the histogram vote lives on); the CSV also has GRIEF's mean rating, the share of correct
matches, and the training pairs' failure rate under the vote (``|error| > 35 px``). The
shipped comparisons are those of the fittest generation. Everything random comes from
``(seed, generation)``, so a run is deterministic and a resumed run repeats it exactly.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tralign.errors import ConfigError
from tralign.files import refuse_to_replace
from tralign.images import load_image
from tralign.methods.features.config import FeatureConfig
from tralign.methods.features.grief import (
    HALF_KERNEL,
    N_BITS,
    box_sums,
    brief_comparisons,
    describe_sums,
    inside,
    load_comparisons,
    write_comparisons,
)
from tralign.methods.features.keypoints import detect, response_order

STATE = "state.json"
COMPARISONS = "comparisons.txt"


@dataclass
class EvolveConfig:
    datasets: list[str] = field(default_factory=list)
    protocol: str = "all-pairs"
    generations: int = 50
    seed: int = 0
    start: str = "brief"  # the first population: "brief" (OpenCV's pattern, as GRIEF), "random" or a comparisons file
    replace: int = 10  # comparisons replaced per generation (GRIEF's tool: 10)
    window: int = 25  # comparison offsets lie in [-window, window] (GRIEF: 51x51 patch)
    n_features: int = 600  # STAR keypoints per training image (by response)
    max_dy: float = 100.0  # matching gate, as grief-star-brief
    tolerance_px: float = 20.0  # a match is correct when |dx - gt| < tolerance_px ...
    correct_dy: float = 30.0  # ... and |dy| < correct_dy
    fail_px: float = 35.0  # training failure rate of the vote, GRIEF protocol
    # synthetic-condition augmentation (``ConditionAugment.as_dict()``): beside every training pair, ``copies`` pairs
    # whose live image is rendered under a random condition (issue 21); None: the plain pairs only, as GRIEF
    augment: dict[str, Any] | None = None


@dataclass
class TrainingImage:
    sums: np.ndarray  # 9x9 box sums (uint16)
    xy: np.ndarray  # (n, 2) keypoints inside the border of any comparison in the window


@dataclass
class TrainingSet:
    images: list[TrainingImage]
    pairs: list[tuple[int, int, float]]  # (map index, live index, gt shift x_live - x_map)
    source: str = ""

    def fingerprint(self) -> str:
        digest = hashlib.sha256()
        for img in self.images:
            digest.update(np.ascontiguousarray(img.xy).tobytes())
            digest.update(np.int64(int(img.sums[::7, ::7].sum())).tobytes())
        digest.update(json.dumps(self.pairs).encode())
        return digest.hexdigest()[:16]


def prepare_image(gray: np.ndarray, cfg: EvolveConfig) -> TrainingImage:
    """STAR keypoints (the strongest ``n_features`` that every comparison can describe)."""
    feature_cfg = FeatureConfig(detector="star", descriptor="brief", n_features=cfg.n_features)
    kps, _ = detect(feature_cfg, gray)
    ranked = [kps[i] for i in response_order(kps)]
    xy = cv2.KeyPoint_convert(ranked).astype(np.float64).reshape(-1, 2)
    border = max(cfg.window + HALF_KERNEL, 28)
    xy = xy[inside(xy, gray.shape[:2], border)][: cfg.n_features]
    return TrainingImage(box_sums(gray), xy)


def training_set_from_images(
    grays: Sequence[np.ndarray], pairs: list[tuple[int, int, float]], cfg: EvolveConfig, source: str = ""
) -> TrainingSet:
    """The training set of ``pairs`` (map index, live index, ground truth ``x_live - x_map``) of ``grays``, with
    ``cfg.augment``'s rendered pairs appended."""
    grays, pairs = augmented(list(grays), [(int(a), int(b), float(s)) for a, b, s in pairs], cfg)
    return TrainingSet([prepare_image(g, cfg) for g in grays], pairs, source)


def augmented(
    grays: list[np.ndarray], pairs: list[tuple[int, int, float]], cfg: EvolveConfig
) -> tuple[list[np.ndarray], list[tuple[int, int, float]]]:
    """``grays`` and ``pairs`` with, per pair, ``copies`` more whose live image is rendered under a random condition
    of ``cfg.augment`` (the map stays as taught; a rendition moves no pixel, so the ground truth is the pair's). Pair
    ``k``'s ``c``-th rendition draws from ``(seed, k, c)`` only: the same pixels every time."""
    if not cfg.augment:
        return grays, pairs
    from tralign.nn.augment import ConditionAugment, render

    spec = ConditionAugment(
        tuple(cfg.augment["conditions"]), tuple(cfg.augment["severity"]), int(cfg.augment["copies"])
    )  # fmt: skip
    grays, out = list(grays), list(pairs)
    for k, (map_index, live_index, gt) in enumerate(pairs):
        for copy in range(spec.copies):
            rendered, _, _ = render(grays[live_index], spec, np.random.default_rng([cfg.seed, k, copy]))
            grays.append(rendered)
            out.append((map_index, len(grays) - 1, gt))
    return grays, out


def training_set_from_datasets(cfg: EvolveConfig, problems: list[str] | None = None) -> TrainingSet:
    """``problems``: what the loaders left out (path and line) is appended to it."""
    from tralign.nn.data import pairs_from_datasets

    pairs = pairs_from_datasets([Path(d) for d in cfg.datasets], protocol=cfg.protocol, both_directions=False, problems=problems)
    paths = sorted({p.map_path for p in pairs} | {p.live_path for p in pairs}, key=str)
    index = {p: i for i, p in enumerate(paths)}
    grays = [load_image(p) for p in paths]
    triples = [(index[p.map_path], index[p.live_path], p.gt_shift) for p in pairs]
    return training_set_from_images(grays, triples, cfg, ", ".join(sorted({p.source for p in pairs})))


# --- one generation --------------------------------------------------------------------


def signed_bits(bits: np.ndarray) -> np.ndarray:
    """Bits as +-1 float32, so that Hamming distances are one matrix product."""
    return np.where(bits, np.float32(1), np.float32(-1))


def hamming_matrix(a_signed: np.ndarray, b_signed: np.ndarray) -> np.ndarray:
    """Hamming distances between rows of +-1 bits: ``(n_bits - a . b) / 2`` (exact in float32)."""
    return (a_signed.shape[1] - a_signed @ b_signed.T) / 2


def vote_error(dx: np.ndarray, gt: float) -> float:
    """``|estimate - gt|`` of the GRIEF-protocol vote (20-px bins over +-1000 px at 20
    offsets, mean of the fullest bin; ``inf`` when no vote), as ``vote_histogram`` gives
    it, with ``bincount`` because this runs for every pair in every generation."""
    best, best_k, best_bin = 0, 0, 0
    for k in range(20):
        idx = np.floor((dx + 1000.0 - k) / 20.0).astype(np.int64)
        idx = idx[(idx >= 0) & (idx < 100)]
        if len(idx) == 0:
            continue
        counts = np.bincount(idx, minlength=100)
        i = int(counts.argmax())
        if counts[i] > best:
            best, best_k, best_bin = int(counts[i]), k, i
    if best == 0:
        return math.inf
    lo = -1000.0 + best_k + 20.0 * best_bin
    inliers = dx[(dx >= lo) & (dx < lo + 20.0)]
    return abs(float(inliers.mean()) - gt)


def mutual_matches(dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mutual nearest neighbours of a distance matrix, as ``match_features`` with
    ``cross_check=True, ratio=1.0``: a tie for the forward best is rejected, the backward
    check takes the first best."""
    if dist.size == 0:
        return np.zeros(0, int), np.zeros(0, int)
    fwd, bwd = dist.argmin(1), dist.argmin(0)
    rows = np.arange(dist.shape[0])
    unique = (dist == dist[rows, fwd][:, None]).sum(1) == 1
    keep = unique & (bwd[fwd] == rows)
    return rows[keep], fwd[keep]


def evaluate_population(ts: TrainingSet, comparisons: np.ndarray, cfg: EvolveConfig) -> tuple[np.ndarray, dict[str, float]]:
    """Ratings (one per comparison) and the population's statistics on the training set."""
    bits = [describe_sums(img.sums, img.xy, comparisons) for img in ts.images]
    signed = [signed_bits(b) for b in bits]
    rating = np.zeros(len(comparisons), np.int64)
    n_correct = n_matches = 0
    errors = []
    for m, lv, gt in ts.pairs:
        i, j = mutual_matches(hamming_matrix(signed[m], signed[lv]))
        d = ts.images[lv].xy[j] - ts.images[m].xy[i]
        gate = np.abs(d[:, 1]) < cfg.max_dy
        i, j, d = i[gate], j[gate], d[gate]
        correct = (np.abs(d[:, 0] - gt) < cfg.tolerance_px) & (np.abs(d[:, 1]) < cfg.correct_dy)
        agree = bits[m][i] == bits[lv][j]  # (n_matches, n_comparisons)
        sign = np.where(correct, 1, -1)[:, None]
        rating += (sign * np.where(agree, 1, -1)).sum(axis=0)
        n_correct += int(correct.sum())
        n_matches += len(i)
        errors.append(vote_error(d[:, 0], gt))
    err = np.asarray(errors)
    n_pairs = max(len(ts.pairs), 1)
    stats = {
        "fitness": n_correct / n_pairs,
        "mean_rating": float(rating.mean()) / max(n_matches, 1),
        "correct_matches": n_correct,
        "matches": n_matches,
        "correct_share": n_correct / max(n_matches, 1),
        "train_fail_rate": float(np.mean(err > cfg.fail_px)) if len(err) else math.nan,
        "train_median_err_px": float(np.median(err)) if len(err) else math.nan,
    }
    return rating, stats


def random_comparisons(rng: np.random.Generator, n: int, window: int) -> np.ndarray:
    return rng.integers(-window, window + 1, size=(n, 4)).astype(np.int32)


def next_population(comparisons: np.ndarray, rating: np.ndarray, cfg: EvolveConfig, generation: int) -> np.ndarray:
    """Replace the ``cfg.replace`` lowest-rated comparisons (lowest index first on ties)."""
    rng = np.random.default_rng([cfg.seed, generation])
    worst = np.argsort(rating, kind="stable")[: cfg.replace]
    out = comparisons.copy()
    out[worst] = random_comparisons(rng, len(worst), cfg.window)
    return out


def initial_population(cfg: EvolveConfig) -> np.ndarray:
    if cfg.start == "brief":
        pop = brief_comparisons()
    elif cfg.start == "random":
        pop = random_comparisons(np.random.default_rng([cfg.seed, 2**31]), N_BITS, cfg.window)
    else:
        pop = load_comparisons(cfg.start)[0][:N_BITS]
    if np.abs(pop).max() > cfg.window:
        raise ConfigError(f"start comparisons reach {int(np.abs(pop).max())} px, beyond window={cfg.window}")
    return np.array(pop, dtype=np.int32)


# --- the resumable run ---------------------------------------------------------------------


def _save_state(out: Path, state: dict[str, Any]) -> None:
    tmp = out / (STATE + ".tmp")
    tmp.write_text(json.dumps(state))
    os.replace(tmp, out / STATE)  # a run killed mid-write keeps the previous state


def _load_state(path: Path) -> dict[str, Any]:
    """The state ``_save_state`` wrote, or a ConfigError naming the file (damaged, edited, another tool's)."""
    from tralign.errors import DataError
    from tralign.files import read_json

    hint = "move it away, or pass --no-resume to start over"
    try:
        state = read_json(path, what="evolution state")
    except DataError as err:
        raise ConfigError(f"{err}; {hint}") from None
    keys = ("config", "training_set", "next_generation", "population", "history", "best")
    if not isinstance(state, dict) or any(k not in state for k in keys):
        raise ConfigError(f"{path}: not a tralign evolve state; {hint}")
    problem = _state_problem(state)
    if problem:
        # with the same configuration and training set, an edited "next_generation": "3" or a population that
        # is not a table of numbers was a ValueError or TypeError traceback in the generation loop
        raise ConfigError(f"{path}: not a tralign evolve state ({problem}); {hint}")
    return state


def _state_problem(state: dict[str, Any]) -> str | None:
    """What in ``state`` (with every key :func:`_save_state` writes) has another JSON type than it writes."""
    from tralign.files import json_kind

    def integer(value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool)

    def whole(value: Any) -> bool:
        return integer(value) and value >= 0

    def table(value: Any) -> bool:  # a population: rows of integers (pixel offsets, of either sign), all of one length
        rows = value if isinstance(value, list) else None
        return (
            rows is not None
            and all(isinstance(r, list) and all(integer(v) for v in r) for r in rows)
            and len({len(r) for r in rows}) <= 1
        )

    if not whole(state["next_generation"]):
        return f"'next_generation' is {json_kind(state['next_generation'])}, not a generation number"
    if not table(state["population"]):
        return "'population' is not a table of comparisons"
    if not isinstance(state["history"], list) or not all(isinstance(row, dict) for row in state["history"]):
        return f"'history' is {json_kind(state['history'])}, not a list of generations"
    best = state["best"]
    if best is not None and not (
        isinstance(best, dict)
        and whole(best.get("generation"))
        and isinstance(best.get("fitness"), int | float)
        and table(best.get("population"))
    ):
        return f"'best' is {json_kind(best)}, not a generation with its fitness and population"
    return None


def evolve(
    cfg: EvolveConfig,
    out: str | Path,
    training: TrainingSet | None = None,
    command: str = "",
    progress: Callable[[int, int, dict[str, float]], None] | None = None,
    resume: bool = True,
    plot: bool = True,
    notify: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Evolve into ``out``; a state there from the same configuration is continued
    (more ``generations`` than before extend it). ``plot=False`` skips fitness.png. ``notify``
    is told each data problem that left a pair out, and whether the run resumes or starts afresh."""
    out = Path(out)
    if resume and not (out / STATE).is_file():
        refuse_to_replace(out, (COMPARISONS, "training.json", "fitness.csv", "fitness.png"), "comparisons")
    out.mkdir(parents=True, exist_ok=True)
    if cfg.replace < 1 or cfg.replace > N_BITS or cfg.generations < 0 or cfg.window < 1:
        raise ConfigError("need 1 <= replace <= 256, generations >= 0 and window >= 1")
    problems: list[str] = []
    ts = training if training is not None else training_set_from_datasets(cfg, problems)
    if notify is not None:
        for problem in problems:
            notify(f"data problem (left out of the training): {problem}")
    fingerprint = ts.fingerprint()
    same = {k: v for k, v in asdict(cfg).items() if k != "generations"}
    state_path = out / STATE
    if resume and state_path.is_file():
        state = _load_state(state_path)
        if state["config"] != json.loads(json.dumps(same)) or state["training_set"] != fingerprint:
            raise ConfigError(f"{state_path} was made with another configuration or training set; use a new --out or --no-resume")
        done = int(state["next_generation"]) - 1
        if done > cfg.generations:
            # Its best may be a later generation than asked for, whose population the state no longer holds: writing
            # it would record --generations G while shipping the best of more, unlike an uninterrupted run of G.
            raise ConfigError(
                f"{state_path} already holds generations 0 to {done}, more than --generations {cfg.generations}; "
                f"give --generations {done} or more to finish it, or use a new --out or --no-resume"
            )
        if notify is not None:
            notify(f"resuming from {state_path}: generations 0 to {state['next_generation'] - 1} already done")
    else:
        if notify is not None:
            notify(f"evolving from the start (a state goes to {state_path} after each generation)")
        population = initial_population(cfg).tolist()
        state = {
            "config": same,
            "training_set": fingerprint,
            "next_generation": 0,
            "population": population,
            "history": [],
            "best": None,
        }
    started = time.time()
    population = np.array(state["population"], dtype=np.int32)
    for generation in range(state["next_generation"], cfg.generations + 1):
        rating, stats = evaluate_population(ts, population, cfg)
        row = {"generation": generation, **stats}
        state["history"].append(row)
        if state["best"] is None or stats["fitness"] > state["best"]["fitness"]:
            state["best"] = {"generation": generation, "fitness": stats["fitness"], "population": population.tolist()}
        population = next_population(population, rating, cfg, generation)
        state.update(next_generation=generation + 1, population=population.tolist())
        _save_state(out, state)
        if progress:
            progress(generation, cfg.generations, stats)
    history = state["history"]
    best = state["best"]
    write_comparisons(out / COMPARISONS, np.array(best["population"]))
    _write_csv(out, history)
    if plot:
        _plot(out, history, best["generation"])
    info = {
        "command": command,
        "evolution": asdict(cfg),
        "trained_on": ts.source or "in-memory training set",
        "n_pairs": len(ts.pairs),
        "data_problems": problems,
        "n_images": len(ts.images),
        "best_generation": best["generation"],
        "best": next(h for h in history if h["generation"] == best["generation"]),
        "first": history[0],
        "generations_done": len(history) - 1,
        "seconds_this_run": round(time.time() - started, 1),
        "comparisons_sha256": hashlib.sha256((out / COMPARISONS).read_bytes()).hexdigest(),
    }
    (out / "training.json").write_text(json.dumps(info, indent=2))
    return info


def _write_csv(out: Path, history: list[dict[str, float]]) -> None:
    with open(out / "fitness.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)


def _plot(out: Path, history: list[dict[str, float]], best_generation: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gens = [h["generation"] for h in history]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3))
    panels = (
        ("fitness", "correct matches per pair"),
        ("correct_share", "share of matches correct"),
        ("train_fail_rate", "training failure rate (>35 px)"),
    )
    for ax, (key, title) in zip(axes, panels, strict=False):
        ax.plot(gens, [h[key] for h in history], marker=".", markersize=3)
        ax.axvline(best_generation, color="grey", linestyle=":", linewidth=1)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("generation")
    fig.tight_layout()
    fig.savefig(out / "fitness.png", dpi=80)
    plt.close(fig)
