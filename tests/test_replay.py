"""tralign replay on small bags written here with rosbags (a repeat run shifted by a known amount)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import textured_image

pytest.importorskip("rosbags", reason="rosbags not installed (pip install 'tralign[bags]')")

from typer.testing import CliRunner

from bag_helpers import open_bag, write_events
from tralign.api import Map
from tralign.cli.main import app
from tralign.datasets.rosbag import import_bag
from tralign.errors import DataError
from tralign.nav.replay import replay

SEC = 1_000_000_000
WORLD = textured_image(width=2400, height=200, seed=3)


def view(place: int, shift: int) -> np.ndarray:
    """The camera at place ``place`` (each place another part of the world); x_live - x_map = shift."""
    x0 = 300 + place * 450
    return WORLD[:, x0 - shift : x0 - shift + 400].copy()


def write_bag(
    path: Path, shifts: list[int], ros1: bool, odometry: bool = True, width: int = 400, twelve_bit: bool = False
) -> Path:
    """One frame per 0.5 m at 2 fps (1 m/s) on /cam, odometry at 10 Hz; ``twelve_bit``: mono16 frames holding a
    12-bit camera's values (the 8-bit view << 4, so 0..4080)."""
    ts, writer, serialize = open_bag(path, ros1)
    T = ts.types

    def header(t: int) -> object:
        kwargs = {"stamp": T["builtin_interfaces/msg/Time"](sec=t // SEC, nanosec=t % SEC), "frame_id": "cam"}
        return T["std_msgs/msg/Header"](**kwargs, **({"seq": 0} if ros1 else {}))

    events = []
    for k, shift in enumerate(shifts):
        t = 10 * SEC + k * SEC // 2
        img = view(k // 2, shift)[:, :width]
        wide = (img.astype("<u2") << 4) if twelve_bit else img
        msg = T["sensor_msgs/msg/Image"](
            header=header(t),
            height=img.shape[0],
            width=img.shape[1],
            encoding="mono16" if twelve_bit else "mono8",
            is_bigendian=0,
            step=img.shape[1] * wide.itemsize,
            data=np.ascontiguousarray(wide).view(np.uint8).ravel(),
        )
        events.append((t, "/cam", msg, "sensor_msgs/msg/Image"))
    if odometry:
        g = T
        for k in range(len(shifts) * 5 + 1):
            t = 10 * SEC + k * SEC // 10
            pose = g["geometry_msgs/msg/PoseWithCovariance"](
                pose=g["geometry_msgs/msg/Pose"](
                    position=g["geometry_msgs/msg/Point"](x=k / 10, y=0.0, z=0.0),
                    orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
                covariance=np.zeros(36),
            )
            zero = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            twist = g["geometry_msgs/msg/TwistWithCovariance"](
                twist=g["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)
            )
            events.append(
                (
                    t,
                    "/odom",
                    T["nav_msgs/msg/Odometry"](header=header(t), child_frame_id="base", pose=pose, twist=twist),
                    "nav_msgs/msg/Odometry",
                )
            )
    write_events(writer, ts, serialize, events)
    return path


REPEAT_SHIFTS = [40, 40, -30, -30, 0, 0, 25, 25]


@pytest.mark.parametrize("ros1", [True, False])
def test_replay_recovers_the_shift_over_distance(tmp_path: Path, ros1: bool) -> None:
    teach = write_bag(tmp_path / ("teach.bag" if ros1 else "teach"), [0] * 8, ros1)
    repeat = write_bag(tmp_path / ("repeat.bag" if ros1 else "repeat"), REPEAT_SHIFTS, ros1)
    table, summary = replay(teach, repeat, "/cam", "star-brief")
    assert list(table["distance_m"]) == pytest.approx([0.5 * k for k in range(8)], abs=1e-6)
    assert list(table["teach_distance_m"]) == pytest.approx(list(table["distance_m"]))
    assert table["shift_px"].astype(float).to_numpy() == pytest.approx(REPEAT_SHIFTS, abs=2)
    assert summary["repeat_frames"] == 8 and summary["found_share"] == 1.0 and summary["frame_period_ms"] == pytest.approx(500)


def test_cli_writes_table_summary_and_plot(tmp_path: Path) -> None:
    teach = write_bag(tmp_path / "teach.bag", [0] * 8, ros1=True)
    repeat = write_bag(tmp_path / "repeat", REPEAT_SHIFTS, ros1=False)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["replay", str(teach), str(repeat), "--topic", "/cam", "-m", "star-brief", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "summary.json").read_text())["repeat_frames"] == 8
    assert (out / "shift.png").stat().st_size > 1000 and len((out / "replay.csv").read_text().splitlines()) == 9
    # a second replay into the same -o replaced these silently
    again = CliRunner().invoke(app, ["replay", str(teach), str(repeat), "--topic", "/cam", "-o", str(out)])
    assert again.exit_code != 0 and "--overwrite" in str(again.exception)
    assert json.loads((out / "summary.json").read_text())["method"] == "star-brief"
    again = CliRunner().invoke(
        app, ["replay", str(teach), str(repeat), "--topic", "/cam", "-m", "orb", "-o", str(out), "--overwrite"]
    )
    assert again.exit_code == 0, again.output
    assert json.loads((out / "summary.json").read_text())["method"] == "orb"


def test_missing_odometry_and_size_mismatch_are_clear_errors(tmp_path: Path) -> None:
    teach = write_bag(tmp_path / "teach.bag", [0] * 4, ros1=True)
    with pytest.raises(DataError, match="no nav_msgs/Odometry"):
        replay(teach, write_bag(tmp_path / "blind.bag", [0] * 4, ros1=True, odometry=False), "/cam", "star-brief")
    with pytest.raises(DataError, match=r"repeat frame at 0.00 m: live image is 300x200 px but the map image is 400x200"):
        replay(teach, write_bag(tmp_path / "narrow.bag", [0] * 4, ros1=True, width=300), "/cam", "star-brief")


def test_an_imported_bag_is_a_streaming_map(tmp_path: Path) -> None:
    teach = write_bag(tmp_path / "teach.bag", [0] * 8, ros1=True)
    import_bag(teach, "/cam", tmp_path / "map", every="1m")
    m = Map.from_folder(tmp_path / "map")
    assert [p.distance for p in m.places] == pytest.approx([0.0, 1.0, 2.0, 3.0], abs=1e-3)
    assert m.at(2.2).load().shape == (200, 400)


def test_with_the_taught_profile_replay_gives_the_repeat_commands(tmp_path: Path) -> None:
    from tralign.nav.controller import ControllerConfig, TaughtProfile

    teach = write_bag(tmp_path / "teach", [0] * 8, ros1=False)
    repeat = write_bag(tmp_path / "repeat", REPEAT_SHIFTS, ros1=False)
    profile = TaughtProfile(np.array([[0.0, 0.8, 0.0], [2.0, 0.6, 0.3]]))
    table, _ = replay(teach, repeat, "/cam", "star-brief", profile=profile, config=ControllerConfig(pixel_turn_gain=0.002))
    taught = np.where(table["distance_m"] >= 2.0, 0.3, 0.0)
    assert table["angular"].to_numpy() == pytest.approx(taught - 0.002 * table["shift_px"].astype(float).to_numpy())
    assert table["forward"].tolist() == [0.8 if d < 2.0 else 0.6 for d in table["distance_m"]]
    assert table["stamp_ns"].tolist() == [10 * SEC + k * SEC // 2 for k in range(8)]


def test_a_one_frame_repeat_writes_strict_json(tmp_path: Path) -> None:
    # one frame has no frame period: summary.json said "frame_period_ms": NaN, which is not JSON
    teach = write_bag(tmp_path / "teach.bag", [0] * 4, ros1=True)
    repeat = write_bag(tmp_path / "repeat.bag", [10], ros1=True)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["replay", str(teach), str(repeat), "--topic", "/cam", "-m", "star-brief", "-o", str(out)])
    assert result.exit_code == 0, result.output

    def refuse(constant: str) -> None:
        raise ValueError(constant)

    summary = json.loads((out / "summary.json").read_text(), parse_constant=refuse)
    assert summary["repeat_frames"] == 1 and summary["frame_period_ms"] is None and summary["keeps_up"] is None


def test_a_twelve_bit_camera_replays_with_image_bits(tmp_path: Path) -> None:
    """mono16 frames of a 12-bit camera: the default keeps their top byte (0..15 grey levels), with image_bits=12
    replay sees the camera's full range and the shifts come back with their sign."""
    teach = write_bag(tmp_path / "teach", [0] * 8, ros1=False, twelve_bit=True)
    repeat = write_bag(tmp_path / "repeat", REPEAT_SHIFTS, ros1=False, twelve_bit=True)
    table, _ = replay(teach, repeat, "/cam", "star-brief", image_bits=12)
    assert table["shift_px"].astype(float).to_numpy() == pytest.approx(REPEAT_SHIFTS, abs=2)
    import tralign.datasets.rosbag as rosbag  # replay imports read_frames from here on use: spy on it there

    seen: list[int] = []
    original = rosbag.read_frames

    def spy(*args, **kwargs):
        frames, info = original(*args, **kwargs)
        seen.extend(int(frame.image.max()) for frame in frames)
        return frames, info

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(rosbag, "read_frames", spy)
        replay(teach, repeat, "/cam", "star-brief")
        assert max(seen) <= 15
        seen.clear()
        replay(teach, repeat, "/cam", "star-brief", image_bits=12)
        assert max(seen) > 200
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["replay", str(teach), str(repeat), "-t", "/cam", "--image-bits", "12", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "summary.json").read_text())["found_share"] == 1.0
