"""The aligner interface every method implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any

from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np


#: the reason of the "no estimate" of a method that measured nothing on an image of a single grey level
FEATURELESS = "featureless image (a single grey level): no shift to measure"


def featureless(img: np.ndarray) -> bool:
    """Whether ``img`` has a single grey level (a lens cap, a blank or saturated frame): a correlation of such an
    image has no peak, and its arg-max (an end of the search range, or 0) is no answer."""
    return bool(img.size == 0 or img.min() == img.max())


class Aligner(ABC):
    """Estimates the horizontal shift between a map image and a live image.

    ``align(map_img, live_img)`` returns an :class:`~tralign.types.Estimate` whose
    ``shift`` is ``x_live - x_map`` in pixels of the images as given: a scene point at
    column ``x`` in the map image is at column ``x + shift`` in the live image. It is
    ``None`` ("no estimate") when the method finds no answer.

    The work is split in two so that an evaluation computes each image's part once and
    reuses it for every pair that contains the image: ``prepare`` does the per-image work
    (features, embeddings...) and ``compare`` the per-pair work.
    """

    name: str = ""
    #: load images in colour (BGR) rather than grayscale
    color: bool = False

    @abstractmethod
    def config(self) -> dict[str, Any]:
        """Every parameter that changes the results, for run metadata and cache keys."""

    @abstractmethod
    def prepare(self, img: np.ndarray) -> Any:
        """Per-image work, independent of the other image of the pair."""

    @abstractmethod
    def compare(self, map_prepared: Any, live_prepared: Any) -> Estimate:
        """Per-pair work on two prepared images."""

    def align(self, map_img: np.ndarray, live_img: np.ndarray) -> Estimate:
        return self.compare(self.prepare(map_img), self.prepare(live_img))

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"
