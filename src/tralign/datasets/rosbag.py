"""Frames from ROS 1 and ROS 2 bags (via the pure-Python ``rosbags`` package).

``import_bag`` reads one camera topic (``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``)
and, when the bag has ``nav_msgs/Odometry``, the distance travelled (the sum of the
odometry positions' steps in x, y, z, interpolated at each image's bag time). It keeps a frame
every ``0.5m`` of travel, every ``2s``, or every frame, and writes them in the thesis's
Consolidated layout (``tralign.datasets.consolidated``), one traversal per bag::

    OUT/images/<traversal>/<position:06d>.png     lossless copies of the kept frames
    OUT/consolidated.csv                          traversal, position, displacement (empty),
                                                  condition, uncertain, image, stamp_ns,
                                                  time_s, distance_m, topic, bag
                                                  (and any other columns the file
                                                  already had, kept as they were)

With ``--every 0.5m`` the position is the index of the 0.5 m step along the path, so the
traversals of several bags imported into one OUT line up by distance, and
``tralign evaluate OUT`` pairs every traversal with the first (the map). The ground truth is
left empty (unknown) until someone annotates the ``displacement`` column.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError, DataError
from tralign.images.io import DEFAULT_MAX_PIXELS, check_image_bits, encoded_header_size, megapixels, sixteen_to_uint8

if TYPE_CHECKING:
    import numpy as np

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
EVERY = re.compile(r"^\s*(?P<value>\d+(?:\.\d+)?)\s*(?P<unit>m|s)\s*$")
CSV_COLUMNS = [
    "traversal",
    "position",
    "displacement",
    "condition",
    "uncertain",
    "image",
    "stamp_ns",
    "time_s",
    "distance_m",
    "topic",
    "bag",
]


@dataclass(frozen=True)
class Frame:
    """A kept frame: bag time and header stamp in ns, travelled distance in m (or None)."""

    position: int
    bag_time_ns: int
    stamp_ns: int
    distance_m: float | None
    image: np.ndarray


def parse_every(text: str | None) -> tuple[float, str] | None:
    """``"0.5m"`` -> ``(0.5, "m")``, ``"2s"`` -> ``(2.0, "s")``, None/``"all"`` -> None."""
    if text is None or text.strip().lower() in ("", "all", "every"):
        return None
    m = EVERY.match(text.lower())
    if not m or float(m.group("value")) <= 0:
        raise ConfigError(f"--every must look like 0.5m or 2s (a positive number of metres or seconds), not {text!r}")
    return float(m.group("value")), m.group("unit")


_CHANNELS = {"mono8": 1, "8uc1": 1, "bgr8": 3, "rgb8": 3, "8uc3": 3, "bgra8": 4, "rgba8": 4, "8uc4": 4, "mono16": 1, "16uc1": 1}


def decode_image(msg: Any, msgtype: str, max_pixels: int | None = DEFAULT_MAX_PIXELS, image_bits: int = 16) -> np.ndarray:
    """A ROS image message as a uint8 grayscale or BGR array (a DataError for an empty one, or
    for a compressed one whose header claims more than ``max_pixels``). A 16-bit image (mono16,
    16UC1, a 16-bit PNG) has ``image_bits`` significant bits (:func:`~tralign.images.io.sixteen_to_uint8`)."""
    img = _decode(msg, msgtype, max_pixels, image_bits)
    if img.size == 0:
        raise DataError(f"empty {img.shape[1] if img.ndim > 1 else 0}x{img.shape[0]} image")
    return img


def _decode(msg: Any, msgtype: str, max_pixels: int | None, image_bits: int) -> np.ndarray:
    import cv2  # on use, here and below: discovering the loaders (the CLI's --loader choices) imports no OpenCV
    import numpy as np

    if msgtype.endswith("CompressedImage"):
        data = np.asarray(msg.data, dtype=np.uint8)
        # from the header, before decoding: a 0.9 MB PNG frame of 30000x30000 decoded to 1.8 GB
        size = encoded_header_size(io.BytesIO(data.tobytes())) if max_pixels and data.size else None
        if max_pixels and size is not None and size[0] * size[1] > max_pixels:
            shown = f"{size[0]}x{size[1]}" if size[1] > 1 else f"{size[0]} pixels"
            raise DataError(f"compressed image is {shown} (from its header), above the limit of {megapixels(max_pixels)}")
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if img is None:
            raise DataError(f"cannot decode compressed image (format {msg.format!r})")
        if img.dtype == np.uint16:
            img = sixteen_to_uint8(img, image_bits)
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR) if img.ndim == 3 and img.shape[2] == 4 else img
    encoding = msg.encoding.lower()
    if encoding not in _CHANNELS:
        raise DataError(f"unsupported image encoding {msg.encoding!r} (supported: {', '.join(sorted(_CHANNELS))})")
    channels = _CHANNELS[encoding]
    sixteen = encoding in ("mono16", "16uc1")
    dtype = np.dtype(">u2" if msg.is_bigendian else "<u2") if sixteen else np.dtype(np.uint8)
    row_bytes = msg.width * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if msg.step < row_bytes or data.size < msg.step * msg.height:
        raise DataError(
            f"image data of {data.size} bytes too short for {msg.width}x{msg.height} {msg.encoding} (step {msg.step})"
        )
    # Rows may be padded to ``step`` bytes: cut the padding before reinterpreting.
    rows = data[: msg.step * msg.height].reshape(msg.height, msg.step)[:, :row_bytes]
    img = np.ascontiguousarray(rows).view(dtype).reshape(msg.height, msg.width, channels)
    if sixteen:
        img = sixteen_to_uint8(img.astype(np.uint16), image_bits)
    if channels == 1:
        return img[:, :, 0].copy()
    if encoding.startswith("rgb"):
        return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR if channels == 4 else cv2.COLOR_RGB2BGR)
    return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR) if channels == 4 else img.copy()


def _stamp_ns(msg: object) -> int:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None:
        return 0
    nanos = getattr(stamp, "nanosec", getattr(stamp, "nsec", 0))
    return int(stamp.sec) * 1_000_000_000 + int(nanos)


def _reader(bag: Path) -> Any:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:  # pragma: no cover - rosbags is an optional dependency
        raise ConfigError("reading bags needs the 'rosbags' package: pip install 'tralign[bags]'") from None
    if not bag.exists():
        raise DataError("bag not found", path=bag)
    # ROS 1 bags carry their message definitions; ROS 2 bags may not, so default to a
    # typestore with the standard messages.
    return AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def read_frames(
    bag: str | Path,
    topic: str,
    every: str | None = None,
    odom_topic: str | None = None,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    image_bits: int = 16,
) -> tuple[list[Frame], dict[str, Any]]:
    """The kept frames of ``topic`` and facts about the bag (topics, odometry used, counts).
    A compressed frame whose header claims more than ``max_pixels`` is not decoded; 16-bit
    frames have ``image_bits`` significant bits (12: a 12-bit camera's 0..4095).

    Frames that cannot be decoded are skipped and listed in ``info["problems"]``.
    """
    import numpy as np

    bag = Path(bag)
    step = parse_every(every)
    check_image_bits(image_bits)  # before the bag is read: not one "skipped frame" per message
    try:
        reader_cm = _reader(bag)
        with reader_cm as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            if topic not in topics:
                images = [t for t, m in topics.items() if m in IMAGE_TYPES]
                raise DataError(f"no topic {topic!r} in the bag; image topics: {', '.join(images) or 'none'}", path=bag)
            if topics[topic] not in IMAGE_TYPES:
                raise DataError(f"topic {topic!r} is {topics[topic]}, not an image topic", path=bag)
            if odom_topic is None:
                odom_topic = next((t for t, m in topics.items() if m == ODOMETRY_TYPE), None)
            elif topics.get(odom_topic) != ODOMETRY_TYPE:
                raise DataError(f"odometry topic {odom_topic!r} is not nav_msgs/Odometry in this bag", path=bag)
            odo_t, odo_d = _odometry(reader, odom_topic) if odom_topic else (np.array([]), np.array([]))
            odo_t, odo_d, odo_problems = finite_odometry(odo_t, odo_d)
            if step is not None and step[1] == "m" and odo_t.size < 2:
                raise DataError("--every in metres needs nav_msgs/Odometry in the bag (none found)", path=bag)
            frames, problems, seen = _select(reader, topic, step, odo_t, odo_d, max_pixels, image_bits)
            problems = odo_problems + problems
    except DataError:
        raise
    except Exception as err:  # rosbags raises its own reader errors for corrupt or unknown files
        raise DataError(f"cannot read bag: {type(err).__name__}: {err}", path=bag) from None
    info = {"topics": topics, "odometry": odom_topic, "messages": seen, "kept": len(frames), "problems": problems}
    return frames, info


def _odometry(reader: Any, topic: str) -> tuple[np.ndarray, np.ndarray]:
    import numpy as np

    times, points = [], []
    for connection, t, raw in reader.messages(connections=[c for c in reader.connections if c.topic == topic]):
        msg = reader.deserialize(raw, connection.msgtype)
        p = msg.pose.pose.position
        times.append(t)
        points.append((p.x, p.y, p.z))
    if not times:
        return np.array([]), np.array([])
    order = np.argsort(times, kind="stable")
    xyz = np.asarray(points, float)[order]
    # A non-finite position is left out of the path (finite_odometry reports it): one NaN step
    # would make every later distance NaN.
    finite = np.isfinite(xyz).all(axis=1)
    steps = np.zeros(len(xyz))
    kept = np.flatnonzero(finite)
    if kept.size > 1:
        steps[kept[1:]] = np.linalg.norm(np.diff(xyz[kept], axis=0), axis=1)
    distance = np.cumsum(steps)
    distance[~finite] = np.nan
    return np.asarray(times, np.int64)[order], distance


def finite_odometry(times: np.ndarray, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The odometry samples whose position was finite, and a problem line for the others
    (NaN or inf in ``pose.pose.position``): they are left out, not interpolated through."""
    import numpy as np

    bad = ~np.isfinite(distance)
    if not bad.any():
        return times, distance, []
    shown = ", ".join(str(int(t)) for t in times[bad][:5]) + (" ..." if bad.sum() > 5 else "")
    problem = f"{int(bad.sum())} odometry message(s) with a non-finite position left out (at {shown} ns)"
    return times[~bad], distance[~bad], [problem]


class EverySelector:
    """Which frames to keep: every frame, one per ``step`` metres of travel or seconds of time.

    ``position(time_ns, distance)`` is the kept frame's position (the index of its step along
    the path or in time, or the frame's index without a step), or ``None`` to skip it. A kept
    frame that then cannot be decoded still uses up its step. Shared by ``import_bag`` and the
    ROS 2 teach node (``tralign.nav.teach``), so both keep the same frames of the same stream.
    """

    def __init__(self, step: tuple[float, str] | None):
        self.step = step
        self.seen = 0
        self.start_ns: int | None = None
        self.next_mark = 0.0

    def position(self, time_ns: int, distance: float | None) -> int | None:
        import numpy as np

        self.seen += 1
        self.start_ns = time_ns if self.start_ns is None else self.start_ns
        if self.step is None:
            return self.seen - 1
        value = distance if self.step[1] == "m" else (time_ns - self.start_ns) / 1e9
        if value is None:
            raise ConfigError("a frame spacing in metres needs odometry")
        if value + 1e-9 < self.next_mark:
            return None
        position = int(np.floor(value / self.step[0] + 1e-9))
        self.next_mark = (position + 1) * self.step[0]
        return position


def _select(
    reader: Any,
    topic: str,
    step: tuple[float, str] | None,
    odo_t: np.ndarray,
    odo_d: np.ndarray,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    image_bits: int = 16,
) -> tuple[list[Frame], list[str], int]:
    import numpy as np

    frames: list[Frame] = []
    problems: list[str] = []
    selector = EverySelector(step)
    for connection, t, raw in reader.messages(connections=[c for c in reader.connections if c.topic == topic]):
        distance = float(np.interp(t, odo_t, odo_d)) if odo_t.size >= 2 else None
        position = selector.position(t, distance)
        if position is None:
            continue
        try:
            msg = reader.deserialize(raw, connection.msgtype)
            image = decode_image(msg, connection.msgtype, max_pixels, image_bits)
        except Exception as err:
            problems.append(f"message {selector.seen} at {t} ns: {err}")
            continue
        frames.append(Frame(position, int(t), _stamp_ns(msg) or int(t), distance, image))
    return frames, problems, selector.seen


def csv_row(
    frame: Frame, traversal: str, image: str, first_time_ns: int, condition: str, topic: str, source: str
) -> dict[str, str]:
    """The consolidated.csv row of a kept frame (``image`` relative to the data-set folder)."""
    return {
        "traversal": traversal,
        "position": str(frame.position),
        "displacement": "",
        "condition": condition,
        "uncertain": "0",
        "image": image,
        "stamp_ns": str(frame.stamp_ns),
        "time_s": f"{(frame.bag_time_ns - first_time_ns) / 1e9:.6f}",
        "distance_m": "" if frame.distance_m is None else f"{frame.distance_m:.4f}",
        "topic": topic,
        "bag": source,
    }


def other_traversals(
    csv_path: Path, traversal: str, overwrite: bool, hint: str = "pass --overwrite or --name"
) -> list[dict[str, str]]:
    """The rows of ``csv_path`` (if any) of every traversal but ``traversal``; a DataError if
    ``traversal`` is there already and ``overwrite`` is false."""
    from tralign.files import open_text

    if not csv_path.is_file():
        return []
    # as the consolidated loader reads it: a byte-order mark (a spreadsheet saved it) is not part
    # of the first column's name, nor are spaces around a name; otherwise every row's traversal
    # read as missing and was written back empty
    with open_text(csv_path, what="ground-truth file") as f:
        reader = csv.DictReader(f)
        try:
            if reader.fieldnames is not None:
                reader.fieldnames = [c.strip() for c in reader.fieldnames]
            existing = []
            for row in reader:
                # cells past the header (an unquoted decimal comma) have no column to be written
                # back under: rewriting the file would drop them for good
                if row.get(None):
                    raise DataError(
                        f"a row has {len(row) - 1 + len(row[None])} values, the header {len(row) - 1} columns "
                        "(quote a value holding a comma); fix it first: nothing imported",
                        path=csv_path,
                        line=reader.line_num,
                    )
                existing.append(row)
        except (csv.Error, UnicodeDecodeError) as err:
            raise DataError(f"unreadable CSV ({err}); nothing imported", path=csv_path) from None
    if any(r.get("traversal") == traversal for r in existing) and not overwrite:
        raise DataError(f"traversal {traversal!r} already imported here; {hint}", path=csv_path)
    return [r for r in existing if r.get("traversal") != traversal]


def write_csv(csv_path: Path, rows: list[dict[str, str]]) -> None:
    """Write consolidated.csv atomically (a temporary file renamed over it): a reader or a crash
    never sees half a file. Columns beyond :data:`CSV_COLUMNS` that rows already in the file
    have (a user's annotations) are kept, after tralign's."""
    # a long row's surplus cells come from csv.DictReader under the key None: not a column
    extra = list(dict.fromkeys(k for row in rows for k in row if isinstance(k, str) and k not in CSV_COLUMNS))
    tmp = csv_path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=[*CSV_COLUMNS, *extra], restval="", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(csv_path)


def check_traversal_name(traversal: str) -> None:
    if not re.fullmatch(r"[A-Za-z0-9_.\-]+", traversal):
        raise ConfigError(f"traversal name {traversal!r} may only use letters, digits, '_', '-', '.'")
    # the name is a folder under OUT/images: '..' was OUT itself, and --overwrite deleted the
    # user's own PNGs there ('.' was OUT/images)
    if not traversal.strip("."):
        raise ConfigError(f"traversal name {traversal!r} needs a letter, digit, '_' or '-' (it names a folder under images/)")


def check_frames_folder(
    folder: Path,
    out: Path,
    kept_rows: list[dict[str, str]],
    overwrite: bool,
    flags: tuple[str, str] = ("--overwrite", "--name NAME"),
) -> None:
    """A DataError naming ``folder`` (the new traversal's frames) if it holds PNG files the import
    would mix its own with or delete: files that the manifest's other traversals (``kept_rows``)
    list, always; without ``overwrite``, any PNG at all (the traversal is not in the manifest
    then: an import that stopped before writing its CSV, or the user's own files). Before, those
    were written over where the names met and kept beside the new frames where they did not.
    ``flags``: how the user asks to overwrite and to name another traversal (the message says it)."""
    overwrite_flag, name_flag = flags
    pngs = sorted(folder.glob("*.png")) if folder.is_dir() else []
    if not pngs:
        return
    listed = {(out / row["image"]).resolve(): row.get("traversal") or "?" for row in kept_rows if row.get("image")}
    others = [png for png in pngs if png.resolve() in listed]
    if others:
        owners = ", ".join(sorted({listed[png.resolve()] for png in others}))
        raise DataError(
            f"holds {_png_files(len(others))} that consolidated.csv lists for traversal {owners} (the first: {others[0].name}); "
            f"use another traversal name ({name_flag}): nothing imported",
            path=folder,
        )
    if not overwrite:
        raise DataError(
            f"already holds {_png_files(len(pngs))} that consolidated.csv does not list (the first: {pngs[0].name}: an "
            f"import that stopped before its CSV was written, or files of your own); {overwrite_flag} replaces them, "
            f"{name_flag} imports into another folder: nothing imported",
            path=folder,
        )


def _png_files(n: int) -> str:
    return f"{n} PNG file{'' if n == 1 else 's'}"


def import_bag(
    bag: str | Path,
    topic: str,
    out: str | Path,
    every: str | None = None,
    traversal: str | None = None,
    condition: str = "",
    odom_topic: str | None = None,
    overwrite: bool = False,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    image_bits: int = 16,
) -> dict[str, Any]:
    """Extract frames of ``topic`` into the data set folder ``out`` as traversal ``traversal``
    (default: the bag's name). Other traversals already in ``out`` are kept. 16-bit frames have
    ``image_bits`` significant bits (see :func:`read_frames`). Returns the ``read_frames`` info
    plus ``traversal`` and ``csv``."""
    import cv2

    bag, out = Path(bag), Path(out)
    if traversal is None:
        traversal = bag.stem if bag.is_file() else bag.name  # ROS 2 bags are folders
    check_traversal_name(traversal)
    frames, info = read_frames(bag, topic, every=every, odom_topic=odom_topic, max_pixels=max_pixels, image_bits=image_bits)
    if not frames:
        # the CLI lists the skipped frames only after a successful import: without the reason here,
        # a camera in an unsupported encoding (bayer_rggb8) read as an empty topic
        skipped = info["problems"]
        why = f"; {len(skipped)} skipped, the first: {skipped[0]}" if skipped else ""
        raise DataError(f"no frames kept from topic {topic!r} ({info['messages']} messages){why}", path=bag)
    csv_path = out / "consolidated.csv"
    kept_rows = other_traversals(csv_path, traversal, overwrite)
    folder = out / "images" / traversal
    check_frames_folder(folder, out, kept_rows, overwrite)
    if folder.exists() and overwrite:
        for old in folder.glob("*.png"):
            old.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    problems = info["problems"]
    for frame in frames:
        name = f"{frame.position:06d}.png"
        try:
            written = cv2.imwrite(str(folder / name), frame.image)
        except cv2.error:
            written = False
        if not written:  # this frame only: the CSV still lists every frame that was written
            problems.append(f"frame at {frame.bag_time_ns} ns: cannot write {folder / name}")
            continue
        rows.append(csv_row(frame, traversal, f"images/{traversal}/{name}", frames[0].bag_time_ns, condition, topic, bag.name))
    if not rows:
        raise DataError(f"no frame could be written to {folder}", path=bag)
    write_csv(csv_path, [*kept_rows, *rows])
    return {**info, "traversal": traversal, "csv": csv_path}
