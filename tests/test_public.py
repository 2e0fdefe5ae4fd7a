"""The shipped checksum manifest of the public GRIEF sets, its parser, and where the sets are looked for."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from http_helpers import write_manifest
from tralign.datasets.public import GRIEF_MANIFEST, data_root, download_dir, path_problem, read_manifest, user_data_dir
from tralign.errors import DataError

SHARED_MANIFEST = Path(__file__).resolve().parents[2] / "shared" / "data" / "grief-files.tsv"


def test_the_shipped_manifest_lists_the_three_sets_at_the_pinned_commit():
    manifest = read_manifest()
    assert manifest.commit == "2bf601c7e3de408815f656668b4eaa39d148e6a0"
    assert {name: len(manifest.files_of(name)) for name in manifest.names()} == {
        "michigan": 70,
        "planetarium": 69,
        "stromovka": 205,
    }
    local = {(f.dataset, f.local) for f in manifest.files}
    # the layouts the loaders read: places x sessions, and season folders
    assert ("michigan", "images/0101.ppm") in local and ("michigan", "ground_truth/angles.txt") in local
    assert ("planetarium", "ground_truth/angles.txt") in local
    assert ("stromovka", "season_01/000000100.bmp") in local and ("stromovka", "season_00/displacements.txt") in local
    assert sum(f.size for f in manifest.files_of("michigan")) == 70_796_903


@pytest.mark.skipif(not SHARED_MANIFEST.is_file(), reason=f"{SHARED_MANIFEST} not found")
def test_the_shipped_manifest_is_the_shared_one():
    assert GRIEF_MANIFEST.read_bytes() == SHARED_MANIFEST.read_bytes()


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("demo\t../etc/passwd\t3\t" + "a" * 40, "unsafe"),
        ("demo\t/etc/passwd\t3\t" + "a" * 40, "unsafe"),
        ("demo\ta//b\t3\t" + "a" * 40, "unsafe"),
        ("demo\ta\\b\t3\t" + "a" * 40, "unsafe"),
        ("demo\ta.txt\tthree\t" + "a" * 40, "not an integer"),
        ("demo\ta.txt\t-1\t" + "a" * 40, "out of range"),
        ("demo\ta.txt\t3\txyz", "40 lower-case hex"),
        ("demo\ta.txt\t3", "3 fields"),
        ("../x\ta.txt\t3\t" + "a" * 40, "set name"),
    ],
)
def test_a_malformed_manifest_line_is_refused_with_its_line(tmp_path, line, message):
    path = tmp_path / "m.tsv"
    path.write_text(f"# header\nset\tpath\tsize\tsha1\ndemo\tok.txt\t1\t{'b' * 40}\n{line}\n")
    with pytest.raises(DataError, match=message) as err:
        read_manifest(path)
    assert err.value.line == 4 and err.value.path == path


def test_duplicates_and_empty_manifests_are_refused(tmp_path):
    path = write_manifest(tmp_path / "m.tsv", "demo", {"a/b.txt": b"x"})
    path.write_text(path.read_text() + f"demo\ta/b.txt\t1\t{'c' * 40}\n")
    with pytest.raises(DataError, match="listed twice"):
        read_manifest(path)
    (tmp_path / "e.tsv").write_text("# nothing\n")
    with pytest.raises(DataError, match="no files"):
        read_manifest(tmp_path / "e.tsv")


def test_local_paths_are_below_each_sets_own_folder(tmp_path):
    files = {"x/one/a.txt": b"1", "x/one/sub/b.txt": b"2", "top.txt": b"3"}
    manifest = read_manifest(write_manifest(tmp_path / "m.tsv", "s", files))
    assert [f.local for f in manifest.files] == ["x/one/a.txt", "x/one/sub/b.txt", "top.txt"]
    one = read_manifest(write_manifest(tmp_path / "n.tsv", "s", {"x/one/a.txt": b"1", "x/one/sub/b.txt": b"2"}))
    assert [f.local for f in one.files] == ["a.txt", "sub/b.txt"]


def test_lookup_order_tralign_data_then_shared_then_the_download_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    shared = tmp_path / "shared"
    monkeypatch.setenv("TRALIGN_DATA", str(tmp_path / "mine"))
    assert data_root(shared) == tmp_path / "mine" == download_dir()
    monkeypatch.delenv("TRALIGN_DATA")
    assert data_root(shared) == user_data_dir()  # ../shared/data absent
    shared.mkdir()
    assert data_root(shared) == shared
    assert download_dir() == user_data_dir()  # never the shared folder: it is read-only in CI
    if sys.platform == "linux":
        assert user_data_dir() == tmp_path / "xdg" / "tralign"


def test_a_missing_public_set_names_the_command_that_fetches_it(tmp_path, monkeypatch):
    """A newcomer without ../shared/data got "data set not found" for ~/.local/share/tralign/michigan."""
    from tralign.datasets import open_dataset

    monkeypatch.setenv("TRALIGN_DATA", str(tmp_path))
    fetch = "data set not found (a public set: `tralign data get michigan` fetches it)"
    assert path_problem(tmp_path / "michigan") == fetch
    with pytest.raises(DataError, match="tralign data get michigan"):
        open_dataset(tmp_path / "michigan")
    elsewhere = path_problem(tmp_path / "other" / "stromovka")  # not where `data get` writes by default
    assert elsewhere is not None and f"`tralign data get stromovka --to {tmp_path / 'other'}`" in elsewhere
    assert path_problem(tmp_path / "mydata") == "data set not found"  # no public set: no command to offer
    assert path_problem(tmp_path) is None


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs Linux (/dev/zero, /proc)")
def test_a_manifest_that_is_no_regular_file_is_refused_unread(tmp_path):
    """Before: `tralign data list --manifest /dev/zero` read the device until a MemoryError
    traceback, and a FIFO hung the command."""
    import os
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    in_use = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    resource.setrlimit(resource.RLIMIT_AS, (in_use + (1 << 30), hard))  # the old read would have taken all there is
    try:
        with pytest.raises(DataError, match="character device, not a regular file") as err:
            read_manifest("/dev/zero")
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
    assert err.value.path == Path("/dev/zero")
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(DataError, match="a FIFO"):
        read_manifest(tmp_path / "fifo")
