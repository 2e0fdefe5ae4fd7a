"""Hypothesis strategies for the files a user hands to tralign, and the code that writes them.

A file is described by a *kind* drawn here and made on disk by :func:`materialize`, so that
special files (FIFOs, ``/dev/zero``, huge sparse files) are only ever made inside the
example's own temporary folder.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np
from hypothesis import strategies as st

#: what may stand where an image is expected
IMAGE_KINDS = (
    "png",
    "jpg",
    "png-other-size",
    "tiny",
    "truncated",
    "garbage",
    "empty",
    "fifo",
    "dev-zero",
    "folder",
    "dangling",
    "sparse",
)
SPECIAL_TEXT_KINDS = ("fifo", "dev-zero", "folder", "sparse", "dangling")


def texture(width: int, height: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.random((max(2, height // 4), max(2, width // 4))).astype(np.float32)
    img = cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def materialize(path: Path, kind: str, seed: int = 0, size: tuple[int, int] = (96, 40)) -> None:
    """Make ``path`` a file of ``kind`` (one of IMAGE_KINDS, or ``text:...`` / ``bytes:...``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    width, height = size
    if kind in ("png", "jpg", "png-other-size", "tiny"):
        w, h = {"png-other-size": (width // 2, height // 2), "tiny": (4, 4)}.get(kind, (width, height))
        _, data = cv2.imencode(".jpg" if kind == "jpg" else ".png", texture(w, h, seed))
        path.write_bytes(data.tobytes())
    elif kind == "truncated":
        _, data = cv2.imencode(".png", texture(width, height, seed))
        path.write_bytes(data.tobytes()[: len(data) // 2])
    elif kind == "garbage":
        path.write_bytes(np.random.default_rng(seed).integers(0, 256, 300, dtype=np.uint8).tobytes())
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev-zero":
        path.symlink_to("/dev/zero")
    elif kind == "folder":
        path.mkdir()
    elif kind == "dangling":
        path.symlink_to(path.parent / "no-such-file")
    elif kind == "sparse":
        with path.open("wb") as f:
            f.truncate(8 << 30)
    else:
        raise ValueError(kind)


# --- numbers as they appear in ground-truth files ------------------------------------------

finite_numbers = st.one_of(
    st.integers(-2000, 2000).map(float),
    st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1.7976931348623157e308, 5e-324]),
)
number_tokens = st.one_of(
    finite_numbers.map(repr),
    st.sampled_from(["nan", "NaN", "inf", "-inf", "Infinity", "1e400", "-1e999", "abc", "0x10", "1,5", "", "١٢", "1e", "--1"]),
)


def parse_number(token: str) -> float | None:
    """The value of a token as tralign's rules say (a finite float), else None: the oracle."""
    try:
        value = float(token)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def number_line(min_tokens: int = 0, max_tokens: int = 4) -> st.SearchStrategy[str]:
    return st.lists(number_tokens, min_size=min_tokens, max_size=max_tokens).map(" ".join)


def text_file(lines: st.SearchStrategy[list[str]]) -> st.SearchStrategy[bytes]:
    """The bytes of a text file of ``lines``, sometimes with a BOM, CRLF, or a non-UTF-8 byte."""
    return st.tuples(lines, st.sampled_from(["plain", "bom", "crlf", "latin1-tail"])).map(_encode_lines)


def _encode_lines(drawn: tuple[list[str], str]) -> bytes:
    lines, style = drawn
    data = ("\r\n" if style == "crlf" else "\n").join(lines).encode()
    if style == "bom":
        data = b"\xef\xbb\xbf" + data
    if style == "latin1-tail":
        data += b"\n\xe9t\xe9 \xff\n"
    return data


def line_values(data: bytes, columns: int) -> list[list[float] | None]:
    """What a ground-truth file's lines must parse to, per non-blank line (None: refused)."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return []
    out: list[list[float] | None] = []
    for line in text.splitlines():
        tokens = line.replace(",", " ").split()
        if not tokens:
            continue
        values = [parse_number(t) for t in tokens]
        out.append(None if any(v is None for v in values) or len(values) < columns else values[:columns])  # type: ignore[misc]
    return out


# --- hostile structured text ---------------------------------------------------------------

depths = st.one_of(st.integers(0, 30), st.integers(150, 260), st.sampled_from([5_000, 100_000]))


@st.composite
def filestorage_text(draw: st.DrawFn) -> str:
    """Text OpenCV's FileStorage would parse: YAML, XML or JSON content, sometimes nested deep."""
    depth = draw(depths)
    syntax = draw(st.sampled_from(["yaml-flow", "yaml-block", "yaml-compact", "xml", "json", "xml-selfclose"]))
    closed = draw(st.booleans())
    if syntax == "yaml-flow":
        return "%YAML:1.0\n---\nImage: " + "[" * depth + ("]" * depth if closed else "") + "\n"
    if syntax == "yaml-block":
        return "%YAML:1.0\n---\n" + "".join(" " * i + "a:\n" for i in range(min(depth, 3000))) + " " * depth + "b: 1\n"
    if syntax == "yaml-compact":
        return "%YAML:1.0\n---\nImage:\n  " + "- " * depth + "1\n"
    if syntax == "xml":
        return (
            '<?xml version="1.0"?>\n<opencv_storage>\n'
            + "<a>" * depth
            + ("</a>" * depth if closed else "")
            + "</opencv_storage>\n"
        )
    if syntax == "xml-selfclose":
        return '<?xml version="1.0"?>\n<opencv_storage>\n' + "<a/>" * depth + "</opencv_storage>\n"
    return '{ "Image": ' + '{"a": ' * depth + ("1" + "}" * depth if closed else "") + " }\n"
