"""Evaluation tracks: the causal map rule, the upper bound, neighbours, no ground truth reaching the aligner."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import textured_image
from tralign.datasets import open_dataset
from tralign.datasets.tracks import with_track
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.tracks import GroupRun, track_aligner
from tralign.methods import make_method
from tralign.methods.experience import ExperienceAligner
from tralign.types import Estimate

WIDTH = 700
#: x_session - x_reference of each session (rows: places), as GRIEF's angles.txt holds them
ANGLES = [[0, 35, -40, 22, -18], [10, -25, 30, 45, -5]]


def crop(base: np.ndarray, x: float) -> np.ndarray:
    x0 = (base.shape[1] - WIDTH) // 2
    return base[:, x0 - int(x) : x0 - int(x) + WIDTH].copy()


def write_places(root: Path, angles: list[list[float]] = ANGLES, duplicate: tuple[int, int] | None = None) -> Path:
    """A GRIEF places layout; ``duplicate=(place, session)`` copies the previous session's file there."""
    (root / "images").mkdir(parents=True)
    (root / "ground_truth").mkdir()
    for p, row in enumerate(angles, start=1):
        base = textured_image(width=1200, height=260, seed=10 + p)
        for s, x in enumerate(row, start=1):
            img = crop(base, x if duplicate != (p, s) else row[s - 2])
            cv2.imwrite(str(root / "images" / f"{s:02d}{p:02d}.png"), img)
    (root / "ground_truth" / "angles.txt").write_text("\n".join(" ".join(str(v) for v in row) for row in angles) + "\n")
    return root


def write_sequence(root: Path, n: int = 6, step: int = 40, turns: tuple[int, ...] = (12, -20, 31, 5, -9, 17)) -> Path:
    """A GRIEF seasons layout along a panorama: map frame i at -step*i, live frame i ``turns[i]`` px from it."""
    base = textured_image(width=1800, height=260, seed=5)
    for season, extra in (("season_00", [0] * n), ("season_01", list(turns[:n]))):
        (root / season).mkdir(parents=True)
        for i in range(n):
            cv2.imwrite(str(root / season / f"{i:09d}.png"), crop(np.roll(base, 0, axis=1), -step * i + extra[i]))
        (root / season / "displacements.txt").write_text("".join(f"{e} 0\n" for e in extra))
    return root


def rows(out: Path, method: str):
    frame = load_results(out)
    return frame[frame["method"] == method].set_index("pair_id").sort_index()


def test_causal_track_maps_hold_only_earlier_sessions_and_build_offsets_in_time_order(tmp_path: Path, monkeypatch) -> None:
    ds = with_track(open_dataset(write_places(tmp_path / "places")), "multi-experience")
    aligner = track_aligner(make_method("star-brief"))
    seen: list[tuple[str, list[str]]] = []
    combine = aligner.combine

    def spy(views, members, singles=None):
        seen.append((live_now[0], [v.label for v in views]))
        return combine(views, members, singles)

    live_now = [""]
    monkeypatch.setattr(aligner, "combine", spy)
    group = ds.track.groups["1"]
    run = GroupRun(aligner, ds.track, group, None, None)
    original = run.estimate

    def estimate(plans, live):
        live_now[0] = live.path.stem
        return original(plans, live)

    run.estimate = estimate  # type: ignore[method-assign]
    pair = next(p for p in ds.pairs if p.id == "p01/s02-s04")
    assert [p.label for p in run.plans(pair)] == ["0201", "0101", "0301"]  # taught s02, then s01, s03: before s04
    # each offset came from a map of the sessions before it (time order), never from later ones
    for live, labels in seen:
        assert all(int(lab[:2]) < int(live[:2]) for lab in labels[1:]), (live, labels)
        assert labels[0] == "0201"
    upper = next(p for p in ds.pairs if p.id == "p01/s02-s04")
    all_track = dataclasses.replace(ds.track, name="multi-experience-all")
    run_all = GroupRun(aligner, all_track, group, None, None)
    assert [p.label for p in run_all.plans(upper)] == ["0201", "0101", "0301", "0501"]  # every session but the live one


@pytest.mark.parametrize("track", ["multi-experience", "multi-experience-all", "sequence"])
def test_no_ground_truth_reaches_the_aligner(tmp_path: Path, track: str) -> None:
    """The same run with every ground truth replaced by NaN, the track's maps built from those
    pairs, gives the same estimates (every track: the sequence one was not run here)."""
    folder = write_sequence(tmp_path / "seq") if track == "sequence" else write_places(tmp_path / "places")
    plain = open_dataset(folder)
    ds = with_track(plain, track)
    blind = with_track(
        dataclasses.replace(plain, pairs=[dataclasses.replace(p, gt_shift=float("nan")) for p in plain.pairs]), track
    )
    evaluate([ds], ["star-brief"], tmp_path / "a", flush_seconds=0)
    evaluate([blind], ["star-brief"], tmp_path / "b", flush_seconds=0)
    label = f"star-brief [{track}]"
    a, b = rows(tmp_path / "a", label), rows(tmp_path / "b", label)
    assert len(a) == len(ds.pairs) == (6 if track == "sequence" else 20) and a["gt"].notna().all() and b["gt"].isna().all()
    assert np.array_equal(a["estimate"].to_numpy(), b["estimate"].to_numpy())
    assert np.array_equal(a["confidence"].to_numpy(), b["confidence"].to_numpy())
    assert (a["abs_error"] < 3).all()  # and the synthetic shifts are recovered (x_live - x_map)


def test_a_track_run_resumes_and_sits_next_to_the_single_pair_rows(tmp_path: Path) -> None:
    folder = write_places(tmp_path / "places")
    single = open_dataset(folder)
    multi = with_track(open_dataset(folder), "multi-experience")
    evaluate([single], ["star-brief"], tmp_path / "run", flush_seconds=0)
    first = evaluate([multi], ["star-brief"], tmp_path / "run", flush_seconds=0)
    again = evaluate([multi, single], ["star-brief"], tmp_path / "run", flush_seconds=0)
    assert first.attempted == 20 and again.attempted == 0 and again.skipped == 40
    frame = load_results(tmp_path / "run")
    assert sorted(frame["method"].unique()) == ["star-brief", "star-brief [multi-experience]"]
    assert set(frame["dataset"]) == {"places"}
    assert (frame.groupby("method")["pair_id"].nunique() == 20).all()
    track = rows(tmp_path / "run", "star-brief [multi-experience]")
    assert (track["compare_ms"] > 0).all() and (track["runtime_ms"] >= track["prepare_live_ms"] + track["compare_ms"]).all()


def test_a_byte_identical_image_is_never_a_view_of_itself(tmp_path: Path) -> None:
    ds = with_track(open_dataset(write_places(tmp_path / "places", duplicate=(1, 5))), "multi-experience-all")
    aligner = track_aligner(make_method("star-brief"))
    run = GroupRun(aligner, ds.track, ds.track.groups["1"], None, None)
    pair = next(p for p in ds.pairs if p.id == "p01/s01-s05")
    views = run.estimate(run.plans(pair), pair.live_image)[0].info["views"]
    assert [v["label"] for v in views] == ["0101", "0201", "0301"]  # 0401 is the same file as 0501


@pytest.mark.timeout(60)
def test_a_huge_k_on_a_sequence_takes_every_neighbour_once(tmp_path: Path) -> None:
    # multi:k=1e18 looped 1e18 steps past the sequence's ends (a hang, every pair)
    ds = with_track(open_dataset(write_sequence(tmp_path / "seq")), "sequence")
    group = next(iter(ds.track.groups.values()))

    def labels(k: str) -> list[str]:
        aligner = track_aligner(make_method(f"multi:inner=ncc,neighbour_offsets=zero,k={k}"))
        return [p.label for p in GroupRun(aligner, ds.track, group, None, None).plans(ds.pairs[2])][1:]

    assert labels("1e18") == labels("6") == ["-1", "+1", "-2", "+2", "+3"]


def test_sequence_track_with_k0_is_the_single_pair_method(tmp_path: Path) -> None:
    folder = write_sequence(tmp_path / "seq")
    evaluate([open_dataset(folder)], ["star-brief"], tmp_path / "run", flush_seconds=0)
    evaluate([with_track(open_dataset(folder), "sequence")], ["multi:inner=star-brief,k=0"], tmp_path / "run", flush_seconds=0)
    single, k0 = rows(tmp_path / "run", "star-brief"), rows(tmp_path / "run", "multi:inner=star-brief,k=0 [sequence]")
    assert len(single) == 6 and np.array_equal(single["estimate"].to_numpy(), k0["estimate"].to_numpy())
    assert np.array_equal(single["confidence"].to_numpy(), k0["confidence"].to_numpy())


def test_sequence_neighbours_chain_through_their_aligned_offsets(tmp_path: Path) -> None:
    ds = with_track(open_dataset(write_sequence(tmp_path / "seq")), "sequence")
    evaluate([ds], ["star-brief", "multi:inner=star-brief,k=1,neighbour_offsets=zero"], tmp_path / "run", flush_seconds=0)
    aligned = rows(tmp_path / "run", "star-brief [sequence]")
    zero = rows(tmp_path / "run", "multi:inner=star-brief,k=1,neighbour_offsets=zero [sequence]")
    assert (aligned["abs_error"] < 2).all()  # neighbours 40 px away, placed by aligning them with the taught frame
    # taken as if 0 px away, the neighbours point 40 px off: out-voted by the taught frame, they lower the confidence
    assert (zero["abs_error"] < 2).all() and (aligned["confidence"] > zero["confidence"]).all()
    run = GroupRun(track_aligner(make_method("star-brief")), ds.track, next(iter(ds.track.groups.values())), None, None)
    plans = run.plans(ds.pairs[2])
    assert [p.label for p in plans] == [plans[0].label, "-1", "+1"]
    assert plans[1].offset == pytest.approx(40, abs=1.5) and plans[2].offset == pytest.approx(-40, abs=1.5)


@pytest.mark.parametrize("track", ["multi-experience", "multi-experience-all"])
def test_select_at_least_the_views_is_the_track_without_select_and_blind_to_ground_truth(tmp_path: Path, track: str) -> None:
    ds = with_track(open_dataset(write_places(tmp_path / "places")), track)
    blind = dataclasses.replace(ds, pairs=[dataclasses.replace(p, gt_shift=float("nan")) for p in ds.pairs])
    evaluate(
        [ds],
        ["star-brief", "multi:inner=star-brief,select=3", "multi:inner=star-brief,select=1"],
        tmp_path / "a",
        flush_seconds=0,
    )
    evaluate([blind], ["multi:inner=star-brief,select=1"], tmp_path / "b", flush_seconds=0)
    every, wide_select = (
        rows(tmp_path / "a", f"star-brief [{track}]"),
        rows(tmp_path / "a", f"multi:inner=star-brief,select=3 [{track}]"),
    )
    assert len(every) == 20 and np.array_equal(every["estimate"].to_numpy(), wide_select["estimate"].to_numpy())
    assert np.array_equal(every["confidence"].to_numpy(), wide_select["confidence"].to_numpy())
    one, one_blind = (
        rows(tmp_path / "a", f"multi:inner=star-brief,select=1 [{track}]"),
        rows(tmp_path / "b", f"multi:inner=star-brief,select=1 [{track}]"),
    )
    assert one_blind["gt"].isna().all() and np.array_equal(one["estimate"].to_numpy(), one_blind["estimate"].to_numpy())
    assert (one["abs_error"] < 3).all()  # the synthetic shifts are recovered (x_live - x_map)


def test_select_keeps_the_taught_view_and_at_most_m_experiences_in_a_track(tmp_path: Path) -> None:
    ds = with_track(open_dataset(write_places(tmp_path / "places")), "multi-experience-all")
    aligner = track_aligner(make_method("multi:inner=star-brief,select=1"))
    run = GroupRun(aligner, ds.track, ds.track.groups["1"], None, None)
    for pair in (p for p in ds.pairs if p.id.startswith("p01/")):
        plans = run.plans(pair)
        est, ms = run.estimate(plans, pair.live_image)
        labels = [v["label"] for v in est.info["views"]]
        assert labels[0] == plans[0].label and len(labels) == 2 and labels[1] in [p.label for p in plans[1:]]
        assert ms["compare_ms"] > 0


def _non_finite_for(aligner, bad_mean: float, shift: float):
    """``aligner`` whose inner method answers ``shift`` for the live image of mean ``bad_mean``."""
    inner = aligner.inner
    prepare, compare = inner.prepare, inner.compare
    inner.prepare = lambda img: (prepare(img), float(img.mean()))
    inner.compare = lambda m, live: Estimate(shift=shift, confidence=0.9) if live[1] == bad_mean else compare(m[0], live[0])
    return aligner


@pytest.mark.parametrize("shift", [float("nan"), float("inf")])
def test_a_non_finite_shift_on_a_track_is_no_estimate_and_never_an_offset(tmp_path: Path, shift: float) -> None:
    """As for a single pair (tasks.finite_estimate): the row is a failure, the session never joins a map,
    and the run folder stays readable (an infinite estimate made a part that load_results refused)."""
    folder = write_places(tmp_path / "places")
    ds = with_track(open_dataset(folder), "multi-experience")
    bad = float(cv2.imread(str(folder / "images" / "0201.png"), cv2.IMREAD_GRAYSCALE).mean())
    aligner = _non_finite_for(ExperienceAligner(inner="ncc"), bad, shift)
    run = GroupRun(aligner, ds.track, ds.track.groups["1"], None, None)
    assert [p.label for p in run.plans(next(p for p in ds.pairs if p.id == "p01/s01-s03"))] == ["0101"]
    evaluate([ds], ["multi"], tmp_path / "run", built={"multi": aligner}, flush_seconds=0)
    frame = rows(tmp_path / "run", "multi [multi-experience]")
    assert frame.loc["p01/s01-s02", "status"] == "no-estimate" and np.isnan(frame.loc["p01/s01-s02", "estimate"])
    assert frame.drop(index="p01/s01-s02")["estimate"].map(np.isfinite).all()
