"""Keep a finished repeat as a new experience of the map (issue 22).

:class:`ExperienceRecorder` watches a repeat and keeps, for each map place, the frame taken
nearest to it whose estimate steered the robot, with that estimate. When the repeat ends it
adds them to the map (:meth:`tralign.Map.add_experience`) under one label and saves them in
the map folder, so that the next repeat (``multi:inner=...``) aligns with them too.

The offset of each experience is the shift tralign estimated for that frame, ``x_frame -
x_taught`` (with a ``multi`` method, the estimate chained to the taught image): never ground
truth, which a robot does not have. A frame without an estimate, below ``min_confidence``, or
with a shift of the image's width or more (no column in common with the taught image) is not
kept; a place no frame steered by gets no experience.

Hooks: :meth:`ExperienceRecorder.observe` takes what :meth:`RepeatController.step` had
(``RepeatController(..., recorder=r)`` calls it); :meth:`on_frame` and :meth:`on_finished` are
the repeat node's ``frame_hooks`` and ``finished_hooks`` (``tralign ros2 repeat -p
record_experience:=true``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tralign.api import Map
from tralign.datasets.experiences import check_label, no_overlap, now_label
from tralign.errors import DataError
from tralign.types import Estimate


@dataclass
class _Kept:
    gap_m: float  # |frame distance - place distance|
    image: np.ndarray
    estimate: Estimate


class ExperienceRecorder:
    """One repeat's frames, one per map place, to add to ``map_`` as experience ``label``."""

    def __init__(
        self,
        map_: Map,
        label: str | None = None,
        method: str = "",
        min_confidence: float | None = None,
        folder: str | Path | None = None,
        save: bool = True,
    ):
        self.map = map_
        self.label = check_label(label or now_label())
        # Refused now, before the repeat: at commit, add_experience would refuse the label at
        # its first place and the whole repeat's experience would be lost at the end.
        taken = [p.index for p in map_.places if any(e.label == self.label for e in p.experiences)]
        if taken:
            raise DataError(
                f"the map already has experience {self.label!r} (at {len(taken)} place(s), first {taken[0]}): "
                "choose another label (ros2 repeat: -p experience_label:=NAME)"
            )
        self.method = method
        self.min_confidence = min_confidence
        self.folder = folder
        self.save = save
        self.kept: dict[int, _Kept] = {}
        self.added = 0
        self.saved_to: Path | None = None
        self._committed = False

    def observe(self, image: np.ndarray | None, distance: float, estimate: Estimate) -> bool:
        """Consider one frame (taken at ``distance`` m); True when it is now its place's best."""
        if image is None or not estimate.found or self._committed:
            return False
        if self.min_confidence is not None and (estimate.confidence is None or not estimate.confidence >= self.min_confidence):
            return False
        if estimate.shift is None or no_overlap(float(estimate.shift), np.shape(image)[1]):
            # an estimate of no column in common with the taught image: add_experience refuses it, and at
            # commit that refusal lost the experiences of every place after this one
            return False
        place = self.map.at(distance)
        gap = abs(distance - place.distance)
        best = self.kept.get(place.index)
        if best is not None and best.gap_m <= gap:
            return False
        self.kept[place.index] = _Kept(gap, np.array(image, copy=True), estimate)
        return True

    def on_frame(self, image: np.ndarray | None, record: Any, command: Any) -> None:
        """The repeat node's frame hook: a frame that steered the robot (``record.used``)."""
        if record.used:
            self.observe(image, record.distance_m, command.estimate)

    def on_finished(self, report: Any = None) -> None:
        """The repeat node's finished hook."""
        self.commit()

    def commit(self) -> int:
        """Add the kept frames to the map (once) and save them; how many were added."""
        if self._committed:
            return self.added
        self._committed = True
        for index in sorted(self.kept):
            kept = self.kept[index]
            self.map.add_experience(index, kept.image, kept.estimate.shift, self.label, kept.estimate.confidence, self.method)
            self.added += 1
        if self.save and self.added and (self.folder is not None or self.map.folder is not None):
            self.saved_to = self.map.save_experiences(self.folder)
        return self.added


__all__ = ["ExperienceRecorder"]
