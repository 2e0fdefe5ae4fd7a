"""The public GRIEF image sets: their checksum manifest, where they go, where tralign looks for them.

``grief-files.tsv`` (shipped in this package) lists every file of the three public sets of
gestom/GRIEF at one commit: the set, the path in the repository, the size in bytes and the git
blob SHA-1 (``sha1(b"blob <size>\\0" + content)``, what ``git hash-object`` prints). ``tralign data
get NAME`` (:mod:`tralign.datasets.fetch`) downloads a set's files and keeps each one only if it
has exactly that size and hash.

A set is written to ``DEST/NAME/`` with the repository's folders below the set's own folder kept
as they are (``datasets/michigan/images/0101.ppm`` becomes ``DEST/michigan/images/0101.ppm``),
which is the layout the GRIEF loaders read (:mod:`tralign.datasets.grief_places`,
:mod:`tralign.datasets.grief_seasons`).

Where the full sets are looked for (:func:`data_root`): ``$TRALIGN_DATA`` if set; else
``../shared/data`` when it exists (the CI layout); else :func:`user_data_dir`, where ``tralign
data get`` puts them by default.
"""

from __future__ import annotations

import os
import posixpath
import re
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from tralign.errors import ConfigError, DataError
from tralign.files import read_text

#: the manifest shipped with tralign (a copy of ../shared/data/grief-files.tsv)
GRIEF_MANIFEST = Path(__file__).with_name("grief-files.tsv")
#: raw files of the repository at a commit: ``{commit}`` is the full commit id of the manifest
GRIEF_RAW_URL = "https://raw.githubusercontent.com/gestom/GRIEF/{commit}"
#: one file may not claim more than this (the largest GRIEF file is 1.2 MB)
MAX_FILE_BYTES = 1 << 31


@dataclass(frozen=True)
class PublicSet:
    """What ``tralign data list`` says of a set, and the options ``tralign evaluate`` needs for it."""

    what: str
    evaluate: str = ""


PUBLIC_SETS = {
    "michigan": PublicSet(
        "a university campus, 12 monthly sessions x 5 places (the repository's datasets/michigan)", "--protocol all-pairs"
    ),
    "planetarium": PublicSet(
        "GRIEF's Planetarium set, 12 sessions x 5 places (the repository's datasets/stromovka)", "--protocol all-pairs"
    ),
    "stromovka": PublicSet("a park path, 101 places, summer (season_00) vs winter (season_01) (the repository's testing_data)"),
}

_SHA1 = re.compile(r"^[0-9a-f]{40}$")
_COMMIT = re.compile(r"^#\s*commit\s+([0-9a-f]{40})\s*$")
_SAFE_PART = re.compile(r"^[A-Za-z0-9._+-]+$")
_HEADER = ["set", "path", "size", "sha1"]


@dataclass(frozen=True)
class RemoteFile:
    """One file of a public set: ``path`` in the repository, ``local`` under ``DEST/<dataset>/``."""

    dataset: str
    path: str
    size: int
    sha1: str
    local: str


@dataclass(frozen=True)
class Manifest:
    """The files of every set in a manifest, and the commit they are pinned to (if it names one)."""

    source: Path
    commit: str | None
    files: tuple[RemoteFile, ...]

    def names(self) -> list[str]:
        return list(dict.fromkeys(f.dataset for f in self.files))

    def files_of(self, name: str) -> list[RemoteFile]:
        files = [f for f in self.files if f.dataset == name]
        if not files:
            raise ConfigError(f"no data set {name!r} in {self.source}; known: {', '.join(self.names())}")
        return files

    def base_url(self) -> str:
        """The default place to fetch from: the repository's raw files at the manifest's commit."""
        if self.commit is None:
            raise ConfigError(f"{self.source} names no commit ('# commit <40 hex digits>'): give --base-url")
        return GRIEF_RAW_URL.format(commit=self.commit)


def _checked_path(text: str, path: Path, line: int) -> str:
    """A relative POSIX path with plain names only: a manifest must not write outside its folder."""
    parts = text.split("/")
    if not text or text.startswith("/") or any(p in ("", ".", "..") or not _SAFE_PART.match(p) for p in parts):
        raise DataError(f"unsafe or malformed path {text!r} (relative, plain names, no '..')", path=path, line=line)
    return text


def _parse_line(fields: list[str], path: Path, line: int) -> tuple[str, str, int, str]:
    if len(fields) != 4:
        raise DataError(f"{len(fields)} fields, expected 4 (set, path, size, sha1)", path=path, line=line)
    name, repo_path, size_text, sha1 = fields
    if not _SAFE_PART.match(name):
        raise DataError(f"malformed set name {name!r}", path=path, line=line)
    try:
        size = int(size_text)
    except ValueError:
        raise DataError(f"size {size_text!r} is not an integer", path=path, line=line) from None
    if not 0 <= size <= MAX_FILE_BYTES:
        raise DataError(f"size {size} out of range (0..{MAX_FILE_BYTES})", path=path, line=line)
    if not _SHA1.match(sha1):
        raise DataError(f"sha1 {sha1!r} is not 40 lower-case hex digits", path=path, line=line)
    return name, _checked_path(repo_path, path, line), size, sha1


def read_manifest(path: str | Path = GRIEF_MANIFEST) -> Manifest:
    """Read a checksum manifest: ``#`` comments (one may be ``# commit <id>``), a header
    ``set path size sha1`` and one tab-separated line per file. A malformed line stops the
    read with its path and line: a manifest is a promise about every file, not a best effort."""
    path = Path(path)
    # as every other input: --manifest /dev/zero was a MemoryError traceback, a FIFO a hang
    text = read_text(path, what="checksum manifest")
    commit = None
    rows: list[tuple[str, str, int, str]] = []
    seen: dict[tuple[str, str], int] = {}
    for line, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip():
            continue
        if raw.startswith("#"):
            found = _COMMIT.match(raw)
            commit = found.group(1) if found else commit
            continue
        fields = raw.split("\t")
        if fields == _HEADER:
            continue
        row = _parse_line(fields, path, line)
        if (row[0], row[1]) in seen:
            raise DataError(f"{row[1]} listed twice for {row[0]} (first on line {seen[row[0], row[1]]})", path=path, line=line)
        seen[row[0], row[1]] = line
        rows.append(row)
    if not rows:
        raise DataError("no files listed", path=path)
    return Manifest(path, commit, tuple(_with_local_paths(rows)))


def _with_local_paths(rows: Iterable[tuple[str, str, int, str]]) -> list[RemoteFile]:
    """Each file's path below its set's own folder: the deepest folder all of the set's files share."""
    by_set: dict[str, list[tuple[str, str, int, str]]] = {}
    for row in rows:
        by_set.setdefault(row[0], []).append(row)
    files = []
    for name, members in by_set.items():
        common = posixpath.commonpath([posixpath.dirname(p) or "." for _, p, _, _ in members])
        common = "" if common == "." else common
        files += [RemoteFile(name, p, size, sha1, posixpath.relpath(p, common) if common else p) for _, p, size, sha1 in members]
    return files


def user_data_dir() -> Path:
    """Where ``tralign data get`` puts the sets unless told otherwise (and ``$TRALIGN_DATA`` is unset):
    ``$XDG_DATA_HOME/tralign`` (default ``~/.local/share/tralign``) on Linux,
    ``~/Library/Application Support/tralign`` on macOS, ``%LOCALAPPDATA%\\tralign`` on Windows."""
    home = Path.home()
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA") or home / "AppData" / "Local")
    elif sys.platform == "darwin":
        base = home / "Library" / "Application Support"
    else:
        base = Path(os.environ.get("XDG_DATA_HOME") or home / ".local" / "share")
    return base / "tralign"


def download_dir() -> Path:
    """Where ``tralign data get`` writes by default: ``$TRALIGN_DATA`` if set, else :func:`user_data_dir`."""
    env = os.environ.get("TRALIGN_DATA")
    return Path(env) if env else user_data_dir()


#: written into a set's folder when ``tralign data get`` starts filling it and removed once every file
#: is there and verified: the folder of an interrupted or failed download already has the loaders'
#: layout (its ground truth comes first), so only this tells it from a full set
INCOMPLETE_MARKER = ".tralign-incomplete"

#: the sets the real-data tests, benchmarks and ``tralign doctor`` need
FULL_SETS = ("michigan", "stromovka")


def get_command(folder: Path) -> str:
    """The ``tralign data get`` that fills ``folder`` (``--to`` when it is not where the command writes
    by default)."""
    to = "" if folder.parent.resolve() == download_dir().resolve() else f" --to {folder.parent}"
    return f"tralign data get {folder.name}{to}"


def path_problem(folder: Path) -> str | None:
    """Why ``folder`` cannot be read at all, said before a loader tries it, or None: missing (with the
    command that fetches it, where its name is a public set's) or left partial by ``tralign data get``.

    A partial set has the loaders' layout already (its ground truth comes first), so it loaded and
    its missing images were reported one by one (or the folder of the first was, alone) instead."""
    if not folder.exists():
        fetch = f" (a public set: `{get_command(folder)}` fetches it)" if folder.name in PUBLIC_SETS else ""
        return f"data set not found{fetch}"
    if folder.is_dir() and (folder / INCOMPLETE_MARKER).exists():
        return f"incomplete download: `{get_command(folder)}` did not finish here; run it again (it resumes)"
    return None


def set_problem(folder: Path) -> str | None:
    """Why ``folder`` is not a usable full set, or None when it is: missing, left partial by a
    ``tralign data get`` that did not finish, or holding no layout a loader reads."""
    if not folder.is_dir():
        return f"{folder} not found"
    if (folder / INCOMPLETE_MARKER).exists():
        return f"{folder} is incomplete (`tralign data get {folder.name}` did not finish there; run it again)"
    from tralign.datasets import detect_loader  # the package is the loaders' registry: imported with this module

    try:
        detect_loader(folder)
    except DataError:
        return f"{folder} holds no data-set layout tralign reads"
    return None


def missing_sets(root: Path, names: Iterable[str] = FULL_SETS) -> list[str]:
    """:func:`set_problem` of each of ``names`` under ``root`` that is not usable."""
    return [problem for name in names if (problem := set_problem(Path(root) / name)) is not None]


def data_root(shared: str | Path = "../shared/data") -> Path:
    """Where the full annotated sets are looked for, in this order: ``$TRALIGN_DATA`` if set;
    ``shared`` (default ``../shared/data``, beside the repository in CI) if it exists; else
    :func:`user_data_dir` (where ``tralign data get`` puts them), whether or not it exists yet."""
    env = os.environ.get("TRALIGN_DATA")
    if env:
        return Path(env)
    shared = Path(shared)
    return shared if shared.is_dir() else user_data_dir()
