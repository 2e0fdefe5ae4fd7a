"""Known-shift crop pairs: exact ground truth in tralign's sign convention."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from conftest import textured_image
from tralign.datasets import open_dataset, sample_path
from tralign.datasets.synthetic import known_shift_pairs
from tralign.methods import make_method


@pytest.fixture(scope="module")
def texture_file(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("tex") / "texture.png"
    cv2.imwrite(str(path), textured_image(width=1000, height=260, seed=5))
    return path


def test_ground_truth_follows_the_sign_convention(texture_file) -> None:
    ds = known_shift_pairs([texture_file], crop_width=600, shifts=[-80, -5, 0, 42, 120], pairs_per_image=5, seed=1)
    assert [p.gt_shift for p in ds] == [-80, -5, 0, 42, 120]
    src = cv2.imread(str(texture_file), cv2.IMREAD_GRAYSCALE)
    for pair in ds:
        map_img, live_img = pair.load()
        assert map_img.shape == live_img.shape == (260, 600)
        s = int(pair.gt_shift)
        # A scene point at map column x is at live column x + s.
        if s >= 0:
            np.testing.assert_array_equal(live_img[:, s:], map_img[:, : 600 - s])
        else:
            np.testing.assert_array_equal(live_img[:, : 600 + s], map_img[:, -s:])
        x_map0 = pair.map_image.crop[0]
        np.testing.assert_array_equal(map_img, src[:, x_map0 : x_map0 + 600])


def test_an_aligner_recovers_the_shift(texture_file) -> None:
    ds = known_shift_pairs([texture_file], crop_width=640, max_shift=90, pairs_per_image=3, seed=2)
    aligner = make_method("sift")
    for pair in ds:
        est = aligner.align(*pair.load())
        assert est.found and abs(est.shift - pair.gt_shift) <= 2, (pair.id, est.shift, pair.gt_shift)


def test_seeded_and_conditioned(texture_file) -> None:
    a = known_shift_pairs([texture_file], seed=4)
    b = known_shift_pairs([texture_file], seed=4)
    c = known_shift_pairs([texture_file], seed=5)
    assert [(p.gt_shift, p.map_image.crop) for p in a] == [(p.gt_shift, p.map_image.crop) for p in b]
    assert [p.gt_shift for p in a] != [p.gt_shift for p in c]
    night = known_shift_pairs([texture_file], seed=4, condition="night", severity=0.3)
    assert all(p.condition == "night(synthetic)" for p in night)
    assert [p.gt_shift for p in night] == [p.gt_shift for p in a]
    np.testing.assert_array_equal(
        night.pairs[0].load()[1], known_shift_pairs([texture_file], seed=4, condition="night", severity=0.3).pairs[0].load()[1]
    )


def test_problems_for_unusable_images(tmp_path, texture_file) -> None:
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not an image")
    ds = known_shift_pairs([bad, texture_file], crop_width=990, shifts=[50], pairs_per_image=1)
    assert len(ds) == 0
    messages = [str(p) for p in ds.problems]
    assert any("broken.png" in m for m in messages) and any("does not fit" in m for m in messages)


def test_as_a_loader() -> None:
    ds = open_dataset(sample_path() / "season_00", loader="known-shift", pairs_per_image=2)
    assert len(ds) == 20 and len({p.id for p in ds}) == 20
    assert all(p.gt_shift is not None and abs(p.gt_shift) <= 100 for p in ds)


def test_pairs_are_made_when_read_and_equal_on_every_read(texture_file) -> None:
    ds = known_shift_pairs([texture_file, texture_file], crop_width=600, pairs_per_image=6, seed=3)
    assert not isinstance(ds.pairs, list) and len(ds) == 12
    listed = list(ds)
    assert [ds.pairs[i] for i in range(12)] == listed and ds.pairs[-1] == listed[-1]
    assert ds.pairs[2:5] == listed[2:5] and ds.pairs[::-4] == listed[::-4]
    assert len({p.id for p in listed}) == 12
    with pytest.raises(IndexError):
        ds.pairs[12]


@pytest.mark.parametrize(
    "kwargs", [{"pairs_per_image": -1}, {"max_shift": -5}, {"max_dy": -3}, {"shifts": [3.7]}, {"pairs_per_image": 2.5}]
)
def test_bad_arguments_are_config_errors(texture_file, kwargs) -> None:
    """-1 / -5 / -3 were numpy ValueErrors ("negative dimensions", "low >= high"); a shift of
    3.7 px made pairs labelled 3."""
    from tralign.errors import ConfigError

    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        known_shift_pairs([texture_file], **kwargs)
    assert [p.gt_shift for p in known_shift_pairs([texture_file], shifts=[4.0, -2], pairs_per_image=2)] == [4, -2]


def test_a_numpy_float_crop_width_is_a_fraction(texture_file) -> None:
    """np.float32(0.6) was taken as a width in px (int: 0), so every image was 'a crop 0x260 that
    does not fit' and the data set was empty."""
    ds = known_shift_pairs([texture_file], crop_width=np.float32(0.6), shifts=[10], pairs_per_image=1)
    assert not ds.problems and ds.pairs[0].map_image.crop[2] == 600
    assert (
        known_shift_pairs([texture_file], crop_width=np.int64(500), shifts=[10], pairs_per_image=1).pairs[0].map_image.crop[2]
        == 500
    )
