"""BearNav's repeat controller: steer by the image shift, drive at the taught speed.

BearNav (stroll_bearnav) repeats a taught path by replaying the taught commands and adding a
heading correction proportional to the horizontal offset between the map image of the current
place and the live image::

    angular = taught_angular + pixelTurnGain * bearnav_estimate     (pixelTurnGain ~ 0.001 rad/s per px)

BearNav's estimate is the mean ``x_map - x_live`` of its inlier matches; tralign's shift is
``x_live - x_map``, the opposite sign. The sign follows from the camera: when the robot has
turned left of the taught heading (counter-clockwise, positive ROS ``angular.z``), the scene
moves right in the live image, so tralign's shift is positive and the robot must turn right
(negative angular) to correct. Hence, in tralign's terms::

    angular = taught_angular - pixel_turn_gain * shift

``forward`` is the taught speed at the current distance. "No estimate" (and, with
``min_confidence``, an estimate whose confidence is below it) keeps the taught command, as
BearNav does when it has too few matches.
"""

from __future__ import annotations

import bisect
import math
import numbers
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from tralign.api import Map, PreparedMap, StreamingAligner, views_method
from tralign.errors import ConfigError, DataError
from tralign.types import Estimate, finite_estimate

#: a taught command beyond these is no robot's (360 km/h, 16 turns a second): a corrupt profile
#: file, refused before a robot is sent it (a sanity bound, not a tuned value)
MAX_TAUGHT_FORWARD = 100.0  # m/s
MAX_TAUGHT_ANGULAR = 100.0  # rad/s


class TaughtProfile:
    """The taught commands over distance: from each row's distance on, ``(forward, angular)``.

    Rows are ``distance (m), forward (m/s), angular (rad/s)`` as in BearNav's path profile
    (``<prefix>.yaml``'s ``Path`` node, whose 4th column, the flipper, is ignored here).
    """

    def __init__(self, rows: np.ndarray, path: str | Path | None = None):
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] < 3 or len(rows) == 0:
            raise DataError(f"a taught profile needs rows of (distance, forward, angular), not shape {rows.shape}", path=path)
        # A NaN or inf here would go out as the robot's command (forward NaN m/s) at every
        # distance its row covers; a NaN distance would sort anywhere and pick the wrong row.
        bad = np.flatnonzero(~np.isfinite(rows[:, :3]).all(axis=1))
        if bad.size:
            row = rows[bad[0], :3]
            raise DataError(
                f"taught profile row {bad[0] + 1} (distance, forward, angular) = {tuple(float(v) for v in row)} "
                f"is not finite ({bad.size} such row(s)): a robot would be sent it",
                path=path,
            )
        order = np.argsort(rows[:, 0], kind="stable")
        self.rows = rows[order, :3]
        self._distances = list(self.rows[:, 0])

    @classmethod
    def constant(cls, forward: float, angular: float = 0.0) -> TaughtProfile:
        return cls(np.array([[0.0, forward, angular]]))

    @classmethod
    def from_bearnav(cls, path: str | Path) -> TaughtProfile:
        """The profile of a BearNav ``<prefix>.yaml``; a command no ground robot was taught with is
        a DataError naming the row (finite is not enough: ``1e308`` m/s was sent as the robot's speed,
        and OpenCV reads an integer past int64 as 9.2e18 without a word)."""
        from tralign.datasets.bearnav import read_path_profile

        profile = cls(read_path_profile(path), path=path)
        limits = np.array([MAX_TAUGHT_FORWARD, MAX_TAUGHT_ANGULAR])
        bad = np.flatnonzero((np.abs(profile.rows[:, 1:3]) > limits).any(axis=1))
        if bad.size:
            row = profile.rows[bad[0]]
            raise DataError(
                f"taught profile: (forward, angular) = ({row[1]:g} m/s, {row[2]:g} rad/s) at {row[0]:g} m is beyond "
                f"{MAX_TAUGHT_FORWARD:g} m/s or {MAX_TAUGHT_ANGULAR:g} rad/s ({bad.size} such row(s)): not a taught path",
                path=path,
            )
        return profile

    def at(self, distance: float) -> tuple[float, float]:
        i = max(0, bisect.bisect_right(self._distances, distance) - 1)
        return float(self.rows[i, 1]), float(self.rows[i, 2])


class Command(NamedTuple):
    forward: float  # m/s
    angular: float  # rad/s, positive = turn left (counter-clockwise), as ROS's angular.z
    estimate: Estimate


#: rad/s per px: the largest pixel_turn_gain taken (one pixel of shift turns the robot 1 rad/s)
MAX_PIXEL_TURN_GAIN = 1.0


@dataclass(frozen=True)
class ControllerConfig:
    pixel_turn_gain: float = 0.001  # rad/s per px of shift (BearNav's pixelTurnGain)
    max_correction: float | None = None  # rad/s: clamp of the correction term (None: none)
    min_confidence: float | None = None  # estimates below it are ignored (methods without confidence: not applied)

    def __post_init__(self) -> None:
        # Checked here, as a robot would otherwise be sent what they make: a NaN gain a NaN
        # angular; a negative clamp (np.clip with min > max) a constant -|clamp| turn whatever
        # the shift; a NaN min_confidence ignores every estimate.
        def finite(value: Any) -> bool:
            return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)

        # Bounded as well: a finite gain of 1e308 sent angular = -inf for a 10 px shift. At the
        # bound one pixel turns the robot by 1 rad/s, a thousand times BearNav's gain.
        if not finite(self.pixel_turn_gain) or abs(self.pixel_turn_gain) > MAX_PIXEL_TURN_GAIN:
            raise ConfigError(
                f"pixel_turn_gain must be a finite number of rad/s per px from -{MAX_PIXEL_TURN_GAIN:g} to "
                f"{MAX_PIXEL_TURN_GAIN:g} (BearNav's is 0.001), not {self.pixel_turn_gain!r}"
            )
        if self.max_correction is not None and not (finite(self.max_correction) and self.max_correction > 0):
            raise ConfigError(f"max_correction must be a finite number of rad/s > 0 (or none), not {self.max_correction!r}")
        if self.min_confidence is not None and not finite(self.min_confidence):
            raise ConfigError(f"min_confidence must be a finite number (or none), not {self.min_confidence!r}")


class RepeatController:
    """``step(live_image, distance)`` -> ``(forward, angular, estimate)`` along a taught map.

    The map image used is the map place nearest to ``distance`` (odometry, metres); its
    per-image work is done once and kept, so a frame costs the live image's preparation and one
    comparison.
    """

    def __init__(
        self,
        aligner: StreamingAligner,
        map_: Map,
        profile: TaughtProfile,
        config: ControllerConfig = ControllerConfig(),
        recorder: Any = None,
    ):
        self.aligner = aligner
        self.map = map_
        self.profile = profile
        self.config = config
        # a tralign.nav.experiences.ExperienceRecorder: the frames that steer are kept as an experience
        self.recorder = recorder
        self._prepared: dict[int, PreparedMap] = {}

    def prepared_place(self, index: int) -> PreparedMap:
        """Map place ``index`` after the method's per-image work (done on first use, then kept).

        A method that takes several views (``multi:inner=...,k=K``) gets the place's
        experiences and its neighbours within +-K as well (:meth:`tralign.api.StreamingAligner.prepare_place`).
        """
        if index not in self._prepared:
            multi = views_method(self.aligner.method)
            k = 0 if multi is None else int(multi.k)
            self._prepared[index] = self.aligner.prepare_place(self.map.neighbourhood(index, k))
        return self._prepared[index]

    def _use_place(self, distance: float) -> int:
        place = self.map.at(distance)
        self.aligner.use_map(self.prepared_place(place.index))
        return place.index

    def _timed_align(self, live_image: np.ndarray) -> tuple[Estimate, float, float]:
        """The estimate, wall-clock ms and this thread's CPU ms (the cost without waiting for a core)."""
        start, start_cpu = time.perf_counter(), time.thread_time()
        estimate = self.aligner.align(live_image)
        return estimate, (time.perf_counter() - start) * 1000, (time.thread_time() - start_cpu) * 1000

    def step(self, live_image: np.ndarray, distance: float) -> Command:
        index = self._use_place(distance)
        # Timed: the live frame's work only; a new map place's preparation is left out (a robot
        # prepares the next place ahead of time).
        estimate, latency_ms, cpu_ms = self._timed_align(live_image)
        estimate.info.update(map_place=index, latency_ms=latency_ms, cpu_ms=cpu_ms)
        command = self.command(estimate, distance)
        if self.recorder is not None and self.usable(command.estimate):
            self.recorder.observe(live_image, distance, command.estimate)
        return command

    def usable(self, estimate: Estimate) -> bool:
        """Whether the estimate steers the robot: found, and confident enough when asked.

        A method that reports no confidence cannot abstain: its estimates are used, and
        ``estimate.info["abstain"]`` says ``"no confidence"`` so that results can tell.
        """
        if not estimate.found:
            return False
        threshold = self.config.min_confidence
        if threshold is None:
            return True
        if estimate.confidence is None:
            estimate.info["abstain"] = "no confidence"
            return True
        return estimate.confidence >= threshold

    def command(self, estimate: Estimate, distance: float) -> Command:
        """The control law alone (see the module docstring for the sign). A NaN or infinite shift is
        "no estimate" (``Command.estimate`` says so): it turned the robot by a NaN command."""
        estimate = finite_estimate(estimate)
        forward, angular = self.profile.at(distance)
        # usable() means found, i.e. a shift: the second test never fails (mypy cannot see the first)
        steered = self.usable(estimate) and estimate.shift is not None
        # whether the shift turned the robot: a frame below min_confidence has an estimate but kept the taught command
        estimate.info["steered"] = steered
        if steered and estimate.shift is not None:
            correction = -self.config.pixel_turn_gain * float(estimate.shift)
            if self.config.max_correction is not None:
                correction = float(np.clip(correction, -self.config.max_correction, self.config.max_correction))
            angular += correction
        return Command(forward, angular, estimate)
