"""A cheap whole-image similarity for choosing which experiences of a place to align with (issue 22).

``multi:inner=SPEC,select=M`` (VT&R3-style, Paton et al. IROS 2016) aligns the live image only
with the taught view and the ``M`` experiences most similar to it. The similarity is the best
normalised cross-correlation over horizontal shifts of small blurred grey thumbnails:

* :func:`thumbnail`: grey, area-resized to :data:`THUMB_WIDTH` px wide (height in proportion),
  Gaussian blur (sigma 1 thumbnail px), zero mean and unit variance;
* :func:`similarity`: for every shift ``s`` of at most :data:`MAX_SHIFT_FRACTION` of the width, the
  Pearson correlation of the overlapping columns; the best of them (in ``[-1, 1]``).

Both are deterministic (no randomness, fixed sizes), and :func:`rank` breaks ties by the
views' order. The shift search makes the score insensitive to the heading error that the inner
method is there to measure; the blur and the small size make it a judge of appearance
(lighting, season), not of detail. A few milliseconds per view.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

THUMB_WIDTH = 64
MAX_SHIFT_FRACTION = 0.25
#: how ``select`` ranks experiences: the similarity to the live image, or (a control) the most recent
SELECT_BY = ("similarity", "recent")


def thumbnail(img: np.ndarray) -> np.ndarray:
    """``img`` (grey or BGR, any size) as a standardised ``THUMB_WIDTH``-wide float32 thumbnail."""
    import cv2
    import numpy as np

    grey = img if img.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_BGR2GRAY)
    grey = np.asarray(grey, dtype=np.float32)
    h, w = grey.shape
    height = max(2, round(h * THUMB_WIDTH / max(w, 1)))
    # area averaging is the anti-aliasing; the blur on the thumbnail (cheap: 64 px wide) smooths
    # what is left of texture, so appearance (light, season) decides and not detail
    small = cv2.resize(grey, (THUMB_WIDTH, height), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigmaX=1.0).astype(np.float64)
    small -= small.mean()
    std = small.std()
    return (small / std if std > 0 else small).astype(np.float32)


def similarity(a: np.ndarray, b: np.ndarray) -> float:
    """The best Pearson correlation of thumbnails ``a`` and ``b`` over horizontal shifts of at most
    ``MAX_SHIFT_FRACTION`` of the width (``b`` moved by ``s`` columns); symmetric in ``a`` and ``b``."""
    import numpy as np

    if a.shape != b.shape:
        raise ValueError(f"thumbnails of different shapes {a.shape} and {b.shape}")
    w = a.shape[1]
    best = -1.0
    limit = int(w * MAX_SHIFT_FRACTION)
    for s in range(-limit, limit + 1):
        x = a[:, max(0, s) : w + min(0, s)].astype(np.float64).ravel()
        y = b[:, max(0, -s) : w + min(0, -s)].astype(np.float64).ravel()
        x = x - x.mean()
        y = y - y.mean()
        norm = float(np.sqrt((x * x).sum() * (y * y).sum()))
        if norm > 0:
            best = max(best, float((x * y).sum()) / norm)
    return best


def rank(live: np.ndarray, views: list[np.ndarray], keep: int) -> list[int]:
    """Indices of the ``keep`` views most similar to ``live``, in the views' own order (ties: the earlier view)."""
    scores = [similarity(live, v) for v in views]
    order = sorted(range(len(views)), key=lambda i: (-scores[i], i))
    return sorted(order[: max(int(keep), 0)])


def choose(kinds: list[str], thumbs: list[Any], live_thumb: Any, keep: int | None, by: str = "similarity") -> list[int]:
    """Indices of the views to align with, in their order: all of them when ``keep`` is None; else
    every view that is not an ``experience`` (the taught view, neighbours) and the ``keep``
    experiences whose thumbnails are most similar to ``live_thumb`` (:func:`rank`), or with
    ``by="recent"`` the last ``keep`` experiences (views in time order; ``thumbs`` unused)."""
    experiences = [i for i, kind in enumerate(kinds) if kind == "experience"]
    if keep is None or len(experiences) <= keep:
        return list(range(len(kinds)))
    if by == "recent":
        chosen = set(experiences[len(experiences) - keep :])
    else:
        chosen = {experiences[i] for i in rank(live_thumb, [thumbs[i] for i in experiences], keep)}
    return [i for i, kind in enumerate(kinds) if kind != "experience" or i in chosen]


def check_select(select: Any, by: str = "similarity") -> tuple[int | None, str]:
    """``multi``'s ``select`` as a whole number >= 0 (None: every view) and a valid ``select_by``."""
    if by not in SELECT_BY:
        raise ConfigError(f"multi: select_by must be one of {', '.join(SELECT_BY)}, not {by!r}")
    if select is None:
        return None, by
    if not isinstance(select, bool) and isinstance(select, (int, float, str)):
        try:
            value = float(select)
        except ValueError:
            value = -1.0
        if value >= 0 and value == int(value):
            return int(value), by
    raise ConfigError(f"multi: select must be a whole number >= 0 (experiences kept besides the taught view), not {select!r}")


__all__ = ["MAX_SHIFT_FRACTION", "SELECT_BY", "THUMB_WIDTH", "check_select", "choose", "rank", "similarity", "thumbnail"]
