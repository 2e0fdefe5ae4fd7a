"""``tralign show``: PNGs of heat maps / sky masks over images, of the matches a masked
aligner keeps and drops (like the thesis's Figures 2 and 3), and of the matches of any
feature method (inliers of the winning histogram bin green, the rest red)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from tralign.cli.app import app
from tralign.cli.common import console
from tralign.errors import ConfigError, DataError
from tralign.images import load_image
from tralign.methods import make_method

if TYPE_CHECKING:
    import numpy as np

    from tralign.methods.features.aligner import FeatureAligner
    from tralign.methods.masked import MaskedAligner


def overlay(img: np.ndarray, heat: np.ndarray, kind: str) -> np.ndarray:
    """BGR picture of ``img`` with its map: sky tinted red (thesis Fig. 3), density in JET (Fig. 2)."""
    import cv2  # on use, here and below: `tralign --help` imports no OpenCV
    import numpy as np

    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    if kind == "sky":
        sky = heat < 0.5
        tint = np.zeros_like(bgr)
        tint[:] = (40, 40, 230)
        bgr[sky] = cv2.addWeighted(bgr, 0.45, tint, 0.55, 0)[sky]
        edges = cv2.morphologyEx(sky.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
        bgr[edges] = (0, 255, 255)
        return bgr
    colours = cv2.applyColorMap(np.clip(heat * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_JET)
    return cv2.addWeighted(bgr, 0.5, colours, 0.5, 0)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    cv2.putText(img, text, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(img, text, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _match_canvas(
    top: np.ndarray, bottom: np.ndarray, map_xy: np.ndarray, live_xy: np.ndarray, matches: Iterable[tuple[int, int, bool]]
) -> tuple[np.ndarray, int]:
    """Map image above the live image, one line per match ``(i_map, i_live, good)`` (green
    when good, red otherwise) in the order given; the canvas and the live image's row offset."""
    import cv2
    import numpy as np

    width = max(top.shape[1], bottom.shape[1])
    pad = lambda im: cv2.copyMakeBorder(im, 0, 0, 0, width - im.shape[1], cv2.BORDER_CONSTANT)  # noqa: E731
    canvas = np.vstack([pad(top), pad(bottom)])
    dy = top.shape[0]
    for i, j, good in matches:
        p = (int(round(map_xy[i][0])), int(round(map_xy[i][1])))
        q = (int(round(live_xy[j][0])), int(round(live_xy[j][1])) + dy)
        cv2.line(canvas, p, q, (60, 220, 60) if good else (40, 40, 255), 1, cv2.LINE_AA)
    return canvas, dy


def matches_figure(aligner: MaskedAligner, map_img: np.ndarray, live_img: np.ndarray) -> tuple[np.ndarray, str]:
    """Map image above the live image, both with their maps; kept matches green, dropped red."""
    import numpy as np

    map_prep, live_prep = aligner.prepare(map_img), aligner.prepare(live_img)
    est = aligner.compare(map_prep, live_prep)
    top = overlay(map_img, aligner.heat_map(map_img), aligner.kind)
    bottom = overlay(live_img, aligner.heat_map(live_img), aligner.kind)
    i_all, l_all = est.info.get("match_idx_all", (np.zeros(0, int), np.zeros(0, int)))
    kept = est.info.get("kept", np.ones(len(i_all), bool))
    canvas, dy = _match_canvas(top, bottom, map_prep.features.xy, live_prep.features.xy, zip(i_all, l_all, kept, strict=False))
    shift = f"{est.shift:+.1f} px" if est.found else f"no estimate ({est.reason})"
    summary = f"{aligner.name}: {int(kept.sum())} kept, {int((~kept).sum())} dropped, shift {shift}"
    _label(canvas, "map: " + summary)
    _label(canvas[dy:], "live")
    return canvas, summary


def feature_matches_figure(aligner: FeatureAligner, map_img: np.ndarray, live_img: np.ndarray) -> tuple[np.ndarray, str]:
    """Map image above the live image; matches after the dy gate, inliers green, outliers red."""
    import cv2
    import numpy as np

    map_prep, live_prep = aligner.prepare(map_img), aligner.prepare(live_img)
    est = aligner.compare(map_prep, live_prep)
    to_bgr = lambda im: cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) if im.ndim == 2 else im.copy()  # noqa: E731
    top, bottom = to_bgr(map_img), to_bgr(live_img)
    i_map, i_live = est.info.get("match_idx", (np.zeros(0, int), np.zeros(0, int)))
    inliers = np.asarray(est.info.get("inliers", np.zeros(len(i_map), bool)), bool)
    # outliers first so that the inliers are drawn on top
    matches = sorted(zip(i_map, i_live, inliers, strict=False), key=lambda t: bool(t[2]))
    canvas, dy = _match_canvas(top, bottom, np.asarray(map_prep.xy, float), np.asarray(live_prep.xy, float), matches)
    shift = f"{est.shift:+.1f} px" if est.found else f"no estimate ({est.reason})"
    summary = f"{aligner.name}: {int(inliers.sum())} inliers of {len(i_map)} matches, shift {shift}"
    _label(canvas, "map: " + summary)
    _label(canvas[dy:], "live")
    return canvas, summary


def _scaled(img: np.ndarray, width: int | None) -> np.ndarray:
    import cv2

    if not width or img.shape[1] <= width:
        return img
    return cv2.resize(img, (width, int(round(img.shape[0] * width / img.shape[1]))), interpolation=cv2.INTER_AREA)


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)[:60] or "method"


@app.command("show")
def show_command(
    images: list[Path] = typer.Argument(..., help="One image (map overlay) or MAP LIVE (overlays and matches)."),
    method: str = typer.Option("sift+sky", "--method", "-m", help="A masked method spec, e.g. sift+sky, orb+selsearch:blur=5."),
    out: Path = typer.Option(Path("."), "--out", "-o", help="Folder for the PNGs (created)."),
    # min=0: a negative width reached cv2.resize as a negative size (a cv2.error traceback)
    width: int = typer.Option(0, min=0, help="Scale the PNGs down to this width (0: as is)."),
    color: bool = typer.Option(True, help="Draw on the colour image (the map itself uses what the method loads)."),
) -> None:
    """Write PNGs of an image with its heat map / sky mask, and of the matches kept and dropped.

    A method with a map modifier (``+sky``, ``+selsearch``) draws overlays and kept/dropped
    matches; any other feature method draws its matches for MAP LIVE.
    """
    import cv2

    from tralign.methods.features.aligner import FeatureAligner
    from tralign.methods.masked import MaskedAligner

    png_options = [cv2.IMWRITE_PNG_COMPRESSION, 9]
    aligner = make_method(method)
    if len(images) not in (1, 2):
        raise ConfigError("show takes one image, or a map image and a live image")
    if not isinstance(aligner, (MaskedAligner, FeatureAligner)):
        raise ConfigError(f"show needs a feature method (e.g. orb, sift+sky), not {method!r}")
    if not isinstance(aligner, MaskedAligner) and len(images) == 1:
        raise ConfigError(
            f"{method!r} has no map modifier (+sky, +selsearch) to overlay: give a map and a live image to draw its matches"
        )
    out.mkdir(parents=True, exist_ok=True)
    loaded = []
    for path in images:
        src = load_image(path, color=aligner.color)
        shown = load_image(path, color=True) if color else src
        loaded.append((path, src, shown))
    # Same-named images from two folders (season_00/0060.jpg, season_01/0060.jpg) get the
    # folder in their file name so that one does not overwrite the other.
    clash = len(images) == 2 and images[0].stem == images[1].stem
    stems = [f"{p.parent.name}-{p.stem}" if clash else p.stem for p in images]
    if len(stems) == 2 and stems[0] == stems[1]:
        # the folders share their name too (a/day/0.jpg, b/day/0.jpg): the live overlay
        # would overwrite the map's
        stems = [f"map-{stems[0]}", f"live-{stems[1]}"]
    if not isinstance(aligner, MaskedAligner):
        (_, map_src, _), (_, live_src, _) = loaded
        canvas, summary = feature_matches_figure(aligner, map_src, live_src)
        target = out / f"{stems[0]}-{stems[1]}-{_slug(aligner.name)}-matches.png"
        if not cv2.imwrite(str(target), _scaled(canvas, width), png_options):
            raise DataError("cannot write PNG", path=target)
        console.print(f"wrote {target}: {summary}", markup=False)
        return
    # Named by the whole spec, not the mask's kind: orb+sky then sift+sky (or +sky with other
    # options) into one folder overwrote each other's pictures
    mask_spec = _slug(aligner.name.split("+", 1)[1]) if "+" in aligner.name else aligner.kind
    for stem, (path, src, shown) in zip(stems, loaded, strict=False):
        heat = aligner.heat_map(src)
        target = out / f"{stem}-{mask_spec}.png"
        picture = _scaled(_label(overlay(shown, heat, aligner.kind), f"{aligner.kind}: {path.name}"), width)
        # cv2.imwrite says False, never raises (a folder of that name, a full disk): "wrote" would be untrue
        if not cv2.imwrite(str(target), picture, png_options):
            raise DataError("cannot write PNG", path=target)
        console.print(f"wrote {target}", markup=False)
    if len(loaded) == 2:
        (_, map_src, _), (_, live_src, _) = loaded
        canvas, summary = matches_figure(aligner, map_src, live_src)
        target = out / f"{stems[0]}-{stems[1]}-{_slug(aligner.name)}-matches.png"
        if not cv2.imwrite(str(target), _scaled(canvas, width), png_options):
            raise DataError("cannot write PNG", path=target)
        console.print(f"wrote {target}: {summary}", markup=False)
