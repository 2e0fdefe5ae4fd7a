"""A run folder: per-pair results as Parquet parts plus a metadata file.

Results are appended as small Parquet files written atomically (temporary name, then
``os.replace``), so a crash or ``kill`` loses at most the rows since the last flush and
never leaves a half-written file. Reading merges all parts and keeps the newest row per
``(dataset, method, pair_id)``, which is how a re-run that retries failed inputs wins.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import uuid
from pathlib import Path
from typing import Any

import pandas as pd

from tralign.errors import TralignError

KEY = ["dataset", "method", "pair_id"]
#: statuses of a finished pair; "error" (bad input) is retried by the next run
FINISHED = ("ok", "no-estimate")

COLUMNS = [
    "dataset", "method", "pair_id", "condition", "sequence", "position", "tags", "gt", "estimate",
    "abs_error", "status", "reason", "matches", "inliers", "score", "confidence", "runtime_ms", "prepare_map_ms",
    "prepare_live_ms", "compare_ms", "backend", "map_path", "live_path", "finished_at",
]


class RunStore:
    def __init__(self, run_dir: str | Path):
        self.dir = Path(run_dir)
        self.parts_dir = self.dir / "results"
        self.meta_path = self.dir / "meta.json"

    def exists(self) -> bool:
        return self.meta_path.is_file() or self.parts_dir.is_dir()

    # --- metadata ---
    def read_meta(self) -> dict[str, Any]:
        if not self.meta_path.is_file():
            return {}
        try:
            meta = json.loads(self.meta_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise TralignError(f"{self.meta_path}: unreadable run metadata ({err}); repair or move it away") from None
        if not isinstance(meta, dict):
            raise TralignError(f"{self.meta_path}: run metadata is not a JSON object; repair or move it away")
        return meta

    def write_meta(self, meta: dict[str, Any]) -> None:
        if self.dir.exists() and not self.dir.is_dir():
            raise TralignError(f"{self.dir}: is a file, not a run folder")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:  # e.g. --out names an existing file
            raise TralignError(f"{self.dir}: cannot use as a run folder ({err.strerror or err})") from None
        _atomic_write_bytes(self.meta_path, json.dumps(meta, indent=2, default=str).encode())

    # --- results ---
    def append(self, rows: list[dict[str, Any]]) -> None:
        if not rows:
            return
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        frame = pd.DataFrame(rows, columns=COLUMNS)
        name = f"part-{time.time_ns()}-{os.getpid()}-{uuid.uuid4().hex[:6]}.parquet"
        _write_parquet(frame, self.parts_dir / name)

    def check_writable(self) -> None:
        """Raise a TralignError naming the folder unless a result part can be written there."""
        try:
            self.parts_dir.mkdir(parents=True, exist_ok=True)
            probe = self.parts_dir / f".probe-{os.getpid()}-{uuid.uuid4().hex[:6]}.tmp"
            probe.write_bytes(b"tralign")
            probe.unlink()
        except OSError as err:
            raise TralignError(f"{self.parts_dir}: cannot write results here ({err.strerror or err})") from None

    def read(self) -> pd.DataFrame:
        parts = sorted(self.parts_dir.glob("part-*.parquet")) if self.parts_dir.is_dir() else []
        if not parts:
            return pd.DataFrame(columns=COLUMNS)
        frames = []
        for part in parts:
            try:
                frames.append(pd.read_parquet(part))
            except Exception as err:  # a foreign or damaged file must not hide the rest
                raise TralignError(f"{part}: unreadable result part ({err}); move it away and re-run") from None
        frame = pd.concat(frames, ignore_index=True)
        frame = frame.sort_values("finished_at", kind="stable").drop_duplicates(KEY, keep="last")
        return frame.reset_index(drop=True)

    def finished_keys(self) -> set[tuple[str, str, str]]:
        frame = self.read()
        done = frame[frame["status"].isin(FINISHED)]
        return set(zip(done["dataset"], done["method"], done["pair_id"]))

    def compact(self) -> None:
        """Merge all parts into one (atomically), e.g. at the end of a run."""
        parts = sorted(self.parts_dir.glob("part-*.parquet")) if self.parts_dir.is_dir() else []
        if len(parts) <= 1:
            return
        frame = self.read()
        name = f"part-{time.time_ns()}-{os.getpid()}-merged.parquet"
        _write_parquet(frame, self.parts_dir / name)
        for part in parts:
            part.unlink(missing_ok=True)


def _write_parquet(frame: pd.DataFrame, path: Path) -> None:
    """Write atomically; on failure (disk full, read-only) remove the partial file and say where."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        frame.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    except OSError as err:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise TralignError(f"{path.parent}: cannot write results ({err.strerror or err}); {len(frame)} rows not saved") from None


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as err:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise TralignError(f"{path}: cannot write ({err.strerror or err})") from None
