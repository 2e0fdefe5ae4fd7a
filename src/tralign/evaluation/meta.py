"""What a run folder's ``meta.json`` keeps, and when a new invocation belongs in the folder.

One run folder holds one experiment: per data set its loader and options (protocol,
reference...), per method its configuration, and one record per invocation (command,
versions, commit, host...). These are the rules on those records, without any file: the
store (:mod:`tralign.evaluation.store`) reads and writes them.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError

if TYPE_CHECKING:  # reading a run folder needs no loader
    from tralign.datasets import Dataset

PACKAGES = ("tralign", "numpy", "scipy", "pandas", "pyarrow", "opencv-contrib-python-headless", "mahotas", "torch", "onnxruntime")
#: options of a synthetic-condition run; another invocation may add conditions to a run folder
CONDITION_OPTIONS = ("conditions", "condition_seed", "condition_severity")


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return versions


def git_commit(where: Path | None = None) -> str | None:
    """The commit of the checkout holding tralign (or ``where``), ``-dirty`` when tracked files
    changed: untracked files (a user's ``mydata/``, run folders) do not change the code."""
    try:
        here = where or Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if out.returncode != 0:
            return None
        status = ["git", "status", "--porcelain", "--untracked-files=no"]
        dirty = subprocess.run(status, cwd=here, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def dataset_record(ds: Dataset, file_sums: dict[str, str] | None = None) -> dict[str, Any]:
    """What ``meta.json`` keeps of a data set: enough to tell whether a later run loads the same pairs.
    ``file_sums``: :meth:`Dataset.file_checksums`, when the caller already has it."""
    return {
        "root": str(ds.root),
        # what the report reopens: for a manifest the file, not its folder (``root``); absolute,
        # since a relative one is relative to where evaluate ran, not where the report runs
        "source": str(Path(ds.source or ds.root).absolute()),
        "loader": ds.loader,
        "options": json.loads(json.dumps(ds.options, default=str)),
        "pairs": len(ds),
        "sha256": ds.checksum(file_sums),
        "problems": recorded_problems(ds.problems),
    }


#: loader problems kept in ``meta.json`` per data set: a ground-truth file of a million bad
#: lines made a 100 MB meta.json, read and rewritten by every later command on the folder
MAX_RECORDED_PROBLEMS = 1000


def recorded_problems(problems: list[Any]) -> list[str]:
    """The first :data:`MAX_RECORDED_PROBLEMS` problems as text, then how many more there were."""
    kept = [str(p) for p in problems[:MAX_RECORDED_PROBLEMS]]
    if len(problems) > MAX_RECORDED_PROBLEMS:
        kept.append(f"... and {len(problems) - MAX_RECORDED_PROBLEMS} more (`tralign validate --max-lines N` lists them)")
    return kept


def invocation_record(command: str | None, threads: int, jobs: int) -> dict[str, Any]:
    return {
        "command": command or " ".join(sys.argv),
        "started": datetime.now(UTC).isoformat(timespec="seconds"),
        "pid": os.getpid(),
        "git_commit": git_commit(),
        "versions": package_versions(),
        "threads": threads,
        "jobs": jobs,
        "host": platform.node(),
    }


def with_invocation(
    meta: dict[str, Any],
    run_dir: Path,
    datasets: dict[str, dict[str, Any]],
    methods: dict[str, dict[str, Any]],
    invocation: dict[str, Any],
) -> dict[str, Any]:
    """``meta`` (changed in place and returned) with this invocation recorded, after checking
    that it belongs to the experiment in the folder (a ConfigError naming ``run_dir`` if not).

    ``datasets`` maps a data-set name to its record (:func:`dataset_record`), ``methods`` a
    spec to its configuration.
    """
    for name, record in datasets.items():
        _check_same_dataset(run_dir, name, meta.get("datasets", {}).get(name), record)
    for spec, config in methods.items():
        stored = meta.get("methods", {}).get(spec)
        if stored is not None and stored != config:
            raise ConfigError(
                f"method {spec!r} has a different configuration than the results already in {run_dir} "
                "(the code or its defaults changed); use a new --out folder"
            )
    meta.setdefault("created", invocation.get("started"))
    meta.setdefault("methods", {}).update(methods)
    stored_sets = meta.setdefault("datasets", {})
    for name, record in datasets.items():
        stored_sets[name] = _merged_dataset(stored_sets.get(name), record)
    invocation = {
        **invocation,
        "datasets": {n: {"pairs": r.get("pairs"), "sha256": r.get("sha256")} for n, r in datasets.items()},
        "methods": sorted(methods),
    }
    meta.setdefault("invocations", []).append(invocation)
    return meta


def folder_methods(meta: dict[str, Any]) -> list[str]:
    """The methods of every invocation in the folder, in the order they first came."""
    methods: list[str] = []
    for invocation in meta.get("invocations", []):
        methods += [m for m in invocation.get("experiment", {}).get("methods", invocation.get("methods", [])) if m not in methods]
    return methods


def folder_experiment(meta: dict[str, Any], current: dict[str, Any]) -> dict[str, Any]:
    """The experiment (plain form) that re-creates every pair of the folder: ``current`` with the
    data sets, methods and synthetic conditions of every invocation recorded in ``meta``.

    An invocation that added a data set or ``--condition night`` to a folder must not make its
    ``experiment.yaml`` forget what the earlier ones ran. Where invocations cut the pairs
    differently (``--limit``/``--sample``), the larger limit is kept, or none: a superset of the
    folder's pairs, never a subset of them."""
    experiments = [inv["experiment"] for inv in meta.get("invocations", []) if isinstance(inv.get("experiment"), dict)]
    if not experiments or experiments[-1] != current:
        experiments.append(current)
    merged = dict(current)
    datasets: dict[str, dict[str, Any]] = {}
    for experiment in experiments:
        for spec in experiment.get("datasets", []):
            # one folder spelled `mydata` once and `./mydata` later is one data set
            key = json.dumps({**spec, "path": os.path.abspath(str(spec.get("path")))}, sort_keys=True, default=str)
            datasets.setdefault(key, spec)
    merged["datasets"] = list(datasets.values())
    merged["methods"] = folder_methods(meta) + [m for m in current.get("methods", []) if m not in folder_methods(meta)]
    if not any("severities" in e for e in experiments):  # a robustness grid names its conditions itself
        conditions: list[str] = []
        for experiment in experiments:
            # an invocation without conditions evaluated the clean pairs
            for name in experiment.get("conditions") or ["clean"]:
                name = "clean" if name == "none" else name
                if name not in conditions:
                    conditions.append(name)
        merged.pop("conditions", None)
        if conditions != ["clean"]:
            merged["conditions"] = conditions
            rendered = [e for e in experiments if any(c not in ("clean", "none") for c in e.get("conditions") or [])]
            for key in ("severity", "condition_seed"):  # the folder refuses a second seed or severity
                merged.pop(key, None)
                if key in rendered[-1]:
                    merged[key] = rendered[-1][key]
    cuts = {(e.get("limit"), e.get("sample"), e.get("seed", 0) if e.get("sample") else None) for e in experiments}
    for key in ("limit", "sample", "seed"):
        merged.pop(key, None)
    if all(limit is not None for limit, _, _ in cuts):
        merged["limit"] = max(limit for limit, _, _ in cuts)
    elif len(cuts) == 1 and next(iter(cuts))[1] is not None:
        _, merged["sample"], seed = next(iter(cuts))
        if seed:
            merged["seed"] = seed
    return merged


def _merged_dataset(previous: dict[str, Any] | None, record: dict[str, Any]) -> dict[str, Any]:
    merged = dict(record)
    if previous is not None and "conditions" in {**previous.get("options", {}), **record["options"]}:
        # an invocation without --condition evaluated the clean pairs
        conditions = set(previous.get("options", {}).get("conditions", ["clean"])) | set(
            record["options"].get("conditions", ["clean"])
        )
        merged["options"] = {**previous["options"], **record["options"], "conditions": sorted(conditions)}
    return merged


def _identity(record: dict[str, Any]) -> dict[str, Any]:
    """What makes two loads of a data set the same pairs: its loader and options
    (protocol, reference, ...). Condition options are compared only when both runs name them."""
    return {
        "loader": record.get("loader"),
        "options": {k: v for k, v in record.get("options", {}).items() if k not in CONDITION_OPTIONS},
    }


def _check_same_dataset(run_dir: Path, name: str, stored: dict[str, Any] | None, new: dict[str, Any]) -> None:
    if stored is None:
        return
    old_id, new_id = _identity(stored), _identity(new)
    for key in ("condition_seed", "condition_severity"):
        a, b = stored.get("options", {}).get(key), new.get("options", {}).get(key)
        if a is not None and b is not None and a != b:
            old_id["options"][key], new_id["options"][key] = a, b
    if old_id != new_id:
        raise ConfigError(
            f"data set {name!r} is already in run folder {run_dir} as {_describe(old_id)}; this command asks for "
            f"{_describe(new_id)}. One run folder holds one experiment: use the same options or a new --out folder"
        )


def _describe(identity: dict[str, Any]) -> str:
    options = ", ".join(f"{k}={v}" for k, v in sorted(identity["options"].items())) or "default options"
    return f"loader {identity['loader']} ({options})"
