"""Issue 25, items 2, 3, 4 and 11: hostile files are refused before they are parsed or read
whole. Whatever could crash, hang or exhaust memory on a regression runs in a child process
with a time limit and a capped address space (tests/faults/helpers.run_bounded)."""

from __future__ import annotations

import os
import shutil
import textwrap

import cv2
import numpy as np
import pytest
from helpers import alias_bomb, run_bounded, sample_images, tralign_bounded, write_csv

from tralign.datasets import sample_path
from tralign.errors import ConfigError, DataError
from tralign.evaluation.experiment import Experiment
from tralign.images import check_filestorage

DEEP = 200_000
#: content that OpenCV parses as XML or JSON whatever the file is called
XML_BOMB = '<?xml version="1.0"?>\n<opencv_storage>\n' + "<a>" * DEEP
JSON_BOMB = '{"a": ' * DEEP


# --- item 2: FileStorage depth by content --------------------------------------------------


@pytest.mark.parametrize(("name", "text"), [("m.yaml", XML_BOMB), ("m.yml", XML_BOMB), ("m.xml", JSON_BOMB)])
def test_filestorage_depth_is_measured_by_content_not_by_name(tmp_path, name, text):
    (tmp_path / name).write_text(text)
    with pytest.raises(DataError, match="nests"):
        check_filestorage(tmp_path / name)


def _bearnav_folder(folder):
    from conftest import textured_image

    img = cv2.cvtColor(textured_image(width=96, height=48), cv2.COLOR_GRAY2BGR)
    folder.mkdir()
    for name in ("a_0.000.yaml", "a_1.000.yaml", "b_0.000.yaml"):
        fs = cv2.FileStorage(str(folder / name), cv2.FILE_STORAGE_WRITE)
        fs.write("Image", img)
        fs.release()
    (folder / "b_1.000.yaml").write_text(XML_BOMB)
    return folder


def test_xml_in_a_bearnav_map_file_is_refused_not_a_segfault(tmp_path):
    folder = _bearnav_folder(tmp_path / "maps")
    code = textwrap.dedent(
        f"""
        from tralign.api import Map
        from tralign.datasets import open_dataset
        from tralign.errors import DataError
        ds = open_dataset({str(folder)!r})
        print("problems:", [str(p) for p in ds.problems])
        try:
            Map.from_folder({str(folder)!r}, traversal="b")
        except DataError as err:
            print("refused:", err)
        """
    )
    out = run_bounded(["-c", code], timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]  # -11 / 139 was OpenCV's stack overflow
    assert "b_1.000.yaml" in out.stdout and "nests" in out.stdout and "refused:" in out.stdout


def test_xml_in_a_yaml_image_is_an_input_error_in_evaluate(tmp_path):
    (a, b), _ = sample_images(tmp_path, n=2, scale=0.25)
    (tmp_path / "bomb.yaml").write_text(XML_BOMB)
    write_csv(tmp_path / "m.csv", [{"map": a, "live": b, "gt": 0}, {"map": a, "live": "bomb.yaml", "gt": 0}])
    run = tralign_bounded("evaluate", tmp_path / "m.csv", "-m", "ncc", "-o", tmp_path / "run", "-q")
    assert run.returncode == 3, run.stderr[-2000:]  # finished, with an input error
    assert "input error" in run.stderr and "bomb.yaml" in run.stderr and "nests" in run.stderr


# --- item 3: special and huge files --------------------------------------------------------


def _special(kind: str, path):
    path.unlink()
    if kind == "dev-zero":
        path.symlink_to("/dev/zero")
    elif kind == "fifo":
        os.mkfifo(path)
    else:  # a 64 GB sparse file: no disk used, a MemoryError when read whole
        with path.open("wb") as f:
            f.truncate(64 << 30)


@pytest.mark.parametrize("kind", ["dev-zero", "fifo", "sparse-64gb"])
def test_special_and_huge_images_are_refused_unread(tmp_path, kind):
    root = tmp_path / "sample"
    shutil.copytree(sample_path(), root)
    victim = root / "season_01" / "000000030.jpg"
    _special(kind, victim)
    # The checksum that every evaluate computes first, then validate and evaluate themselves:
    # each read /dev/zero until the OOM killer, hung on the FIFO, or raised MemoryError.
    code = f"from tralign.datasets import open_dataset\nprint(open_dataset({str(root)!r}).checksum())"
    out = run_bounded(["-c", code], memory_bytes=2 << 30, timeout=60)
    assert out.returncode == 0 and len(out.stdout.strip()) == 64, out.stderr[-2000:]
    checked = tralign_bounded("validate", root, memory_bytes=2 << 30, timeout=60)
    assert checked.returncode == 1 and "000000030.jpg" in checked.stderr and "refused" in checked.stderr, checked.stderr
    run = tralign_bounded("evaluate", root, "-m", "ncc", "-o", tmp_path / "run", "-q", memory_bytes=2 << 30, timeout=120)
    assert run.returncode == 3, run.stderr[-2000:]  # finished, with an input error
    assert "input error" in run.stderr and "000000030.jpg" in run.stderr and "done: 10 evaluations" in run.stderr


def test_a_fifo_as_ground_truth_is_a_loader_problem_not_a_hang(tmp_path):
    root = tmp_path / "sample"
    shutil.copytree(sample_path(), root)
    gt = root / "season_01" / "displacements.txt"
    gt.unlink()
    os.mkfifo(gt)
    checked = tralign_bounded("validate", root, timeout=60)
    assert checked.returncode == 1 and "displacements.txt" in checked.stderr and "FIFO" in checked.stderr


# --- item 4: alias bombs in experiment files -----------------------------------------------

LAUGHS = alias_bomb("datasets: [x]\nout: run\nmethods: *i\n")


def test_an_alias_bomb_in_an_experiment_file_is_refused_at_once(tmp_path):
    (tmp_path / "exp.yaml").write_text(LAUGHS)
    code = (
        "from tralign.evaluation.experiment import Experiment\n"
        "from tralign.errors import ConfigError\n"
        f"try:\n    Experiment.from_file({str(tmp_path / 'exp.yaml')!r})\n"
        "except ConfigError as err:\n    print('refused:', err)\n"
    )
    out = run_bounded(["-c", code], memory_bytes=2 << 30, timeout=30)  # was 53 s and 3.5 GB, one level more: all memory
    assert out.returncode == 0 and "refused:" in out.stdout and "aliases expand" in out.stdout, out.stderr[-1000:]


def test_experiment_files_keep_their_yaml_messages(tmp_path):
    (tmp_path / "exp.yaml").write_text("datasets: [x]\nmethods: [sift\nout: run\n")
    with pytest.raises(ConfigError, match=r"exp.yaml:\d+: not valid YAML"):
        Experiment.from_file(tmp_path / "exp.yaml")
    (tmp_path / "deep.yaml").write_text("methods: " + "[" * 20_000 + "]" * 20_000 + "\n")
    with pytest.raises(ConfigError, match="nests too deeply"):
        Experiment.from_file(tmp_path / "deep.yaml")


# --- item 11: --max-pixels from the header -------------------------------------------------


def test_max_pixels_is_checked_on_the_header_before_decoding(tmp_path, monkeypatch):
    from tralign.evaluation.tasks import FailedImage, prepare_image
    from tralign.types import ImageRef

    path = tmp_path / "big.png"
    cv2.imwrite(str(path), np.zeros((5000, 6000), np.uint8))  # 30 MP; a 30000x30000 one is 0.9 MB and 1.9 GB decoded

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded an image that its header already refuses")

    monkeypatch.setattr(cv2, "imdecode", no_decoding)
    item = prepare_image(make_ncc(), ImageRef(path), max_pixels=24_000_000)
    assert isinstance(item, FailedImage) and item.status == "error"
    assert "6000x5000" in item.reason and "from its header" in item.reason and "big.png" in item.reason


def make_ncc():
    from tralign.methods import make_method

    return make_method("ncc")


# The formats OpenCV decodes that Pillow cannot read a header of: a 9 MB run-length HDR file
# of 12000x12000 decoded to 2.3 GB (32-bit floats) before its size was checked.
OPENCV_ONLY_HEADERS = {
    "hdr": b"#?RADIANCE\n# made by hand\nFORMAT=32-bit_rle_rgbe\n\n-Y 12000 +X 11000\n\x02\x02\x2a\xf8",
    "pfm": b"PF\n11000 12000\n-1.0\n" + bytes(64),
    "pam": b"P7\nWIDTH 11000\nHEIGHT 12000\nDEPTH 1\nMAXVAL 255\nTUPLTYPE GRAYSCALE\nENDHDR\n" + bytes(64),
}


@pytest.mark.parametrize("kind", sorted(OPENCV_ONLY_HEADERS))
def test_max_pixels_is_checked_on_headers_that_only_opencv_reads(tmp_path, monkeypatch, kind):
    from tralign.evaluation.tasks import FailedImage, prepare_image
    from tralign.types import ImageRef

    path = tmp_path / "big.png"  # OpenCV goes by the content, not by the name
    path.write_bytes(OPENCV_ONLY_HEADERS[kind])

    def no_decoding(*args, **kwargs):  # so no regression can allocate what the header claims
        raise AssertionError("decoded an image that its header already refuses")

    monkeypatch.setattr(cv2, "imdecode", no_decoding)
    item = prepare_image(make_ncc(), ImageRef(path), max_pixels=24_000_000)
    assert isinstance(item, FailedImage) and item.status == "error"
    assert "11000x12000" in item.reason and "from its header" in item.reason and "big.png" in item.reason


@pytest.mark.parametrize("kind", sorted(OPENCV_ONLY_HEADERS))
def test_small_opencv_only_images_still_load(tmp_path, kind):
    from tralign.evaluation.tasks import PreparedImage, prepare_image
    from tralign.images.io import image_header_size
    from tralign.types import ImageRef

    path = tmp_path / f"small.{kind}"
    img = np.random.default_rng(0).random((40, 50, 3)).astype(np.float32)
    assert cv2.imwrite(str(path), img if kind != "pam" else (img * 255).astype(np.uint8))
    assert image_header_size(path) == (50, 40)
    assert isinstance(prepare_image(make_ncc(), ImageRef(path)), PreparedImage)


def test_an_hdr_header_padded_to_hide_its_size_is_refused(tmp_path, monkeypatch):
    from tralign.evaluation.tasks import FailedImage, prepare_image
    from tralign.types import ImageRef

    path = tmp_path / "padded.hdr"
    path.write_bytes(b"#?RADIANCE\n" + b"#\n" * 100_000 + b"FORMAT=32-bit_rle_rgbe\n\n-Y 30000 +X 30000\n")
    monkeypatch.setattr(cv2, "imdecode", lambda *a, **k: pytest.fail("decoded"))
    item = prepare_image(make_ncc(), ImageRef(path), max_pixels=24_000_000)
    assert isinstance(item, FailedImage) and "from its header" in item.reason


def png_header(width: int, height: int) -> bytes:
    """A PNG that claims ``width`` x ``height`` and holds almost no data (never decoded here)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(bytes(64))) + chunk(b"IEND", b"")


def test_validate_refuses_what_evaluate_refuses_from_the_header(tmp_path, monkeypatch, capsys):
    from helpers import tralign

    (tmp_path / "big.png").write_bytes(png_header(6000, 5000))  # 30000x30000 like this: 0.9 MB, 900 MB decoded
    write_csv(tmp_path / "pairs.csv", [{"id": "p0", "map": "big.png", "live": "big.png", "gt": 0}])
    decoded = []
    monkeypatch.setattr(cv2, "imdecode", lambda *a, **k: decoded.append(1))  # never allocates what the header says
    code, _, out = tralign(monkeypatch, capsys, "validate", tmp_path)
    assert code == 1 and "big.png" in out and "6000x5000" in out and "from its header" in out and not decoded
    code, _, out = tralign(monkeypatch, capsys, "validate", tmp_path, "--max-pixels", "0")  # no limit, as evaluate's
    assert code == 1 and "from its header" not in out and "cannot decode" in out and decoded


@pytest.mark.parametrize("kind", ["deep", "fifo", "dev-zero"])
def test_a_hostile_calibration_file_is_an_error_naming_it(tmp_path, kind):
    path = tmp_path / "cal.json"
    if kind == "deep":
        path.write_text("[" * 100_000 + "]" * 100_000)  # was a RecursionError traceback
    else:
        path.write_text("{}")
        _special(kind, path)  # a hang, and a read of /dev/zero up to a MemoryError
    code = (
        "from tralign.errors import DataError\nfrom tralign.evaluation.confidence import Calibration\n"
        f"try:\n    Calibration.load({str(path)!r})\nexcept DataError as err:\n    print(err)\n"
    )
    out = run_bounded(["-c", code], memory_bytes=2 << 30, timeout=30)
    assert out.returncode == 0 and "cal.json" in out.stdout and "calibration file" in out.stdout, out.stderr[-2000:]


@pytest.mark.parametrize("header", ["png", "hdr"])
def test_a_compressed_bag_frame_is_checked_on_its_header_before_decoding(tmp_path, monkeypatch, header):
    pytest.importorskip("rosbags", reason="rosbags not installed")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from tralign.datasets.rosbag import import_bag

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    small = cv2.imencode(".png", np.random.default_rng(0).integers(0, 255, (24, 32), np.uint8))[1].ravel()
    # 0.9 MB of PNG of 30000x30000 was decoded to 1.8 GB and written out; an HDR one to 10.8 GB
    big = png_header(11000, 12000) if header == "png" else OPENCV_ONLY_HEADERS["hdr"]
    bag = tmp_path / "run1"
    with Writer(bag, version=9) as writer:
        conn = writer.add_connection("/cam", "sensor_msgs/msg/CompressedImage", typestore=ts)
        for k, data in enumerate([small, np.frombuffer(big, np.uint8), small]):
            stamp = T["builtin_interfaces/msg/Time"](sec=k, nanosec=0)
            msg = T["sensor_msgs/msg/CompressedImage"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam"), format="png", data=np.asarray(data, np.uint8)
            )
            writer.write(conn, (k + 1) * 10**9, ts.serialize_cdr(msg, "sensor_msgs/msg/CompressedImage"))
    decode = cv2.imdecode
    monkeypatch.setattr(
        cv2, "imdecode", lambda data, flags: decode(data, flags) if data.size == small.size else pytest.fail("decoded")
    )
    info = import_bag(bag, "/cam", tmp_path / "out")
    assert info["kept"] == 2 and len(info["problems"]) == 1
    assert "11000x12000 (from its header), above the limit of 24.0 MP" in info["problems"][0]
