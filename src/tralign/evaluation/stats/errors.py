"""Which pairs count, their errors and their failures: what every statistic of a run is made of.

All errors are absolute errors ``e = |estimate - gt|`` in px, where estimates and ground
truth are shifts ``x_live - x_map`` (tralign's sign convention). A pair with no estimate is a
*failure*: it counts against every failure rate and threshold curve, but has no error.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tralign.evaluation.metrics import DEFAULT_THRESHOLD


def scored(results: pd.DataFrame) -> pd.DataFrame:
    """Attempted pairs with ground truth: input errors are not attempts (as in ``metrics``)."""
    return results[(results["status"] != "error") & results["gt"].notna()]


def errors_of(frame: pd.DataFrame) -> np.ndarray:
    """Absolute errors of the pairs with an estimate (failures by no-estimate are excluded)."""
    ok = frame[(frame["status"] == "ok") & frame["abs_error"].notna()]
    errors: np.ndarray = ok["abs_error"].astype(float).to_numpy()
    return errors


def failures(frame: pd.DataFrame, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """Boolean per row: no estimate, or ``e > threshold`` (the ``metrics`` definition)."""
    err = frame["abs_error"].astype(float).to_numpy()
    has = (frame["status"] == "ok").to_numpy() & ~np.isnan(err)
    failed: np.ndarray = ~has | (np.where(has, err, 0.0) > threshold)
    return failed
