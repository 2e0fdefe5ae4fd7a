"""``tralign data get``: download a public set's files, each verified against the manifest.

Each file is fetched from ``BASE/<path in the repository>`` (default: the repository's raw files
at the manifest's commit, over HTTPS) into ``DEST/<set>/<path below the set's folder>.part``,
and renamed to its final name only once its size and git blob SHA-1 match the manifest
(:mod:`tralign.datasets.public`). So:

* a finished file is always a verified one; files already there and verified are skipped;
* an interrupted download resumes from its ``.part`` with an HTTP range request (a server that
  ignores the range sends the whole file, which then replaces the part);
* a file whose hash does not match (corrupt on the server, on the way or on disk) is deleted and
  fetched again from scratch, up to ``attempts`` times; a server that sends more bytes than the
  manifest's size is refused at once (nothing is written past that size);
* one file that cannot be had does not stop the others: they are all listed in the error at the end;
  a destination that is full or read-only stops the set at once, with one error that says so, and
  a server that does not answer for ``UNREACHABLE_FILES`` files in a row stops it too;
* until every file of the set is there and verified, ``DEST/<set>/.tralign-incomplete`` says so
  (:func:`tralign.datasets.public.set_problem`): the tests and ``tralign doctor`` do not take a
  partial set for a full one.

Only this module opens network connections, and only when ``tralign data get`` runs it.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tralign.datasets.public import INCOMPLETE_MARKER, Manifest, RemoteFile
from tralign.errors import ConfigError, TralignError
from tralign.files import release_lock, try_lock, write_holder

#: held (``flock``) by the ``data get`` filling a set's folder; its pid inside, for the message
LOCK_NAME = ".tralign-lock"

CHUNK = 1 << 16
TIMEOUT_S = 30.0

#: called with the number of bytes just received or checked
Advance = Callable[[int], None]

#: what the file system says when the whole destination folder, not one file, cannot take the set:
#: every later file would fail the same way, three tries each
FOLDER_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})

#: files in a row without any answer from the server after which the rest of the set is not tried
UNREACHABLE_FILES = 3


def destination_error(err: OSError, root: Path) -> TralignError:
    """The error of an OSError while preparing the set's folder ``root``: :func:`folder_error`'s where it
    applies, else one naming the path."""
    return folder_error(err, root) or TralignError(f"{err.filename or root}: {err.strerror or err}: give --to a folder")


def folder_error(err: OSError, where: Path) -> TralignError | None:
    """The error that stops a download whose destination is full or read-only (None for any other
    OSError): it names the path and says what to do, where a per-file line would promise that
    running the same command again helps."""
    if err.errno not in FOLDER_ERRNOS:
        return None
    fix = "make it writable" if err.errno == errno.EROFS else "free space there"
    return TralignError(
        f"{err.filename or where}: {err.strerror}: {fix} or give --to another folder, then run the same command "
        "(the files verified so far are kept)"
    )


class FetchError(TralignError):
    """One file could not be fetched; ``retry`` says whether another attempt may help, ``unreachable``
    that no HTTP answer came at all (the server, not the file, is the problem)."""

    def __init__(self, message: str, retry: bool = True, unreachable: bool = False):
        super().__init__(message)
        self.retry = retry
        self.unreachable = unreachable


@dataclass
class FetchReport:
    """What :func:`get_dataset` did: files fetched, resumed and skipped, and failures (path: why)."""

    fetched: int = 0
    resumed: int = 0
    skipped: int = 0
    refetched: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    #: files left untried because the server did not answer (``stopped`` says so)
    not_tried: int = 0
    stopped: str | None = None


def git_blob_sha1(path: Path, size: int) -> str:
    """git's blob hash of the file, ``sha1(b"blob <size>\\0" + content)``, read in chunks."""
    digest = hashlib.sha1(b"blob %d\0" % size)
    with path.open("rb") as f:
        while chunk := f.read(CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def is_verified(path: Path, remote: RemoteFile) -> bool:
    """Whether ``path`` holds exactly the manifest's file (size first: cheap and catches truncation)."""
    try:
        if path.stat().st_size != remote.size:
            return False
        return git_blob_sha1(path, remote.size) == remote.sha1
    except OSError:
        return False


def check_base_url(url: str) -> str:
    if not re.match(r"^https?://[^/\s]+", url):
        raise ConfigError(f"--base-url must be an http:// or https:// URL, not {url!r}")
    return url.rstrip("/")


def file_url(base_url: str, remote: RemoteFile) -> str:
    from urllib.parse import quote

    return f"{base_url}/{quote(remote.path)}"


def _open(url: str, offset: int, timeout: float) -> Any:
    import http.client
    from importlib.metadata import PackageNotFoundError, version
    from urllib.error import HTTPError, URLError
    from urllib.request import Request, urlopen

    try:  # the installed distribution's version: importing the facade from here would go up a layer
        agent = f"tralign/{version('tralign')}"
    except PackageNotFoundError:
        agent = "tralign"
    headers = {"User-Agent": agent}
    if offset:
        headers["Range"] = f"bytes={offset}-"
    try:
        return urlopen(Request(url, headers=headers), timeout=timeout)
    except HTTPError as err:
        # 4xx: the file is not there (or not for us); another try would get the same answer
        raise FetchError(f"HTTP {err.code} {err.reason} from {url}", retry=err.code >= 500) from None
    except URLError as err:
        raise FetchError(f"cannot reach {url}: {err.reason}", unreachable=True) from None
    except (http.client.HTTPException, OSError) as err:
        # connected, but no status line came: a server or proxy that hangs (30 s a try) or hangs up.
        # Not counted as silence, it let every file of a set be tried three times: hours for Stromovka
        raise FetchError(f"no answer from {url}: {type(err).__name__}: {err}", unreachable=True) from None


def _start_offset(response: Any, offset: int, url: str) -> int:
    """Where the body starts in the file: ``offset`` for a range answer, 0 for the whole file."""
    if offset and response.status == 206:
        found = re.match(r"bytes (\d+)-", response.headers.get("Content-Range", ""))
        if not found or int(found.group(1)) != offset:
            raise FetchError(f"{url}: range answer starts at {response.headers.get('Content-Range')!r}, asked for {offset}")
        return offset
    if response.status != 200:
        raise FetchError(f"{url}: unexpected HTTP status {response.status}")
    return 0


def download(url: str, part: Path, remote: RemoteFile, advance: Advance, timeout: float | None = None) -> int:
    """Append ``url``'s bytes to ``part`` (resuming from its size); return the bytes received.

    Never writes beyond the manifest's size: a server that has more to send is refused. ``timeout``
    (default :data:`TIMEOUT_S`) bounds each wait for the server."""
    offset = part.stat().st_size if part.exists() else 0
    received = 0
    with _open(url, offset, TIMEOUT_S if timeout is None else timeout) as response:
        start = _start_offset(response, offset, url)
        if start < offset:
            advance(start - offset)  # the whole file comes again: what the part held is counted anew
        length = response.headers.get("Content-Length")
        if length is not None and length.isdigit() and start + int(length) > remote.size:
            raise FetchError(
                f"{url}: the server offers {start + int(length)} bytes, the manifest says {remote.size}", retry=False
            )
        remaining = remote.size - start
        with part.open("r+b" if start else "wb") as f:
            f.seek(start)
            f.truncate()
            while remaining > 0:
                chunk = response.read(min(CHUNK, remaining))
                if not chunk:
                    break
                f.write(chunk)
                remaining -= len(chunk)
                received += len(chunk)
                advance(len(chunk))
            if remaining == 0 and response.read(1):
                raise FetchError(f"{url}: the server sent more than the manifest's {remote.size} bytes", retry=False)
    return received


def fetch_file(remote: RemoteFile, target: Path, base_url: str, advance: Advance, attempts: int = 3) -> str:
    """Make ``target`` the verified file; return ``"skipped"``, ``"fetched"``, ``"resumed"`` or
    ``"refetched"`` (a corrupt copy was replaced). Raises :class:`FetchError` when it cannot."""
    import http.client

    if is_verified(target, remote):
        advance(remote.size)
        return "skipped"
    outcome = "fetched"
    if target.exists():
        target.unlink()  # wrong size or hash: never trusted again
        outcome = "refetched"
    part = target.with_name(target.name + ".part")
    target.parent.mkdir(parents=True, exist_ok=True)
    url = file_url(base_url, remote)
    counted = 0  # this file's bytes shown by ``advance`` so far

    def step(n: int) -> None:
        nonlocal counted
        counted += n
        advance(n)

    problem = "no attempt made"
    unreachable = False
    for _ in range(attempts):
        mismatch = False  # this attempt got the whole file, and it was another file
        have = part.stat().st_size if part.exists() else 0
        if have > remote.size:
            part.unlink()
            have = 0
        if have and outcome == "fetched":
            outcome = "resumed"
        step(have - counted)
        try:
            if have < remote.size:  # a complete part (a run stopped before checking it) is checked below
                download(url, part, remote, step)
            problem = ""
        except FetchError as err:
            if not err.retry:
                part.unlink(missing_ok=True)
                raise FetchError(f"{remote.path}: {err}", retry=False) from None
            problem = str(err)
            unreachable = err.unreachable
        except (http.client.HTTPException, OSError) as err:  # cut off, timed out: the next attempt resumes
            if isinstance(err, OSError) and err.errno in FOLDER_ERRNOS:
                # a write into the part (disk full) names no file: name it for folder_error
                raise OSError(err.errno, err.strerror, err.filename or str(part)) from None
            problem = f"{url}: {type(err).__name__}: {err}"
        done = part.stat().st_size if part.exists() else 0
        if done == remote.size:
            if git_blob_sha1(part, remote.size) == remote.sha1:
                os.replace(part, target)
                return outcome
            part.unlink()  # complete but wrong: start over
            step(-counted)
            problem = f"{url}: checksum mismatch (its git blob SHA-1 is not the manifest's {remote.sha1})"
            mismatch = True
            outcome = "refetched"
        if not problem:
            problem = f"{url}: the connection closed after {done} of {remote.size} bytes"
    # every attempt got the whole file and it was another file: running again would fetch it again
    advice = "the server holds another file than the manifest names: check --base-url" if mismatch else "the same command resumes"
    raise FetchError(f"{remote.path}: {problem} (gave up after {attempts} attempts; {advice})", unreachable=unreachable)


def get_dataset(
    manifest: Manifest,
    name: str,
    dest: Path,
    base_url: str | None = None,
    advance: Advance | None = None,
    on_file: Callable[[RemoteFile, str], None] | None = None,
    attempts: int = 3,
) -> FetchReport:
    """Fetch every file of set ``name`` into ``dest/name/``; see the module's docstring.

    ``advance(n)`` follows the bytes (verified files already there count at once),
    ``on_file(file, outcome)`` each file's outcome (``failed: ...`` for a failure)."""
    files = manifest.files_of(name)
    base = check_base_url(base_url) if base_url else manifest.base_url()
    root = Path(dest) / name
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise destination_error(err, root) from None
    with _filling(root):
        return _fill(files, name, root, base, advance, on_file, attempts)


@contextmanager
def _filling(root: Path) -> Iterator[None]:
    """Hold ``root`` for one ``data get``: two at once replaced each other's ``.part`` files and reported checksum
    mismatches. A killed download leaves no stale lock (:func:`~tralign.files.try_lock`)."""
    try:
        fd, holder = try_lock(root / LOCK_NAME)
    except OSError as err:  # the folder, not the lock file inside it, is what the user named
        raise folder_error(err, root) or TralignError(f"{root}: {err.strerror or err}: give --to a folder") from None
    if fd is None:
        raise TralignError(f"{root}: another `tralign data get` (process {holder}) is filling this folder; wait for it to finish")
    try:
        write_holder(fd)
        yield
    finally:
        release_lock(fd)


def _fill(
    files: list[RemoteFile],
    name: str,
    root: Path,
    base: str,
    advance: Advance | None,
    on_file: Callable[[RemoteFile, str], None] | None,
    attempts: int,
) -> FetchReport:
    marker = root / INCOMPLETE_MARKER
    try:
        needed = sum(f.size for f in files if not (root / f.local).is_file())
        free = shutil.disk_usage(root).free
        if needed > free:
            raise TralignError(
                f"{root}: {needed / 1e6:.0f} MB needed, {free / 1e6:.0f} MB free: free space there or give --to another folder"
            )
        marker.write_text(f"tralign data get {name} has not finished filling this folder; run it again\n")
    except OSError as err:
        raise destination_error(err, root) from None
    report = FetchReport()
    step = advance or (lambda n: None)
    silent = 0  # files in a row that got no HTTP answer at all
    for index, remote in enumerate(files):
        if silent == UNREACHABLE_FILES:
            # the server is down or the network is: every other file would wait for the same
            # nothing, three times (30 s each where packets are dropped), and print the same line
            report.not_tried = len(files) - index
            report.stopped = (
                f"{base} did not answer for {silent} files in a row, so the {report.not_tried} file(s) after them "
                "were not tried: check the network (or --base-url), then run the same command; with no network "
                f"here, run it where there is one (--to DIR), copy DIR/{name} to {root} and run it here again: it "
                "verifies the copy without connecting"
            )
            break
        try:
            outcome = fetch_file(remote, root / remote.local, base, step, attempts)
        except (FetchError, OSError) as err:
            if isinstance(err, OSError) and (stop := folder_error(err, root / remote.local)) is not None:
                raise stop from None
            # OSError: the local copy cannot be replaced (a folder or an unwritable file in its
            # place); like a file the server does not have, it must not stop the others
            reason = (
                str(err)
                if isinstance(err, FetchError)
                else f"{remote.path}: {err.filename or root / remote.local}: {err.strerror or err}"
            )
            report.failed.append(reason)
            outcome = f"failed: {reason}"
            silent = silent + 1 if isinstance(err, FetchError) and err.unreachable else 0
        else:
            silent = 0
            if outcome == "skipped":
                report.skipped += 1
            else:
                report.fetched += 1
                report.resumed += outcome == "resumed"
                if outcome == "refetched":
                    report.refetched.append(remote.path)
        if on_file is not None:
            on_file(remote, outcome)
    if not report.failed and not report.not_tried:
        marker.unlink()
    return report
