"""Property-based tests of what a repeat reads besides the map images: the experiences of a map
folder (``experiences/experiences.csv`` and the images it names, :mod:`tralign.datasets.experiences`)
and BearNav's taught path profile (``<prefix>.yaml``'s ``Path``, the controller's commands).

The property: a TralignError naming the file, or a correct result (every experience finite, its
image inside the map folder, and the save that follows changing none of the user's other files),
never a crash, a hang or unbounded memory."""

from __future__ import annotations

import csv
import io
import math
import tempfile
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from fuzz.fuzz_targets import digests
from fuzz.fuzzing import fuzz_settings
from fuzz.inputs import IMAGE_KINDS, SPECIAL_TEXT_KINDS, filestorage_text, materialize, number_tokens, parse_number
from tralign.datasets.experiences import COLUMNS

N_PLACES = 3
IMAGE_PATHS = [
    "experiences/a/000001.png",
    "experiences/a/000001.png",
    "/etc/hostname",
    "../outside.png",
    "experiences/../../outside.png",
    "season_00/000000000.png",
    "",
    "experiences/a",
    "experiences/a/000001.png\x00x",
]
place_tokens = st.one_of(
    st.sampled_from(["0", "1", "2", "3", "-1", " 1", "1_0", "1.0", "٢", "99999999999999999999999"]), number_tokens
)
labels = st.sampled_from(["a", "a", "b", "../x", "", "a" * 81, "winter-2027", "é", "a b"])
cells = st.one_of(st.text(max_size=6), st.just("x" * 200_000))


HOSTILE = {
    "traversal": st.sampled_from(["season_01", "", "season_00\n"]),
    "place": place_tokens,
    "distance_m": number_tokens,
    "label": labels,
    "offset_px": number_tokens,
    "confidence": number_tokens,
    "method": st.sampled_from(["x,y", "\x00", "ncc\r\n"]),
    "image": st.sampled_from(IMAGE_PATHS),
    "added": cells,
}


@st.composite
def index_rows(draw):
    """Rows that start as a save writes them (mostly read back whole), then 0-2 fields made hostile."""
    rows = []
    for k in range(draw(st.integers(0, 4))):
        place = draw(st.integers(0, N_PLACES - 1))
        row = {
            "traversal": "season_00",
            "place": str(place),
            "distance_m": repr(float(place)),
            "label": f"e{k}",
            "offset_px": repr(draw(st.floats(-500, 500, allow_nan=False))),
            "confidence": draw(st.sampled_from(["", "0.5"])),
            "method": "ncc",
            "image": f"experiences/e{k}/{place:06d}.png",
            "added": "2027-01-01T00:00:00+00:00",
        }
        for field in draw(st.lists(st.sampled_from(COLUMNS), max_size=2, unique=True)):
            row[field] = draw(HOSTILE[field])
        rows.append(row)
    header = draw(st.sampled_from([COLUMNS, COLUMNS, COLUMNS[:-1], [*COLUMNS, "extra"]]))
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=header, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows([{k: r.get(k, "") for k in header} for r in rows])
    data = text.getvalue()
    cut = draw(st.sampled_from([None] * 6 + [0.5, 0.9]))
    if cut is not None:
        data = data[: int(len(data) * cut)]
    return data


def _digests(root: Path) -> dict[str, str]:
    return digests(root)


@fuzz_settings(12, long_factor=20)
@given(index_rows(), st.sampled_from(["text"] * 10 + list(SPECIAL_TEXT_KINDS)), st.sampled_from(IMAGE_KINDS))
def test_map_folders_with_experiences(sandbox, index, index_kind, image_kind):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "map"
        for i in range(N_PLACES):
            materialize(root / "season_00" / f"{i:09d}.png", "png", seed=i)
        materialize(Path(tmp) / "outside.png", "png", seed=9)  # what an index escaping the folder would reach
        materialize(root / "experiences" / "a" / "000001.png", image_kind, seed=5)
        for k in range(4):  # the images the rows name before they are made hostile
            for place in range(N_PLACES):
                materialize(root / "experiences" / f"e{k}" / f"{place:06d}.png", "png", seed=place)
        index_path = root / "experiences" / "experiences.csv"
        if index_kind == "text":
            index_path.write_text(index)
        else:
            materialize(index_path, index_kind)
        before = _digests(root)
        outcome = sandbox.run("map_experiences", str(root))
        assert outcome.clean(), str(outcome)
        if outcome.kind == "tralign":
            assert str(root) in outcome.message, outcome.message
            assert _digests(root) == before  # a refused map folder is left as it was
            return
        for exp in outcome.value["experiences"]:
            assert math.isfinite(exp["offset"]) and 0 <= exp["place"] < N_PLACES, exp
            assert Path(exp["path"]).resolve().is_relative_to(root.resolve()), exp  # never a file outside the map
        after = outcome.value["digests"]
        for name, digest in before.items():  # the save rewrites the index and its own images, nothing else
            if not name.startswith("experiences/"):
                assert after.get(name) == digest, name


drivable = st.floats(-5, 5, allow_nan=False).map(repr)  # a profile a robot could drive
profile_tokens = st.one_of(
    *[drivable] * 8,
    number_tokens.filter(lambda t: "," not in t and t),
    st.sampled_from([".nan", ".inf", "-.inf", "1e308", "1e2", "100.0", "-100.5"]),
)


@st.composite
def profile_files(draw):
    kind = draw(st.sampled_from(["sequence", "sequence", "sequence", "matrix", "nested", "special"]))
    if kind == "special":
        return draw(st.sampled_from(SPECIAL_TEXT_KINDS)), None
    if kind == "nested":
        return "text:" + draw(filestorage_text()).replace("Image", "Path"), None
    tokens = draw(st.lists(profile_tokens, min_size=draw(st.sampled_from([4, 8, 4, 0])), max_size=12))
    if draw(st.integers(0, 3)):  # mostly whole rows of four
        tokens = tokens[: len(tokens) // 4 * 4]
    if kind == "sequence":
        return "text:%YAML:1.0\n---\nPath: [ " + ", ".join(tokens) + " ]\n", tokens
    rows, cols = draw(st.sampled_from([(len(tokens) // 4, 4), (1, len(tokens)), (10**9, 4), (-1, 4)]))
    return (
        "text:%YAML:1.0\n---\nPath: !!opencv-matrix\n   rows: {}\n   cols: {}\n   dt: d\n   data: [ {} ]\n".format(
            rows, cols, ", ".join(tokens)
        ),
        None,
    )


@fuzz_settings(20)
@given(profile_files())
def test_taught_path_profiles(sandbox, drawn):
    spec, tokens = drawn
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "teach.yaml"
        if spec.startswith("text:"):
            path.write_text(spec[5:])
        else:
            materialize(path, spec)
        outcome = sandbox.run("taught_profile", str(path))
        assert outcome.clean(), str(outcome)
        if outcome.kind == "tralign":
            assert str(path) in outcome.message, outcome.message
            return
        rows = outcome.value
        assert rows and all(math.isfinite(v) for row in rows for v in row)
        assert all(abs(row[1]) <= 100 and abs(row[2]) <= 100 for row in rows), rows  # no command a robot cannot take
        if tokens is not None:  # the oracle: each row is the file's numbers (distance, forward, angular), by distance
            values = [parse_number(t.replace(".nan", "nan").replace(".inf", "inf")) for t in tokens]
            expected = sorted((v[0], v[1], v[2]) for v in zip(*[iter(values)] * 4, strict=False))
            assert sorted(tuple(r) for r in rows) == expected
