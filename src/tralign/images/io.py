"""Image files: loading with errors that name the file, and OpenCV FileStorage images."""

from __future__ import annotations

import dataclasses
import errno
import os
import re
import stat
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

from tralign.errors import ConfigError, DataError
from tralign.files import MAX_IMAGE_BYTES, open_regular, read_bytes, resolve_path

if TYPE_CHECKING:
    import numpy as np

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff")
MIN_SIZE = (16, 16)  # (width, height): below this no method has anything to work with


def load_image(path: str | Path, color: bool = False, bits: int = 16) -> np.ndarray:
    """Read an image as uint8 grayscale (H, W) or BGR colour (H, W, 3).

    A 16-bit file (PNG, TIFF) is read as its top byte (``>> 8``, as OpenCV converts it) unless
    ``bits`` (9..16) says how many of its bits are significant: 12 for a 12-bit camera whose values
    run 0..4095 keeps ``value >> 4`` (:func:`sixteen_to_uint8`). No file can tell 12 significant bits
    from a dark 16-bit exposure, so the caller says; 8-bit files are read alike whatever ``bits``.

    Only a regular file of at most :data:`~tralign.files.MAX_IMAGE_BYTES` is read (a FIFO, a
    device or a huge sparse file is an input error, never a hang or a ``MemoryError``).
    """
    bits = check_image_bits(bits, "bits")
    import cv2  # on use, here and below: data-set discovery and `tralign list` stay free of OpenCV
    import numpy as np

    path = Path(path)
    if not os.path.lexists(path):
        raise DataError("image file not found", path=path)
    if path.is_symlink() and not path.exists():
        raise DataError(f"image file not found: {_broken_link(path)}", path=path)
    if path.suffix.lower() in FILESTORAGE_EXTENSIONS:
        return _load_filestorage_image(path, color)
    try:
        data = np.fromfile(str(path), dtype=np.uint8) if _is_plain_file(path) else None
    except OSError as err:  # permissions, I/O errors: the input's fault, not the method's
        raise DataError(f"cannot read image: {err.strerror or err}", path=path) from None
    if data is None:
        data = np.frombuffer(read_bytes(path, MAX_IMAGE_BYTES, "image"), np.uint8)
    if data.size == 0:
        raise DataError("empty image file (0 bytes)", path=path)
    flags = cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE
    try:
        img = cv2.imdecode(data, flags) if bits == 16 else _decode_sixteen(data, flags, bits)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        raise DataError("cannot decode image (corrupt or unsupported format)", path=path)
    return img


def _decode_sixteen(data: np.ndarray, flags: int, bits: int) -> np.ndarray | None:
    """``data`` decoded at its own depth, a 16-bit image converted by its ``bits`` significant bits; any other
    depth (8-bit, float) decoded as with the default, so that ``bits`` changes 16-bit files only."""
    import cv2
    import numpy as np

    img = cv2.imdecode(data, flags | cv2.IMREAD_ANYDEPTH)
    if img is not None and img.dtype == np.uint16:
        return sixteen_to_uint8(img, bits)
    return img if img is None or img.dtype == np.uint8 else cv2.imdecode(data, flags)


def _broken_link(path: Path) -> str:
    """What is wrong with the symbolic link ``path`` that leads to no file: "image file not found"
    alone named a file that ``ls`` lists."""
    try:
        os.stat(path)
    except OSError as err:
        if err.errno == errno.ELOOP:
            return "a symbolic link that loops"
    target = resolve_path(path)
    return f"a symbolic link to {target}, which is not there" if isinstance(target, Path) else f"a symbolic link ({target})"


def _is_plain_file(path: Path) -> bool:
    """A regular file within the size limit, which ``np.fromfile`` may read whole; anything
    else goes through :func:`~tralign.files.read_bytes`, which refuses it with the reason."""
    try:
        info = path.stat()
    except OSError:
        return False
    return stat.S_ISREG(info.st_mode) and info.st_size <= MAX_IMAGE_BYTES


def check_min_size(img: np.ndarray, path: str | Path | None = None) -> None:
    """A DataError naming ``path`` when ``img`` is below :data:`MIN_SIZE` (a 4x4 image is bad
    input, not a method's failure): the API's bound, also in ``evaluate`` and ``validate``."""
    if img.shape[1] < MIN_SIZE[0] or img.shape[0] < MIN_SIZE[1]:
        raise DataError(f"image is {img.shape[1]}x{img.shape[0]} px, smaller than {MIN_SIZE[0]}x{MIN_SIZE[1]}", path=path)


def uint8_hint(dtype: Any) -> str:
    """How to make an image of ``dtype`` the uint8 every method takes, as a parenthesis for an error ("" if unknown)."""
    import numpy as np

    if np.issubdtype(dtype, np.floating):
        return " (for a float image in [0, 1] use (img * 255).round().astype(np.uint8))"
    if dtype == np.uint16:
        # ">> 8" alone left a 12-bit camera's 0..4095 (LSB-aligned in the 16-bit container) as 0..15: black
        return (
            " (for 16-bit use np.minimum(img >> (bits - 8), 255).astype(np.uint8) for a sensor of `bits` bits, "
            "e.g. >> 4 for 12-bit data in a 16-bit container, >> 8 for full 16-bit data)"
        )
    return ""


#: the significant bits a 16-bit image may have: 16 (full range) down to 9 (8 would need no container)
IMAGE_BITS = range(9, 17)


def check_image_bits(bits: object, name: str = "image_bits") -> int:
    """``bits`` if it is a number of significant bits of 16-bit images tralign converts (9..16),
    else a ConfigError naming ``name`` (the option as the user spelled it)."""
    if isinstance(bits, bool) or not isinstance(bits, int) or bits not in IMAGE_BITS:
        raise ConfigError(
            f"{name} must be a whole number of significant bits from {IMAGE_BITS[0]} to {IMAGE_BITS[-1]} "
            f"(12 for a 12-bit camera whose 16-bit values run 0..4095; 16, the default, for the full range), not {bits!r}"
        )
    return bits


def sixteen_to_uint8(img: np.ndarray, bits: int = 16) -> np.ndarray:
    """A uint16 image of ``bits`` significant bits (values below ``2**bits``, in the low bits) as
    uint8: its top 8 significant bits, values above ``2**bits - 1`` clipped to 255.

    No image can say how many of its bits are significant (a 12-bit frame reads as a dark 16-bit
    one), so the caller is told: with the default 16 this is ``img >> 8``, as before.
    """
    import numpy as np

    shift = check_image_bits(bits) - 8
    return np.minimum(img >> shift, 255).astype(np.uint8)


def check_same_size(map_shape: tuple[int, ...], live_shape: tuple[int, ...]) -> None:
    """A :class:`DataError` unless the two images (given by their shapes) have the same size."""
    if tuple(map_shape[:2]) != tuple(live_shape[:2]):
        (mh, mw), (lh, lw) = map_shape[:2], live_shape[:2]
        raise DataError(
            f"live image is {lw}x{lh} px but the map image is {mw}x{mh} px: shifts are measured in pixels of the "
            "images as given, so resize one of them the way the map was taught"
        )


def image_header_size(path: str | Path) -> tuple[int, int] | None:
    """``(width, height)`` from an image file's header, without decoding its pixels; None when
    the header cannot be read here (an unknown format, a FileStorage file, a file that is not
    there: the decoder then says what is wrong)."""
    try:
        f = open_regular(path, MAX_IMAGE_BYTES, "image")
    except DataError:
        return None
    with f:
        return encoded_header_size(f)


def encoded_header_size(f: BinaryIO) -> tuple[int, int] | None:
    """``(width, height)`` from the header of the encoded image in the seekable binary file
    ``f`` (an open file, or ``io.BytesIO`` of a compressed ROS image), as :func:`image_header_size`."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Pillow's DecompressionBombWarning: the caller decides
        try:
            with Image.open(f) as im:
                return int(im.size[0]), int(im.size[1])
        except Image.DecompressionBombError as err:  # over twice Pillow's own bound: no size given
            pixels = re.search(r"\((\d+) pixels\)", str(err))
            return (int(pixels.group(1)), 1) if pixels else (1 << 40, 1)
        except Exception:  # not a format Pillow knows, or a damaged header
            pass
    try:
        f.seek(0)
        return _opencv_only_header_size(f.read(_HEADER_BYTES))
    except OSError:
        return None


#: how much of a file :func:`_opencv_only_header_size` reads: these headers are text lines
_HEADER_BYTES = 64 << 10
_HEADER_NUMBER = rb"(?:\s|#[^\n]*\n)+(\d+)"  # PAM/PFM: a number after whitespace and comments


def _opencv_only_header_size(head: bytes) -> tuple[int, int] | None:
    """``(width, height)`` from the header of the formats OpenCV decodes and Pillow does not
    read: Radiance HDR, colour PFM, PAM. A 9 MB run-length HDR file of 12000x12000 is
    decoded as 32-bit floats, 2.3 GB, before the decoded image can be refused, so the size
    must come from the header as it does for the other formats."""
    if head.startswith((b"#?RADIANCE", b"#?RGBE")):
        # OpenCV reads "-Y height +X width" on the line after "FORMAT=...\n\n"
        size = re.search(rb"\nFORMAT=[^\n]*\n\n\s*-Y\s+(\d+)\s+\+X\s+(\d+)", head)
        if size is None:  # damaged (the decoder says so), or padded past what is read here to hide its size
            return (1 << 40, 1) if len(head) >= _HEADER_BYTES else None
        return int(size.group(2)), int(size.group(1))
    if head[:2] in (b"PF", b"Pf"):
        size = re.match(rb"P[Ff]" + _HEADER_NUMBER + _HEADER_NUMBER, head)
        return (int(size.group(1)), int(size.group(2))) if size else None
    if head.startswith(b"P7"):
        end = head.find(b"ENDHDR")
        fields = dict(re.findall(rb"^\s*(WIDTH|HEIGHT)\s+(\d+)", head[: end if end >= 0 else None], re.MULTILINE))
        if b"WIDTH" in fields and b"HEIGHT" in fields:
            return int(fields[b"WIDTH"]), int(fields[b"HEIGHT"])
        return (1 << 40, 1) if end < 0 and len(head) >= _HEADER_BYTES else None
    return None


#: Images with more pixels are refused as bad input (an 8000x6000 pair needed 11 GB with SIFT).
DEFAULT_MAX_PIXELS = 24_000_000


def megapixels(pixels: float) -> str:
    """A number of pixels for a message: one decimal from 1 MP, three significant digits below,
    plain pixels below 0.01 MP. One decimal throughout said "0.0 MP" for a --max-pixels of 5000."""
    if pixels < 10_000:
        return f"{pixels:.0f} pixel{'s' * (pixels != 1)}"
    return f"{pixels / 1e6:.1f} MP" if pixels >= 1e6 else f"{pixels / 1e6:.3g} MP"


def check_header_pixels(path: str | Path, max_pixels: int | None) -> None:
    """A DataError naming ``path`` when its header says it has more than ``max_pixels`` pixels,
    before it is decoded (a 0.9 MB 30000x30000 PNG decodes to 1.9 GB)."""
    if not max_pixels:
        return
    size = image_header_size(path)
    if size is None or size[0] * size[1] <= max_pixels:
        return
    shown = f"{size[0]}x{size[1]}" if size[1] > 1 else f"{size[0]} pixels"
    raise DataError(
        f"image is {shown} ({megapixels(size[0] * size[1])}, from its header), above the limit of {megapixels(max_pixels)}; "
        "downscale it (shifts are in pixels of the image as given) or raise --max-pixels",
        path=path,
    )


def load_view(
    path: str | Path,
    color: bool = False,
    crop: tuple[int, int, int, int] | None = None,
    transforms: Sequence[tuple[str, Sequence[tuple[str, Any]]]] = (),
    seed: int = 0,
    bits: int = 16,
) -> np.ndarray:
    """The image at ``path`` as a pair sees it: read with ``bits`` significant bits of a 16-bit file
    (:func:`load_image`), cropped to ``crop`` (``x, y, width, height`` in source pixels), then passed
    through ``transforms`` (``(name, params)`` entries of ``tralign.images.conditions.TRANSFORMS``) in
    order, all drawing from one generator seeded with ``seed``. This is ``tralign.types.ImageRef.load``."""
    import numpy as np

    img = load_image(path, color=color, bits=bits)
    if crop is not None:
        x, y, w, h = crop
        # w, h <= 0 too: numpy read a width of -5 as "all but the last 5 columns"
        if x < 0 or y < 0 or w <= 0 or h <= 0 or x + w > img.shape[1] or y + h > img.shape[0]:
            raise DataError(f"crop {crop} outside image of size {img.shape[1]}x{img.shape[0]}", path=Path(path))
        img = img[y : y + h, x : x + w].copy()
    if transforms:
        from tralign.images.conditions import TRANSFORMS

        rng = np.random.default_rng(seed)
        for name, params in transforms:
            img = TRANSFORMS.get(name)(img, rng=rng, **dict(params))
    return img


def freeze_arrays(value: Any) -> Any:
    """Make every numpy array in ``value`` (nested in tuples, lists, dicts, dataclasses)
    read-only and return ``value``: cached images are shared between pairs, so a method
    that wrote into one would change the answers of later pairs.

    This stops numpy writes only: OpenCV's Python binding ignores the flag on its input
    arrays, so a cv2 call that works in place (``phaseCorrelate`` with a window) must be
    avoided in the method itself; the every-method determinism test catches both.
    """
    import numpy as np

    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, (tuple, list)):
        for item in value:
            freeze_arrays(item)
    elif isinstance(value, dict):
        for item in value.values():
            freeze_arrays(item)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            freeze_arrays(getattr(value, f.name))
    return value


FILESTORAGE_EXTENSIONS = (".yaml", ".yml", ".xml")
#: OpenCV's FileStorage parsers recurse once per nesting level and overflow the C stack
#: (a segfault that kills the whole run) somewhere above a few thousand levels; files
#: written by OpenCV nest a handful of levels, so anything deeper is refused unparsed.
MAX_FILESTORAGE_NESTING = 200
MAX_FILESTORAGE_BYTES = 1 << 30
#: a line's block-nesting prefix (indentation, compact "- - -", "? :"), after a newline
_BLOCK_PREFIX = re.compile(rb"(?<=\n)[ \t\-?:]+")
_CHUNK_BYTES = 4 << 20


def check_filestorage(path: Path) -> None:
    """Raise DataError when ``path`` is too large or nests too deeply to hand to OpenCV.

    OpenCV chooses the parser (YAML, XML or JSON) from the file's first bytes, not from its
    name, so the depth is measured the way each parser would nest, whatever the extension
    says: XML elements, YAML/JSON flow brackets and YAML block indentation. The depth is
    over-estimated (brackets inside quoted strings count too), which can only refuse a
    strange file, never let a dangerous one through. The file is read in blocks of 4 MB: a
    1 GB file costs tens of MB here, not ten times its size.
    """
    try:
        with open_regular(path, MAX_FILESTORAGE_BYTES, "OpenCV FileStorage file") as f:
            depth = _filestorage_depth(f)
    except OSError as err:
        raise DataError(f"cannot read file: {err.strerror or err}", path=path) from None
    if depth > MAX_FILESTORAGE_NESTING:
        raise DataError(
            f"OpenCV FileStorage file nests {depth} levels deep (limit {MAX_FILESTORAGE_NESTING}): refused unparsed", path=path
        )


def _filestorage_depth(f: Any) -> int:
    """The deepest nesting any of OpenCV's three parsers would reach in the open file ``f``."""
    import numpy as np

    xml = flow = 0  # running depths at the end of the blocks read so far
    deepest = 0
    before = b"\n"  # the byte before this block (a newline: the file starts a line)
    overlap = b"\n"  # the end of the previous block, so a line prefix across blocks is seen whole
    while True:
        block = f.read(_CHUNK_BYTES)
        if not block:
            return deepest
        raw = np.frombuffer(before + block, np.uint8)
        first, second = raw[:-1], raw[1:]  # each byte pair ending in this block, once
        opens = (first == ord("<")) & (second != ord("/")) & (second != ord("?")) & (second != ord("!"))
        closes = ((first == ord("<")) & (second == ord("/"))) | ((first == ord("/")) & (second == ord(">")))
        steps = opens.astype(np.int32) - closes
        xml_depths = xml + np.cumsum(steps, dtype=np.int64)
        byte = raw[1:]
        flow_steps = (byte == ord("[")).astype(np.int32) + (byte == ord("{")) - (byte == ord("]")) - (byte == ord("}"))
        flow_depths = flow + np.cumsum(flow_steps, dtype=np.int64)
        deepest = max(deepest, int(xml_depths.max(initial=0)), int(flow_depths.max(initial=0)))
        # A prefix longer than the overlap was already longer than the limit in the previous block.
        text = overlap + block
        deepest = max(deepest, max((m.end() - m.start() for m in _BLOCK_PREFIX.finditer(text)), default=0))
        xml, flow = int(xml_depths[-1]), int(flow_depths[-1])
        before, overlap = block[-1:], block[-(MAX_FILESTORAGE_NESTING + 2) :]


def _load_filestorage_image(path: Path, color: bool, node: str = "Image") -> np.ndarray:
    """The ``Image`` matrix of an OpenCV FileStorage file (e.g. a stroll_bearnav map)."""
    import cv2
    import numpy as np

    check_filestorage(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:  # the parser's error surfaces as either
        cause = err.__cause__ or err
        raise DataError(f"cannot parse OpenCV FileStorage file: {str(cause).splitlines()[-1]}", path=path) from None
    try:
        if not fs.isOpened():
            raise DataError("cannot open OpenCV FileStorage file", path=path)
        img = fs.getNode(node).mat()
    except (cv2.error, SystemError) as err:  # e.g. an empty or scalar "Image:" node
        raise DataError(f"no readable {node!r} matrix: {str(err).strip().splitlines()[-1]}", path=path) from None
    finally:
        fs.release()
    if img is None or img.size == 0:
        raise DataError(f"no {node!r} matrix in this file", path=path)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise DataError(f"{node!r} is {img.dtype} with shape {img.shape}, not an 8-bit image", path=path)
    # A 4-channel matrix came back BGRA where BGR was asked for, and a 2-channel one was an
    # OpenCV channel error: only gray, BGR and BGRA (its alpha dropped) are images.
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    elif img.ndim == 3 and img.shape[2] != 3:
        raise DataError(f"{node!r} has {img.shape[2]} channels, not 1 (gray), 3 (BGR) or 4 (BGRA)", path=path)
    return as_channels(img, color)


def as_channels(img: np.ndarray, color: bool) -> np.ndarray:
    """``img`` as BGR (``color``) or grayscale, converted only when it is the other kind."""
    import cv2

    if color and img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if not color and img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def to_gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        import cv2

        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def find_image(stem_path: Path) -> Path | None:
    """The file ``stem_path`` with any supported image extension, or None."""
    for ext in IMAGE_EXTENSIONS:
        for candidate in (stem_path.with_suffix(ext), stem_path.with_suffix(ext.upper())):
            if candidate.is_file():
                return candidate
    return None
