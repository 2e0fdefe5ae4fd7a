"""Data-set loaders. Each module of this package registers ``(detect, load)`` in :data:`LOADERS`
(imported on the registry's first use).

Ground truth everywhere is ``x_live - x_map`` in pixels (see ``tralign.types``).
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from tralign.datasets.base import Dataset, leave_out_unencodable, with_image_bits
from tralign.errors import ConfigError, DataError
from tralign.registry import Registry

#: Layout name -> ``(detect(path) -> bool, load(path, **options) -> Dataset)``; other packages add
#: theirs under the entry-point group ``tralign.loaders``.
LOADERS: Registry[Any] = Registry("data-set loader", builtins="tralign.datasets", plugins="tralign.loaders")


def detect_loader(path: Path) -> str:
    from tralign.datasets.manifest import FOLDER_MANIFESTS

    # a pairs.csv the user wrote says which pairs they mean: it wins over the layout its images
    # may also have (BearNav maps, a Consolidated or GRIEF folder), which was read instead
    if path.is_dir() and "manifest" in LOADERS and any((path / name).is_file() for name in FOLDER_MANIFESTS):
        return "manifest"
    for name in LOADERS.names():
        detect, _ = LOADERS.get(name)
        if detect(path):
            return name
    raise DataError("cannot tell the data-set layout; name it with --loader (" + ", ".join(LOADERS.names()) + ")", path=path)


def open_dataset(path: str | Path, loader: str | None = None, image_bits: int = 16, **options: Any) -> Dataset:
    """Load a data set, detecting its layout unless ``loader`` is named.

    Options a loader does not take (e.g. ``protocol`` for a manifest) are ignored, so one
    command line can name several data sets of different layouts. ``image_bits``: the significant
    bits of its 16-bit image files, for every layout (:func:`~tralign.datasets.base.with_image_bits`).
    """
    from tralign.datasets.public import path_problem

    path = Path(path)
    problem = path_problem(path)
    if problem is not None:
        raise DataError(problem, path=path)
    name = loader or detect_loader(path)
    _, load = LOADERS.get(name)
    accepted = inspect.signature(load).parameters
    kwargs = {k: v for k, v in options.items() if k in accepted and v is not None}
    dataset = load(path, **kwargs)
    if not isinstance(dataset, Dataset):
        raise ConfigError(f"loader {name!r} returned {type(dataset).__name__}, not Dataset")
    if dataset.source is None:
        dataset.source = path
    return with_image_bits(leave_out_unencodable(dataset, dataset.source), image_bits)


def sample_path() -> Path:
    """The small real sample shipped inside the package (Stromovka summer/winter pairs)."""
    return Path(__file__).parent / "sample" / "stromovka"


__all__ = ["LOADERS", "Dataset", "detect_loader", "open_dataset", "sample_path"]
