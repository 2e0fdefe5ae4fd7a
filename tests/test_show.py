"""``tralign show``: overlay and match PNGs."""

from __future__ import annotations

import cv2
import numpy as np
from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.cli.show import overlay
from tralign.datasets import sample_path

runner = CliRunner()


def test_show_writes_overlays_and_matches(tmp_path, monkeypatch):
    monkeypatch.setenv("TRALIGN_CACHE", str(tmp_path / "cache"))
    a = sample_path() / "season_00" / "000000050.jpg"
    b = sample_path() / "season_01" / "000000050.jpg"
    result = runner.invoke(
        app, ["show", str(a), str(b), "-m", "orb+selsearch:width=128", "-o", str(tmp_path / "out"), "--width", "400"]
    )
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert names == [
        "season_00-000000050-season_01-000000050-orb_selsearch_width_128-matches.png",
        "season_00-000000050-selsearch_width_128.png",
        "season_01-000000050-selsearch_width_128.png",
    ]
    for path in (tmp_path / "out").glob("*.png"):
        img = cv2.imread(str(path))
        assert img is not None and img.shape[1] == 400


def test_show_rejects_a_method_without_map(tmp_path):
    a = sample_path() / "season_00" / "000000050.jpg"
    result = runner.invoke(app, ["show", str(a), "-m", "orb", "-o", str(tmp_path)])
    assert result.exit_code != 0


def test_sky_overlay_tints_only_the_sky():
    img = np.full((40, 50), 128, np.uint8)
    heat = np.ones((40, 50), np.float32)
    heat[:10] = 0
    out = overlay(img, heat, "sky")
    assert out.shape == (40, 50, 3)
    assert np.all(out[30:] == 128)  # ground untouched
    assert out[3, 25, 2] > out[3, 25, 0]  # sky reddened (BGR)


def test_show_draws_matches_of_a_plain_feature_method(tmp_path):
    a = sample_path() / "season_00" / "000000050.jpg"
    b = sample_path() / "season_01" / "000000050.jpg"
    result = runner.invoke(app, ["show", str(a), str(b), "-m", "orb", "-o", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    (png,) = (tmp_path / "out").glob("*.png")
    assert png.name == "season_00-000000050-season_01-000000050-orb-matches.png"
    img = cv2.imread(str(png))
    green = (img[..., 1] > 200) & (img[..., 0] < 90) & (img[..., 2] < 90)
    assert green.sum() > 50  # inlier lines drawn
    assert "inliers of" in result.output


def test_show_rejects_a_method_without_features(tmp_path):
    a = sample_path() / "season_00" / "000000050.jpg"
    result = runner.invoke(app, ["show", str(a), str(a), "-m", "ncc", "-o", str(tmp_path)])
    assert result.exit_code != 0 and "feature method" in str(result.exception)


def test_show_keeps_both_overlays_when_the_folders_share_their_name_too(tmp_path):
    # a/day/0.jpg and b/day/0.jpg: "day-0-sky.png" twice, the live overlay over the map's
    for side, season in (("a", "season_00"), ("b", "season_01")):
        (tmp_path / side / "day").mkdir(parents=True)
        img = cv2.imread(str(sample_path() / season / "000000050.jpg"))
        cv2.imwrite(str(tmp_path / side / "day" / "0.png"), cv2.resize(img, (256, 96)))
    a, b = tmp_path / "a" / "day" / "0.png", tmp_path / "b" / "day" / "0.png"
    result = runner.invoke(app, ["show", str(a), str(b), "-m", "orb+sky", "-o", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (tmp_path / "out").glob("*.png"))
    assert names == ["live-day-0-sky.png", "map-day-0-live-day-0-orb_sky-matches.png", "map-day-0-sky.png"]


def test_show_refuses_a_negative_width(tmp_path):
    # was a cv2.error traceback from cv2.resize once the images were loaded and matched
    a = sample_path() / "season_00" / "000000050.jpg"
    b = sample_path() / "season_01" / "000000050.jpg"
    result = runner.invoke(app, ["show", str(a), str(b), "-m", "orb", "-o", str(tmp_path / "out"), "--width", "-5"])
    assert result.exit_code == 2, result.output
    assert "--width" in result.output and not (tmp_path / "out").exists()


def test_show_says_when_an_overlay_cannot_be_written(tmp_path, monkeypatch):
    # a folder where the overlay PNG goes: cv2.imwrite returned False and show said "wrote" (exit 0)
    monkeypatch.setenv("TRALIGN_CACHE", str(tmp_path / "cache"))
    a = sample_path() / "season_00" / "000000050.jpg"
    (tmp_path / "out" / "000000050-sky.png").mkdir(parents=True)
    result = runner.invoke(app, ["show", str(a), "-m", "orb+sky", "-o", str(tmp_path / "out")])
    assert result.exit_code != 0
    assert "cannot write PNG" in str(result.exception) and "000000050-sky.png" in str(result.exception)


def test_show_of_two_masked_methods_into_one_folder_keeps_both(tmp_path, monkeypatch):
    # the matches PNG was named by the mask's kind only: sift+sky overwrote orb+sky's, and
    # +sky with other options overwrote the plain +sky overlay
    monkeypatch.setenv("TRALIGN_CACHE", str(tmp_path / "cache"))
    a = sample_path() / "season_00" / "000000050.jpg"
    b = sample_path() / "season_01" / "000000050.jpg"
    for spec in ("orb+selsearch:width=128", "akaze+selsearch:width=128", "orb+selsearch:width=96"):
        result = runner.invoke(app, ["show", str(a), str(b), "-m", spec, "-o", str(tmp_path / "out"), "--width", "300"])
        assert result.exit_code == 0, result.output
    matches = sorted(p.name for p in (tmp_path / "out").glob("*-matches.png"))
    assert len(matches) == 3, matches
    assert len(list((tmp_path / "out").glob("season_00-000000050-selsearch_width_*.png"))) == 2
