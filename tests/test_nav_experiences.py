"""A finished repeat kept as an experience: by the controller, by the repeat node's hooks, then used."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

import tralign
from conftest import shifted_pair
from tralign.api import Map
from tralign.errors import DataError
from tralign.nav.controller import RepeatController, TaughtProfile
from tralign.nav.experiences import ExperienceRecorder
from tralign.types import Estimate


def _map_folder(tmp_path: Path, texture: np.ndarray) -> tuple[Path, list[np.ndarray]]:
    """Two places of different scenes, one metre apart."""
    root = tmp_path / "map"
    (root / "season_00").mkdir(parents=True)
    bases = [texture, np.ascontiguousarray(texture[::-1])]
    for i, base in enumerate(bases):
        cv2.imwrite(str(root / "season_00" / f"{i:09d}.png"), shifted_pair(0, base=base)[0])
    return root, bases


@pytest.mark.parametrize("turn", [-28, 33])
def test_a_repeat_becomes_an_experience_with_its_own_estimates(tmp_path: Path, texture: np.ndarray, turn: int) -> None:
    folder, bases = _map_folder(tmp_path, texture)
    map_ = Map.from_folder(folder)
    recorder = ExperienceRecorder(map_, label="repeat-1", method="grief-star-brief")
    controller = RepeatController(tralign.load_method("grief-star-brief"), map_, TaughtProfile.constant(0.3), recorder=recorder)
    # frames at 0.0, 0.3 (place 0) and 0.9, 1.2 m (place 1); the nearest to each place is kept
    frames = {0.0: (0, turn), 0.3: (0, turn + 9), 0.9: (1, -turn), 1.2: (1, 5)}
    for distance, (place, shift) in frames.items():
        controller.step(shifted_pair(shift, base=bases[place])[1], distance)
    assert recorder.commit() == 2 and recorder.commit() == 2  # once
    assert recorder.saved_to == folder / "experiences" / "experiences.csv"

    again = Map.from_folder(folder)
    exps = [p.experiences for p in again.places]
    assert [len(e) for e in exps] == [1, 1] and exps[0][0].label == "repeat-1"
    # the offsets are what the controller estimated for the kept frames (0.0 m and 0.9 m)
    assert exps[0][0].offset == pytest.approx(turn, abs=1.5) and exps[1][0].offset == pytest.approx(-turn, abs=1.5)
    assert exps[0][0].method == "grief-star-brief" and exps[0][0].confidence is not None

    # the next repeat, with multi, aligns with the taught image and the experience
    live = shifted_pair(turn - 11, base=bases[0])[1]
    follower = RepeatController(tralign.load_method("multi:inner=grief-star-brief,k=0"), again, TaughtProfile.constant(0.3))
    est = follower.step(live, 0.1).estimate
    assert est.shift == pytest.approx(turn - 11, abs=1.5)
    assert [v["kind"] for v in est.info["views"]] == ["taught", "experience"] and est.info["agreement"] == 1.0


def test_frames_without_an_estimate_or_confidence_are_not_kept(texture: np.ndarray) -> None:
    map_ = Map.from_images([shifted_pair(0, base=texture)[0]])
    recorder = ExperienceRecorder(map_, label="r", min_confidence=0.5, save=False)
    img = shifted_pair(4, base=texture)[1]
    assert not recorder.observe(img, 0.0, Estimate.none("no matches"))
    assert not recorder.observe(img, 0.0, Estimate(4.0, confidence=0.2))
    assert not recorder.observe(None, 0.0, Estimate(4.0, confidence=0.9))
    assert not recorder.observe(img, 0.0, Estimate(4.0, confidence=float("nan")))  # unknown, as None: was kept
    assert recorder.commit() == 0 and not map_.places[0].experiences


def test_a_frame_whose_estimate_leaves_the_image_is_not_kept_and_the_others_are_added(texture: np.ndarray) -> None:
    # add_experience refuses an offset of the image's width or more (no column in common): kept, such a frame
    # made commit() fail at its place, and the places after it lost their experiences
    map_ = Map.from_images([shifted_pair(0, base=texture)[0], shifted_pair(0, base=texture[:, ::-1].copy())[0]])
    recorder = ExperienceRecorder(map_, label="r", save=False)
    img = shifted_pair(4, base=texture)[1]  # 1024 px wide
    assert not recorder.observe(img, 0.0, Estimate(1024.0, confidence=0.9))
    assert not recorder.observe(img, 0.0, Estimate(-1500.0, confidence=0.9))
    assert recorder.observe(img, 1.0, Estimate(4.0, confidence=0.9))
    assert recorder.commit() == 1 and not map_.places[0].experiences and map_.places[1].experiences[0].offset == 4.0


def test_the_repeat_node_hooks_record_the_frames_that_steered(tmp_path: Path, texture: np.ndarray) -> None:
    folder, bases = _map_folder(tmp_path, texture)
    map_ = Map.from_folder(folder)
    recorder = ExperienceRecorder(map_)  # label: repeat-<UTC time>
    assert recorder.label.startswith("repeat-")
    img = shifted_pair(12, base=bases[1])[1]
    est = Estimate(12.0, confidence=0.9)
    recorder.on_frame(img, SimpleNamespace(used=False, distance_m=1.0), SimpleNamespace(estimate=est))
    assert not recorder.kept  # a frame that did not steer (no estimate, below min_confidence)
    recorder.on_frame(img, SimpleNamespace(used=True, distance_m=1.0), SimpleNamespace(estimate=est))
    recorder.on_finished(SimpleNamespace(reason="finished"))
    assert [len(p.experiences) for p in Map.from_folder(folder).places] == [0, 1]


def test_a_label_the_map_already_has_is_refused_before_the_repeat(tmp_path: Path, texture: np.ndarray) -> None:
    """Before: the recorder took the label, the robot drove the whole repeat, and commit (at the
    node's stop) raised "place 0 already has an experience": nothing of the repeat was kept."""
    folder, bases = _map_folder(tmp_path, texture)
    map_ = Map.from_folder(folder)
    map_.add_experience(1, shifted_pair(5, base=bases[1])[1], 5.0, "winter")
    with pytest.raises(DataError, match=r"already has experience 'winter'.*experience_label"):
        ExperienceRecorder(map_, label="winter")
    assert ExperienceRecorder(map_, label="spring").label == "spring"
