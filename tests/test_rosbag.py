"""ROS 1 and ROS 2 bags written here with rosbags' own writers, then imported."""

from __future__ import annotations

import csv
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from conftest import textured_image, twelve_bit

pytest.importorskip("rosbags", reason="rosbags not installed (pip install 'tralign[bags]')")

from typer.testing import CliRunner

from bag_helpers import open_bag, write_events
from tralign.cli.main import app
from tralign.datasets import detect_loader, open_dataset
from tralign.datasets.rosbag import decode_image, import_bag, parse_every, read_frames
from tralign.errors import ConfigError, DataError

SEC = 1_000_000_000
T0 = 1_700_000_000 * SEC


def frame(k: int) -> np.ndarray:
    return textured_image(width=64, height=40, seed=k)


def _msgs(ts, ros1: bool):
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]

    def header(t: int) -> object:
        kwargs = {"stamp": Time(sec=t // SEC, nanosec=t % SEC), "frame_id": "cam"}
        if ros1:
            kwargs["seq"] = 0
        return T["std_msgs/msg/Header"](**kwargs)

    def raw(t: int, img: np.ndarray, encoding: str, pad: int = 0) -> object:
        channels = 1 if img.ndim == 2 else 3
        step = img.shape[1] * channels + pad
        rows = np.zeros((img.shape[0], step), np.uint8)
        rows[:, : img.shape[1] * channels] = img.reshape(img.shape[0], -1)
        return T["sensor_msgs/msg/Image"](
            header=header(t),
            height=img.shape[0],
            width=img.shape[1],
            encoding=encoding,
            is_bigendian=0,
            step=step,
            data=rows.ravel(),
        )

    def compressed(t: int, img: np.ndarray) -> object:
        _ok, data = cv2.imencode(".png", img)
        return T["sensor_msgs/msg/CompressedImage"](header=header(t), format="png", data=np.frombuffer(data.tobytes(), np.uint8))

    def odom(t: int, x: float) -> object:
        g = T
        pose = g["geometry_msgs/msg/PoseWithCovariance"](
            pose=g["geometry_msgs/msg/Pose"](
                position=g["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        )
        twist = g["geometry_msgs/msg/TwistWithCovariance"](
            twist=g["geometry_msgs/msg/Twist"](
                linear=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            ),
            covariance=np.zeros(36),
        )
        return T["nav_msgs/msg/Odometry"](header=header(t), child_frame_id="base", pose=pose, twist=twist)

    return raw, compressed, odom


def write_bag(path: Path, ros1: bool, n: int = 10, speed: float = 0.25, fps: float = 2.0) -> Path:
    """n frames at fps on /camera/image (mono8, row padding) and /camera/color (rgb8) and
    /camera/compressed; odometry at 10 Hz moving +x at speed m/s."""
    ts, writer, serialize = open_bag(path, ros1)
    raw, compressed, odom = _msgs(ts, ros1)
    events = []
    for k in range(n):
        t = T0 + int(k / fps * SEC)
        img = frame(k)
        events += [(t, "/camera/image", raw(t, img, "mono8", pad=3), "sensor_msgs/msg/Image")]
        events += [(t, "/camera/color", raw(t, cv2.cvtColor(img, cv2.COLOR_GRAY2RGB), "rgb8"), "sensor_msgs/msg/Image")]
        events += [(t, "/camera/compressed", compressed(t, img), "sensor_msgs/msg/CompressedImage")]
    for k in range(int(n / fps * 10) + 1):
        t = T0 + int(k / 10 * SEC)
        events.append((t, "/odom", odom(t, speed * k / 10), "nav_msgs/msg/Odometry"))
    write_events(writer, ts, serialize, events)
    return path


@pytest.fixture(params=["ros1", "ros2"])
def bag(request, tmp_path: Path) -> Path:
    ros1 = request.param == "ros1"
    return write_bag(tmp_path / ("run1.bag" if ros1 else "run1"), ros1=ros1)


@pytest.mark.parametrize("topic", ["/camera/image", "/camera/color", "/camera/compressed"])
def test_every_frame_pixels_and_stamps(bag: Path, topic: str) -> None:
    frames, info = read_frames(bag, topic)
    assert info["odometry"] == "/odom" and info["kept"] == 10 and not info["problems"]
    for k, f in enumerate(frames):
        assert f.position == k and f.stamp_ns == T0 + k * SEC // 2
        img = f.image if f.image.ndim == 2 else cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
        np.testing.assert_array_equal(img, frame(k))
        assert f.distance_m == pytest.approx(0.125 * k, abs=1e-6)  # 0.25 m/s, 2 fps


def test_every_distance_and_time(bag: Path) -> None:
    by_distance, _ = read_frames(bag, "/camera/image", every="0.5m")
    # frames at 0, 0.125, ..., 1.125 m: kept at 0, 0.5, 1.0 m (frames 0, 4, 8).
    assert [f.position for f in by_distance] == [0, 1, 2]
    assert [f.stamp_ns for f in by_distance] == [T0 + k * SEC // 2 for k in (0, 4, 8)]
    by_time, _ = read_frames(bag, "/camera/image", every="1.5s")
    assert [f.stamp_ns for f in by_time] == [T0 + k * SEC // 2 for k in (0, 3, 6, 9)]


def test_import_makes_a_loadable_data_set(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    a = write_bag(tmp_path / "day.bag", ros1=True)
    b = write_bag(tmp_path / "night", ros1=False)
    import_bag(a, "/camera/image", out, every="0.5m", condition="day")
    import_bag(b, "/camera/compressed", out, every="0.5m", condition="night")
    assert (out / "images" / "day" / "000002.png").is_file()
    assert detect_loader(out) == "consolidated"
    ds = open_dataset(out)
    assert [p.id for p in ds] == ["day-night/000", "day-night/001", "day-night/002"]
    assert all(p.gt_shift is None and p.condition == "night" for p in ds)
    assert not ds.problems
    with pytest.raises(DataError, match="already imported"):
        import_bag(b, "/camera/compressed", out, every="0.5m")
    import_bag(b, "/camera/compressed", out, every="1s", overwrite=True, traversal="night")
    assert len(open_dataset(out)) == 3  # positions 0..4 by time; 3 of them exist in "day"


@pytest.mark.parametrize("encoding", ["utf-8", "utf-8-sig"])
def test_a_second_import_keeps_the_users_annotations(tmp_path: Path, encoding: str) -> None:
    # a spreadsheet's byte-order mark made every existing row's traversal read as missing (written
    # back empty), and a column the user added was dropped
    import csv

    out = tmp_path / "ds"
    import_bag(write_bag(tmp_path / "day.bag", ros1=True, n=4), "/camera/image", out, every="0.5m", condition="day")
    path = out / "consolidated.csv"
    with path.open(newline="") as f:
        rows = [{**r, "displacement": "12.5", "notes": "checked"} for r in csv.DictReader(f)]
    with path.open("w", newline="", encoding=encoding) as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    import_bag(write_bag(tmp_path / "night", ros1=False, n=4), "/camera/compressed", out, every="0.5m", condition="night")
    with path.open(newline="") as f:
        after = list(csv.DictReader(f))
    assert [r for r in after if r["traversal"] == "day"] == rows
    assert {r["traversal"] for r in after} == {"day", "night"} and all(
        r["notes"] == "" for r in after if r["traversal"] == "night"
    )
    assert [p.gt_shift for p in open_dataset(out)] == [None] * len(open_dataset(out))


def test_cli(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run.bag", ros1=True, n=4)
    result = CliRunner().invoke(
        app, ["import-bag", str(bag), "--topic", "/camera/color", "--every", "0.5s", "--out", str(tmp_path / "ds")]
    )
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "ds" / "images" / "run").glob("*.png"))) == 4


def test_cli_prints_a_bounded_number_of_skipped_frames(tmp_path: Path, monkeypatch) -> None:
    """Before: every skipped frame of the bag had its own line (a bag of broken frames scrolled for minutes)."""
    import tralign.datasets.rosbag as rosbag
    from tralign.cli.common import MAX_PRINTED_PROBLEMS

    info = {"problems": [f"message {i}: broken" for i in range(500)], "odometry": None, "traversal": "run"}
    info |= {"kept": 0, "messages": 500, "csv": str(tmp_path / "ds" / "consolidated.csv")}
    monkeypatch.setattr(rosbag, "import_bag", lambda *args, **kwargs: info)
    result = CliRunner().invoke(app, ["import-bag", str(tmp_path / "run.bag"), "--topic", "/cam", "--out", str(tmp_path / "ds")])
    assert result.exit_code == 0, result.output
    assert result.output.count("skipped frame:") == MAX_PRINTED_PROBLEMS + 1
    assert f"... and {500 - MAX_PRINTED_PROBLEMS} more" in result.output


def test_clear_errors(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "run.bag", ros1=True, n=2)
    with pytest.raises(DataError, match="image topics: /camera/image"):
        read_frames(bag, "/nope")
    with pytest.raises(DataError, match="not an image topic"):
        read_frames(bag, "/odom")
    with pytest.raises(ConfigError, match=r"0.5m or 2s"):
        parse_every("5 furlongs")
    with pytest.raises(DataError, match="bag not found"):
        read_frames(tmp_path / "missing.bag", "/camera/image")
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n garbage")
    with pytest.raises(DataError, match=r"junk.bag"):
        read_frames(tmp_path / "junk.bag", "/camera/image")


def test_import_into_a_data_set_keeps_its_own_columns(tmp_path: Path) -> None:
    """Before: consolidated.csv was rewritten with import-bag's columns only, so an existing data
    set's extra columns (notes, annotator) vanished from its rows."""
    out = tmp_path / "ds"
    (out / "images" / "A000").mkdir(parents=True)
    cv2.imwrite(str(out / "images" / "A000" / "000.png"), frame(0))
    (out / "consolidated.csv").write_text(
        "traversal,position,displacement,condition,uncertain,image,notes,annotator\n"
        "A000,0,12.5,day,,images/A000/000.png,tree fell,anna\n"
    )
    import_bag(write_bag(tmp_path / "run.bag", ros1=True, n=2), "/camera/image", out)
    rows = list(csv.DictReader((out / "consolidated.csv").open(newline="")))
    assert rows[0]["notes"] == "tree fell" and rows[0]["annotator"] == "anna" and rows[0]["displacement"] == "12.5"
    assert [r["traversal"] for r in rows] == ["A000", "run", "run"] and rows[1]["notes"] == ""


@pytest.mark.parametrize("name", ["..", ".", "..."])
def test_a_traversal_name_of_dots_is_refused(tmp_path: Path, name: str) -> None:
    """Before: --name .. made OUT/images/.. (OUT itself) the traversal's folder, and a second
    import with --overwrite deleted every PNG of the user's in OUT."""
    bag = write_bag(tmp_path / "run.bag", ros1=True, n=2)
    out = tmp_path / "ds"
    out.mkdir()
    cv2.imwrite(str(out / "mine.png"), frame(0))
    for _ in range(2):
        with pytest.raises(ConfigError, match="traversal name"):
            import_bag(bag, "/camera/image", out, traversal=name, overwrite=True)
    assert sorted(p.name for p in out.rglob("*")) == ["mine.png"]


def test_no_frame_kept_says_why(tmp_path: Path) -> None:
    """Before: a topic of frames that cannot be decoded (a Bayer camera) failed with 'no frames
    kept from topic (3 messages)' only: the frames' problems were printed after a success."""
    ts, writer, serialize = open_bag(tmp_path / "cam.bag", ros1=True)
    T = ts.types
    events = []
    for k in range(3):
        header = T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=k + 1, nanosec=0), frame_id="c")
        data = np.zeros(64 * 40, np.uint8)
        msg = T["sensor_msgs/msg/Image"](
            header=header, height=40, width=64, encoding="bayer_rggb8", is_bigendian=0, step=64, data=data
        )
        events.append(((k + 1) * SEC, "/cam", msg, "sensor_msgs/msg/Image"))
    write_events(writer, ts, serialize, events)
    with pytest.raises(DataError, match=r"3 messages\); 3 skipped, the first: .*unsupported image encoding 'bayer_rggb8'"):
        import_bag(tmp_path / "cam.bag", "/cam", tmp_path / "ds")


def test_a_row_longer_than_the_header_stops_the_import(tmp_path: Path) -> None:
    """Before: the user's row A000,0,12,5,day,0,images/A000/000.png (a decimal comma) was
    written back as A000,0,12,5,day,0 under the header's six columns: its image path, past
    the header, was dropped for good, and the 5 became the condition."""
    out = tmp_path / "ds"
    (out / "images" / "A000").mkdir(parents=True)
    cv2.imwrite(str(out / "images" / "A000" / "000.png"), frame(0))
    text = "traversal,position,displacement,condition,uncertain,image\nA000,0,12,5,day,0,images/A000/000.png\n"
    (out / "consolidated.csv").write_text(text)
    with pytest.raises(DataError, match=r"consolidated.csv:2: a row has 7 values, the header 6 columns.*nothing imported"):
        import_bag(write_bag(tmp_path / "run.bag", ros1=True, n=2), "/camera/image", out)
    assert (out / "consolidated.csv").read_text() == text and not (out / "images" / "run").exists()


@pytest.mark.parametrize("listed", [False, True])
def test_pngs_the_manifest_does_not_list_are_not_overwritten_without_overwrite(tmp_path: Path, listed: bool) -> None:
    """Before: a folder images/NAME holding PNGs that consolidated.csv does not list (an import
    stopped before its CSV was written, the user's own frames, or no CSV at all) was written into
    without --overwrite: same-named frames replaced, the others left among the new import's."""
    bag = write_bag(tmp_path / "run.bag", ros1=True, n=4)
    out = tmp_path / "ds"
    if listed:  # another traversal in the manifest: its rows are kept, but they do not list images/run
        import_bag(bag, "/camera/image", out, traversal="other")
    folder = out / "images" / "run"
    folder.mkdir(parents=True)
    for name in ("000000.png", "000099.png"):
        cv2.imwrite(str(folder / name), frame(7))
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    csv_before = (out / "consolidated.csv").read_bytes() if listed else None
    with pytest.raises(DataError, match=r"images/run: already holds 2 PNG.*--overwrite") as err:
        import_bag(bag, "/camera/image", out)
    assert err.value.path == folder
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # nothing written or deleted
    assert ((out / "consolidated.csv").read_bytes() if listed else None) == csv_before
    info = import_bag(bag, "/camera/image", out, overwrite=True)
    assert sorted(p.name for p in folder.iterdir()) == [f"{k:06d}.png" for k in range(info["kept"])]
    rows = list(csv.DictReader((out / "consolidated.csv").open(newline="")))
    assert [r["image"] for r in rows if r["traversal"] == "run"] == [f"images/run/{k:06d}.png" for k in range(info["kept"])]


def test_pngs_of_another_traversal_are_never_deleted(tmp_path: Path) -> None:
    """--overwrite replaces the traversal's own frames, not the files another traversal's rows list."""
    bag = write_bag(tmp_path / "run.bag", ros1=True, n=3)
    out = tmp_path / "ds"
    import_bag(bag, "/camera/image", out, traversal="other")
    rows = list(csv.DictReader((out / "consolidated.csv").open(newline="")))
    (out / "images" / "run").mkdir()
    moved = out / "images" / "run" / "000000.png"
    (out / rows[0]["image"]).rename(moved)  # the user moved one of other's frames under images/run and said so
    rows[0]["image"] = "images/run/000000.png"
    with (out / "consolidated.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with pytest.raises(DataError, match="other"):
        import_bag(bag, "/camera/image", out, overwrite=True)
    assert moved.is_file()


# --- 16-bit frames with fewer significant bits -------------------------------------------------


def mono16_msg(img: np.ndarray, encoding: str = "mono16", bigendian: bool = False, pad: int = 0) -> SimpleNamespace:
    data = img.astype(">u2" if bigendian else "<u2").tobytes()
    step = img.shape[1] * 2 + pad
    rows = np.zeros((img.shape[0], step), np.uint8)
    rows[:, : img.shape[1] * 2] = np.frombuffer(data, np.uint8).reshape(img.shape[0], -1)
    return SimpleNamespace(
        height=img.shape[0], width=img.shape[1], encoding=encoding, is_bigendian=int(bigendian), step=step, data=rows.ravel()
    )


def png16_msg(img: np.ndarray) -> SimpleNamespace:
    _ok, data = cv2.imencode(".png", img)
    return SimpleNamespace(format="png", data=np.frombuffer(data.tobytes(), np.uint8))


SIXTEEN_BIT_MESSAGES = {
    "mono16": lambda img: (mono16_msg(img, pad=6), "sensor_msgs/msg/Image"),
    "16UC1 big-endian": lambda img: (mono16_msg(img, "16UC1", bigendian=True), "sensor_msgs/msg/Image"),
    "16-bit PNG": lambda img: (png16_msg(img), "sensor_msgs/msg/CompressedImage"),
    "16-bit colour PNG": lambda img: (png16_msg(np.dstack([img] * 3)), "sensor_msgs/msg/CompressedImage"),
}


@pytest.mark.parametrize("kind", list(SIXTEEN_BIT_MESSAGES))
def test_a_12_bit_frame_in_16_bits_keeps_its_grey_levels_with_image_bits_12(kind: str) -> None:
    """Before: every 16-bit frame was ``>> 8``, so a 12-bit camera's 0..4095 became 0..15 (a black
    frame); the default still does that, ``image_bits=12`` gives the full 0..255."""
    scene = textured_image(width=64, height=40, seed=3)
    assert scene.min() == 0 and scene.max() == 255
    msg, msgtype = SIXTEEN_BIT_MESSAGES[kind](twelve_bit(scene))
    default = decode_image(msg, msgtype)
    twelve = decode_image(msg, msgtype, image_bits=12)
    if default.ndim == 3:
        assert np.array_equal(default[..., 0], default[..., 2]) and np.array_equal(twelve[..., 0], twelve[..., 2])
        default, twelve = default[..., 0], twelve[..., 0]
    assert default.dtype == twelve.dtype == np.uint8
    np.testing.assert_array_equal(default, scene >> 4)  # the old result, unchanged: at most 16 grey levels
    assert default.max() == 15
    np.testing.assert_array_equal(twelve, scene)
    assert twelve.min() == 0 and twelve.max() == 255


def test_image_bits_clips_values_above_its_range_and_16_is_the_top_byte() -> None:
    values = np.array([[0, 15, 16, 4095, 4096, 40000, 65535]] * 16, np.uint16)
    msg = mono16_msg(values)
    assert decode_image(msg, "sensor_msgs/msg/Image", image_bits=12)[0].tolist() == [0, 0, 1, 255, 255, 255, 255]
    assert decode_image(msg, "sensor_msgs/msg/Image", image_bits=10)[0].tolist() == [0, 3, 4, 255, 255, 255, 255]
    assert decode_image(msg, "sensor_msgs/msg/Image", image_bits=16)[0].tolist() == [0, 0, 0, 15, 16, 156, 255]


@pytest.mark.parametrize("bits", [8, 17, 0, True, 12.0, "12"])
def test_image_bits_outside_9_to_16_is_refused(tmp_path: Path, bits) -> None:
    bag = write_bag(tmp_path / "run.bag", ros1=True, n=1)
    with pytest.raises(ConfigError, match=r"image_bits must be a whole number of significant bits from 9 to 16"):
        read_frames(bag, "/camera/image", image_bits=bits)
    with pytest.raises(ConfigError, match=r"from 9 to 16"):
        decode_image(mono16_msg(np.zeros((16, 16), np.uint16)), "sensor_msgs/msg/Image", image_bits=bits)


def write_mono16_bag(path: Path, scenes: list[np.ndarray]) -> Path:
    ts, writer, serialize = open_bag(path, ros1=False)
    T = ts.types
    events = []
    for k, scene in enumerate(scenes):
        t = T0 + k * SEC
        msg = mono16_msg(twelve_bit(scene, seed=k))
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // SEC, nanosec=0), frame_id="cam")
        image = T["sensor_msgs/msg/Image"](
            header=header, height=msg.height, width=msg.width, encoding="mono16", is_bigendian=0, step=msg.step, data=msg.data
        )
        events.append((t, "/camera/mono16", image, "sensor_msgs/msg/Image"))
    write_events(writer, ts, serialize, events)
    return path


def test_import_bag_and_its_cli_take_the_image_bits(tmp_path: Path) -> None:
    scenes = [frame(k) for k in range(3)]
    bag = write_mono16_bag(tmp_path / "night", scenes)
    import_bag(bag, "/camera/mono16", tmp_path / "old", traversal="night")
    result = CliRunner().invoke(
        app, ["import-bag", str(bag), "--topic", "/camera/mono16", "--image-bits", "12", "--out", str(tmp_path / "new")]
    )
    assert result.exit_code == 0, result.output
    for k, scene in enumerate(scenes):
        old = cv2.imread(str(tmp_path / "old" / "images" / "night" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
        new = cv2.imread(str(tmp_path / "new" / "images" / "night" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(old, scene >> 4)
        np.testing.assert_array_equal(new, scene)
    assert new.dtype == np.uint8 and new.max() - new.min() > 200
    refused = CliRunner().invoke(
        app, ["import-bag", str(bag), "--topic", "/camera/mono16", "--image-bits", "8", "--out", str(tmp_path / "x")]
    )
    assert refused.exit_code == 2 and "--image-bits" in refused.output and "greater than or equal to 9" in refused.output, (
        refused.output
    )
    assert not (tmp_path / "x").exists()
