"""The teach node's recorder without ROS: the map it writes is import-bag's on the same stream."""

from __future__ import annotations

import csv
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags", reason="rosbags not installed (pip install 'tralign[bags]')")

from bag_helpers import TEACH_FRAMES, taught_angular, view, write_drive_bag
from conftest import twelve_bit
from tralign.api import Map
from tralign.datasets.rosbag import import_bag
from tralign.errors import ConfigError, DataError
from tralign.nav.controller import TaughtProfile
from tralign.nav.teach import TeachRecorder, image_bits_warning, profile_path


def bag_messages(bag: Path):
    """The bag's messages in bag order, deserialized as the node would get them."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for connection, _, raw in reader.messages():
            yield connection.topic, reader.deserialize(raw, connection.msgtype)


def rows(csv_path: Path) -> list[dict[str, str]]:
    with csv_path.open(newline="") as f:
        return [{k: v for k, v in r.items() if k != "bag"} for r in csv.DictReader(f)]


def test_the_recorded_map_is_import_bags(tmp_path: Path) -> None:
    bag = write_drive_bag(tmp_path / "teach", [0] * TEACH_FRAMES, compressed=False)
    recorder = TeachRecorder(tmp_path / "map", "teach", spacing_m=1.0, topic="/cam")
    for topic, msg in bag_messages(bag):
        if topic == "/cam":
            recorder.on_image(msg)
        else:
            recorder.on_odometry(msg)
    summary = recorder.finish()
    import_bag(bag, "/cam", tmp_path / "imported", every="1m", traversal="teach")
    ours = rows(tmp_path / "map" / "consolidated.csv")
    assert ours == rows(tmp_path / "imported" / "consolidated.csv") and len(ours) == TEACH_FRAMES // 2
    for row in ours:
        a, b = (cv2.imread(str(tmp_path / d / row["image"]), cv2.IMREAD_UNCHANGED) for d in ("map", "imported"))
        assert np.array_equal(a, b)
    assert summary["frames_seen"] == TEACH_FRAMES and summary["frames_kept"] == TEACH_FRAMES // 2
    assert summary["velocity_source"] == "odometry" and not summary["problems"]
    m = Map.from_folder(tmp_path / "map")
    assert [p.distance for p in m.places] == pytest.approx([0, 1, 2, 3, 4, 5]) and m.at(2.2).load().shape == (200, 400)
    profile = TaughtProfile.from_bearnav(profile_path(tmp_path / "map"))
    for d in (0.0, 0.5, 1.0, 2.6, 5.9):
        assert profile.at(d) == pytest.approx((1.0, taught_angular(d)))
    assert not list((tmp_path / "map").rglob(".*.tmp")), "no temporary file is left behind"


def header(t_s: float) -> SimpleNamespace:
    ns = round((100 + t_s) * 1e9)  # a zero stamp would mean "no stamp"
    return SimpleNamespace(stamp=SimpleNamespace(sec=ns // 10**9, nanosec=ns % 10**9))


def odom(t_s: float, x: float, forward: float = 0.0) -> SimpleNamespace:
    zero = SimpleNamespace(x=0.0, y=0.0, z=0.0)
    return SimpleNamespace(
        header=header(t_s),
        pose=SimpleNamespace(pose=SimpleNamespace(position=SimpleNamespace(x=x, y=0.0, z=0.0))),
        twist=SimpleNamespace(twist=SimpleNamespace(linear=SimpleNamespace(x=forward, y=0.0, z=0.0), angular=zero)),
    )


def frame(t_s: float, img: np.ndarray) -> SimpleNamespace:
    _, png = cv2.imencode(".png", img)
    return SimpleNamespace(header=header(t_s), format="png", data=png.tobytes())


def test_a_frame_waits_for_odometry_at_its_stamp_then_is_placed_by_interpolation(tmp_path: Path) -> None:
    recorder = TeachRecorder(tmp_path, "t", spacing_m=0.5)
    recorder.on_odometry(odom(0.0, 0.0))
    recorder.on_image(frame(0.75, view(0, 0)), compressed=True)  # odometry has not reached 0.75 s yet
    assert len(recorder.pending) == 1 and not recorder.rows
    recorder.on_odometry(odom(1.0, 1.0))
    assert not recorder.pending and recorder.rows[0]["distance_m"] == "0.7500" and recorder.rows[0]["position"] == "1"
    recorder.on_image(frame(0.9, view(1, 0)), compressed=True)  # 0.9 m: the 0.5 m step is used up
    recorder.on_image(frame(1.0, view(1, 0)), compressed=True)
    assert [r["position"] for r in recorder.rows] == ["1", "2"]


def test_commands_are_the_profile_when_they_came_and_bad_frames_are_listed(tmp_path: Path) -> None:
    recorder = TeachRecorder(tmp_path, "t", spacing_m=0.0)
    recorder.on_odometry(odom(0.0, 0.0, forward=0.9))
    recorder.on_cmd_vel(SimpleNamespace(linear=SimpleNamespace(x=0.5), angular=SimpleNamespace(z=0.1)))
    recorder.on_odometry(odom(1.0, 1.0, forward=0.9))
    recorder.on_cmd_vel(SimpleNamespace(linear=SimpleNamespace(x=0.5), angular=SimpleNamespace(z=0.1)))  # unchanged: no row
    recorder.on_cmd_vel(SimpleNamespace(linear=SimpleNamespace(x=0.5), angular=SimpleNamespace(z=-0.2)))
    recorder.on_image(SimpleNamespace(header=header(0.5), format="png", data=b"not a png"), compressed=True)
    recorder.on_image(frame(1.0, view(0, 0)), compressed=True)
    summary = recorder.finish()
    assert summary["velocity_source"] == "cmd_vel" and summary["profile_rows"] == 2
    assert TaughtProfile.from_bearnav(tmp_path / "profiles" / "t.yaml").rows.tolist() == [[0.0, 0.5, 0.1], [1.0, 0.5, -0.2]]
    assert summary["frames_kept"] == 1 and "cannot decode" in summary["problems"][0]
    assert recorder.finish() == {**summary, "seconds": pytest.approx(summary["seconds"], abs=5)}  # idempotent
    recorder.on_odometry(odom(2.0, 2.0))
    recorder.on_image(frame(2.0, view(1, 0)), compressed=True)
    assert len(recorder.rows) == 1 and recorder.odometry.count == 2, "a finished map takes nothing more"


def test_an_existing_traversal_is_kept_unless_overwrite_and_names_are_checked(tmp_path: Path) -> None:
    first = TeachRecorder(tmp_path, "run1", spacing_m=0.0)
    first.on_odometry(odom(0.0, 0.0))
    first.on_image(frame(0.0, view(0, 0)), compressed=True)
    first.finish()
    with pytest.raises(DataError, match="overwrite:=true"):
        TeachRecorder(tmp_path, "run1")
    second = TeachRecorder(tmp_path, "run2", spacing_m=0.0)
    second.on_odometry(odom(0.0, 0.0))
    second.on_image(frame(0.0, view(1, 0)), compressed=True)
    second.finish()
    assert {r["traversal"] for r in rows(tmp_path / "consolidated.csv")} == {"run1", "run2"}
    TeachRecorder(tmp_path, "run1", overwrite=True).finish()
    assert {r["traversal"] for r in rows(tmp_path / "consolidated.csv")} == {"run2"}
    with pytest.raises(ConfigError, match="traversal name"):
        TeachRecorder(tmp_path, "a/b")
    with pytest.raises(ConfigError, match="velocity_source"):
        TeachRecorder(tmp_path, "x", velocity_source="joystick")


def test_odometry_with_a_nan_position_is_left_out_as_import_bag_does(tmp_path: Path) -> None:
    """Before: one NaN position made the distance NaN for good, and every later frame failed
    (``int(nan)`` in the frame selector): the map stopped growing."""
    recorder = TeachRecorder(tmp_path, "t", spacing_m=0.5)
    recorder.on_odometry(odom(0.0, 0.0))
    recorder.on_odometry(odom(0.5, float("nan")))
    recorder.on_odometry(odom(1.0, 1.0))
    for t in (0.0, 0.5, 1.0):
        recorder.on_image(frame(t, view(0, 0)), compressed=True)
    summary = recorder.finish()
    assert [r["distance_m"] for r in recorder.rows] == ["0.0000", "0.5000", "1.0000"]
    assert summary["distance_m"] == 1.0 and summary["odometry_messages"] == 2
    assert len(summary["problems"]) == 1 and "not finite" in summary["problems"][0]


def test_a_long_stream_of_bad_odometry_keeps_a_bounded_list_of_problems(tmp_path: Path) -> None:
    """Before: one problem line per bad message, kept for the node's life (50 Hz for hours) and
    each printed at its end."""
    recorder = TeachRecorder(tmp_path, "t", spacing_m=0.5)
    recorder.on_odometry(odom(0.0, 0.0))
    for i in range(5000):
        recorder.on_odometry(odom(0.01 * i, float("nan")))
    problems = recorder.finish()["problems"]
    assert len(recorder.problems) == 5000 and len(problems) == recorder.problems.keep + 1
    assert problems[-1] == f"{5000 - recorder.problems.keep} more odometry messages left out"
    assert all("not finite" in p for p in problems[:-1])


def test_a_nan_twist_or_command_is_left_out_of_the_profile(tmp_path: Path) -> None:
    """Before: the profile YAML got ``nan``, which OpenCV reads back as a string and as
    1.8e308: the repeat node read a taught forward speed of 1.8e308 m/s there."""
    recorder = TeachRecorder(tmp_path, "t", spacing_m=0.0, velocity_source="odometry")
    for t, (x, forward) in enumerate([(0.0, 0.5), (0.5, float("nan")), (1.0, 0.5)]):
        recorder.on_odometry(odom(float(t), x, forward=forward))
        recorder.on_image(frame(float(t), view(0, 0)), compressed=True)
    summary = recorder.finish()
    profile = TaughtProfile.from_bearnav(tmp_path / "profiles" / "t.yaml")
    assert profile.rows.tolist() == [[0.0, 0.5, 0.0]] and profile.at(0.7) == (0.5, 0.0)
    assert len(summary["problems"]) == 1 and "odometry twist" in summary["problems"][0]
    commands = TeachRecorder(tmp_path, "c", spacing_m=0.0, velocity_source="cmd_vel")
    commands.on_cmd_vel(SimpleNamespace(linear=SimpleNamespace(x=0.4), angular=SimpleNamespace(z=0.0)))
    commands.on_cmd_vel(SimpleNamespace(linear=SimpleNamespace(x=float("inf")), angular=SimpleNamespace(z=0.0)))
    assert commands.command_rows == [(0.0, 0.4, 0.0)] and "cmd_vel (inf, 0.0) is not finite" in commands.problems.lines()[0]


def test_overwrite_leaves_a_consistent_map_before_the_first_new_frame(tmp_path: Path) -> None:
    """Before: the old traversal's PNGs were deleted at start but its CSV rows (and profile)
    stayed until the first new frame was kept: a node killed in between left a map whose
    places named missing images."""
    first = TeachRecorder(tmp_path, "run1", spacing_m=0.0)
    first.on_odometry(odom(0.0, 0.0, forward=0.5))
    first.on_image(frame(0.0, view(0, 0)), compressed=True)
    first.finish()
    other = TeachRecorder(tmp_path, "run2", spacing_m=0.0)
    other.on_odometry(odom(0.0, 0.0))
    other.on_image(frame(0.0, view(1, 0)), compressed=True)
    other.finish()
    TeachRecorder(tmp_path, "run1", overwrite=True)  # restarted, then killed: no finish()
    assert {r["traversal"] for r in rows(tmp_path / "consolidated.csv")} == {"run2"}
    assert not (tmp_path / "profiles" / "run1.yaml").exists() and (tmp_path / "profiles" / "run2.yaml").exists()
    assert Map.from_folder(tmp_path, traversal="run2").places[0].load().shape == (200, 400)


def test_a_teach_that_kept_no_frame_says_so_when_the_map_is_read(tmp_path: Path) -> None:
    """Before: the header-only CSV (a wrong image_topic) read as 'no distance_m, traversal or
    image column (write the map with tralign import-bag)', though every column is there."""
    recorder = TeachRecorder(tmp_path, "t", spacing_m=0.5)
    recorder.on_odometry(odom(0.0, 0.0))
    assert recorder.finish()["frames_kept"] == 0
    with pytest.raises(DataError, match="no map places: the file has no rows"):
        Map.from_folder(tmp_path)


def test_pngs_the_manifest_does_not_list_are_refused_unless_overwrite(tmp_path: Path) -> None:
    # as import-bag: frames already in images/run1 (a teach stopped before its CSV, or the user's) were written over
    folder = tmp_path / "images" / "run1"
    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "000003.png"), view(0, 0))
    with pytest.raises(DataError, match=r"images/run1: already holds 1 PNG.*overwrite:=true.*traversal:=NAME"):
        TeachRecorder(tmp_path, "run1")
    assert sorted(p.name for p in folder.iterdir()) == ["000003.png"]
    TeachRecorder(tmp_path, "run1", overwrite=True).finish()
    assert list(folder.glob("*.png")) == []


def test_no_odometry_on_the_topic_is_said_with_the_topics_seen(tmp_path: Path) -> None:
    # a wrong odom_topic was silent: frames waited for odometry, then were skipped one by one
    recorder = TeachRecorder(tmp_path, "run1", spacing_m=0.5, max_pending=2)
    for k in range(4):
        recorder.on_image(frame(0.1 * k, view(k, 0)), compressed=True)
    said = recorder.missing_odometry("/odom_wrong", 5.2, ["/odom", "/wheel/odom"])
    assert said is not None and "no odometry received on /odom_wrong in 5 s" in said
    assert "4 camera frames received" in said and "no map image is kept" in said
    assert "nav_msgs/Odometry topics now: /odom, /wheel/odom" in said and "odom_topic:=" in said
    assert "no publisher of nav_msgs/Odometry discovered" in recorder.missing_odometry("/odom_wrong", 5, [])
    assert "topics now" not in recorder.missing_odometry("/odom_wrong", 5)  # not known: not guessed
    bad = odom(0.5, float("nan"))
    recorder.on_odometry(bad)
    assert "1 odometry messages on /odom_wrong in 5 s, none usable (odometry at" in recorder.missing_odometry("/odom_wrong", 5)
    recorder.on_odometry(odom(0.6, 0.0))
    assert recorder.missing_odometry("/odom_wrong", 5) is None
    assert recorder.summary()["frames_received"] == 4


def test_the_summary_says_how_many_frames_were_skipped_and_why(tmp_path: Path) -> None:
    # "1 of 1 kept" after 5 frames: the 4 skipped before any odometry arrived were counted nowhere
    from tralign.nav.teach import summary_lines

    recorder = TeachRecorder(tmp_path, "run1", spacing_m=0.5, max_pending=1)
    for k in range(5):  # the oldest waiting frame is placed, without odometry: skipped
        recorder.on_image(frame(0.1 * k, view(k, 0)), compressed=True)
    recorder.on_odometry(odom(0.0, 0.0))
    recorder.on_odometry(odom(1.0, 1.0))
    bad = SimpleNamespace(header=header(1.0), format="png", data=b"not a png")
    recorder.on_image(bad, compressed=True)
    recorder.on_image(frame(1.0, view(5, 0)), compressed=True)
    summary = recorder.finish()
    assert summary["frames_received"] == 7 and summary["frames_kept"] == 1
    assert summary["frames_without_odometry"] == 4 and summary["frames_unreadable"] == 1
    first, *rest = summary_lines(summary)
    assert first.startswith("tralign teach: 1 of 7 frames kept over 1.00 m") and "profile from odometry" in first, first
    assert "4 skipped: no odometry had arrived yet" in first and "1 skipped: could not be read" in first, first
    assert "1 left out by the 0.5 m spacing" in first, first
    assert len(rest) == 1 and rest[0].startswith("tralign teach: skipped: message"), rest  # the unreadable one, once


def mono16_frame(t_s: float, img: np.ndarray) -> SimpleNamespace:
    data = img.astype("<u2").tobytes()
    return SimpleNamespace(
        header=header(t_s),
        height=img.shape[0],
        width=img.shape[1],
        encoding="mono16",
        is_bigendian=0,
        step=2 * img.shape[1],
        data=data,
    )


@pytest.mark.parametrize("compressed", [False, True])
def test_a_12_bit_camera_is_taught_with_its_grey_levels_with_image_bits_12(tmp_path: Path, compressed: bool) -> None:
    """Before: a 12-bit camera's mono16 frames (0..4095) were kept as ``>> 8``, 0..15: a black map;
    the default still keeps them so, ``image_bits=12`` keeps the full range."""
    scenes = [view(k, 0) for k in range(2)]
    kept = {}
    for bits in (16, 12):
        recorder = TeachRecorder(tmp_path, f"bits{bits}", spacing_m=0.0, image_bits=bits)
        recorder.on_odometry(odom(0.0, 0.0))
        for k, scene in enumerate(scenes):
            sixteen = twelve_bit(scene, seed=k)
            recorder.on_image(frame(float(k), sixteen) if compressed else mono16_frame(float(k), sixteen), compressed=compressed)
        summary = recorder.finish()
        assert summary["frames_kept"] == 2 and not summary["problems"]
        kept[bits] = [cv2.imread(str(tmp_path / r["image"]), cv2.IMREAD_UNCHANGED) for r in recorder.rows]
    for scene, old, new in zip(scenes, kept[16], kept[12], strict=True):
        np.testing.assert_array_equal(old, scene >> 4)
        np.testing.assert_array_equal(new, scene)
        assert old.max() <= 15 and new.max() - new.min() > 200
    with pytest.raises(ConfigError, match="image_bits must be a whole number of significant bits from 9 to 16"):
        TeachRecorder(tmp_path, "x", image_bits=8)


def test_the_taught_image_bits_are_recorded_and_a_repeat_with_others_is_warned(tmp_path: Path) -> None:
    """The taught images are 8-bit already, so a repeat converts only its live frames, by its own image_bits: the
    teach node records the bits it used, and a repeat with other bits gets a warning (none where they agree, and none
    for a map the teach node did not make)."""
    recorder = TeachRecorder(tmp_path, "run1", spacing_m=0.0, image_bits=12)
    recorder.on_odometry(odom(0.0, 0.0))
    recorder.on_image(mono16_frame(0.0, twelve_bit(view(0, 0), seed=0)), compressed=False)
    assert recorder.finish()["image_bits"] == 12
    warning = image_bits_warning(tmp_path, "run1", 16)
    assert warning is not None and "image_bits=12" in warning and "-p image_bits:=12" in warning
    assert image_bits_warning(tmp_path, "run1", 12) is None
    assert image_bits_warning(tmp_path / "not-a-map", None, 16) is None
