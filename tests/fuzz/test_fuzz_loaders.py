"""Fuzzing every data-set loader with hostile folders: GRIEF's two layouts, manifests (CSV and
YAML), BearNav FileStorage maps, the thesis's consolidated layout and map folders.

Property: the loader and ``validate`` either refuse with a TralignError naming a file, or
give pairs whose ground truth is finite and is what the files say (an independent oracle
parses them here), with every problem naming a file; never a crash, hang or unbounded
memory (the sandbox), never a silently wrong number.
"""

from __future__ import annotations

import csv
import io
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz.fuzzing import fuzz_settings
from fuzz.inputs import (
    IMAGE_KINDS,
    SPECIAL_TEXT_KINDS,
    filestorage_text,
    line_values,
    materialize,
    number_line,
    number_tokens,
    parse_number,
    text_file,
)

images = st.sampled_from(IMAGE_KINDS)
common_images = st.sampled_from(["png", "png", "png", "jpg", *IMAGE_KINDS])  # mostly readable


def _check_clean(outcome, root: Path) -> dict | None:
    assert outcome.clean(), str(outcome)
    if outcome.kind == "tralign":
        assert str(root) in outcome.message or "data set" in outcome.message, outcome.message
        return None
    value = outcome.value
    assert value["finite"], value["pairs"]
    for problem, where in zip(value["problems"], value["problem_paths"], strict=True):
        assert where is not None and where.startswith(str(root)), problem
    for line in value["errors"]:
        assert str(root) in line or "pair id" in line or "no pairs" in line or "ground truth" in line or "sizes" in line, line
    return value


def _close(a: float | None, b: float) -> bool:
    return a is not None and math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-9)


# --- GRIEF season folders --------------------------------------------------------------------


@st.composite
def season_layouts(draw):
    n_seasons = draw(st.integers(1, 3))
    n_places = draw(st.integers(1, 4))
    seasons = []
    for s in range(n_seasons):
        files = {}
        for place in range(n_places):
            if draw(st.integers(0, 9)) > 0:  # sometimes an image is missing
                files[f"{place:09d}.{draw(st.sampled_from(['png', 'jpg', 'PNG']))}"] = draw(common_images)
        if draw(st.integers(0, 12)) == 0:
            gt: object = draw(st.sampled_from(SPECIAL_TEXT_KINDS))
        else:
            gt = draw(text_file(st.lists(number_line(1, 3), max_size=n_places + 1)))
        seasons.append((f"season_{s:02d}", files, gt))
    return seasons


def _write_seasons(root: Path, layout) -> None:
    for index, (season, files, gt) in enumerate(layout):
        folder = root / season
        folder.mkdir(parents=True)
        for k, (name, kind) in enumerate(files.items()):
            materialize(folder / name, kind, seed=index * 10 + k)
        if isinstance(gt, bytes):
            (folder / "displacements.txt").write_bytes(gt)
        else:
            materialize(folder / "displacements.txt", gt)


@fuzz_settings(12)
@given(season_layouts())
def test_grief_season_folders(sandbox, layout):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        _write_seasons(root, layout)
        value = _check_clean(sandbox.run("load_dataset", str(root), "grief-seasons"), root)
        if value is None:
            return
        # the oracle: gt = dx_live - dx_ref for every place whose lines both parse
        shifts = {}
        for season, _files, gt in layout:
            rows = line_values(gt, 2) if isinstance(gt, bytes) else []
            shifts[season] = {i: row[0] for i, row in enumerate(rows) if row is not None}
        ref = layout[0][0]
        for pair_id, gt, _, _ in value["pairs"]:
            seasons, place = pair_id.split("/")
            live = seasons.split("-")[1]
            expected = shifts[live][int(place)] - shifts[ref][int(place)]
            assert math.isfinite(expected) and _close(gt, expected), (pair_id, gt, expected)


# --- GRIEF places x sessions -----------------------------------------------------------------


@st.composite
def place_layouts(draw):
    sessions = draw(st.lists(st.integers(1, 3), min_size=1, max_size=3, unique=True))
    places = draw(st.lists(st.integers(0, 4), min_size=1, max_size=3, unique=True))
    files = {f"{s:02d}{p:02d}.png": draw(common_images) for s in sessions for p in places if draw(st.integers(0, 9)) > 0}
    angles = draw(text_file(st.lists(number_line(1, len(sessions) + 1), max_size=len(places) + 2)))
    return sorted(sessions), sorted(places), files, angles


@fuzz_settings(10)
@given(place_layouts())
def test_grief_place_folders(sandbox, layout):
    _, _, files, angles = layout
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        for k, (name, kind) in enumerate(files.items()):
            materialize(root / "images" / name, kind, seed=k)
        (root / "ground_truth").mkdir(parents=True)
        (root / "ground_truth" / "angles.txt").write_bytes(angles)
        if not files:
            (root / "images").mkdir(parents=True)
        value = _check_clean(sandbox.run("load_dataset", str(root), "grief-places"), root)
        if value is None:
            return
        present = sorted({int(name[:2]) for name in files})
        rows = line_values(angles, len(present))
        for pair_id, gt, _, _ in value["pairs"]:
            place = int(pair_id[1:3])
            map_s, live_s = int(pair_id.split("/s")[1][:2]), int(pair_id.split("-s")[1][:2])
            assert place >= 1 and place - 1 < len(rows) and rows[place - 1] is not None, (pair_id, rows)
            row = rows[place - 1]
            expected = row[present.index(live_s)] - row[present.index(map_s)]
            assert _close(gt, expected), (pair_id, gt, expected)


# --- manifests ---------------------------------------------------------------------------------

path_texts = st.sampled_from(
    ["a.png", "b.png", "c.jpg", "missing.png", "../outside.png", "/etc/passwd", "sub/../a.png", "", "fifo.png", "zero.png"]
)
cells = st.one_of(st.text(max_size=12), number_tokens, st.sampled_from(["uncertain", "night;uncertain", "day", "1", ""]))


@st.composite
def csv_manifests(draw):
    header = [
        "id",
        "map",
        "live",
        "gt",
        *draw(st.lists(st.sampled_from(["condition", "tags", "sequence", "position", "extra"]), unique=True)),
    ]
    if draw(st.integers(0, 15)) == 0:
        header = draw(st.permutations(header))[: draw(st.integers(0, len(header)))]
    rows = []
    for i in range(draw(st.integers(0, 6))):
        row = {
            "id": draw(st.sampled_from([f"r{i}", f"r{i}", "dup", ""])),
            "map": draw(path_texts),
            "live": draw(path_texts),
            "gt": draw(number_tokens),
        }
        row.update({c: draw(cells) for c in header if c not in row})
        fields = [row.get(c, "") for c in header]
        if draw(st.integers(0, 10)) == 0:
            fields = fields[: draw(st.integers(0, len(fields)))] + ["extra"] * draw(st.integers(0, 2))
        rows.append(fields)
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(header)
    writer.writerows(rows)
    style = draw(st.sampled_from(["plain", "bom", "latin1-tail"]))
    data = buffer.getvalue().encode()
    return header, rows, (b"\xef\xbb\xbf" + data) if style == "bom" else data + (b"\xe9\xff\n" if style == "latin1-tail" else b"")


def _manifest_images(root: Path) -> None:
    for name, kind in (("a.png", "png"), ("b.png", "png"), ("c.jpg", "jpg"), ("fifo.png", "fifo"), ("zero.png", "dev-zero")):
        materialize(root / name, kind)
    materialize(root.parent / "outside.png", "png")


@fuzz_settings(12)
@given(csv_manifests())
def test_csv_manifests(sandbox, manifest):
    header, rows, data = manifest
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        _manifest_images(root)
        (root / "m.csv").write_bytes(data)
        value = _check_clean(sandbox.run("load_dataset", str(root / "m.csv"), "manifest", {"include_uncertain": True}), root)
        if value is None:
            return
        ids = [p[0] for p in value["pairs"]]
        assert len(ids) == len(set(ids))
        for pair_id, gt, map_path, live_path in value["pairs"]:
            assert map_path.startswith(str(root)) and live_path.startswith(str(root))  # never outside the manifest's folder
            if "gt" in header and pair_id.startswith("r") and ids.count(pair_id) == 1:
                source = [r for r in rows if len(r) == len(header) and r[header.index("id")] == pair_id]
                if len(source) == 1:
                    text = source[0][header.index("gt")]
                    expected = parse_number(text)
                    assert (gt is None and not text.strip()) or (expected is not None and _close(gt, expected)), (
                        pair_id,
                        gt,
                        text,
                    )


yaml_scalars = st.one_of(
    st.sampled_from(["a.png", "b.png", "missing.png", ".nan", ".inf", "-.inf", "~", "yes", "1e400", "[1, 2]", "{x: 1}", "0x1F"]),
    number_tokens,
)


@st.composite
def yaml_manifests(draw):
    """YAML text from a small grammar: entries of scalars, lists and mappings, anchors and aliases, nesting."""
    lines = []
    anchors = []
    if draw(st.booleans()):
        depth = draw(st.integers(1, 12))
        lines.append("a0: &a0 [" + ", ".join(["x"] * draw(st.integers(1, 9))) + "]")
        anchors.append("a0")
        for level in range(1, depth):
            lines.append(f"a{level}: &a{level} [" + ", ".join([f"*a{level - 1}"] * draw(st.integers(1, 9))) + "]")
            anchors.append(f"a{level}")
    if draw(st.integers(0, 10)) == 0:
        lines.append("deep: " + "[" * draw(st.integers(1, 30_000)))
    lines.append("pairs:")
    for i in range(draw(st.integers(0, 5))):
        fields = {
            "map": draw(yaml_scalars),
            "live": draw(yaml_scalars),
            "gt": draw(yaml_scalars),
            "id": draw(st.sampled_from([f"y{i}", "same", f"y{i}"])),
        }
        if anchors and draw(st.booleans()):
            fields[draw(st.sampled_from(["tags", "condition", "gt"]))] = "*" + draw(st.sampled_from(anchors))
        lines.append("  - {" + ", ".join(f"{k}: {v}" for k, v in fields.items()) + "}")
    return "\n".join(lines) + "\n"


@fuzz_settings(12)
@given(yaml_manifests())
def test_yaml_manifests(sandbox, text):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        _manifest_images(root)
        (root / "m.yaml").write_text(text)
        _check_clean(sandbox.run("load_dataset", str(root / "m.yaml"), "manifest"), root)


# --- BearNav map folders (OpenCV FileStorage) ------------------------------------------------


@st.composite
def bearnav_folders(draw):
    files = {}
    for prefix in draw(st.lists(st.sampled_from(["a", "b", "c"]), min_size=1, max_size=3, unique=True)):
        for distance in draw(
            st.lists(st.sampled_from(["0.000", "0.500", "1.000", "1.0004", "2"]), min_size=1, max_size=3, unique=True)
        ):
            ext = draw(st.sampled_from(["yaml", "yml", "yaml"]))
            kind = draw(
                st.sampled_from(["map", "map", "map", "keypoints-only", "hostile", "garbage", "empty", "fifo", "dev-zero"])
            )
            files[f"{prefix}_{distance}.{ext}"] = (kind, draw(filestorage_text()) if kind == "hostile" else "")
    return files


def _write_bearnav(root: Path, files) -> None:
    import cv2

    from fuzz.inputs import texture

    root.mkdir(parents=True)
    for k, (name, (kind, text)) in enumerate(sorted(files.items())):
        path = root / name
        if kind in ("map", "keypoints-only"):
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
            if kind == "map":
                fs.write("Image", cv2.cvtColor(texture(64, 32, k), cv2.COLOR_GRAY2BGR))
            else:
                fs.startWriteStruct("Keypoints", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
                for v in (1.0, 2.0, 3.0, 0.0, 1.0, 0, -1):
                    fs.write("", v)
                fs.endWriteStruct()
            fs.release()
        elif kind == "hostile":
            path.write_text(text)
        elif kind == "garbage":
            path.write_bytes(b"%YAML:1.0\n" + bytes(range(256)))
        else:
            materialize(path, kind)


@fuzz_settings(10)
@given(bearnav_folders())
def test_bearnav_map_folders(sandbox, files):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "maps"
        _write_bearnav(root, files)
        _check_clean(sandbox.run("load_dataset", str(root), "bearnav"), root)
        places = sandbox.run("map_places", str(root))
        assert places.clean(), str(places)
        if places.kind == "ok":
            assert all(math.isfinite(d) for d in places.value) and places.value == sorted(places.value)


@fuzz_settings(10)
@given(filestorage_text(), st.sampled_from([".yaml", ".yml", ".xml", ".json"]))
def test_filestorage_images_of_any_content_and_name(sandbox, text, suffix):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        materialize(root / "a.png", "png")
        (root / f"bomb{suffix}").write_text(text)
        (root / "m.csv").write_text(f"map,live,gt\na.png,bomb{suffix},0\n")
        _check_clean(sandbox.run("load_dataset", str(root / "m.csv"), "manifest"), root)


# --- the thesis's consolidated layout and map folders of named images ------------------------


@st.composite
def consolidated_folders(draw):
    traversals = draw(st.lists(st.sampled_from(["A000", "A001", "B", "A000"]), min_size=1, max_size=3))
    rows = []
    for t in traversals:
        for position in draw(st.lists(st.sampled_from(["0", "1", "2", "-1", "x", "1.5", ""]), max_size=3)):
            rows.append(
                [
                    t,
                    position,
                    draw(number_tokens),
                    draw(st.sampled_from(["", "0", "1", "yes"])),
                    draw(st.sampled_from(["day", "night", ""])),
                ]
            )
    header = draw(
        st.sampled_from(
            [
                ["traversal", "position", "displacement", "uncertain", "condition"],
                ["traversal", "position"],
                ["position", "displacement"],
            ]
        )
    )
    return header, rows


@fuzz_settings(10)
@given(consolidated_folders(), st.lists(common_images, min_size=6, max_size=6))
def test_consolidated_folders(sandbox, table, kinds):
    header, rows = table
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        k = 0
        for t in ("A000", "A001", "B"):
            for position in ("000", "001"):
                materialize(root / "images" / t / f"{position}.png", kinds[k % len(kinds)], seed=k)
                k += 1
        buffer = io.StringIO()
        csv.writer(buffer).writerows([header, *[r[: len(header)] for r in rows]])
        (root / "consolidated.csv").write_text(buffer.getvalue())
        _check_clean(sandbox.run("load_dataset", str(root), "consolidated"), root)


@fuzz_settings(10)
@given(
    st.lists(
        st.sampled_from(["0", "0.5", "1.25", "-3", "nan", "inf", "-inf", "1e999", "1e308", "abc", "2.0", "0x5"]),
        min_size=1,
        max_size=5,
        unique=True,
    )
)
def test_map_folders_of_images_named_by_distance(sandbox, stems):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "map"
        for k, stem in enumerate(stems):
            materialize(root / f"{stem}.png", "png", seed=k)
        outcome = sandbox.run("map_places", str(root))
        assert outcome.clean(), str(outcome)
        if outcome.kind == "ok":
            expected = sorted(float(s) for s in stems)
            assert outcome.value == expected and all(math.isfinite(d) for d in expected)
        else:
            assert str(root) in outcome.message


@pytest.mark.parametrize("kind", SPECIAL_TEXT_KINDS)
def test_special_files_where_text_is_expected(sandbox, kind):
    """Not property-based: each special kind once where every loader reads text."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        _manifest_images(root)
        materialize(root / "m.csv", kind)
        outcome = sandbox.run("load_dataset", str(root / "m.csv"), "manifest")
        assert outcome.kind == "tralign" and "m.csv" in outcome.message, str(outcome)
