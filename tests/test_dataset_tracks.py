"""Which images make each track's maps: places in time order, traversals in place order, clear refusals."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import textured_image
from test_tracks import write_places, write_sequence
from tralign.cli.main import app
from tralign.datasets import open_dataset, sample_path
from tralign.datasets.conditions import with_condition
from tralign.datasets.tracks import split_protocol, with_track
from tralign.errors import ConfigError
from tralign.evaluation.experiment import DatasetSpec, Experiment
from tralign.evaluation.runner import load_results


def test_protocol_names_split_into_loader_protocol_and_track() -> None:
    assert split_protocol("multi-experience") == (None, "multi-experience")
    assert split_protocol("sequence") == (None, "sequence")
    assert split_protocol("single") == (None, None)
    assert split_protocol("all-pairs") == ("all-pairs", None) and split_protocol(None) == (None, None)


def test_places_are_groups_of_sessions_in_time_order(tmp_path: Path) -> None:
    ds = with_track(open_dataset(write_places(tmp_path / "p")), "multi-experience")
    assert sorted(ds.track.groups) == ["1", "2"]
    assert ds.track.groups["1"].labels == ["0101", "0201", "0301", "0401", "0501"]
    group, taught, live = ds.track.locate(next(p for p in ds.pairs if p.id == "p02/s02-s05"))
    assert group.key == "2" and (taught, live) == (1, 4)
    # a synthetic condition renders the live image; the pair still finds its place and its session
    night = with_condition(ds, "night", severity=0.9)
    assert night.track is ds.track
    assert night.track.locate(night.pairs[0])[1:] == ds.track.locate(ds.pairs[0])[1:]
    assert all(not ref.transforms for g in ds.track.groups.values() for ref in g.images)  # views as recorded


def test_sessions_named_with_numbers_of_any_width_are_in_time_order(tmp_path: Path) -> None:
    """s9 before s10 (string order put s10 and s11 before s2: the causal map of live s2 held them)."""
    import cv2

    from test_tracks import crop
    from tralign.evaluation.tracks import GroupRun, track_aligner
    from tralign.methods import make_method

    base = textured_image(width=1200, height=260, seed=11)
    sessions = [1, 2, 9, 10, 11]
    for s in sessions:
        (tmp_path / f"s{s}").mkdir()
        cv2.imwrite(str(tmp_path / f"s{s}" / "p1.png"), crop(base, 3 * s))
    rows = [f"s1/p1.png,s{s}/p1.png,1,s{s}" for s in sessions[1:]]
    (tmp_path / "pairs.csv").write_text("map,live,position,sequence\n" + "\n".join(rows) + "\n")
    ds = with_track(open_dataset(tmp_path), "multi-experience")
    group = ds.track.groups["1"]
    assert [ref.path.parent.name for ref in group.images] == [f"s{s}" for s in sessions]
    run = GroupRun(track_aligner(make_method("star-brief")), ds.track, group, None, None)
    live_s2 = next(p for p in ds.pairs if p.sequence == "s2")
    assert [plan.ref.path.parent.name for plan in run.plans(live_s2)] == ["s1"]  # nothing recorded after s2
    # a traversal without places is in file-name order, numbers compared as numbers
    (tmp_path / "seq").mkdir()
    for i in (8, 9, 10):
        cv2.imwrite(str(tmp_path / "seq" / f"frame{i}.png"), crop(base, -20 * i))
    seq_rows = [f"seq/frame{i}.png,s1/p1.png" for i in (10, 9, 8)]
    (tmp_path / "seq.csv").write_text("map,live\n" + "\n".join(seq_rows) + "\n")
    (seq,) = with_track(open_dataset(tmp_path / "seq.csv"), "sequence").track.groups.values()
    assert seq.labels == ["frame8", "frame9", "frame10"]


def test_a_sequence_is_one_map_traversal_in_place_order(tmp_path: Path) -> None:
    ds = with_track(open_dataset(write_sequence(tmp_path / "s")), "sequence")
    (group,) = ds.track.groups.values()
    assert group.labels == [f"{i:09d}" for i in range(6)] and group.key.endswith("season_00")
    assert with_track(open_dataset(sample_path()), "sequence").track.groups  # the shipped Stromovka sample


def test_tracks_that_do_not_fit_a_layout_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a sequence"):
        with_track(open_dataset(write_places(tmp_path / "p")), "sequence")
    with pytest.raises(ConfigError, match="unknown track"):
        with_track(open_dataset(sample_path()), "multi")
    with pytest.raises(ConfigError, match="more than two sessions"):
        with_track(open_dataset(sample_path()), "multi-experience")  # two seasons: nothing to add


def test_an_experiment_loads_one_folder_on_two_tracks_under_one_name(tmp_path: Path) -> None:
    folder = write_places(tmp_path / "places")
    exp = Experiment(
        datasets=[DatasetSpec(folder), DatasetSpec(folder, protocol="multi-experience")],
        methods=["star-brief"],
        out=tmp_path / "o",
    )
    single, multi = exp.load()
    assert single.name == multi.name == "places" and single.track is None and multi.track.name == "multi-experience"
    assert single.options == multi.options  # the same pairs (all-pairs): one data set record in the run folder


def test_evaluate_command_runs_a_track(tmp_path: Path) -> None:
    folder = write_places(tmp_path / "places")
    args = ["evaluate", str(folder), "--protocol", "multi-experience", "-m", "star-brief", "-o", str(tmp_path / "run"), "-q"]
    result = CliRunner().invoke(app, [*args, "--limit", "4"])
    assert result.exit_code == 0, result.output
    assert "multi-experience track" in result.output
    assert list(load_results(tmp_path / "run")["method"].unique()) == ["star-brief [multi-experience]"]
    bad = CliRunner().invoke(
        app, ["evaluate", str(folder), "--protocol", "sequence", "-m", "star-brief", "-o", str(tmp_path / "r2")]
    )
    assert bad.exit_code != 0 and "not a sequence" in str(bad.exception)
