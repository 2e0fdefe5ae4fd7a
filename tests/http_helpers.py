"""A file server on 127.0.0.1 for the download tests: started by the test, in a thread, never the internet.

It serves ``files`` (URL path -> bytes) with HTTP range requests, and can misbehave per path:
``truncate_once`` (the first answer stops half-way through), ``corrupt`` (right size, wrong bytes),
``too_long`` (more bytes than the file has, announced) and ``too_long_unannounced`` (more bytes,
no Content-Length). Every request is logged as ``(path, range header or None)``.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path


def blob_sha1(data: bytes) -> str:
    """git's blob hash, written out here independently of tralign's."""
    return hashlib.sha1(b"blob " + str(len(data)).encode() + b"\x00" + data).hexdigest()


class FileServer:
    def __init__(self, files: dict[str, bytes]):
        self.files = dict(files)
        self.behaviour: dict[str, str] = {}
        self.requests: list[tuple[str, str | None]] = []
        self._served: dict[str, int] = {}
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: object) -> None:  # quiet
                pass

            def do_GET(self) -> None:
                server.serve(self)

        return Handler

    def serve(self, request: BaseHTTPRequestHandler) -> None:
        path = request.path
        ranged = request.headers.get("Range")
        self.requests.append((path, ranged))
        if path not in self.files:
            request.send_error(404)
            return
        data = self.files[path]
        how = self.behaviour.get(path, "")
        self._served[path] = self._served.get(path, 0) + 1
        if how == "corrupt":
            data = bytes([data[0] ^ 0xFF]) + data[1:]
        start = int(ranged.split("=")[1].split("-")[0]) if ranged and how not in ("too_long", "too_long_unannounced") else 0
        body = data[start:]
        if how in ("too_long", "too_long_unannounced"):
            body = data + b"extra bytes the manifest does not know"
        request.send_response(206 if start else 200)
        if start:
            request.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        if how == "too_long_unannounced":
            request.send_header("Connection", "close")
            request.close_connection = True
        else:
            request.send_header("Content-Length", str(len(body)))
        request.end_headers()
        if how == "truncate_once" and self._served[path] == 1:
            request.wfile.write(body[: len(body) // 2])
            request.wfile.flush()
            request.close_connection = True
            return
        request.wfile.write(body)

    def gets(self, path: str) -> list[str | None]:
        """The range header of each request of ``path``."""
        return [r for p, r in self.requests if p == path]


@contextmanager
def file_server(files: dict[str, bytes]) -> Iterator[FileServer]:
    server = FileServer(files)
    thread = threading.Thread(target=server.httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.httpd.shutdown()
        server.httpd.server_close()
        thread.join(5)


def write_manifest(path: Path, name: str, files: dict[str, bytes], commit: str | None = None) -> Path:
    """A checksum manifest of ``files`` (path in the repository -> content) as set ``name``."""
    lines = ["# a test manifest", *([f"# commit {commit}"] if commit else []), "set\tpath\tsize\tsha1"]
    lines += [f"{name}\t{p}\t{len(data)}\t{blob_sha1(data)}" for p, data in files.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def mirror_of(folder: Path, prefix: str) -> dict[str, bytes]:
    """Every file under ``folder`` as ``prefix/<path below folder>`` -> bytes (a mirror's repository paths)."""
    return {f"{prefix}/{p.relative_to(folder).as_posix()}": p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
