"""grief-xfeat-guided (methods/xfeat_guided.py, methods/features/guided.py): the map image's XFeat keypoints
matched into the live image's dense XFeat map, then grief-xfeat's vote: sign, no estimate, the map
keypoints, the row gate, the sub-cell parabola, the shared XFeat pass inside fuse."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shifted_pair
from tralign.errors import ConfigError
from tralign.methods import make_method

pytest.importorskip("torch")
pytest.importorskip("kornia")
guided = pytest.importorskip("tralign.methods.features.guided")
networks = pytest.importorskip("tralign.methods.features.networks")

MEMBER = "grief-xfeat-guided:scale=0.5,reference_width=1024"


def _available(spec: str) -> None:
    try:
        make_method(spec)
    except ImportError as err:
        pytest.skip(f"{spec}: {err}")


@pytest.mark.parametrize("spec", [MEMBER, "grief-xfeat-guided"])
def test_known_shifts_in_both_directions_keep_the_sign(spec, texture):
    _available(spec)
    aligner = make_method(spec)
    for shift in (-41, 29):
        est = aligner.align(*shifted_pair(shift, base=texture))
        assert est.found, est.reason
        assert est.shift == pytest.approx(shift, abs=2), spec
        assert est.histogram is not None and len(est.info["dx"]) == est.n_matches  # what fuse re-votes


def test_a_featureless_live_image_gives_no_estimate(texture):
    _available(MEMBER)
    map_img, _ = shifted_pair(0, base=texture)
    est = make_method(MEMBER).align(map_img, np.full_like(map_img, 128))
    assert not est.found and est.shift is None
    assert "featureless" in est.reason


def test_the_map_keypoints_are_grief_xfeats(texture):
    _available(MEMBER)
    img, _ = shifted_pair(0, base=texture)
    mine = make_method(MEMBER).prepare(img)
    theirs = make_method("grief-xfeat:scale=0.5,reference_width=1024").prepare(img)
    np.testing.assert_array_equal(mine.xy, theirs.xy)
    np.testing.assert_array_equal(mine.descriptors, theirs.descriptors)
    assert len(mine) == 1600


def test_the_dense_map_is_xfeats_unit_descriptors_on_its_grid(texture):
    _available(MEMBER)
    img, _ = shifted_pair(0, base=texture)
    feats = make_method(MEMBER).prepare(img)
    rows, cols = feats.extra["dense_hw"]
    assert (rows, cols) == (384 // 2 // 8, 1024 // 2 // 8)  # XFeat's 1/8 grid of its 512x192 input
    np.testing.assert_allclose(np.linalg.norm(feats.extra["dense"], axis=1), 1.0, atol=1e-5)
    # a keypoint exactly on a cell's position samples that cell's descriptor (bicubic at a grid point)
    centres_x, centres_y = feats.extra["cell_x"], feats.extra["cell_y"]
    assert centres_x[0] < centres_x[1] < centres_x[-1] < 1024 and np.allclose(np.diff(centres_x), np.diff(centres_x)[0])
    assert 0 < centres_y[0] < centres_y[-1] < 384


def test_matches_only_come_from_rows_within_max_dy(texture):
    _available(MEMBER)
    map_img, live_img = shifted_pair(23, base=texture)
    aligner = make_method(f"{MEMBER},max_dy=20")
    map_feats, live_feats = aligner.prepare(map_img), aligner.prepare(live_img)
    _, i_map, cells = aligner.gated_matches(map_feats, live_feats)
    rows = cells // live_feats.extra["dense_hw"][1]
    assert len(i_map) and np.all(np.abs(live_feats.extra["cell_y"][rows] - map_feats.xy[i_map, 1]) < 20)
    # with max_dy below half a row pitch some keypoints have no row at all and give no match
    tight = make_method(f"{MEMBER},max_dy=2")
    assert len(tight.gated_matches(map_feats, live_feats)[1]) < len(map_feats)


def test_the_parabola_recovers_a_sub_cell_peak_and_leaves_the_border_alone():
    x = np.arange(8, dtype=float)
    peak = 3.3
    sims = np.stack([-((x - peak) ** 2), -((x - 0.2) ** 2), np.full(8, 0.5)])
    offset = guided._parabola(sims, np.array([3, 0, 4]))
    assert offset[0] == pytest.approx(0.3)  # exact for a quadratic
    assert offset[1] == 0.0  # first column: no neighbour on the left
    assert offset[2] == 0.0  # flat: no curvature, no offset


def test_cell_centres_are_where_xfeat_samples_them():
    # 64 cells over a 512 px pass of a 1024 px image: XFeat reads cell j at (j + 0.5) * 511 / 64 pass px
    centres = guided._cell_centres(64, 512, 512, 1024)
    assert centres[0] == pytest.approx((0.5 * 511 / 64 + 0.5) * 2 - 0.5)
    assert centres[-1] == pytest.approx((63.5 * 511 / 64 + 0.5) * 2 - 0.5)


def test_its_xfeat_pass_still_feeds_an_enclosing_capture(texture):
    """Inside fuse the guided member is the shared pass's source; its own capture must not hide the features
    from fuse's (the Siamese member would run a second pass)."""
    _available(MEMBER)
    img, _ = shifted_pair(0, base=texture)
    with networks.capture() as outer:
        make_method(MEMBER).prepare(img)
    assert "feats" in outer and outer["input_hw"] == (192, 512)


def test_a_fusion_with_it_in_place_of_the_xfeat_votes_shares_the_pass_and_keeps_the_sign(texture):
    _available(MEMBER)
    spec = "fuse:members=grief-star-brief|grief-xfeat-guided:scale=0.5;reference_width=1024|snn-xfeat,mimic=0|1|1"
    fused = make_method(spec)
    assert fused.shared_xfeat is not None and fused.shared_xfeat.source == 1
    for shift in (-37, 23):
        est = fused.align(*shifted_pair(shift, base=texture))
        assert est.found and est.shift == pytest.approx(shift, abs=2)


@pytest.mark.parametrize("param", ["ratio=0.8", "cross_check=false", "estimator=median", "matcher=lightglue", "adapter=x"])
def test_what_does_not_apply_is_refused(param):
    with pytest.raises(ConfigError, match="unknown parameter"):
        make_method(f"grief-xfeat-guided:{param}")


@pytest.mark.parametrize("modifier", ["sky", "selsearch"])
def test_modifiers_that_weigh_live_keypoints_refuse_it(modifier):
    """+sky/+selsearch read the live image's keypoint values at the index gated_matches returns: here a cell's
    index, so they read another keypoint's value (or past the end: an IndexError at scale 1)."""
    _available(MEMBER)
    with pytest.raises(ConfigError, match="dense map"):
        make_method(f"grief-xfeat-guided+{modifier}")


def test_lit_selects_the_map_keypoints_and_keeps_the_sign(texture):
    _available(MEMBER)
    aligner = make_method(f"{MEMBER}+lit")
    est = aligner.align(*shifted_pair(-37, base=texture))
    assert est.found and est.shift == pytest.approx(-37, abs=2)


# --- mutual=true: the dense mutual check (the second variant) ----------------------------------


def _unit(*values: float) -> np.ndarray:
    v = np.asarray(values, np.float32)
    return v / np.linalg.norm(v)


def _synthetic(map_desc: list[np.ndarray], map_xy: list[tuple[float, float]], cells: np.ndarray, cell_y: list[float]):
    """Map keypoints and a live dense map (``cells``: rows x cols x channels) without the network."""
    from tralign.methods.features.keypoints import Features

    rows, cols, _ = cells.shape
    map_feats = Features(np.asarray(map_xy, float), np.ones(len(map_xy)), np.stack(map_desc), binary=False)
    live = Features(np.zeros((0, 2)), np.zeros(0), np.zeros((0, cells.shape[2]), np.float32), binary=False)
    live.extra = {
        "dense": cells.reshape(rows * cols, -1),
        "dense_hw": (rows, cols),
        "cell_x": np.arange(cols) * 16.0 + 8.0,
        "cell_y": np.asarray(cell_y, float),
    }
    return map_feats, live


def test_mutual_keeps_only_one_of_two_map_keypoints_that_share_a_best_cell():
    """A repeated texture: two map keypoints (on the same row) whose best live cell is the same one. Without the
    check both vote; with it only the one most similar to the cell, or on a tie the lower index. A keypoint whose
    row is outside that cell's gate does not compete for it."""
    _available(MEMBER)
    texture, other, far = _unit(1, 0, 0), _unit(0, 1, 0), _unit(0, 0, 1)
    cells = np.tile(other, (2, 5, 1))
    cells[0, 2] = texture  # the row at y=10: the texture's one cell
    cells[1, 4] = texture  # the row at y=100: another copy, outside the first row's gate
    cells[0, 0] = far
    near_copy = _unit(1, 0.05, 0)  # a little less like the texture
    cases = {
        "tie": ([texture, texture, texture], [0]),
        "second closer": ([near_copy, texture, texture], [1]),
    }
    for name, (descs, kept_on_row_0) in cases.items():
        map_feats, live = _synthetic(descs, [(40.0, 10.0), (90.0, 12.0), (60.0, 100.0)], cells, [10.0, 100.0])
        plain = make_method(f"{MEMBER},max_dy=20").gated_matches(map_feats, live)
        mutual = make_method(f"{MEMBER},max_dy=20,mutual=true").gated_matches(map_feats, live)
        assert list(plain[1]) == [0, 1, 2] and list(plain[2]) == [2, 2, 9], name  # both share cell (0, 2)
        assert list(mutual[1]) == [*kept_on_row_0, 2], name  # keypoint 2's cell (1, 4) is its own
        assert list(mutual[2]) == [2, 9], name
        np.testing.assert_allclose(mutual[0], plain[0][mutual[1]])


def test_mutual_keeps_a_subset_of_the_plain_matches(texture):
    _available(MEMBER)
    map_img, live_img = shifted_pair(23, base=texture)
    plain, mutual = make_method(MEMBER), make_method(f"{MEMBER},mutual=true")
    map_feats, live_feats = plain.prepare(map_img), plain.prepare(live_img)
    dx_p, i_p, cells_p = plain.gated_matches(map_feats, live_feats)
    dx_m, i_m, cells_m = mutual.gated_matches(map_feats, live_feats)
    assert 0 < len(i_m) < len(i_p)
    position = np.searchsorted(i_p, i_m)
    np.testing.assert_array_equal(i_p[position], i_m)  # each kept keypoint was matched without the check ...
    np.testing.assert_array_equal(cells_p[position], cells_m)  # ... to the same cell, at the same dx
    np.testing.assert_array_equal(dx_p[position], dx_m)
    assert len(np.unique(cells_m)) == len(cells_m)  # and no cell is any longer matched twice


def test_mutual_keeps_the_sign_of_known_shifts(texture):
    _available(MEMBER)
    aligner = make_method(f"{MEMBER},mutual=true")
    for shift in (-41, 29):
        est = aligner.align(*shifted_pair(shift, base=texture))
        assert est.found, est.reason
        assert est.shift == pytest.approx(shift, abs=2)


def test_mutual_is_off_by_default_and_named_in_the_configuration_only_when_on():
    """Off, the configuration (and so the cache keys) is the method as first measured."""
    _available(MEMBER)
    assert make_method(MEMBER).mutual is False and "mutual" not in make_method(MEMBER).config()
    assert make_method(f"{MEMBER},mutual=true").config()["mutual"] is True
    with pytest.raises(ConfigError, match="mutual"):
        make_method(f"{MEMBER},mutual=maybe")
