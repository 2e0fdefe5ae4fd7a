"""Reading input files without trusting what they are: regular files only, bounded in size.

A data set comes from elsewhere, so any path in it may be a FIFO (``open`` blocks forever), a
symlink to ``/dev/zero`` (a read never ends and grows until the OOM killer), a directory, or
a sparse file of 64 GB (a read is a ``MemoryError``). Every reader of an input file goes
through :func:`open_regular`, which opens without blocking, checks on the open descriptor
(no race between the check and the read) that it is a regular file of at most ``limit``
bytes, and reads at most that many bytes.
"""

from __future__ import annotations

import hashlib
import io
import os
import stat
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any, BinaryIO

from tralign.errors import DataError

#: the largest text input (manifest, ground truth, configuration) read whole: a 1,000,000-row
#: manifest is about 60 MB
MAX_TEXT_BYTES = 256 << 20
#: the largest image file read (an uncompressed 16-bit 24 MP TIFF is 144 MB)
MAX_IMAGE_BYTES = 1 << 30

_KINDS = {
    stat.S_IFDIR: "a folder",
    stat.S_IFIFO: "a FIFO",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
}


def open_regular(path: str | Path, limit: int, what: str = "file") -> BinaryIO:
    """``path`` opened for binary reading, or a :class:`DataError` naming it when it is not a
    regular file, is larger than ``limit`` bytes, or cannot be opened."""
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer forever
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise DataError(f"cannot read {what}: {err.strerror or err}", path=path) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = _KINDS.get(stat.S_IFMT(info.st_mode), "not a regular file")
            raise DataError(f"{what} is {kind}, not a regular file: refused", path=path)
        if info.st_size > limit:
            raise DataError(f"{what} of {info.st_size} bytes is over the {limit}-byte limit: refused", path=path)
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def resolve_path(path: Path) -> Path | str:
    """``path.resolve()``, or why it has no resolved form: a path from a data set may run into
    a symlink loop (a ``RuntimeError`` before Python 3.13, an ``OSError`` after) or hold a NUL
    byte (``ValueError``), which must be that row's problem, not a traceback of the command."""
    try:
        return path.resolve()
    except RuntimeError:
        return "a symlink loop"
    except OSError as err:
        return err.strerror or str(err)
    except ValueError as err:
        return str(err)


def is_file(path: Path) -> bool | str:
    """``path.is_file()``, or why it cannot be told: a name over the system's limit is an
    ``OSError`` that ``Path.is_file`` passes on."""
    try:
        return path.is_file()
    except OSError as err:
        return err.strerror or str(err)


def read_bytes(path: str | Path, limit: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (see :func:`open_regular`)."""
    path = Path(path)
    with open_regular(path, limit, what) as f:
        try:
            # the size it has now, plus one byte to see it grew: reading `limit` bytes would
            # allocate them first, 256 MB for every small text file
            data = f.read(os.fstat(f.fileno()).st_size + 1)
            while len(data) <= limit:
                more = f.read(min(1 << 20, limit + 1 - len(data)))
                if not more:
                    break
                data += more
        except OSError as err:
            raise DataError(f"cannot read {what}: {err.strerror or err}", path=path) from None
    if len(data) > limit:  # it grew after the check
        raise DataError(f"{what} is over the {limit}-byte limit: refused", path=path)
    return data


def read_text(path: str | Path, limit: int = MAX_TEXT_BYTES, what: str = "file") -> str:
    """A regular file as UTF-8 text without its byte-order mark, or a DataError naming it."""
    data = read_bytes(path, limit, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise DataError(f"not UTF-8 text (byte {err.start})", path=Path(path)) from None


def file_sha256(path: str | Path, limit: int = MAX_IMAGE_BYTES) -> str:
    """SHA-256 of a regular file, streamed (never held whole); for anything that is not a
    regular file of at most ``limit`` bytes, a marker that says what it is instead.

    A data set's checksum must not read what a loader refuses to read: the marker keeps the
    checksum defined (and different from any content) without touching such a file.
    """
    try:
        f = open_regular(path, limit)
    except DataError as err:
        return f"unreadable:{err.message}"
    digest = hashlib.sha256()
    with f:
        left = limit
        try:
            while left > 0:
                block = f.read(min(1 << 20, left))
                if not block:
                    break
                digest.update(block)
                left -= len(block)
        except OSError as err:
            return f"unreadable:{err.strerror or err}"
    return digest.hexdigest()


def read_json(path: str | Path, limit: int = MAX_TEXT_BYTES, what: str = "JSON file") -> object:
    """A JSON file's value, or a DataError naming it (unreadable, not UTF-8, not JSON, or
    nested so deeply that the parser gives up)."""
    import json

    text = read_text(path, limit, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise DataError(f"{what} is not valid JSON ({err.msg})", path=Path(path), line=err.lineno) from None
    except RecursionError:
        raise DataError(f"{what} nests too deeply", path=Path(path)) from None


def json_kind(value: object) -> str:
    """What a JSON value is, in the words of a message ("a list", "null"...): a file of the
    wrong shape is told what it holds, not Python's ``TypeError`` about indexing it."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    return "a list" if isinstance(value, list) else "an object" if isinstance(value, dict) else type(value).__name__


def is_json_number(value: object) -> bool:
    """A JSON number (``true`` and ``false`` are not, though Python counts them as ints)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


#: the largest CSV manifest or table streamed row by row (never held whole)
MAX_CSV_BYTES = 4 << 30


def open_text(path: str | Path, limit: int = MAX_CSV_BYTES, what: str = "file") -> io.TextIOWrapper:
    """A regular file opened as UTF-8 text for ``csv`` (BOM dropped, newlines as written), or a
    DataError naming it (see :func:`open_regular`)."""
    return io.TextIOWrapper(open_regular(path, limit, what), encoding="utf-8-sig", newline="")


def read_csv_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a CSV file with a header (a regular file, UTF-8, bounded as text), or a
    DataError naming it."""
    import csv

    try:
        return list(csv.DictReader(io.StringIO(read_text(path), newline="")))
    except csv.Error as err:
        raise DataError(f"unreadable CSV: {err}", path=path) from None


# --- checksummed cache entries ---------------------------------------------------------------

#: the first bytes of a cache entry; a SHA-256 of the payload follows, then the payload
ENTRY_MAGIC = b"TRALIGN-PREPARED-1\n"


def _umask() -> int:
    """This process's umask, read without changing it where Linux shows it (setting it to read
    it back would race with other threads creating files)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: Path, data: bytes) -> None:
    """``data`` in ``path`` whole or not at all (temporary file + rename), with the permissions
    ``open(path, "wb")`` would give it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file 0600 whatever the umask: a run folder's meta.json and results
        # were unreadable to the colleague reading a shared run (summary: PermissionError)
        if hasattr(os, "fchmod"):
            os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_entry(path: Path, payload: bytes) -> None:
    """A cache entry holding ``payload`` behind its SHA-256 (:func:`read_entry` checks it)."""
    atomic_write(path, ENTRY_MAGIC + hashlib.sha256(payload).digest() + payload)


def read_entry(path: Path) -> tuple[bytes | None, bool]:
    """``(payload, damaged)`` of a cache entry: ``(None, False)`` when there is none, ``(None,
    True)`` when it is damaged, truncated or empty (never trusted: the caller removes it)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None, False
    header = len(ENTRY_MAGIC) + 32
    if len(data) >= header and data.startswith(ENTRY_MAGIC):
        digest, payload = data[len(ENTRY_MAGIC) : header], data[header:]
        if hashlib.sha256(payload).digest() == digest:
            return payload, False
    return None, True


@lru_cache(maxsize=1)
def code_version() -> str:
    """A digest of tralign's source and of the libraries whose objects are cached: part of
    every cache key, so that a changed method never reads what an older one prepared."""
    import cv2
    import numpy as np

    digest = hashlib.sha256(f"{ENTRY_MAGIC!r}|{np.__version__}|{cv2.__version__}|".encode())
    package = Path(__file__).resolve().parent  # the tralign package
    for path in sorted(package.rglob("*.py")):
        digest.update(f"{path.relative_to(package)}\n".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def refuse_to_replace(folder: Path, names: tuple[str, ...], what: str) -> None:
    """A ConfigError when ``folder`` already holds any of ``names``: a fresh training there would
    overwrite them (a model trained for hours, or a user's own files of the same names)."""
    from tralign.errors import ConfigError

    present = [name for name in names if (folder / name).exists()]
    if present:
        raise ConfigError(
            f"{folder} already holds {', '.join(present)} ({what} this command cannot resume): "
            "use a new --out, or --no-resume to replace them"
        )


def try_lock(path: Path) -> tuple[int | None, str]:
    """Open ``path`` (creating it, never through a link) and take an exclusive ``flock`` without waiting.

    Returns ``(fd, "")`` when this process now holds it, or ``(None, holder)`` when another does: the pid
    the holder wrote into the file and, where it wrote one, its host (``"1234 on robot-2"``; a folder shared
    over NFS can be held from another machine, where the pid alone names nothing), ``"unknown"`` if none. The
    kernel drops an ``flock`` when its holder dies, so a killed process never leaves a stale lock; the pid is only
    there for the message. An ``OSError`` of the open (a read-only folder, a link in the lock's place) is the caller's to word.

    The file gets the permissions the umask gives, as every other file a run writes. A lock that this
    user may not write (another user's, in a folder shared with a group) is opened for reading:
    ``flock`` needs no more, and only the pid is not written (:func:`write_holder`).
    """
    import fcntl

    nofollow = getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | nofollow, 0o666)
    except PermissionError as err:
        try:
            fd = os.open(path, os.O_RDONLY | nofollow)
        except OSError:
            raise err from None  # a folder this user may not write to: that is what to say
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        written = os.read(fd, 320).decode(errors="replace").split()
        os.close(fd)
        return None, " on ".join(written[:2]) or "unknown"
    return fd, ""


def _writable(fd: int) -> bool:
    import fcntl

    return fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE != os.O_RDONLY


def write_holder(fd: int) -> None:
    """This process's pid and host in a lock taken by :func:`try_lock`, for the message of the next one
    (nothing where the lock could only be opened for reading)."""
    if _writable(fd):
        import socket

        # short and plain, so that a run folder's check of its lock (64 bytes, digits and a name) still knows it
        host = "".join(c for c in socket.gethostname() if c.isascii() and (c.isalnum() or c in "-._"))[:40]
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {host}\n".encode(), 0)


def release_lock(fd: int) -> None:
    """Empty and release a lock taken by :func:`try_lock`."""
    import fcntl

    if _writable(fd):
        os.ftruncate(fd, 0)
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
