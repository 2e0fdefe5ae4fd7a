"""The GRIEF descriptor (methods/features/grief.py), its presets (methods/star_grief.py)
and the evolution of its comparisons (evolution.py, ``tralign evolve``)."""

from __future__ import annotations

import json
import re
import shutil

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from tralign.datasets import sample_path
from tralign.errors import ConfigError, DataError
from tralign.evolution import (
    EvolveConfig,
    augmented,
    evolve,
    hamming_matrix,
    mutual_matches,
    signed_bits,
    training_set_from_images,
)
from tralign.images import load_image
from tralign.methods import make_method
from tralign.methods.features.config import FeatureConfig
from tralign.methods.features.grief import (
    GriefExtractor,
    brief_comparisons,
    read_comparisons,
    resolve_comparisons,
    write_comparisons,
)
from tralign.methods.features.keypoints import Features
from tralign.methods.features.matching import match_features
from tralign.nn.data import perturb


def _sample_images() -> list[np.ndarray]:
    return [load_image(p) for p in sorted((sample_path() / "season_00").glob("*.jpg"))]


def _star_keypoints(gray: np.ndarray, n: int = 800) -> list[cv2.KeyPoint]:
    kps = cv2.xfeatures2d.StarDetector_create(maxSize=45, responseThreshold=0).detect(gray, None)
    return sorted(kps, key=lambda kp: -kp.response)[:n]


# --- comparisons files -------------------------------------------------------------------


def test_comparisons_round_trip_in_grief_format(tmp_path):
    rng = np.random.default_rng(1)
    comparisons = rng.integers(-25, 26, size=(256, 4))
    path = tmp_path / "pairs.txt"
    write_comparisons(path, comparisons)
    first = path.read_text().splitlines()[0].split()
    assert [int(v) for v in first] == comparisons[0].tolist()  # x1 y1 x2 y2, one per line
    np.testing.assert_array_equal(read_comparisons(path), comparisons)


def test_grief_files_with_512_lines_use_their_first_256(tmp_path):
    rng = np.random.default_rng(2)
    comparisons = rng.integers(-25, 26, size=(512, 4))
    write_comparisons(tmp_path / "p.txt", comparisons)
    extractor = GriefExtractor(read_comparisons(tmp_path / "p.txt"))
    np.testing.assert_array_equal(extractor.comparisons, comparisons[:256])


def test_bad_comparisons_file_names_path_and_line(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("1 2 3 4\n1 2 x 4\n")
    with pytest.raises(DataError, match=r"bad.txt:2: expected 4 integers"):
        read_comparisons(path)
    path.write_text("1 2 3 4\n" * 10)
    with pytest.raises(DataError, match="10 comparisons"):
        read_comparisons(path)
    with pytest.raises(ConfigError, match="no comparisons file"):
        resolve_comparisons(tmp_path / "missing.txt")
    with pytest.raises(DataError, match=r"bad.txt"):
        make_method(f"star-grief:comparisons={path}")


# --- the descriptor --------------------------------------------------------------------


def test_grief_with_briefs_pattern_is_opencv_brief_bit_for_bit():
    gray = _sample_images()[0]
    kps = _star_keypoints(gray)
    kps_cv, desc_cv = cv2.xfeatures2d.BriefDescriptorExtractor_create(32).compute(gray, list(kps))
    kps_g, desc_g = GriefExtractor(brief_comparisons()).compute(gray, list(kps))
    assert [kp.pt for kp in kps_g] == [kp.pt for kp in kps_cv]
    np.testing.assert_array_equal(desc_g, desc_cv)


def test_star_grief_with_briefs_pattern_equals_star_brief():
    m, live = (load_image(sample_path() / s / "000000020.jpg") for s in ("season_00", "season_01"))
    for family in ("star", "grief-star"):
        brief = make_method(f"{family}-brief").align(m, live)
        grief = make_method(f"{family}-grief:comparisons=brief").align(m, live)
        assert grief.shift == brief.shift and grief.n_matches == brief.n_matches


def test_comparisons_change_the_descriptor():
    gray = _sample_images()[0]
    kps = _star_keypoints(gray, 200)
    flipped = brief_comparisons()[:, [2, 3, 0, 1]]  # swapping the points inverts each bit
    _, a = GriefExtractor(brief_comparisons()).compute(gray, list(kps))
    _, b = GriefExtractor(flipped).compute(gray, list(kps))
    differ = np.unpackbits(a ^ b, axis=1).mean()
    assert differ > 0.9  # not 1.0: equal box sums give 0 both ways


def test_presets_name_their_training_set():
    from tralign.methods import METHODS

    for name in ("star-grief", "grief-star-grief"):
        assert "evolved on Michigan only" in METHODS.doc(name)
        config = make_method(name).config()
        assert config["trained_on"] == "michigan" and len(config["comparisons_sha256"]) == 64
    assert make_method("star-grief:comparisons=grief-stromovka").config()["trained_on"] == "stromovka"


@pytest.mark.parametrize(
    "spec", ["grief-star-grief:vote_range=1e308", "grief-star-grief:bin_width=1e-9", "star-grief:n_offsets=100000000"]
)
def test_a_vote_too_large_to_build_is_refused_with_the_spec(spec):
    # it was an OverflowError or a MemoryError on every pair, each recorded by evaluate as a "no estimate"
    with pytest.raises(ConfigError, match=r"histogram bins, more than 1e\+06"):
        make_method(spec)


@pytest.mark.parametrize("spec", ["star-brief:comparisons=grief-michigan", "star-grief:descriptor=sift"])
def test_comparisons_on_a_descriptor_that_ignores_them_are_refused(spec):
    # star-brief:comparisons=... built and ran plain BRIEF; star-grief:descriptor=sift recorded michigan's comparisons
    with pytest.raises(ConfigError, match="is read by descriptor=grief only"):
        make_method(spec)


# --- evolution -------------------------------------------------------------------------


def test_mutual_matches_are_match_features_with_ties_rejected():
    gray = _sample_images()[1]
    live = np.roll(gray, 17, axis=1)
    extractor = GriefExtractor(brief_comparisons())
    a_kps, a = extractor.compute(gray, _star_keypoints(gray, 300))
    b_kps, b = extractor.compute(live, _star_keypoints(live, 300))
    fa = Features(cv2.KeyPoint_convert(a_kps), np.zeros(len(a)), a, True)
    fb = Features(cv2.KeyPoint_convert(b_kps), np.zeros(len(b)), b, True)
    expected = match_features(FeatureConfig("star", "brief", cross_check=True, ratio=1.0), fa, fb)
    dist = hamming_matrix(signed_bits(np.unpackbits(a, axis=1).astype(bool)), signed_bits(np.unpackbits(b, axis=1).astype(bool)))
    got = mutual_matches(dist)
    assert set(zip(*got, strict=False)) == set(zip(*(e.tolist() for e in expected), strict=False))


@pytest.fixture(scope="module")
def synthetic_training():
    """Sample images (left halves) and copies shifted by known amounts (np.roll:
    x_live = x_map + s), each with an independent appearance change."""
    rng = np.random.default_rng(0)
    images, pairs = [], []
    for gray in _sample_images()[:3]:
        gray = np.ascontiguousarray(gray[:, :512])
        for shift in (-60, 45):
            images += [perturb(gray, rng, 1.0), perturb(np.roll(gray, shift, axis=1), rng, 1.0)]
            pairs.append((len(images) - 2, len(images) - 1, float(shift)))
    cfg = EvolveConfig(start="random", replace=40, n_features=200, generations=4, seed=3)
    return cfg, training_set_from_images(images, pairs, cfg, "synthetic")


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory, synthetic_training):
    cfg, ts = synthetic_training
    out = tmp_path_factory.mktemp("straight")
    return out, evolve(cfg, out, training=ts, plot=False)


def test_evolution_improves_fitness(straight_run, synthetic_training):
    cfg, _ = synthetic_training
    out, info = straight_run
    rows = (out / "fitness.csv").read_text().splitlines()
    assert len(rows) == 1 + cfg.generations + 1  # header, generation 0..G
    assert info["best"]["fitness"] > info["first"]["fitness"]
    assert info["best_generation"] > 0


def test_evolution_is_deterministic_for_a_seed(tmp_path, straight_run, synthetic_training):
    cfg, ts = synthetic_training
    out, info = straight_run
    again = evolve(cfg, tmp_path / "again", training=ts, plot=False)
    assert (tmp_path / "again" / "comparisons.txt").read_text() == (out / "comparisons.txt").read_text()
    assert again["best"] == info["best"]
    other = evolve(EvolveConfig(**{**cfg.__dict__, "seed": 4, "generations": 0}), tmp_path / "other", training=ts, plot=False)
    assert other["first"] != info["first"]  # the random start depends on the seed


def test_resumed_evolution_repeats_an_uninterrupted_one(tmp_path, straight_run, synthetic_training):
    cfg, ts = synthetic_training
    out, straight = straight_run
    evolve(EvolveConfig(**{**cfg.__dict__, "generations": 2}), tmp_path / "resumed", training=ts, plot=False)
    state = json.loads((tmp_path / "resumed" / "state.json").read_text())
    assert state["next_generation"] == 3
    told: list[str] = []
    resumed = evolve(cfg, tmp_path / "resumed", training=ts, plot=False, notify=told.append)
    assert told == [f"resuming from {tmp_path / 'resumed' / 'state.json'}: generations 0 to 2 already done"]
    assert (tmp_path / "resumed" / "fitness.csv").read_text() == (out / "fitness.csv").read_text()
    assert resumed["best"] == straight["best"]
    with pytest.raises(ConfigError, match="another configuration"):
        evolve(EvolveConfig(**{**cfg.__dict__, "replace": 5}), tmp_path / "resumed", training=ts, plot=False)


def test_resuming_with_fewer_generations_than_done_is_refused(straight_run, synthetic_training):
    cfg, ts = synthetic_training
    out, _ = straight_run
    before = (out / "comparisons.txt").read_text(), (out / "training.json").read_text()
    fewer = EvolveConfig(**{**cfg.__dict__, "generations": cfg.generations - 2})
    with pytest.raises(ConfigError, match=rf"generations 0 to {cfg.generations}, more than --generations {cfg.generations - 2}"):
        evolve(fewer, out, training=ts, plot=False)
    assert ((out / "comparisons.txt").read_text(), (out / "training.json").read_text()) == before


def test_condition_augmentation_adds_rendered_live_images_with_the_pairs_ground_truth():
    gray = np.ascontiguousarray(_sample_images()[0][:, :512])
    grays, pairs = [gray, np.roll(gray, 30, axis=1)], [(0, 1, 30.0)]
    cfg = EvolveConfig(augment={"conditions": ["night", "fog"], "severity": [0.5, 1.0], "copies": 2}, seed=2)
    out_grays, out_pairs = augmented(grays, pairs, cfg)
    assert out_pairs == [(0, 1, 30.0), (0, 2, 30.0), (0, 3, 30.0)]  # the map stays the taught image
    assert len(out_grays) == 4 and all(g.shape == gray.shape and g.dtype == np.uint8 for g in out_grays)
    assert not np.array_equal(out_grays[2], grays[1]) and not np.array_equal(out_grays[2], out_grays[3])
    again, _ = augmented(grays, pairs, cfg)
    assert all(np.array_equal(a, b) for a, b in zip(again, out_grays, strict=True))  # drawn from (seed, pair, copy)
    other, _ = augmented(grays, pairs, EvolveConfig(**{**cfg.__dict__, "seed": 3}))
    assert not np.array_equal(other[2], out_grays[2])
    assert augmented(grays, pairs, EvolveConfig()) == (grays, pairs)  # no augmentation: the pairs as given


@pytest.mark.slow
def test_evolve_command_on_the_sample(tmp_path):
    from tralign.cli.main import app

    out = tmp_path / "evolved"
    args = ["evolve", "--dataset", str(sample_path()), "--out", str(out), "--generations", "1", "--n-features", "150"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    comparisons = read_comparisons(out / "comparisons.txt")
    assert comparisons.shape == (256, 4) and np.abs(comparisons).max() <= 25
    info = json.loads((out / "training.json").read_text())
    assert info["command"].startswith("tralign") and info["trained_on"] == "stromovka"
    assert (out / "fitness.png").stat().st_size > 1000 and (out / "fitness.csv").is_file()
    estimate = make_method(f"star-grief:comparisons={out}").align(*_pair_of_sample())
    assert estimate.shift is not None


def test_evolve_command_records_its_condition_augmentation(tmp_path):
    from tralign.cli.main import app

    out = tmp_path / "evolved"
    args = ["evolve", "--dataset", str(sample_path()), "--out", str(out), "--generations", "0", "--n-features", "100"]
    result = CliRunner().invoke(app, [*args, "--condition-augment", "night", "--augment-copies", "1"])
    assert result.exit_code == 0, result.output
    info = json.loads((out / "training.json").read_text())
    assert info["evolution"]["augment"] == {"conditions": ["night"], "severity": [0.3, 1.0], "copies": 1}
    assert info["n_pairs"] == 2 * 10 and info["n_images"] == 20 + 10  # the sample's 10 pairs, each rendered once
    bad = CliRunner().invoke(app, [*args[:4], str(tmp_path / "bad"), *args[5:], "--condition-augment", "rain"])
    assert bad.exit_code != 0 and "unknown condition" in f"{bad.output}{bad.exception}"
    assert not (tmp_path / "bad" / "comparisons.txt").exists()


def test_evolve_threads_win_over_the_environment(tmp_path, monkeypatch):
    # os.environ.setdefault: with OMP_NUM_THREADS=1 already set, --threads 2 ran one BLAS thread
    from threadpoolctl import threadpool_info

    from tralign.cli.main import app
    from tralign.evaluation.executors import pin_threads

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    pin_threads(1)  # as in a process started with OMP_NUM_THREADS=1
    seen = []
    monkeypatch.setattr(
        "tralign.evolution.evolve",
        lambda *a, **k: seen.append([p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]),
    )
    args = ["evolve", "--dataset", str(sample_path()), "--out", str(tmp_path / "e"), "--generations", "0", "--threads", "2"]
    CliRunner().invoke(app, args)
    try:
        assert seen and all(n == 2 for n in seen[0])
    finally:
        pin_threads(1)


def _pair_of_sample() -> tuple[np.ndarray, np.ndarray]:
    season_00, season_01 = (load_image(sample_path() / s / "000000040.jpg") for s in ("season_00", "season_01"))
    return season_00, season_01


def test_evolving_into_a_folder_of_comparisons_it_cannot_resume_is_refused(tmp_path, synthetic_training):
    cfg, ts = synthetic_training
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "comparisons.txt").write_text("my hand-made comparisons\n")
    quick = EvolveConfig(**{**cfg.__dict__, "generations": 0})
    with pytest.raises(ConfigError, match=r"already holds comparisons\.txt.*--no-resume"):
        evolve(quick, mine, training=ts, plot=False)
    assert (mine / "comparisons.txt").read_text() == "my hand-made comparisons\n"
    evolve(quick, mine, training=ts, plot=False, resume=False)  # asked: replaced
    assert (mine / "comparisons.txt").read_text() != "my hand-made comparisons\n"


def test_evolving_on_a_set_with_a_bad_ground_truth_line_reports_it(tmp_path):
    data = tmp_path / "ds"
    shutil.copytree(sample_path(), data)
    gt = data / "season_01" / "displacements.txt"
    lines = gt.read_text().splitlines(keepends=True)
    lines[10] = "ten 5\n"  # image 000000010's line
    gt.write_text("".join(lines))
    told: list[str] = []
    cfg = EvolveConfig(datasets=[str(data)], generations=0, n_features=60)
    info = evolve(cfg, tmp_path / "out", plot=False, notify=told.append)
    assert info["data_problems"] == [f"{gt}:11: non-numeric value 'ten'"] and info["n_pairs"] == 9
    assert f"data problem (left out of the training): {gt}:11: non-numeric value 'ten'" in told


def test_a_damaged_or_foreign_state_is_a_clear_error_naming_it(tmp_path, synthetic_training):
    cfg, ts = synthetic_training
    quick = EvolveConfig(**{**cfg.__dict__, "generations": 0})
    evolve(quick, tmp_path, training=ts, plot=False)
    state = tmp_path / "state.json"
    state.write_text(state.read_text()[:500])  # cut off
    with pytest.raises(ConfigError, match=r"state\.json.*not valid JSON.*--no-resume"):
        evolve(quick, tmp_path, training=ts, plot=False)
    state.write_text('{"step": 3}')  # another tool's state.json
    with pytest.raises(ConfigError, match="not a tralign evolve state"):
        evolve(quick, tmp_path, training=ts, plot=False)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("next_generation", "1", "'next_generation' is a string"),  # was a TypeError traceback in range()
        ("population", [[1, 2], [3]], "'population' is not a table"),  # was a ValueError traceback in np.array
        ("population", "abc", "'population' is not a table"),
        ("history", {}, "'history' is an object"),
        ("best", [], "'best' is a list"),
    ],
)
def test_a_state_of_the_same_run_with_values_of_another_type_is_named(tmp_path, synthetic_training, key, value, message):
    cfg, ts = synthetic_training
    quick = EvolveConfig(**{**cfg.__dict__, "generations": 0})
    evolve(quick, tmp_path, training=ts, plot=False)
    state = tmp_path / "state.json"
    edited = {**json.loads(state.read_text()), key: value}
    state.write_text(json.dumps(edited))
    with pytest.raises(ConfigError, match=rf"state\.json: not a tralign evolve state \({re.escape(message)}.*--no-resume"):
        evolve(EvolveConfig(**{**cfg.__dict__, "generations": 1}), tmp_path, training=ts, plot=False)
