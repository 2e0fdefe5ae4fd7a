"""One evaluated pair: the row the task graph writes and the run folder stores.

:class:`ResultRow`'s fields are the run folder's columns, in their order: the store declares
its Parquet schema from them (:data:`tralign.evaluation.store.COLUMNS`), so a column added
here is written and read everywhere, and one cannot be written that the store does not know.

Shifts follow tralign's sign convention: ``gt`` and ``estimate`` are ``x_live - x_map`` in
pixels of the images as given; ``abs_error = |estimate - gt|``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields
from typing import Any

from tralign.types import Estimate, Pair


def _measurement() -> Any:
    """A column that only a compared pair has."""
    return field(default=None, metadata={"measurement": True})


@dataclass(kw_only=True)
class ResultRow:
    """The outcome of one method on one pair.

    ``status``: ``ok`` (an estimate), ``no-estimate`` (the method found no answer, or raised:
    a failure of the method) or ``error`` (bad input: retried by the next run). The fields
    made with ``_measurement()`` (``estimate`` ... ``backend``) are what comparing the pair
    measured; a pair that was never compared (an image failed, the method raised) has none,
    and :meth:`record` leaves them out, so that they are missing values of the run folder
    (Arrow doubles of nulls), not Python ``None`` objects.
    """

    dataset: str
    method: str
    pair_id: str
    condition: str
    sequence: str
    position: int | None
    tags: str
    gt: float | None
    estimate: float | None = _measurement()
    abs_error: float | None = _measurement()
    status: str = ""
    reason: str | None = None
    matches: int | None = _measurement()
    inliers: int | None = _measurement()
    score: float | None = _measurement()
    confidence: float | None = _measurement()
    runtime_ms: float | None = _measurement()
    prepare_map_ms: float | None = _measurement()
    prepare_live_ms: float | None = _measurement()
    compare_ms: float | None = _measurement()
    backend: str | None = _measurement()
    map_path: str
    live_path: str
    finished_at: float = 0.0

    @classmethod
    def of(cls, dataset: str, method: str, pair: Pair) -> ResultRow:
        """The row of ``pair`` before it has an outcome: what the pair itself says."""
        return cls(
            dataset=dataset,
            method=method,
            pair_id=pair.id,
            condition=pair.condition,
            sequence=pair.sequence,
            position=pair.position,
            tags=";".join(pair.tags),
            gt=pair.gt_shift,
            map_path=str(pair.map_image.key),
            live_path=str(pair.live_image.key),
        )

    def failed(self, status: str, reason: str) -> ResultRow:
        """This row as a pair that was not compared (bad input, or a method that raised)."""
        self.status, self.reason, self.finished_at = status, reason, time.time()
        return self

    def measured(self, estimate: Estimate, prepare_map_ms: float, prepare_live_ms: float, compare_ms: float) -> ResultRow:
        """This row with ``estimate`` and its cost: ``runtime_ms`` is what one standalone
        alignment costs (both images prepared, then compared)."""
        self.estimate = estimate.shift
        if estimate.shift is not None and self.gt is not None:
            self.abs_error = abs(estimate.shift - self.gt)
        self.status = "ok" if estimate.found else "no-estimate"
        self.reason = estimate.reason
        self.matches, self.inliers = estimate.n_matches, estimate.n_inliers
        self.score, self.confidence = estimate.score, estimate.confidence
        self.runtime_ms = prepare_map_ms + prepare_live_ms + compare_ms
        self.prepare_map_ms, self.prepare_live_ms, self.compare_ms = prepare_map_ms, prepare_live_ms, compare_ms
        self.backend = str(estimate.info.get("backend", ""))
        self.finished_at = time.time()
        return self

    @property
    def compared(self) -> bool:
        """Whether the method compared the pair: :meth:`measured` always sets the cost."""
        return self.runtime_ms is not None

    def record(self) -> dict[str, Any]:
        """The row as the store writes it (column -> value); an unmeasured row has no measurements."""
        return {name: getattr(self, name) for name in (COLUMNS if self.compared else UNMEASURED)}


#: the run folder's columns, in order
COLUMNS = [f.name for f in fields(ResultRow)]
#: the columns of a pair that was never compared
UNMEASURED = [f.name for f in fields(ResultRow) if not f.metadata.get("measurement")]
#: columns of text: the store writes one that is missing in every row of a part as nulls, so parts merge
TEXT_COLUMNS = [f.name for f in fields(ResultRow) if str(f.type).startswith("str")]
