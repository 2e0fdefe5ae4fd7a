"""The nodes' parameter table: typed overrides, and the same table in docs/robot.md."""

from __future__ import annotations

import pytest

from conftest import REPO
from tralign.errors import ConfigError
from tralign.nav.ros2_params import PARAMETERS, coerce, parameter_table, parameters_for


def param(name: str):
    return next(p for p in PARAMETERS if p.name == name)


def test_overrides_take_the_parameters_type() -> None:
    assert coerce(param("spacing"), 1) == 1.0 and isinstance(coerce(param("spacing"), 1), float)  # -p spacing:=1
    assert coerce(param("threads"), 2.0) == 2 and coerce(param("compressed"), "true") is True
    assert coerce(param("map"), 7) == "7"
    for name, value in (("threads", 1.5), ("compressed", 1), ("spacing", "far"), ("spacing", True)):
        with pytest.raises(ConfigError, match=f"parameter {name} must be"):
            coerce(param(name), value)


def test_each_node_has_its_own_and_the_shared_parameters() -> None:
    teach, repeat = {p.name for p in parameters_for("teach")}, {p.name for p in parameters_for("repeat")}
    assert {"map", "image_topic", "odom_topic", "spacing", "velocity_source"} <= teach
    assert {"map", "method", "pixel_turn_gain", "odom_wait", "debug_image"} <= repeat and "spacing" not in repeat
    assert len({p.name for p in PARAMETERS}) == len(PARAMETERS)


def test_the_docs_show_this_table() -> None:
    assert parameter_table() in (REPO / "docs" / "robot.md").read_text(), "paste parameter_table() into docs/robot.md"


@pytest.mark.parametrize("value", ["nan", float("nan"), float("inf"), "-inf"])
def test_a_float_parameter_must_be_finite(value) -> None:
    """Before: -p pixel_turn_gain:=nan was taken, and every published angular was NaN."""
    with pytest.raises(ConfigError, match="pixel_turn_gain must be a finite float"):
        coerce(param("pixel_turn_gain"), value)


@pytest.mark.parametrize("name", ["spacing", "odom_wait", "image_timeout", "threads"])
def test_a_negative_number_is_refused_where_zero_means_off(name: str) -> None:
    """Before: -p spacing:=-0.5 kept every frame and -p image_timeout:=-1 turned the camera
    watchdog off, silently (a negative number read as the parameter's 0)."""
    assert coerce(param(name), 0) == 0
    with pytest.raises(ConfigError, match=f"parameter {name} must be at least 0"):
        coerce(param(name), -1)


def test_the_teach_recorder_refuses_a_negative_spacing(tmp_path) -> None:
    from tralign.nav.teach import TeachRecorder

    for spacing in (-0.5, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="spacing must be"):
            TeachRecorder(tmp_path, "t", spacing_m=spacing)
    assert TeachRecorder(tmp_path, "t", spacing_m=0).selector.step is None


def test_image_bits_is_a_whole_number_from_9_to_16() -> None:
    """``-p image_bits:=12`` for a 12-bit camera; 8 or 17 would be a shift the decoder refuses on
    every frame, so the node refuses them at start."""
    bits = param("image_bits")
    assert bits.default == 16 and bits.nodes == "teach, repeat"
    assert coerce(bits, 12) == 12 and coerce(bits, 12.0) == 12 and coerce(bits, 16) == 16 and coerce(bits, 9) == 9
    with pytest.raises(ConfigError, match="parameter image_bits must be at least 9"):
        coerce(bits, 8)
    with pytest.raises(ConfigError, match="parameter image_bits must be at most 16"):
        coerce(bits, 17)
    with pytest.raises(ConfigError, match="parameter image_bits must be a"):
        coerce(bits, 12.5)
