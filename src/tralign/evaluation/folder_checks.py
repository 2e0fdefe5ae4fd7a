"""Checks of what a run folder holds and where it may be, so that every reader refuses the
same things with the same message naming the file: a result part that is not tralign's (its
key columns, each column's kind), a ``meta.json`` of another shape, and a run folder that is
no folder (an empty name, the root of the file system)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tralign.errors import ConfigError, TralignError
from tralign.evaluation.rows import COLUMNS, TEXT_COLUMNS

#: what tells a run folder's rows apart
KEY = ["dataset", "method", "pair_id"]


def check_run_folder(path: str | Path) -> Path:
    """``path`` as a run folder, or a ConfigError: an empty name (which would put a run's files
    in the current folder) or the root of a file system is refused."""
    if not str(path).strip():
        raise ConfigError("the run folder (--out) is empty: name a folder")
    resolved = Path(path).expanduser().resolve()
    if resolved == Path(resolved.anchor):
        raise ConfigError(f"{path}: is the root of the file system, not a run folder; name a folder under it")
    return Path(path)


#: shifts in px: missing (NaN) or finite, never infinite
FINITE_COLUMNS = ("gt", "estimate", "abs_error")
#: columns every result part has: without them its rows cannot be told apart or ordered
REQUIRED_COLUMNS = (*KEY, "status", "finished_at")


def check_part_columns(frame: pd.DataFrame, part: Path, required: Sequence[str] = REQUIRED_COLUMNS) -> None:
    """A TralignError naming ``part`` unless it has tralign's key columns and each of its
    columns the type tralign writes (text or numbers): a foreign Parquet file in ``results/``
    is refused by every reader, never skipped by one and refused by another."""
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise TralignError(f"{part}: unreadable result part (not tralign's: no column {missing[0]!r}); move it away and re-run")
    for column in frame.columns:
        if column in TEXT_COLUMNS:
            ok = pd.api.types.infer_dtype(frame[column], skipna=True) in ("string", "empty")
        elif column in COLUMNS:
            ok = pd.api.types.is_numeric_dtype(frame[column]) or bool(frame[column].isna().all())
            if ok and column in FINITE_COLUMNS and pd.api.types.is_float_dtype(frame[column]):
                ok = not bool(np.isinf(frame[column].to_numpy()).any())  # tralign never stores an infinite shift
        else:
            continue  # a column a later tralign may add
        if not ok:
            raise TralignError(
                f"{part}: unreadable result part (column {column!r} holds {frame[column].dtype} values of the wrong kind); "
                "move it away and re-run"
            )


def check_meta_shape(meta: Any, path: Path) -> None:
    """A TralignError naming ``path`` unless ``meta`` has the shape tralign writes (a mapping
    with mappings ``datasets`` and ``methods`` and a list ``invocations`` of mappings), down to
    the entries its readers walk: each method's configuration a mapping (or null), each data set's
    ``options`` a mapping and ``problems`` a list, each invocation's ``methods`` a list and its
    ``versions`` and ``experiment`` mappings (the experiment's ``datasets`` a list of mappings).
    A list or a string in one of those was an AttributeError or TypeError traceback in
    ``report`` or in the next ``evaluate`` into the folder."""
    from tralign.files import json_kind

    problem = None
    if not isinstance(meta, dict):
        problem = f"is {json_kind(meta)}, not a JSON object"
    else:
        for key, kind in (("datasets", dict), ("methods", dict), ("invocations", list)):
            value = meta.get(key, kind())
            items = value.values() if isinstance(value, dict) else value
            # a method recorded as null is read as one without a configuration, which every reader allows
            if not isinstance(value, kind) or not all(isinstance(v, dict) or (key == "methods" and v is None) for v in items):
                problem = f"has a malformed {key!r} entry"
                break
        else:
            problem = _entry_problem(meta)
    if problem:
        raise TralignError(f"{path}: run metadata {problem}; repair or move it away")


def _entry_problem(meta: dict[str, Any]) -> str | None:
    """What is malformed inside the data set records and invocations of a ``meta.json`` of the
    right outline, in words; None when nothing is."""
    from tralign.files import json_kind

    def wrong(record: dict[str, Any], key: str, kind: type) -> bool:
        return key in record and not isinstance(record[key], kind)

    for name, record in meta.get("datasets", {}).items():
        for key, kind, what in (("options", dict, "an object"), ("problems", list, "a list")):
            if wrong(record, key, kind):
                return f"has {key} for data set {name!r} that are {json_kind(record[key])}, not {what}"
    for number, invocation in enumerate(meta.get("invocations", []), 1):
        for key, kind, what in (("methods", list, "a list"), ("versions", dict, "an object"), ("experiment", dict, "an object")):
            if wrong(invocation, key, kind):
                return f"has an invocation (number {number}) whose {key!r} is {json_kind(invocation[key])}, not {what}"
        experiment = invocation.get("experiment", {})
        for key in ("datasets", "methods"):
            if wrong(experiment, key, list) or (
                key == "datasets" and not all(isinstance(spec, dict) for spec in experiment.get(key, []))
            ):
                return f"has an invocation (number {number}) whose experiment has malformed {key!r}"
    return None
