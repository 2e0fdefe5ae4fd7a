"""`tralign data get`: files fetched from a server on 127.0.0.1 that the test starts, each verified,
resumed when cut off, refused when corrupt or too long, re-fetched when a local copy is bad."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from http_helpers import blob_sha1, file_server, write_manifest
from tralign.cli.main import app
from tralign.datasets.fetch import FetchError, fetch_file, get_dataset, git_blob_sha1
from tralign.datasets.public import read_manifest, set_problem
from tralign.errors import ConfigError, DataError, TralignError

runner = CliRunner()
RNG = np.random.default_rng(3)
FILES = {
    "sets/demo/ground_truth/angles.txt": b"0 1 2\n3 4 5\n",
    "sets/demo/images/0101.ppm": RNG.integers(0, 256, 300_000, dtype=np.uint8).tobytes(),
    "sets/demo/images/0102.ppm": RNG.integers(0, 256, 200_000, dtype=np.uint8).tobytes(),
    "sets/demo/images/0201.ppm": RNG.integers(0, 256, 150_000, dtype=np.uint8).tobytes(),
}
TRUNCATED, CORRUPT = "/sets/demo/images/0102.ppm", "/sets/demo/images/0201.ppm"


@pytest.fixture
def served(tmp_path):
    with file_server({"/" + p: data for p, data in FILES.items()}) as server:
        yield server, read_manifest(write_manifest(tmp_path / "m.tsv", "demo", FILES))


def test_git_blob_sha1_is_gits_hash_object(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(FILES["sets/demo/images/0101.ppm"])
    assert git_blob_sha1(path, path.stat().st_size) == blob_sha1(path.read_bytes())
    if shutil.which("git"):
        assert (
            git_blob_sha1(path, path.stat().st_size)
            == subprocess.check_output(["git", "hash-object", str(path)]).decode().strip()
        )


def test_get_writes_the_sets_layout_resumes_a_cut_off_file_and_refuses_a_corrupt_one(served, tmp_path):
    server, manifest = served
    server.behaviour = {TRUNCATED: "truncate_once", CORRUPT: "corrupt"}
    dest = tmp_path / "data"
    report = get_dataset(manifest, "demo", dest, server.url)
    root = dest / "demo"
    # the folders below the set's own folder, as the loaders read them
    assert (root / "ground_truth" / "angles.txt").read_bytes() == FILES["sets/demo/ground_truth/angles.txt"]
    assert (root / "images" / "0102.ppm").read_bytes() == FILES["sets/demo/images/0102.ppm"]
    # the cut-off answer was resumed where it stopped, with a range request
    first, second = server.gets(TRUNCATED)
    assert first is None and second == f"bytes={len(FILES['sets/demo/images/0102.ppm']) // 2}-"
    # the corrupt file was tried three times, refused each time, and left no file behind
    assert len(server.gets(CORRUPT)) == 3 and not (root / "images" / "0201.ppm").exists()
    assert not list(root.rglob("*.part"))
    assert report.fetched == 3 and report.skipped == 0 and len(report.failed) == 1 and "checksum mismatch" in report.failed[0]
    # the same command would fetch the same wrong file: the advice says where to look instead
    assert "another file than the manifest names" in report.failed[0] and "the same command" not in report.failed[0]

    server.behaviour = {}  # the server is fixed: only the missing file is fetched, the others are verified and skipped
    server.requests.clear()
    report = get_dataset(manifest, "demo", dest, server.url)
    assert [p for p, _ in server.requests] == [CORRUPT]
    assert report.fetched == 1 and report.skipped == 3 and not report.failed
    assert (root / "images" / "0201.ppm").read_bytes() == FILES["sets/demo/images/0201.ppm"]


def test_a_partial_file_continues_and_a_bad_local_copy_is_replaced(served, tmp_path):
    server, manifest = served
    root = tmp_path / "data" / "demo"
    data = FILES["sets/demo/images/0101.ppm"]
    (root / "images").mkdir(parents=True)
    (root / "images" / "0101.ppm.part").write_bytes(data[:1000])  # an earlier run stopped here
    corrupt = bytearray(FILES["sets/demo/images/0102.ppm"])
    corrupt[5] ^= 1
    (root / "images" / "0102.ppm").write_bytes(bytes(corrupt))  # right size, wrong bytes
    (root / "images" / "0201.ppm").write_bytes(b"short")  # truncated
    outcomes = {}
    report = get_dataset(manifest, "demo", tmp_path / "data", server.url, on_file=lambda f, o: outcomes.update({f.local: o}))
    assert server.gets("/sets/demo/images/0101.ppm") == ["bytes=1000-"]
    assert outcomes == {
        "ground_truth/angles.txt": "fetched",
        "images/0101.ppm": "resumed",
        "images/0102.ppm": "refetched",
        "images/0201.ppm": "refetched",
    }
    assert report.fetched == 4 and not report.failed
    for path, content in FILES.items():
        assert (root / path.removeprefix("sets/demo/")).read_bytes() == content


def test_a_partial_file_restarts_when_the_server_ignores_ranges(served, tmp_path):
    server, manifest = served
    remote = next(f for f in manifest.files if f.local == "images/0101.ppm")
    target = tmp_path / "0101.ppm"
    target.with_name("0101.ppm.part").write_bytes(b"garbage that is not the start of the file")
    original = server.serve

    def whole_file(request):  # answers 200 with the whole file, whatever the Range header says
        del request.headers["Range"]
        original(request)

    server.serve = whole_file
    seen = []
    assert fetch_file(remote, target, server.url, seen.append) == "resumed"
    assert target.read_bytes() == FILES["sets/demo/images/0101.ppm"]
    assert sum(seen) == remote.size  # the garbage part's bytes were not counted twice


@pytest.mark.parametrize("how", ["too_long", "too_long_unannounced"])
def test_a_server_sending_more_than_the_manifest_size_is_refused(served, tmp_path, how):
    server, manifest = served
    server.behaviour = {CORRUPT: how}
    remote = next(f for f in manifest.files if "/" + f.path == CORRUPT)
    target = tmp_path / "0201.ppm"
    with pytest.raises(FetchError, match="manifest"):
        fetch_file(remote, target, server.url, lambda n: None)
    assert len(server.gets(CORRUPT)) == 1  # refused at once: not worth another try
    assert not target.exists() and not target.with_name("0201.ppm.part").exists()


def test_missing_file_and_unreachable_server_say_where(served, tmp_path):
    server, manifest = served
    del server.files[CORRUPT]
    report = get_dataset(manifest, "demo", tmp_path / "data", server.url)
    assert len(report.failed) == 1 and "HTTP 404" in report.failed[0] and CORRUPT in report.failed[0]
    assert len(server.gets(CORRUPT)) == 1  # a 404 is not retried
    remote = manifest.files[0]
    with pytest.raises(FetchError, match=r"cannot reach http://127\.0\.0\.1:9/"):
        fetch_file(remote, tmp_path / "x", "http://127.0.0.1:9", lambda n: None, attempts=1)


def test_a_folder_where_a_file_goes_fails_that_file_only(served, tmp_path):
    # it used to end the whole download with IsADirectoryError: the files after it were never fetched
    server, manifest = served
    root = tmp_path / "data" / "demo"
    (root / "images" / "0101.ppm").mkdir(parents=True)
    report = get_dataset(manifest, "demo", tmp_path / "data", server.url)
    assert len(report.failed) == 1 and "images/0101.ppm" in report.failed[0] and "Is a directory" in report.failed[0]
    assert report.fetched == 3
    for path in ("images/0102.ppm", "images/0201.ppm"):
        assert (root / path).read_bytes() == FILES["sets/demo/" + path]


def test_progress_counts_every_byte_once(served, tmp_path):
    server, manifest = served
    server.behaviour = {TRUNCATED: "truncate_once"}
    seen = []
    get_dataset(manifest, "demo", tmp_path / "data", server.url, advance=seen.append)
    assert sum(seen) == sum(map(len, FILES.values()))
    seen.clear()
    get_dataset(manifest, "demo", tmp_path / "data", server.url, advance=seen.append)  # all skipped: counted at once
    assert sum(seen) == sum(map(len, FILES.values()))


def test_base_url_default_and_checks(tmp_path):
    manifest = read_manifest(write_manifest(tmp_path / "m.tsv", "demo", FILES, commit="ab" * 20))
    assert manifest.base_url() == "https://raw.githubusercontent.com/gestom/GRIEF/" + "ab" * 20
    without = read_manifest(write_manifest(tmp_path / "n.tsv", "demo", FILES))
    with pytest.raises(ConfigError, match="names no commit"):
        get_dataset(without, "demo", tmp_path / "data")
    with pytest.raises(ConfigError, match="http:// or https://"):
        get_dataset(manifest, "demo", tmp_path / "data", "file:///etc")
    with pytest.raises(ConfigError, match="no data set 'nope'"):
        get_dataset(manifest, "nope", tmp_path / "data")


def test_cli_get_and_list(served, tmp_path):
    server, _ = served
    manifest = tmp_path / "m.tsv"
    dest = tmp_path / "data"
    args = ["--manifest", str(manifest), "--to", str(dest)]
    res = runner.invoke(app, ["data", "list", *args])
    assert res.exit_code == 0, res.output
    # the listing went to stderr, so `tralign data list | grep demo` found nothing
    assert "demo" in res.stdout and "not downloaded" in res.stdout and "demo" not in res.stderr
    res = runner.invoke(app, ["data", "get", "demo", *args, "--base-url", server.url + "/", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "4 fetched" in res.output and f"-> {dest / 'demo'}" in res.output.replace("\n", "")
    # not a terminal: Rich broke the printed command (and a URL, a path) at 80 columns, so that a copy
    # of it from a log did not run; each is a line of its own now
    evaluate = f"  evaluate it: tralign evaluate {dest / 'demo'} -m grief-star-brief -o runs/demo"
    assert evaluate in res.output.splitlines(), res.output
    assert "downloaded" in runner.invoke(app, ["data", "list", *args]).output
    server.files[CORRUPT] = b"changed on the server"
    (dest / "demo" / "images" / "0201.ppm").unlink()
    res = runner.invoke(app, ["data", "get", "demo", *args, "--base-url", server.url, "--quiet"])
    assert isinstance(res.exception, TralignError) and "1 file(s) not fetched" in str(res.exception)
    assert "not fetched:" in res.output and "0201.ppm" in res.output
    res = runner.invoke(app, ["data", "get", "nope", *args, "--base-url", server.url])
    assert isinstance(res.exception, ConfigError) and "no data set 'nope'" in str(res.exception)


def test_nothing_connects_at_import_or_evaluate_time(tmp_path):
    """An audit hook refuses every socket connection while tralign is imported and a run evaluates."""
    code = (
        "import sys\n"
        "def hook(event, args):\n"
        "    if event == 'socket.connect':\n"
        "        raise RuntimeError(f'network use: {args}')\n"
        "sys.addaudithook(hook)\n"
        "import tralign, tralign.cli.main\n"
        "from tralign.datasets import open_dataset, sample_path\n"
        "from tralign.evaluation.runner import evaluate\n"
        f"report = evaluate([open_dataset(sample_path())], ['ncc'], {str(tmp_path / 'run')!r})\n"
        "assert report.attempted == 10 and not report.errors, report\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_an_unfinished_download_is_not_taken_for_a_full_set(served, tmp_path, monkeypatch):
    # a `data get michigan stromovka` that could not reach its server left both folders with the
    # loaders' layout (empty): doctor said "full data sets found" and the real-data tests failed, not skipped
    from tralign.cli.doctor import data_check
    from tralign.datasets.public import missing_sets, set_problem

    server, manifest = served
    kept = server.files.pop(CORRUPT)
    dest = tmp_path / "data"
    report = get_dataset(manifest, "demo", dest, server.url)
    assert len(report.failed) == 1
    assert "incomplete" in (set_problem(dest / "demo") or "")
    monkeypatch.setenv("TRALIGN_DATA", str(dest))
    check = data_check()
    assert not check.ok and f"{dest / 'michigan'} not found" in check.detail
    (dest / "michigan").mkdir()
    assert "holds no data-set layout" in missing_sets(dest, ["michigan"])[0]
    server.files[CORRUPT] = kept
    assert not get_dataset(manifest, "demo", dest, server.url).failed
    assert set_problem(dest / "demo") is None  # the rerun completed it: a full set again


def test_a_partial_set_is_refused_by_name_before_anything_reads_it(served, tmp_path, monkeypatch):
    # a `data get` that could not finish leaves the loaders' layout: `tralign run --check` said "1 experiment
    # file(s) OK", then the run stopped on "DEST/michigan/images: No such file or directory"
    from tralign.datasets import open_dataset

    monkeypatch.setenv("TRALIGN_DATA", str(tmp_path / "elsewhere"))
    server, manifest = served
    kept = server.files.pop(CORRUPT)
    dest = tmp_path / "data"
    assert len(get_dataset(manifest, "demo", dest, server.url).failed) == 1
    experiment = tmp_path / "demo.yaml"
    experiment.write_text(f"out: {tmp_path / 'run'}\ndatasets:\n  - path: {dest / 'demo'}\nmethods: [ncc]\n")
    rerun = f"`tralign data get demo --to {dest}` did not finish here; run it again"
    for args in (["run", "--check", str(experiment)], ["evaluate", str(dest / "demo"), "-m", "ncc", "-o", str(tmp_path / "r")]):
        res = runner.invoke(app, args)
        assert isinstance(res.exception, TralignError) and rerun in str(res.exception), res.output
    assert not (tmp_path / "run").exists() and not (tmp_path / "r").exists()
    with pytest.raises(DataError, match="incomplete download"):
        open_dataset(dest / "demo")
    server.files[CORRUPT] = kept
    assert not get_dataset(manifest, "demo", dest, server.url).failed
    assert len(open_dataset(dest / "demo")) > 0  # complete: read as it is


@pytest.mark.parametrize(("code", "fix"), [(errno.ENOSPC, "free space there"), (errno.EROFS, "make it writable")])
def test_a_full_or_read_only_destination_stops_at_once_naming_the_path(served, tmp_path, monkeypatch, code, fix):
    # a disk that filled up during the download (or a read-only one) failed every remaining file three
    # times, each line naming the URL and saying "the same command resumes", which it could not
    from tralign.datasets import fetch

    server, manifest = served
    calls = []

    def no_room(url, part, remote, advance, timeout=fetch.TIMEOUT_S):
        calls.append(url)
        with part.open("wb") as f:
            f.write(b"x")
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(fetch, "download", no_room)
    dest = tmp_path / "data"
    with pytest.raises(TralignError) as raised:
        get_dataset(manifest, "demo", dest, server.url)
    part = dest / "demo" / "ground_truth" / "angles.txt.part"
    assert str(raised.value).startswith(f"{part}: {os.strerror(code)}: {fix} or give --to another folder")
    assert len(calls) == 1
    monkeypatch.setattr(fetch.shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(10**9, 10**9, 1000))
    with pytest.raises(TralignError, match=r"demo: 1 MB needed, 0 MB free: free space there or give --to another folder"):
        get_dataset(manifest, "demo", dest, server.url)


def test_a_server_that_does_not_answer_stops_the_set_after_a_few_files(served, tmp_path):
    # with the network down every file was tried three times and printed its own 4-line error (70 for
    # Michigan, 205 for Stromovka); where packets are dropped that is 30 s a try, hours in all
    from tralign.datasets.fetch import UNREACHABLE_FILES

    server, manifest = served
    dest = tmp_path / "data"
    report = get_dataset(manifest, "demo", dest, "http://127.0.0.1:9")  # nothing listens there
    assert len(report.failed) == UNREACHABLE_FILES and report.not_tried == len(FILES) - UNREACHABLE_FILES
    assert report.stopped is not None and "check the network (or --base-url)" in report.stopped
    assert "incomplete" in (set_problem(dest / "demo") or "")
    res = runner.invoke(
        app,
        ["data", "get", "demo", "--manifest", str(manifest.source), "--to", str(dest), "--base-url", "http://127.0.0.1:9"],
    )
    assert f"{len(FILES)} file(s) not fetched" in str(res.exception) and "stopped:" in res.output
    stopped = next(line for line in res.output.splitlines() if line.startswith("stopped:"))
    assert "http://127.0.0.1:9 did not answer" in stopped and stopped.endswith("it verifies the copy without connecting")
    server.files.clear()  # a server that answers 404 for every file: each file is its own problem
    report = get_dataset(manifest, "demo", dest, server.url)
    assert len(report.failed) == len(FILES) and report.not_tried == 0 and report.stopped is None


@pytest.mark.timeout(60)  # before: 4 files x 3 tries x 30 s
def test_a_server_that_accepts_but_never_answers_stops_the_set_too(served, tmp_path, monkeypatch):
    # connected, but no status line ever came (a hung server or proxy): each try waited 30 s and did not
    # count as silence, so every file was tried three times: 105 min for Michigan, 5 h for Stromovka
    import socket

    from tralign.datasets import fetch

    _, manifest = served
    monkeypatch.setattr(fetch, "TIMEOUT_S", 0.2)
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(64)  # never accepted: the kernel completes each connection and no answer follows
        report = get_dataset(manifest, "demo", tmp_path / "data", f"http://127.0.0.1:{listener.getsockname()[1]}")
    assert len(report.failed) == fetch.UNREACHABLE_FILES and report.not_tried == len(FILES) - fetch.UNREACHABLE_FILES
    assert "no answer from" in report.failed[0] and "TimeoutError" in report.failed[0] and report.stopped is not None


def test_a_second_download_into_the_same_folder_is_refused_while_the_first_runs(served, tmp_path):
    """Two `data get` of one set raced: each replaced the other's .part files and reported checksum mismatches."""
    from tralign.datasets.fetch import _filling

    server, manifest = served
    dest = tmp_path / "data"
    (dest / "demo").mkdir(parents=True)
    with _filling(dest / "demo"):  # the first one, still running
        with pytest.raises(TralignError, match=rf"another `tralign data get` \(process {os.getpid()} on [\w.-]+\) is filling"):
            get_dataset(manifest, "demo", dest, server.url)
    assert not list((dest / "demo").rglob("*.ppm"))  # the refused one wrote nothing
    report = get_dataset(manifest, "demo", dest, server.url)  # once it has finished
    assert not report.failed and report.fetched == len(FILES)
