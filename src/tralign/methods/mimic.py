"""Tone matching: the modifier ``+mimic`` for any aligner (``grief-star-brief+mimic``,
``snn-xfeat+mimic:floor=0.004``; inside a fusion ``fuse:members=grief-star-brief&mimic|...``).

A degraded live image has lost what its tone curve took away: under glare 40-60 % of it is clipped
to white and the rest is squeezed towards it; in fog the shadows are lifted; at dusk the channels
are tinted and the contrast falls. The map image still has all of it, so the two images disagree
about *where* there is anything to detect and describe: the map spends its keypoints on regions
that are white in the live image, and a binary descriptor compares pixels that are all equal in
one image and random in the other. The remedy, in the spirit of ``+reblur`` (blur the sharper image
to match), is to give the map the live image's tone curve: **histogram specification** of the map
onto the live image, channel by channel. Under a global monotonic change of tone (a gain with
clipping, a gamma, a tint, a lift) this reproduces the live image's tones on the map's scene:
the map's brightest ``p`` (``p`` the live image's clipped share) become white, the same scene
regions that clipped in the live image, and the clip contours, which are most of what a glared
image still has (docs/glare.md), appear in both.

It does not model what is not a function of the scene's brightness: the torch beam of the
synthetic night (a spatial fall-off) or noise. That is measured, not assumed (docs/night.md).

``+mimic`` does, pair by pair:

1. **the gate**: nothing is done unless the live image passes ``+deglare``'s glare test
   (``tralign.methods.glare.passes_gate``, docs/glare.md, fixed there before this modifier
   existed): at least ``clipped`` (1 %) of its grey pixels at ``sat`` (250) or above, a tone range
   was lost, **and** a floor (1st percentile in linear light) of at least ``floor`` (0.005), no
   black left: a veil. The clipped test alone opens on clean Stromovka winter images (snow and sky
   at white), whose tones differ from the summer map's because the scene does, and re-toning them
   loses pairs (docs/glare.md, "+mimic"); the floor shuts it on every clean and night image of both
   sets but a handful of Michigan's. ``floor=0`` leaves the clipped test alone, ``floor=0,clipped=0``
   opens the gate on every pair. A shut gate makes ``compare`` the wrapped aligner's own on the
   images as given, bit for bit;
2. **the tone curve**: each channel of the map (the grey image for a grey aligner) is mapped
   through ``T(m) = min{l : F_live(l) >= (F_map(m - 1) + F_map(m)) / 2}``, ``F`` the cumulative
   histograms: every map level goes to the live level at its mid-rank, so a tone the live image
   holds over a share ``q`` of its pixels is given to the same share of the map (exactly, up to
   ties of one map level), and clipping is reproduced, not blurred into 254s;
3. the re-toned map is prepared again by the wrapped aligner and compared with the live image.

Only the map's pixel values change, never their positions, so the shift keeps tralign's
convention: ``x_live - x_map`` in pixels of the images as given. ``Estimate.info["mimic"]`` says
whether the map was re-toned and the live image's share of pixels at ``sat`` or above.

**Per pair, not per image**, as ``+reblur``: ``prepare`` keeps only what is the image's own (the
wrapped aligner's preparation of the image as given, the image, its clipped share), and the re-toned
map is prepared inside ``compare`` for that pair alone; its cost is one more ``prepare`` of the
wrapped aligner per pair when the gate opens.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.methods.glare import glare_floor
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np


def _check(img: np.ndarray) -> None:
    import numpy as np

    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ConfigError(f"+mimic takes uint8 grayscale or BGR images, not {img.dtype} with shape {img.shape}")


def histograms(img: np.ndarray) -> np.ndarray:
    """The 256-bin histogram of each channel, shape ``(channels, 256)`` (one row for a grey image), int64."""
    import cv2
    import numpy as np

    _check(img)
    channels = 1 if img.ndim == 2 else img.shape[2]
    rows = [cv2.calcHist([img], [c], None, [256], [0, 256])[:, 0] for c in range(channels)]
    return np.rint(np.stack(rows)).astype(np.int64)


def tone_table(source_hist: np.ndarray, target_hist: np.ndarray) -> np.ndarray:
    """The uint8 table that gives an image with histogram ``source_hist`` the tones of ``target_hist`` (256 bins each):
    level ``m`` goes to the smallest target level whose cumulative share reaches ``m``'s mid-rank share. Monotonic."""
    import numpy as np

    src = source_hist.astype(np.float64)
    tgt = np.cumsum(target_hist.astype(np.float64))
    if src.sum() <= 0 or tgt[-1] <= 0:
        raise ConfigError("+mimic: an image without pixels has no tones to match")
    cdf = np.cumsum(src) / src.sum()
    mid = cdf - src / src.sum() / 2
    table = np.searchsorted(tgt / tgt[-1], mid, side="left")
    return np.clip(table, 0, 255).astype(np.uint8)


def retone(img: np.ndarray, target_hist: np.ndarray) -> np.ndarray:
    """``img`` (uint8, grey or BGR) with each channel's histogram specified onto ``target_hist``'s row of the same
    channel (``histograms`` of the target image; a grey target for a colour image is used for every channel)."""
    import numpy as np

    own = histograms(img)
    if target_hist.shape[0] not in (1, own.shape[0]):
        raise ConfigError(f"+mimic: {own.shape[0]}-channel image, {target_hist.shape[0]}-channel target")
    if img.ndim == 2:
        return tone_table(own[0], target_hist[0])[img]
    out = np.empty_like(img)
    for c in range(img.shape[2]):
        out[..., c] = tone_table(own[c], target_hist[min(c, target_hist.shape[0] - 1)])[img[..., c]]
    return out


def clipped_share(img: np.ndarray, sat: int = 250) -> float:
    """The share of the image's grey pixels at ``sat`` or above."""
    import numpy as np

    gray = to_gray(img)
    return float(np.count_nonzero(gray >= sat)) / max(1, gray.size)


CLIPPED, FLOOR, SAT = 0.01, 0.005, 250  # the default gate: +deglare's glare test (docs/glare.md)


def glared(gray: np.ndarray, clipped: float = CLIPPED, floor: float = FLOOR, sat: int = SAT, share: float | None = None) -> bool:
    """The gate: at least ``clipped`` of the grey image's pixels at ``sat`` or above and, unless ``floor`` is 0, a floor
    (``tralign.methods.glare.glare_floor``) of at least ``floor``. ``share``: the clipped share, when known."""
    if (clipped_share(gray, sat) if share is None else share) < clipped:
        return False
    return floor <= 0 or glare_floor(gray, float(sat)) >= floor  # the clipped half of +deglare's test is done above


def retoned_like(map_img: np.ndarray, live_img: np.ndarray) -> np.ndarray:
    """The map image with the live image's tones (each channel's histogram specified onto the live image's)."""
    return retone(map_img, histograms(live_img))


@dataclass
class MimicPrepared:
    """One image's part: the wrapped aligner's preparation of it as given, the image, its grey copy and its clipped
    share. Nothing here depends on the other image of a pair; the floor and the histograms are computed in ``compare``,
    only for a pair whose live image has clipped enough (most images never need them)."""

    inner: Any
    image: np.ndarray
    gray: np.ndarray
    clipped: float


class MimicAligner(Aligner):
    """Any aligner whose map image is given the live image's tone curve before the pair is compared (module docstring)."""

    def __init__(self, inner: Aligner, clipped: float = CLIPPED, floor: float = FLOOR, sat: int = SAT) -> None:
        if not 0.0 <= clipped <= 1.0 or not 0.0 <= floor <= 1.0 or not 0 < sat <= 255:
            raise ConfigError(
                f"+mimic: clipped and floor are in [0, 1], sat a grey level in (0, 255]; not {clipped}, {floor}, {sat}"
            )
        self.inner = inner
        self.clipped, self.floor = float(clipped), float(floor)
        self.sat = int(sat)
        self.color = inner.color
        self.name = f"{inner.name}+mimic"

    def config(self) -> dict[str, Any]:
        return {
            "class": "MimicAligner",
            "inner": self.inner.config(),
            "clipped": self.clipped,
            "floor": self.floor,
            "sat": self.sat,
        }

    def prepare(self, img: np.ndarray) -> MimicPrepared:
        _check(img)
        gray = to_gray(img)
        return MimicPrepared(self.inner.prepare(img), img, gray, clipped_share(gray, self.sat))

    def opens(self, live_prep: MimicPrepared) -> bool:
        """Whether the map is re-toned for this live image: at least ``clipped`` of its grey pixels at ``sat`` or above
        and, unless ``floor`` is 0, a floor of at least ``floor`` (module docstring)."""
        return glared(live_prep.gray, self.clipped, self.floor, self.sat, share=live_prep.clipped)

    def compare(self, map_prep: MimicPrepared, live_prep: MimicPrepared) -> Estimate:
        opened = self.opens(live_prep)
        a = map_prep.inner
        if opened:
            a = self.inner.prepare(retoned_like(map_prep.image, live_prep.image))
        est = self.inner.compare(a, live_prep.inner)
        est.info["mimic"] = {"retoned": opened, "live_clipped": round(live_prep.clipped, 4)}
        return est


def mimic_modifier(aligner: Aligner, clipped: float = CLIPPED, floor: float = FLOOR, sat: int = SAT) -> MimicAligner:
    """The map image given the live image's tone curve (histogram specification per channel), when the live image is
    glared: at least ``clipped`` of its grey pixels at ``sat`` or above and a floor of at least ``floor``."""
    return MimicAligner(aligner, clipped=clipped, floor=floor, sat=sat)


MODIFIERS.register("mimic", mimic_modifier)
