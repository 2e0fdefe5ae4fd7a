"""What a method's confidence is worth: risk-coverage, AURC, calibration (ECE).

A method reports ``Estimate.confidence`` in ``[0, 1]`` (its meaning is documented per method,
see ``docs/fusion-confidence.md``). An evaluation turns it into two questions:

* **risk-coverage**: if the least confident pairs were dropped (the robot keeps its heading
  there), how often would the kept pairs fail? Pairs are sorted by confidence, most
  confident first; a pair without an estimate (or without a confidence) counts as a failure
  *and* as the least confident. ``risk[k]`` is the failure rate among the ``k + 1`` most
  confident pairs, ``coverage[k] = (k + 1) / n``. Equal confidences are one block: the
  curve is only evaluated where a block ends, so the order inside a tie cannot matter.
* **AURC**: the mean of ``risk`` over the ``n`` coverages ``1/n .. 1`` (ties use the
  block-end risk for every member of the block), lower is better; a perfect ranking of
  ``f`` failures among ``n`` pairs still has an AURC > 0.
* **fail_at_90**: the risk at the smallest block end with coverage >= 90 %.
* **calibration**: ``confidence`` vs the probability that ``|error| <= threshold``:
  a reliability diagram (equal-width bins) and the expected calibration error
  ``ECE = sum_b n_b / n * |accuracy_b - mean confidence_b|`` over the scored pairs, a pair
  without an estimate at confidence 0 and incorrect (it claims nothing and is counted as the
  failure it is: it adds no gap). A group where the method has no estimate at all has no ECE
  (NaN, shown "–"): there is no confidence to calibrate, and the 0 the formula gives would read
  as perfectly calibrated. Its AURC and fail_at_90 are 1: those measure failures, and every
  pair failed. An isotonic (monotone) map fitted on one data set and applied to another makes
  confidences comparable probabilities.

Most methods' confidence is ``tralign.methods.peaks.peak_distinctness``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tralign.errors import ConfigError, DataError

# --- risk-coverage ------------------------------------------------------------------------


@dataclass
class RiskCoverage:
    coverage: np.ndarray  # at each block end, ascending
    risk: np.ndarray  # failure rate among the kept pairs there
    thresholds: np.ndarray  # the confidence of the block (keep pairs with confidence >= it)
    aurc: float
    fail_at_90: float
    n: int


def _outcomes(frame: pd.DataFrame, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """``(confidence, failed)`` of the scored pairs of one run frame; missing -> -inf, failed."""
    scored = frame[(frame["status"] != "error") & frame["gt"].notna()]
    ok = (scored["status"] == "ok").to_numpy()
    err = pd.to_numeric(scored["abs_error"], errors="coerce").to_numpy(dtype=np.float64)
    conf_col = scored["confidence"] if "confidence" in scored else pd.Series(np.nan, index=scored.index)
    conf = pd.to_numeric(conf_col, errors="coerce").to_numpy(dtype=np.float64)
    failed = ~ok | ~(err <= threshold)
    conf = np.where(ok & np.isfinite(conf), conf, -np.inf)
    return conf, failed


def risk_coverage(confidence: np.ndarray, failed: np.ndarray) -> RiskCoverage:
    """The risk-coverage curve of pairs with ``confidence`` (-inf/NaN: no estimate) and outcome ``failed``."""
    conf = np.asarray(confidence, dtype=np.float64)
    failed = np.asarray(failed, dtype=bool)
    if conf.shape != failed.shape:
        raise ConfigError(f"confidence has shape {conf.shape}, failures {failed.shape}")
    n = len(conf)
    if n == 0:
        empty = np.zeros(0)
        return RiskCoverage(empty, empty, empty, float("nan"), float("nan"), 0)
    conf = np.where(np.isfinite(conf), conf, -np.inf)
    order = np.argsort(-conf, kind="stable")
    conf, failed = conf[order], failed[order]
    cum_fail = np.cumsum(failed)
    # a block of equal confidences ends where the next confidence differs
    ends = np.flatnonzero(np.append(conf[1:] != conf[:-1], True))
    kept = ends + 1
    risk = cum_fail[ends] / kept
    coverage = kept / n
    block_sizes = np.diff(np.concatenate([[0], kept]))
    aurc = float(np.sum(risk * block_sizes) / n)
    at_90 = int(np.searchsorted(coverage, 0.9 - 1e-12))
    return RiskCoverage(coverage, risk, conf[ends], aurc, float(risk[at_90]), n)


def run_risk_coverage(frame: pd.DataFrame, threshold: float) -> RiskCoverage:
    conf, failed = _outcomes(frame, threshold)
    return risk_coverage(conf, failed)


def reports_confidence(frame: pd.DataFrame) -> bool:
    """Whether a method's rows carry a confidence anywhere (an abstaining method's "no estimate" rows
    keep the confidence it abstained at)."""
    return "confidence" in frame and bool(pd.to_numeric(frame["confidence"], errors="coerce").notna().any())


def confidence_columns(
    frame: pd.DataFrame, threshold: float, calibration: Calibration | None = None, reports: bool | None = None
) -> dict[str, Any]:
    """The summary's ``aurc``, ``fail_at_90`` and ``ece`` for one group of a run (None when undefined:
    no scored pair, or a method that reports no confidence). ``reports``: whether the method reports
    one (:func:`reports_confidence` of all its rows; default: of ``frame``'s). A group where such a
    method has no estimate at all has the worst AURC and fail_at_90 (1), not none: its pairs are
    failures like any other's; its ECE is None (see the module docstring: nothing to calibrate)."""
    conf, failed = _outcomes(frame, threshold)
    if reports is None:
        reports = reports_confidence(frame)
    if not reports or len(conf) == 0:
        return {"aurc": None, "fail_at_90": None, "ece": None}
    if calibration is not None:
        conf = np.where(np.isfinite(conf), calibration.apply(conf), -np.inf)
    rc = risk_coverage(conf, failed)
    ece = expected_calibration_error(conf, ~failed)
    return {"aurc": rc.aurc, "fail_at_90": rc.fail_at_90, "ece": ece if math.isfinite(ece) else None}


# --- calibration --------------------------------------------------------------------------


@dataclass
class ReliabilityBins:
    edges: np.ndarray
    mean_confidence: np.ndarray  # NaN for empty bins
    accuracy: np.ndarray
    counts: np.ndarray
    estimated: int | None = None  # pairs with a confidence (an estimate); None: not known, as many as counted

    @property
    def ece(self) -> float:
        """Expected calibration error: the count-weighted mean |accuracy - confidence| over the bins;
        NaN without any pair, or without any estimate (only no-estimate pairs at confidence 0: nothing
        to calibrate, and 0 would read as perfectly calibrated)."""
        n = self.counts.sum()
        if n == 0 or self.estimated == 0:
            return float("nan")
        full = self.counts > 0
        return float(np.sum(self.counts[full] * np.abs(self.accuracy[full] - self.mean_confidence[full])) / n)


def reliability_bins(confidence: np.ndarray, correct: np.ndarray, n_bins: int = 10) -> ReliabilityBins:
    """Equal-width confidence bins on [0, 1]; a missing estimate (-inf/NaN) counts as confidence 0."""
    if n_bins < 1:
        raise ConfigError("n_bins must be >= 1")
    conf = np.asarray(confidence, dtype=np.float64)
    estimated = int(np.isfinite(conf).sum())
    conf = np.clip(np.where(np.isfinite(conf), conf, 0.0), 0.0, 1.0)
    correct = np.asarray(correct, dtype=np.float64)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, conf, side="right") - 1, 0, n_bins - 1)
    counts = np.bincount(idx, minlength=n_bins)
    with np.errstate(invalid="ignore"):
        mean_conf = np.bincount(idx, weights=conf, minlength=n_bins) / counts
        accuracy = np.bincount(idx, weights=correct, minlength=n_bins) / counts
    return ReliabilityBins(edges, mean_conf, accuracy, counts, estimated)


def expected_calibration_error(confidence: np.ndarray, correct: np.ndarray, n_bins: int = 10) -> float:
    return reliability_bins(confidence, correct, n_bins).ece


@dataclass
class Calibration:
    """A monotone map confidence -> P(|error| <= threshold), fitted by isotonic regression.

    Stored as the fitted step points ``(x, y)``; ``apply`` interpolates linearly between
    them and holds the end values outside.
    """

    method: str
    threshold: float
    x: np.ndarray
    y: np.ndarray
    fitted_on: str = ""
    n: int = 0

    def apply(self, confidence: np.ndarray) -> np.ndarray:
        conf = np.asarray(confidence, dtype=np.float64)
        out = np.interp(np.where(np.isfinite(conf), conf, 0.0), self.x, self.y)
        return np.where(np.isfinite(conf), out, conf)

    def to_json(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "threshold": self.threshold,
            "fitted_on": self.fitted_on,
            "n": self.n,
            "x": [float(v) for v in self.x],
            "y": [float(v) for v in self.y],
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        from tralign.files import read_json

        path = Path(path)
        # through read_json: a FIFO, /dev/zero or a file nested 100,000 levels deep is an
        # error naming the file (were a hang, a MemoryError and a RecursionError traceback)
        data: Any = read_json(path, what="calibration file")
        problem = _calibration_shape_problem(data)
        if problem:
            # a list, a number or a mapping of other keys was "not a calibration file (TypeError: list
            # indices must be integers...)", and a threshold "35" or x ["0.1"] was converted silently
            raise DataError(
                f"not a calibration file: {problem} (tralign calibrate writes an object with method, threshold, x and y)",
                path=path,
            )
        x, y = np.asarray(data["x"], float), np.asarray(data["y"], float)
        cal = cls(data["method"], float(data["threshold"]), x, y, data.get("fitted_on", ""), data.get("n", 0))
        if x.ndim != 1 or y.ndim != 1 or len(x) == 0 or len(x) != len(y) or np.any(np.diff(x) < 0):
            raise DataError("calibration points must be non-empty lists of numbers, of equal length, with ascending x", path=path)
        # what isotonic_fit writes: NaN slipped through the ascending check, and a "probability"
        # of 5 or -3 gave a silently wrong ECE
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all((y >= 0) & (y <= 1))):
            raise DataError("calibration points must be finite, with every y a probability in [0, 1]", path=path)
        if not math.isfinite(cal.threshold) or cal.threshold <= 0:
            raise DataError(f"calibration threshold {cal.threshold!r} is not a positive number of pixels", path=path)
        return cal


def _calibration_shape_problem(data: Any) -> str | None:
    """What makes ``data`` (a parsed JSON file) other than what :meth:`Calibration.to_json`
    writes, in words; None when it has that shape (its values are checked by :meth:`Calibration.load`)."""
    from tralign.files import is_json_number, json_kind

    if not isinstance(data, dict):
        return f"it holds {json_kind(data)}, not an object"
    missing = [key for key in ("method", "threshold", "x", "y") if key not in data]
    if missing:
        return f"no {', '.join(repr(k) for k in missing)}"
    if not isinstance(data["method"], str) or not data["method"].strip():
        return f"'method' is {json_kind(data['method']) if data['method'] != '' else 'empty'}, not a method's name"
    if not is_json_number(data["threshold"]):
        return f"'threshold' is {json_kind(data['threshold'])}, not a number of pixels"
    for key in ("x", "y"):
        value = data[key]
        if not isinstance(value, list):
            return f"{key!r} is {json_kind(value)}, not a list of numbers"
        wrong = [v for v in value if not is_json_number(v)]
        if wrong:
            return f"{key!r} holds {json_kind(wrong[0])}, where calibration points are lists of numbers"
    if not isinstance(data.get("fitted_on", ""), str):
        return f"'fitted_on' is {json_kind(data['fitted_on'])}, not text"
    n = data.get("n", 0)
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        return f"'n' is {n!r}, not a count of pairs" if is_json_number(n) else f"'n' is {json_kind(n)}, not a count of pairs"
    return None


def isotonic_fit(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pool-adjacent-violators: the non-decreasing step function closest to ``y`` (least squares).

    Returns one ``(x, y)`` point per distinct ``x`` (each pooled block keeps its points), so
    ``np.interp`` between them gives a monotone map.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    x, y = x[order], y[order]
    ux, start = np.unique(x, return_index=True)
    sums = np.add.reduceat(y, start)
    counts = np.diff(np.append(start, len(x))).astype(np.float64)
    # blocks: value, weight, how many distinct x they cover
    values: list[float] = []
    weights: list[float] = []
    sizes: list[int] = []
    for s, c in zip(sums, counts, strict=False):
        values.append(s / c)
        weights.append(c)
        sizes.append(1)
        while len(values) > 1 and values[-2] > values[-1]:
            w = weights[-2] + weights[-1]
            v = (values[-2] * weights[-2] + values[-1] * weights[-1]) / w
            size = sizes[-2] + sizes[-1]
            del values[-1], weights[-1], sizes[-1]
            values[-1], weights[-1], sizes[-1] = v, w, size
    fitted = np.repeat(values, sizes)
    return ux, fitted


def fit_calibration(frame: pd.DataFrame, method: str, threshold: float, fitted_on: str = "") -> Calibration:
    """Isotonic map of ``method``'s confidence to P(|error| <= threshold) on one run frame."""
    sub = frame[frame["method"] == method]
    if sub.empty:
        known = ", ".join(sorted(frame["method"].unique()))
        raise ConfigError(f"method {method!r} not in this run; known: {known}")
    conf, failed = _outcomes(sub, threshold)
    conf = np.where(np.isfinite(conf), conf, 0.0)
    if len(conf) < 2:
        raise ConfigError(f"{method}: {len(conf)} scored pairs, too few to calibrate")
    x, y = isotonic_fit(conf, (~failed).astype(np.float64))
    return Calibration(method, threshold, x, y, fitted_on=fitted_on, n=len(conf))


def calibration_table(
    frame: pd.DataFrame, threshold: float, calibration: Calibration | None = None, n_bins: int = 10
) -> ReliabilityBins:
    conf, failed = _outcomes(frame, threshold)
    if calibration is not None:
        conf = np.where(np.isfinite(conf), calibration.apply(conf), -np.inf)
    return reliability_bins(conf, ~failed, n_bins)


def add_confidence_columns(
    summary: pd.DataFrame,
    results: pd.DataFrame,
    by: str | None,
    threshold: float,
    calibrations: dict[str, Calibration] | None = None,
) -> pd.DataFrame:
    """``summary`` (from ``metrics.summarize``) with ``aurc``, ``fail_at_90`` and ``ece`` per row.

    ``calibrations`` maps a method to the calibration applied to its confidence first.
    """
    from tralign.evaluation.metrics import iter_groups, overall_rows

    # the overall group is keyed apart: a condition may be called "all" too, and its values
    # replaced the overall row's
    overall_key = "\x00all"
    values: dict[tuple[str, str, str], dict[str, Any]] = {}
    for (dataset, method), frame in results.groupby(["dataset", "method"], sort=False):
        cal = (calibrations or {}).get(str(method))
        # decided over the method's rows: a condition where it has no estimate at all (no confidence
        # either) was left without an AURC, as if it did not report one, instead of AURC 100 %
        reports = reports_confidence(frame)
        for k, (group, sub) in enumerate(iter_groups(frame, by)):
            key = (str(dataset), str(method), overall_key if k == 0 else str(group))
            values[key] = confidence_columns(sub, threshold, cal, reports)
    out = summary.copy()
    groups = [overall_key if o else str(g) for o, g in zip(overall_rows(out), out["group"], strict=True)]
    for column in ("aurc", "fail_at_90", "ece"):
        out[column] = [
            values.get((str(d), str(m), g), {}).get(column) for d, m, g in zip(out["dataset"], out["method"], groups, strict=True)
        ]
    return out
