"""Map modifiers (+sky, +selsearch): identity without a map, masked regions ignored,
weighted votes, and use through the runner."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import shifted_pair, textured_image
from tralign.errors import ConfigError
from tralign.methods import METHODS, make_method
from tralign.methods.features.aligner import FeatureAligner
from tralign.methods.masked import MaskedAligner, sample_map
from tralign.methods.peaks import vote_histogram

BAND = 280  # rows above it hold a distractor scene with another shift


def _ones(img: np.ndarray) -> np.ndarray:
    return np.ones(img.shape[:2], np.float32)


def _top_masked(img: np.ndarray) -> np.ndarray:
    heat = np.ones(img.shape[:2], np.float32)
    heat[: BAND + 10] = 0.0
    return heat


def _wrap(spec: str, map_fn=_ones, **kwargs) -> MaskedAligner:
    return MaskedAligner(make_method(spec), "test", map_fn, {}, **kwargs)


@pytest.fixture(scope="module")
def two_scene_pair() -> tuple[np.ndarray, np.ndarray]:
    """Top band shifted by +150 px (and larger, so it wins an unmasked vote), bottom by -40."""
    map_a, live_a = shifted_pair(150, width=640, base=textured_image(width=1000, seed=5))
    map_b, live_b = shifted_pair(-40, width=640, base=textured_image(width=1000, seed=6))
    return np.vstack([map_a[:BAND], map_b[BAND:]]), np.vstack([live_a[:BAND], live_b[BAND:]])


@pytest.mark.parametrize(
    "spec,kwargs",
    [
        ("sift", {}),
        ("sift", {"mode": "weight"}),
        ("orb", {}),
        ("orb", {"mode": "weight"}),
        ("orb", {"stage": "features"}),
        ("orb", {"source": "live"}),
    ],
)
def test_a_map_of_ones_gives_the_plain_result(spec: str, kwargs: dict, texture: np.ndarray) -> None:
    map_img, live_img = shifted_pair(37, base=texture)
    plain = make_method(spec).align(map_img, live_img)
    masked = _wrap(spec, **kwargs).align(map_img, live_img)
    assert plain.found and masked.found
    assert masked.shift == plain.shift
    assert (masked.n_matches, masked.n_inliers) == (plain.n_matches, plain.n_inliers)
    assert abs(plain.shift - 37) < 2  # sign convention: x_live - x_map


def test_sky_modifier_without_sky_equals_the_plain_aligner(texture: np.ndarray) -> None:
    map_img, live_img = shifted_pair(-25, base=texture)
    plain = make_method("orb").align(map_img, live_img)
    with_sky = make_method("orb+sky").align(map_img, live_img)
    assert with_sky.shift == plain.shift and with_sky.n_matches == plain.n_matches
    assert with_sky.info["n_dropped"] == 0


@pytest.mark.parametrize("kwargs", [{}, {"stage": "features"}, {"mode": "weight"}])
def test_masked_region_is_ignored(kwargs: dict, two_scene_pair: tuple[np.ndarray, np.ndarray]) -> None:
    map_img, live_img = two_scene_pair
    plain = make_method("sift").align(map_img, live_img)
    assert plain.found and abs(plain.shift - 150) < 3, "the distractor must win without a map"
    aligner = _wrap("sift", _top_masked, **kwargs)
    map_prep, live_prep = aligner.prepare(map_img), aligner.prepare(live_img)
    est = aligner.compare(map_prep, live_prep)
    assert est.found and abs(est.shift + 40) < 3
    i_map, i_live = est.info["match_idx"]
    voted = est.info["inliers"]
    # No voting match comes from a keypoint inside the masked band.
    assert np.all(map_prep.features.xy[i_map[voted], 1] >= BAND + 10 - 0.5)
    assert np.all(live_prep.features.xy[i_live[voted], 1] >= BAND + 10 - 0.5)


@pytest.mark.parametrize("kwargs", [{"stage": "features"}, {"stage": "features", "source": "live"}])
def test_a_learned_matcher_sees_only_the_kept_keypoints(kwargs: dict, two_scene_pair: tuple[np.ndarray, np.ndarray]) -> None:
    # LighterGlue reads its keypoints from Features.extra: dropping keypoints must drop those rows too
    # (it once kept all of them and failed on mismatched tensor sizes)
    pytest.importorskip("kornia")
    try:
        inner = make_method("xfeat-lighterglue")
    except ImportError as err:
        pytest.skip(f"xfeat-lighterglue: {err}")
    map_img, live_img = two_scene_pair
    aligner = MaskedAligner(inner, "test", _top_masked, {}, **kwargs)
    map_prep = aligner.prepare(map_img)
    assert len(map_prep.features.extra["kpts"]) == len(map_prep.features) == len(map_prep.features.descriptors)
    est = aligner.compare(map_prep, aligner.prepare(live_img))
    assert est.found and abs(est.shift + 40) < 3


def test_one_sided_source_reads_only_that_image(two_scene_pair: tuple[np.ndarray, np.ndarray]) -> None:
    map_img, live_img = two_scene_pair
    # Only the map image's map matters with source=map: masking just the live image's map is a no-op.
    live_only_zero = lambda img: _top_masked(img) if img is live_img else _ones(img)  # noqa: E731
    est = _wrap("sift", live_only_zero, source="map").align(map_img, live_img)
    assert abs(est.shift - 150) < 3
    est = _wrap("sift", live_only_zero, source="live").align(map_img, live_img)
    assert abs(est.shift + 40) < 3


def test_source_both_drops_a_match_masked_in_either_image(two_scene_pair: tuple[np.ndarray, np.ndarray]) -> None:
    """docs/heatmaps.md said a match was dropped when its value was low "in both images"."""
    map_img, live_img = two_scene_pair
    for masked in (map_img, live_img):
        one_side = lambda img, masked=masked: _top_masked(img) if img is masked else _ones(img)  # noqa: E731
        est = _wrap("sift", one_side).align(map_img, live_img)  # source=both, mode=filter: the defaults
        assert abs(est.shift + 40) < 3


def test_vote_weights() -> None:
    dx = np.array([10.0, 11, 12, 13, 50, 51])
    plain = vote_histogram(dx, 20, 100)
    same = vote_histogram(dx, 20, 100, weights=np.ones(6))
    assert plain.shift == same.shift and np.array_equal(plain.inliers, same.inliers)
    assert plain.counts.dtype.kind == "i"  # unweighted result unchanged
    # Heavier votes win the histogram, and zero-weight votes are no inliers.
    heavy = vote_histogram(dx, 20, 100, weights=np.array([1, 1, 1, 1, 3, 3.0]))
    assert heavy.shift == pytest.approx(50.5)
    partial = vote_histogram(dx, 20, 100, weights=np.array([0, 1, 1, 0, 0, 0.0]))
    assert partial.shift == pytest.approx(11.5) and partial.inliers.tolist() == [False, True, True, False, False, False]
    weighted_mean = vote_histogram(dx, 20, 100, weights=np.array([3, 1, 0, 0, 0, 0.0]))
    assert weighted_mean.shift == pytest.approx((3 * 10 + 11) / 4)
    with pytest.raises(ConfigError):
        vote_histogram(dx, 20, 100, weights=np.ones(3))


def test_every_feature_aligner_takes_both_modifiers() -> None:
    names = []
    for name in METHODS.names():
        try:
            aligner = make_method(name)
            if isinstance(aligner, FeatureAligner) and aligner.matches_live_keypoints:
                names.append(name)
        except ConfigError:  # a method that needs a trained model is no feature aligner anyway
            continue
    assert {"sift", "orb", "star-brief", "agast-brief"} <= set(names)
    for name in names:
        for mod in ("sky", "selsearch"):
            aligner = make_method(f"{name}+{mod}")
            assert isinstance(aligner, MaskedAligner) and aligner.name == f"{name}+{mod}"
            assert aligner.config()["inner"] == make_method(name).config()


def test_bad_modifier_use_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="feature aligner"):
        make_method("ncc+sky")
    with pytest.raises(ConfigError, match="unknown parameter"):
        make_method("sift+sky:colour=true")
    with pytest.raises(ConfigError):
        make_method("sift+selsearch:mode=sometimes")
    with pytest.raises(ConfigError):
        make_method("sift+sky:stage=features,mode=weight")


def test_options_reach_the_map() -> None:
    a = make_method("orb+selsearch:threshold=0.4,blur=0,width=128,ss_mode=single,strategies=color/size")
    cfg = a.config()
    assert cfg["threshold"] == 0.4 and cfg["map_config"]["blur"] == 0.0
    assert cfg["map_config"]["width"] == 128 and cfg["map_config"]["mode"] == "single"
    assert cfg["map_config"]["strategies"] == ["color", "size"]


def test_sample_map_rounds_and_clips() -> None:
    heat = np.arange(12, dtype=np.float32).reshape(3, 4)
    xy = np.array([[0.2, 0.2], [3.6, 2.9], [-5, 1], [1.5, 9]])
    assert sample_map(heat, xy).tolist() == [0.0, 11.0, 4.0, 10.0]


def test_usable_in_evaluate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tralign.datasets import open_dataset, sample_path
    from tralign.evaluation.runner import evaluate, load_results

    monkeypatch.setenv("TRALIGN_CACHE", str(tmp_path / "cache"))
    ds = open_dataset(sample_path())
    ds.pairs = ds.pairs[:3]
    report = evaluate([ds], ["orb", "orb+sky", "orb+selsearch:width=128"], tmp_path / "run")
    assert not report.errors
    df = load_results(tmp_path / "run")
    assert sorted(df["method"].unique()) == ["orb", "orb+selsearch:width=128", "orb+sky"]
    assert len(df) == 9
    assert list((tmp_path / "cache").glob("selsearch/*/*/*.npy"))
