"""What alignment errors would do to a robot that steers by them (a bearing-only VT&R model).

The model is deliberately small and its assumptions are explicit, so its numbers are a
comparison between methods, not a prediction for a particular robot:

* the robot repeats a taught path in steps of ``step_m`` metres; its state is the lateral
  offset ``y`` (m, positive to the left) and heading error ``phi`` (rad, positive to the
  left) relative to the path;
* the true image shift seen at a step is ``s = (phi + y / depth_m) * width_px / hfov_rad``
  px: turning left (or standing left of the path, for scenery at ``depth_m``) moves the
  scene right in the live image, i.e. a positive ``x_live - x_map``;
* the aligner reports ``s + e`` where ``e`` is its error at that place (from a run:
  ``estimate - gt``); with no estimate the robot keeps its heading (BearNav repeats the
  taught command);
* the heading is corrected by ``-gain * (s + e) * hfov_rad / width_px`` each step, as in
  BearNav's ``angular = taught + pixelTurnGain * estimate`` (its estimate is ``x_map - x_live``,
  the opposite of this shift), then the robot moves ``step_m``.

Krajník et al. (2010) show that this loop converges to the path when the estimate is
right; a burst of large errors turns the robot away and it can leave its corridor (the
thesis: "the robot gets lost after a few large errors in a row").
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tralign.errors import ConfigError

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True)
class SteeringModel:
    step_m: float = 0.5
    width_px: int = 1024
    hfov_deg: float = 70.0
    depth_m: float = 10.0
    gain: float = 0.5
    corridor_m: float = 1.0  # |y| above this: the robot has left the path ("lost")

    def __post_init__(self) -> None:
        check_steering_model(self)

    @property
    def rad_per_px(self) -> float:
        return math.radians(self.hfov_deg) / self.width_px


def check_steering_model(model: SteeringModel) -> None:
    """A ConfigError naming the setting unless it is a finite number in its range (a zero
    field of view or width divided by zero; a zero step reported no offsets at all)."""
    checks = (
        ("step_m", model.step_m > 0, "> 0"),
        ("width_px", model.width_px >= 1, ">= 1"),
        ("hfov_deg", 0 < model.hfov_deg <= 360, "> 0 and <= 360"),
        ("depth_m", model.depth_m > 0, "> 0"),
        # a share of the measured error corrected per step: above 2 each correction overshoots by
        # more than the error, so even right estimates diverge (a gain of 1e308 ended in a
        # ValueError from math.sin of an infinite heading)
        ("gain", 0 <= model.gain <= 2, ">= 0 and <= 2"),
        ("corridor_m", model.corridor_m > 0, "> 0"),
    )
    for name, in_range, wanted in checks:
        value = getattr(model, name)
        if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(value) or not in_range:
            raise ConfigError(f"steering model setting {name} must be a finite number {wanted}, not {value!r}")


@dataclass
class Trajectory:
    lateral_m: np.ndarray  # offset after each step
    heading_rad: np.ndarray
    lost_at: int | None  # first step outside the corridor, or None

    @property
    def max_abs_offset_m(self) -> float:
        return float(np.max(np.abs(self.lateral_m))) if len(self.lateral_m) else 0.0


def simulate(errors_px: np.ndarray, model: SteeringModel = SteeringModel(), y0: float = 0.0, phi0: float = 0.0) -> Trajectory:
    """Repeat a path whose k-th alignment has error ``errors_px[k]`` (NaN: no estimate)."""
    y, phi = y0, phi0
    ys, phis, lost_at = [], [], None
    for k, error in enumerate(np.asarray(errors_px, dtype=float)):
        true_shift = (phi + y / model.depth_m) / model.rad_per_px
        if not math.isnan(error):
            phi -= model.gain * (true_shift + error) * model.rad_per_px
        y += model.step_m * math.sin(phi)
        ys.append(y)
        phis.append(phi)
        if lost_at is None and abs(y) > model.corridor_m:
            lost_at = k
    return Trajectory(np.array(ys), np.array(phis), lost_at)


def renditions(results: pd.DataFrame) -> pd.Series:
    """Which rendition of the places each row is: ``clean`` for the real images, else the
    synthetic condition and severity (``night(synthetic, s=0.6)``), as the robustness summary
    reads them. One ``--condition`` run holds a clean and a synthetic pair of every place under
    the same sequence: they are two traversals, not one of twice the places."""
    import pandas as pd

    from tralign.evaluation.robustness import CLEAN, cell_label, with_cells

    if "condition" not in results.columns:
        return pd.Series(CLEAN, index=results.index, dtype=object)
    labelled = with_cells(results.assign(**{c: results.get(c, "") for c in ("pair_id", "tags")}))
    return pd.Series(
        [
            CLEAN if name == CLEAN else cell_label(name, severity)
            for name, severity in zip(labelled["cell_condition"], labelled["cell_severity"], strict=True)
        ],
        index=results.index,
        dtype=object,
    )


def simulate_run(results: pd.DataFrame, model: SteeringModel = SteeringModel()) -> pd.DataFrame:
    """One simulated repeat per (dataset, method, rendition, sequence), places in ``position`` order.

    Returns a frame with the maximum lateral offset, whether and where the robot left its
    corridor, the number of steps and of those without an estimate (``held_steps``: the
    heading was kept), per traversal (``condition``: :func:`renditions`).
    """
    import pandas as pd

    rows = []
    scored = results[(results["status"] != "error") & results["gt"].notna()]
    scored = scored.assign(rendition=renditions(scored))
    keys = ["dataset", "method", "rendition", "sequence"]
    for (dataset, method, rendition, sequence), frame in scored.groupby(keys, sort=True):
        frame = frame.sort_values("position", kind="stable")
        errors = (frame["estimate"].astype(float) - frame["gt"].astype(float)).to_numpy()
        traj = simulate(errors, model)
        rows.append(
            {
                "dataset": dataset,
                "method": method,
                "condition": rendition,
                "sequence": sequence,
                "steps": len(errors),
                "held_steps": int(np.isnan(errors).sum()),  # no estimate: the heading was kept
                "max_offset_m": traj.max_abs_offset_m,
                "lost": traj.lost_at is not None,
                "lost_at_position": None if traj.lost_at is None else frame["position"].iloc[traj.lost_at],
            }
        )
    columns = ["dataset", "method", "condition", "sequence", "steps", "held_steps", "max_offset_m", "lost", "lost_at_position"]
    return pd.DataFrame(rows, columns=columns)
