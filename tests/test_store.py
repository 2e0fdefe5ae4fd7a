"""The run folder: atomic parts, one experiment per folder, one metadata record per invocation."""

from __future__ import annotations

import os

import pandas as pd
import pytest

from tralign.errors import ConfigError, TralignError
from tralign.evaluation.store import COLUMNS, RunFolderBusy, RunStore, require_results


def _record(**options):
    return {"root": "/data/michigan", "loader": "grief-places", "options": options, "pairs": 55, "sha256": "abc"}


def _inv(command: str) -> dict:
    return {"command": command, "started": "2026-01-01T00:00:00+00:00"}


def test_each_invocation_is_recorded_with_its_methods_and_data(tmp_path):
    store = RunStore(tmp_path)
    store.begin({"michigan": _record(protocol="first-session")}, {"sift": {"n": 500}}, _inv("one"))
    store.begin({"michigan": _record(protocol="first-session")}, {"ncc": {"w": 1}}, _inv("two"))
    meta = store.read_meta()
    assert [i["command"] for i in meta["invocations"]] == ["one", "two"]
    assert [i["methods"] for i in meta["invocations"]] == [["sift"], ["ncc"]]
    assert meta["invocations"][1]["datasets"] == {"michigan": {"pairs": 55, "sha256": "abc"}}
    assert set(meta["methods"]) == {"sift", "ncc"} and meta["created"] == "2026-01-01T00:00:00+00:00"


def test_another_protocol_for_a_data_set_in_the_folder_is_refused(tmp_path):
    store = RunStore(tmp_path)
    store.begin({"michigan": _record(protocol="first-session")}, {"sift": {}}, _inv("one"))
    with pytest.raises(ConfigError, match=r"'michigan' is already in run folder .*protocol=first-session.*protocol=all-pairs"):
        store.begin({"michigan": _record(protocol="all-pairs")}, {"ncc": {}}, _inv("two"))
    meta = store.read_meta()
    assert meta["datasets"]["michigan"]["options"]["protocol"] == "first-session" and len(meta["invocations"]) == 1


def test_another_loader_or_method_config_is_refused(tmp_path):
    store = RunStore(tmp_path)
    store.begin({"michigan": _record(protocol="all-pairs")}, {"sift": {"n": 500}}, _inv("one"))
    with pytest.raises(ConfigError, match="loader manifest"):
        store.begin({"michigan": {**_record(), "loader": "manifest"}}, {}, _inv("two"))
    with pytest.raises(ConfigError, match="different configuration"):
        store.begin({}, {"sift": {"n": 1000}}, _inv("three"))


def test_conditions_may_be_added_but_not_rendered_differently(tmp_path):
    store = RunStore(tmp_path)
    store.begin({"s": _record()}, {}, _inv("clean"))
    store.begin({"s": _record(conditions=["night"], condition_seed=0)}, {}, _inv("night"))
    assert store.read_meta()["datasets"]["s"]["options"]["conditions"] == ["clean", "night"]
    with pytest.raises(ConfigError, match="condition_seed=1"):
        store.begin({"s": _record(conditions=["fog"], condition_seed=1)}, {}, _inv("fog"))


def _row(pair: str, finished: float) -> dict:
    return {c: None for c in COLUMNS} | {"dataset": "d", "method": "m", "pair_id": pair, "status": "ok", "finished_at": finished}


def test_newest_row_wins_and_compaction_keeps_every_pair(tmp_path):
    store = RunStore(tmp_path)
    store.append([_row("a", 1.0), _row("b", 1.0)])
    store.append([_row("a", 2.0) | {"status": "no-estimate"}])
    store.compact()
    assert len(list(store.parts_dir.glob("part-*.parquet"))) == 1
    frame = store.read().set_index("pair_id")
    assert frame.loc["a", "status"] == "no-estimate" and len(frame) == 2


def test_compaction_streams_parts_of_different_types_into_the_same_rows(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    # an error-only part (no estimate, no backend, int-free), then parts with ints and text
    store.append([_row("a", 1.0) | {"status": "error", "reason": "bad file", "estimate": None, "matches": None}])
    store.append([_row("a", 2.0) | {"matches": 12, "backend": "opencv"}, _row("b", 2.0) | {"matches": 3}])
    store.append([_row("c", 3.0) | {"matches": 7.5, "tags": "uncertain"}])
    before = store.read()
    monkeypatch.setattr(RunStore, "read", lambda *a, **k: pytest.fail("compaction loaded the whole run"))
    store.compact()
    monkeypatch.undo()
    assert len(list(store.parts_dir.glob("part-*.parquet"))) == 1
    after = store.read()

    def same_form(frame):  # missing text is None in one and NaN in another: the same for every reader
        frame = frame.sort_values("pair_id").reset_index(drop=True).astype(object)
        return frame.where(frame.notna(), None)

    pd.testing.assert_frame_equal(same_form(after), same_form(before))
    assert after.set_index("pair_id").loc["a", "backend"] == "opencv"


def test_a_part_removed_while_reading_is_not_reported_unreadable(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    store.append([_row("a", 1.0)])
    store.append([_row("b", 1.0)])
    original = pd.read_parquet
    calls = []

    def compacting_meanwhile(path, *args, **kwargs):
        if not calls:  # another process merges the parts between our listing and our read
            calls.append(path)
            monkeypatch.setattr(pd, "read_parquet", original)
            store.compact()
            raise FileNotFoundError(path)
        return original(path, *args, **kwargs)

    monkeypatch.setattr(pd, "read_parquet", compacting_meanwhile)
    assert sorted(store.read()["pair_id"]) == ["a", "b"]


def test_a_run_begun_but_without_results_is_refused_by_its_readers(tmp_path):
    store = RunStore(tmp_path)
    store.begin({"michigan": _record(protocol="first-session")}, {"sift": {"n": 500}}, _inv("one"))
    store.parts_dir.mkdir()  # the results folder, still empty: the first flush had not come
    with pytest.raises(TralignError, match=r"the run has no results yet"):
        require_results(tmp_path)


def test_a_damaged_part_is_named(tmp_path):
    store = RunStore(tmp_path)
    store.parts_dir.mkdir()
    (store.parts_dir / "part-1-x.parquet").write_bytes(b"not parquet")
    with pytest.raises(TralignError, match=r"part-1-x.parquet: unreadable result part"):
        store.read()


def test_a_foreign_parquet_part_read_for_some_columns_names_the_missing_one(tmp_path):
    # the resume reads a few columns: Arrow's error was the foreign file's whole schema, a field a line
    store = RunStore(tmp_path)
    store.append([_row("a", 1.0)])
    pd.DataFrame({"pair_id": ["x"], "labels": [1]}).to_parquet(store.parts_dir / "part-9-x.parquet")
    with pytest.raises(TralignError, match=r"part-9-x.parquet: unreadable result part \(not tralign's: no column '\w+'\)") as err:
        store.finished_keys()
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("kind", ["fifo", "folder", "dangling link"])
def test_a_part_that_is_not_a_file_is_named_not_blamed_on_compaction(tmp_path, kind):
    # Arrow's FileNotFoundError for these made every read retry, then say "another process compacting it?"
    store = RunStore(tmp_path)
    store.append([_row("a", 1.0)])
    part = store.parts_dir / "part-9-x.parquet"
    {"fifo": lambda: os.mkfifo(part), "folder": part.mkdir, "dangling link": lambda: part.symlink_to(tmp_path / "gone")}[kind]()
    with pytest.raises(TralignError, match=r"part-9-x.parquet: not a regular file") as err:
        store.read()
    assert "compacting" not in str(err.value)


@pytest.mark.parametrize(
    "name, content",
    [("lock", "my notes\n"), ("meta.json", '{"title": "my notes"}'), ("experiment.yaml", "mine: 1\n"), ("inputs.parquet", "x")],
)
def test_a_folder_holding_a_users_file_under_a_run_files_name_is_refused_untouched(tmp_path, name, content):
    (tmp_path / name).write_text(content)
    with pytest.raises(TralignError, match=rf"holds {name} that is not a tralign run's"):
        with RunStore(tmp_path).locked():
            pass
    assert (tmp_path / name).read_text() == content and not (tmp_path / "results").exists()


def test_a_lock_that_links_elsewhere_is_refused_and_its_target_kept(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "lock").symlink_to(target)
    with pytest.raises(TralignError, match="holds lock that is not"):
        with RunStore(tmp_path / "run").locked():
            pass
    assert target.read_text() == "keep me"


def test_a_run_folder_is_still_resumed_and_only_tralign_temporaries_are_removed(tmp_path):
    store = RunStore(tmp_path)
    store.begin({"s": _record()}, {}, _inv("one"))
    store.append([_row("a", 1.0)])
    (tmp_path / "lock").write_text("12345\n")  # a killed writer's pid
    (tmp_path / "results").joinpath(".notes.tmp").write_text("mine")
    (tmp_path / "results").joinpath(".part-1-2-abc.parquet.x1y2.tmp").write_bytes(b"half")
    with store.locked():
        pass
    assert sorted(p.name for p in (tmp_path / "results").iterdir() if p.name.startswith(".")) == [".notes.tmp"]
    assert len(store.read()) == 1


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_run_files_get_the_permissions_the_umask_gives(tmp_path, umask):
    # mkstemp made meta.json and every result part 0600 whatever the umask, so a colleague could
    # not read a shared run folder
    import os
    import stat

    old = os.umask(umask)
    try:
        store = RunStore(tmp_path / "run")
        store.begin({"s": _record()}, {}, _inv("one"))
        store.append([_row("a", 1.0)])
    finally:
        os.umask(old)
    files = [store.meta_path, *store.parts_dir.glob("part-*.parquet")]
    assert len(files) == 2 and {stat.S_IMODE(f.stat().st_mode) for f in files} == {0o666 & ~umask}


def test_the_lock_gets_the_umask_permissions_so_a_group_shared_run_can_be_resumed(tmp_path):
    # the lock was created 0644 whatever the umask: in a folder shared with a group (umask 002)
    # every file of the run was group-writable but the lock, and a colleague resuming the run
    # was refused 'cannot write results here (Permission denied)'
    import os
    import stat

    old = os.umask(0o002)
    try:
        store = RunStore(tmp_path / "run")
        with store.locked():
            pass
    finally:
        os.umask(old)
    assert stat.S_IMODE(store.lock_path.stat().st_mode) == 0o664


def test_a_lock_this_user_may_not_write_is_still_taken_and_held(tmp_path, monkeypatch):
    # another user's 0644 lock (a run folder made before the fix above): flock needs only read access
    import os

    from tralign import files

    store = RunStore(tmp_path / "run")
    with store.locked():
        pass
    real_open = os.open

    def open_as_another_user(path, flags, *args, **kwargs):
        if os.fspath(path).endswith("/lock") and flags & os.O_ACCMODE != os.O_RDONLY:
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(files.os, "open", open_as_another_user)
    with store.locked():
        with pytest.raises(RunFolderBusy, match="in use by process unknown"):
            with RunStore(tmp_path / "run").locked():
                pass
    with store.locked():  # released
        pass


def test_a_run_refused_before_it_began_leaves_the_file_system_as_it_was(tmp_path):
    # the folder (and its missing parents), lock, meta.json and results/ stayed behind a refusal
    datasets, methods = {"michigan": _record()}, {"sift": {"n": 500}}

    def refuse():
        raise ConfigError("refused")

    store = RunStore(tmp_path / "new" / "run")
    with pytest.raises(ConfigError, match="refused"), store.writing(datasets, methods, _inv("x"), check_inputs=refuse):
        pass
    assert not (tmp_path / "new").exists()
    # the user's own folder stays, with only what it held: here a file where the results would go
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "results").write_text("mine")
    with pytest.raises(TralignError, match="cannot write results"), RunStore(mine).writing(datasets, methods, _inv("y")):
        pass
    assert sorted(p.name for p in mine.iterdir()) == ["results"] and (mine / "results").read_text() == "mine"
    # a run that began keeps its folder, whatever ends it
    with pytest.raises(RuntimeError), RunStore(tmp_path / "began").writing(datasets, methods, _inv("z")):
        raise RuntimeError("a failure during the run")
    assert RunStore(tmp_path / "began").read_meta()["invocations"][0]["command"] == "z"


def test_a_refusal_never_removes_what_a_run_started_beside_it_wrote(tmp_path, monkeypatch):
    # what was missing when this run looked may be written by another before this one takes the lock
    datasets, methods = {"michigan": _record()}, {"sift": {"n": 500}}
    run = tmp_path / "run"
    real_locked = RunStore.locked

    def another_run_first(self, busy: bool):
        self.dir.mkdir(parents=True, exist_ok=True)
        self.meta_path.write_text('{"invocations": []}')
        (self.dir / "inputs.parquet").write_text("theirs")
        if busy:
            raise RunFolderBusy(f"run folder {self.dir} is in use by process 1")
        return real_locked(self)

    def refuse():
        raise ConfigError("refused")

    for busy in (True, False):
        monkeypatch.setattr(RunStore, "locked", lambda self, busy=busy: another_run_first(self, busy))
        with (
            pytest.raises((RunFolderBusy, ConfigError)),
            RunStore(run).writing(datasets, methods, _inv("x"), check_inputs=refuse),
        ):
            pass
        assert run.joinpath("meta.json").is_file() and run.joinpath("inputs.parquet").read_text() == "theirs", busy
        monkeypatch.undo()
        for leftover in run.iterdir():
            leftover.unlink() if leftover.is_file() else leftover.rmdir()
        run.rmdir()
