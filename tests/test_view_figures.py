"""Figures of single pairs: the match view colours inliers and outliers, the similarity curve its transforms."""

from __future__ import annotations

import matplotlib.colors as mcolors
import numpy as np
import pytest

import tralign
from conftest import shifted_pair
from tralign.reporting import figures, view_figures


def test_match_view_colours_inliers(texture, tmp_path):
    map_img, live_img = shifted_pair(37, base=texture)
    aligner = tralign.get_method("orb")
    mp, lp = aligner.prepare(map_img), aligner.prepare(live_img)
    est = aligner.compare(mp, lp)
    assert est.shift == pytest.approx(37, abs=2)
    thinned = view_figures.match_view_figure(map_img, live_img, mp.xy, lp.xy, est, max_lines=10)
    counts = {c.get_label(): len(c.get_segments()) for c in thinned.axes[0].collections}
    assert counts == {"inliers": est.n_inliers, "outliers": 0}  # thinning drops outliers, never inliers
    fig = view_figures.match_view_figure(map_img, live_img, mp.xy, lp.xy, est, gt=37.0, title="orb", max_lines=10_000)
    by_label = {c.get_label(): c for c in fig.axes[0].collections}
    assert len(by_label["inliers"].get_segments()) == est.n_inliers
    assert len(by_label["outliers"].get_segments()) == est.n_matches - est.n_inliers
    assert mcolors.to_hex(by_label["inliers"].get_colors()[0]) == view_figures.INLIER_COLOR
    # a segment joins a map keypoint to its live match drawn below the map (offset h + gap)
    seg = by_label["inliers"].get_segments()[0]
    assert seg[1][1] - seg[0][1] == pytest.approx(map_img.shape[0] + 10, abs=50)
    assert len(fig.axes[1].patches) == len(est.histogram[1])  # one bar per vote bin
    paths = figures.save(fig, tmp_path / "match")
    assert [p.suffix for p in paths] == [".png", ".svg"] and all(p.stat().st_size > 1000 for p in paths)


def test_similarity_curve_with_transforms(texture, tmp_path):
    map_img, live_img = shifted_pair(-25, base=texture)
    est = tralign.get_method("ncc").align(map_img[:, ::2], live_img[:, ::2])
    assert est.curve is not None
    from tralign.methods.peaks import transform_curve

    shifts, sim = est.curve
    fig = view_figures.similarity_curve_figure(
        shifts,
        sim,
        {"spline": transform_curve(shifts, sim, "spline"), "gauss": transform_curve(shifts, sim, "gauss")[1]},
        gt=-12.5,
        estimate=est.shift,
    )
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert {"similarity (raw)", "spline", "gauss"} <= set(labels)
    raw = fig.axes[0].get_lines()[0]
    assert raw.get_ydata().max() == pytest.approx(1.0) and raw.get_ydata().min() == pytest.approx(0.0)
    assert shifts[np.argmax(raw.get_ydata())] == pytest.approx(-12.5, abs=1)
