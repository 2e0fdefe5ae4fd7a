"""The repeat controller's law and sign, and the map/profile look-ups it relies on."""

from __future__ import annotations

import re

import numpy as np
import pytest

import tralign
from conftest import shifted_pair
from tralign.api import Map
from tralign.errors import ConfigError, DataError
from tralign.nav.controller import ControllerConfig, RepeatController, TaughtProfile
from tralign.types import Estimate


def controller(profile: TaughtProfile | None = None, **cfg: float) -> RepeatController:
    base, _ = shifted_pair(0)
    return RepeatController(
        tralign.load_method("star-brief"),
        Map.from_images([base]),
        profile or TaughtProfile.constant(0.5, 0.1),
        ControllerConfig(**cfg),
    )


def test_positive_shift_turns_right() -> None:
    # Robot turned left of the taught heading -> scene moved right (shift > 0) -> turn right.
    c = controller(pixel_turn_gain=0.001)
    forward, angular, _ = c.command(Estimate(shift=50.0), 3.0)
    assert forward == 0.5 and angular == pytest.approx(0.1 - 0.05)
    assert c.command(Estimate(shift=-50.0), 3.0).angular == pytest.approx(0.1 + 0.05)


def test_no_estimate_keeps_taught_command() -> None:
    c = controller()
    assert c.command(Estimate.none("no matches"), 1.0)[:2] == (0.5, 0.1)


def test_low_confidence_is_ignored_only_when_confidence_is_known() -> None:
    c = controller(min_confidence=0.5)
    assert c.command(Estimate(shift=80.0, confidence=0.2), 0.0).angular == pytest.approx(0.1)
    assert c.command(Estimate(shift=80.0, confidence=0.9), 0.0).angular == pytest.approx(0.1 - 0.08)
    unknown = Estimate(shift=80.0)
    assert c.command(unknown, 0.0).angular == pytest.approx(0.1 - 0.08)
    assert unknown.info["abstain"] == "no confidence"


def test_correction_clamp() -> None:
    c = controller(max_correction=0.02)
    assert c.command(Estimate(shift=500.0), 0.0).angular == pytest.approx(0.08)


@pytest.mark.parametrize("shift", [-60, 45])
def test_step_aligns_against_the_nearest_map_place(texture: np.ndarray, shift: int) -> None:
    map_a, live = shifted_pair(shift, base=texture)
    other, _ = shifted_pair(0, base=np.ascontiguousarray(texture[::-1]))
    m = Map.from_images([other, map_a], spacing_m=2.0)
    c = RepeatController(
        tralign.load_method("star-brief"), m, TaughtProfile.constant(1.0), ControllerConfig(pixel_turn_gain=0.001)
    )
    _forward, angular, est = c.step(live, distance=1.6)  # nearest place: the second, at 2 m
    assert est.info["map_place"] == 1 and est.shift == pytest.approx(shift, abs=2)
    assert angular == pytest.approx(-0.001 * est.shift)
    assert est.info["latency_ms"] > 0


def test_taught_profile_is_piecewise_constant() -> None:
    p = TaughtProfile(np.array([[2.0, 0.3, -0.1], [0.0, 0.5, 0.0], [5.0, 0.4, 0.2]]))
    assert p.at(-1.0) == (0.5, 0.0) and p.at(1.99) == (0.5, 0.0) and p.at(2.0) == (0.3, -0.1) and p.at(9.0) == (0.4, 0.2)
    with pytest.raises(DataError, match="rows of"):
        TaughtProfile(np.zeros((0, 3)))


@pytest.mark.parametrize(
    "cfg",
    [
        {"max_correction": -0.1},
        {"max_correction": float("inf")},
        {"pixel_turn_gain": float("nan")},
        {"pixel_turn_gain": 1e308},  # finite: a 10 px shift sent angular = -inf
        {"pixel_turn_gain": -2.0},
        {"min_confidence": float("nan")},
    ],
)
def test_settings_that_would_steer_wrongly_are_refused(cfg: dict[str, float]) -> None:
    """Before: max_correction=-0.1 gave a constant -0.1 rad/s turn for every shift (np.clip with
    min > max), a NaN gain a NaN angular, a NaN min_confidence ignored every estimate."""
    with pytest.raises(ConfigError, match=next(iter(cfg))):
        ControllerConfig(**cfg)
    law = controller(max_correction=0.1, min_confidence=0.5)
    assert law.command(Estimate(50.0, confidence=0.9), 0.0)[:2] == (0.5, pytest.approx(0.1 - 0.05))
    assert law.command(Estimate(-500.0, confidence=0.9), 0.0)[:2] == (0.5, pytest.approx(0.1 + 0.1))


def test_multi_with_min_confidence_still_aligns_with_the_neighbours(texture: np.ndarray) -> None:
    # multi:min_confidence=C is multi under +abstain: the controller and prepare_place looked for
    # multi's views on the wrapper only, so the place was prepared as its taught image alone and
    # the neighbours (and experiences) were silently left out of every frame
    places = [shifted_pair(s, base=texture)[1] for s in (-40, 0, 40)]
    live = shifted_pair(12, base=texture)[1]
    plain = RepeatController(tralign.load_method("multi:k=1"), Map.from_images(places), TaughtProfile.constant(1.0))
    wrapped = RepeatController(
        tralign.load_method("multi:k=1,min_confidence=0.0"), Map.from_images(places), TaughtProfile.constant(1.0)
    )
    assert type(wrapped.prepared_place(1).prepared).__name__ == "Views"
    assert len(wrapped.prepared_place(1).prepared.views) == 3
    a, b = plain.step(live, 1.0).estimate, wrapped.step(live, 1.0).estimate
    assert b.found and (b.shift, b.confidence) == (a.shift, a.confidence)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_taught_profile_refuses_non_finite_rows(tmp_path, bad: float) -> None:
    # a BearNav Path profile with .Nan/.Inf (or an array with a NaN) was accepted and the
    # controller then sent forward=nan or angular=inf to the robot at that distance
    with pytest.raises(DataError, match=r"row 2 .* not finite"):
        TaughtProfile(np.array([[0.0, 0.3, 0.0], [1.0, bad, 0.1]]))
    with pytest.raises(DataError, match="row 1"):
        TaughtProfile.constant(bad)
    yaml = tmp_path / "teach.yaml"
    yaml.write_text("%YAML:1.0\nPath: [ 0., 0.3, 0., 0., 1.0, 0.3, .Nan, 0. ]\n")
    with pytest.raises(DataError, match=r"teach\.yaml.*row 2"):
        TaughtProfile.from_bearnav(yaml)


@pytest.mark.parametrize(
    ("row", "shown"),
    [
        ("1.0, 1e308, 0.1", "1e+308 m/s"),  # finite: it was sent as the robot's speed
        ("1.0, 0.3, -1e300", "-1e+300 rad/s"),
        ("1.0, 99999999999999999999999, 0.1", "9.22337e+18 m/s"),  # OpenCV saturates it to int64's largest
    ],
)
def test_a_bearnav_profile_of_commands_no_robot_was_taught_is_refused(tmp_path, row: str, shown: str) -> None:
    yaml = tmp_path / "teach.yaml"
    yaml.write_text(f"%YAML:1.0\nPath: [ 0., 0.3, 0., 0., {row}, 0. ]\n")
    with pytest.raises(DataError, match=rf"teach\.yaml: taught profile: .*{re.escape(shown)}.* at 1 m is beyond 100 m/s"):
        TaughtProfile.from_bearnav(yaml)
    yaml.write_text("%YAML:1.0\nPath: [ 0., 0.3, 0., 0., 1.0, -100.0, 100.0, 0. ]\n")  # at the bounds: taken
    assert TaughtProfile.from_bearnav(yaml).at(2.0) == (-100.0, 100.0)


@pytest.mark.parametrize("shift", [float("nan"), float("inf")])
def test_a_non_finite_shift_keeps_taught_command(shift: float) -> None:
    # it was "found": the robot was sent angular = NaN (or -inf), and the experience recorder kept the frame
    command = controller(min_confidence=0.5).command(Estimate(shift=shift, confidence=0.9), 1.0)
    assert command[:2] == (0.5, 0.1)
    assert command.estimate.shift is None and "non-finite shift" in command.estimate.reason
