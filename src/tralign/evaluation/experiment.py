"""An experiment as a file: which data sets (loader, protocol...), which methods, which
conditions and where the run folder goes. ``tralign evaluate --config FILE`` and the flags
of ``tralign evaluate`` build the same :class:`Experiment`; the one that ran is stored with
its invocation in the run folder's ``meta.json``.

.. code-block:: yaml

    out: runs/n500-stromovka
    datasets:
      - path: ${TRALIGN_DATA}/stromovka     # $TRALIGN_DATA defaults to ../shared/data
        protocol: reference                 # loader options: loader, protocol, reference, include_uncertain, name,
                                            # image_bits (12: 16-bit files of a 12-bit camera)
    methods: [sift, star-brief, ncc]
    conditions: [clean, night]              # optional, as --condition
    limit: 20                               # optional: the first 20 pairs of each data set

``severities: [0.3, 0.6, 0.9]`` makes it a robustness grid (:mod:`tralign.evaluation.robustness`):
every condition named (default: all, and clean) at every severity.

Relative paths are relative to the current folder, as on the command line.
"""

from __future__ import annotations

import difflib
import math
import os
import random
import re
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from tralign.datasets import Dataset, open_dataset
from tralign.datasets.base import parse_yaml
from tralign.errors import ConfigError, DataError
from tralign.evaluation.options import ExecutionOptions
from tralign.files import read_text
from tralign.images.io import check_image_bits


@dataclass
class DatasetSpec:
    """One data set of an experiment and the options of its loader."""

    path: Path
    loader: str | None = None
    protocol: str | None = None
    reference: str | None = None
    include_uncertain: bool = False
    name: str | None = None
    #: significant bits of its 16-bit image files (12: a 12-bit camera's 0..4095); 16 keeps the top byte
    image_bits: int = 16

    def options(self) -> dict[str, Any]:
        return {
            "protocol": self.protocol,
            "reference": self.reference,
            "include_uncertain": self.include_uncertain,
            "name": self.name,
            "image_bits": self.image_bits,
        }


@dataclass
class Experiment:
    """Everything ``tralign evaluate`` needs; see the module docstring for the file form."""

    datasets: list[DatasetSpec]
    methods: list[str]
    out: Path
    conditions: list[str] = field(default_factory=list)
    severity: float | None = None
    severities: list[float] | None = None
    condition_seed: int = 0
    limit: int | None = None
    sample: int | None = None
    seed: int = 0
    jobs: int = 1
    threads: int = 1
    flush_seconds: float = 2.0

    @classmethod
    def from_file(cls, path: str | Path) -> Experiment:
        path = Path(path)
        try:
            text = read_text(path, what="experiment file")
        except DataError as err:
            raise ConfigError(f"{path}: cannot read the experiment file ({err.message})") from None
        try:
            data = parse_yaml(text, path)  # the manifests' guard: an alias bomb is refused before it is built
        except DataError as err:
            where = f"{path}:{err.line}" if err.line is not None else str(path)
            raise ConfigError(f"{where}: not valid YAML ({err.message})") from None
        twice = _duplicate_key(text)
        if twice is not None:  # YAML keeps the last silently: `methods:` twice ran only the second list
            key, line, first = twice
            raise ConfigError(f"{path}:{line}: key {key!r} is given twice (first on line {first}); keep one")
        return cls.from_dict(data, source=path, lines=_key_lines(text))

    @classmethod
    def from_dict(cls, data: Any, source: str | Path = "<experiment>", lines: dict[str, int] | None = None) -> Experiment:
        lines = lines or {}

        def where(key: str) -> str:
            return f"{source}:{lines[key]}" if key in lines else str(source)

        def text(value: Any, what: str, key: str, kind: str = "a path") -> str:
            # str() of anything else ran into a folder named "['a']", and YAML 1.1 reads an unquoted 010 as 8
            if not isinstance(value, str):
                raise ConfigError(
                    f"{where(key)}: {what} must be {kind} written as text, not {value!r} "
                    "(YAML reads some unquoted values as numbers, dates or lists: quote it)"
                )
            return value

        if not isinstance(data, dict):
            raise ConfigError(f"{source}: an experiment is a mapping with keys datasets, methods, out, ...")
        _reject_unknown(data, {f.name for f in fields(cls)}, where, "")
        for required in ("datasets", "methods", "out"):
            if not data.get(required):
                raise ConfigError(f"{source}: {required!r} is missing")
        specs = []
        raw_sets = data["datasets"] if isinstance(data["datasets"], list) else [data["datasets"]]
        for index, item in enumerate(raw_sets):
            item = {"path": item} if isinstance(item, str) else item
            if not isinstance(item, dict) or "path" not in item:
                raise ConfigError(f"{where('datasets')}: data set {index + 1} needs a 'path'")
            _reject_unknown(item, {f.name for f in fields(DatasetSpec)}, where, "datasets.")
            path = text(item["path"], f"data set {index + 1}'s path", "datasets")
            specs.append(DatasetSpec(**{**item, "path": Path(expand(path, where("datasets")))}))
        methods = data["methods"] if isinstance(data["methods"], list) else [data["methods"]]
        for index, method in enumerate(methods):
            text(method, f"methods entry {index + 1}", "methods", "a method spec")
        rest = {k: v for k, v in data.items() if k not in ("datasets", "methods", "out")}
        if isinstance(rest.get("conditions"), str):
            rest["conditions"] = [rest["conditions"]]
        if _is_number(rest.get("severities")):  # `severities: 0.9`, a grid of one severity
            rest["severities"] = [rest["severities"]]
        experiment = cls(
            datasets=specs, methods=list(methods), out=Path(expand(text(data["out"], "out", "out"), where("out"))), **rest
        )
        experiment.validate(str(source))
        return experiment

    def validate(self, source: str = "experiment") -> None:
        for key in ("limit", "sample", "jobs", "threads"):
            value = getattr(self, key)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
                raise ConfigError(f"{source}: {key} must be a whole number >= 1, not {value!r}")
        if self.limit is not None and self.sample is not None:
            raise ConfigError(f"{source}: give limit or sample, not both")
        check_values(self, source)
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"{source}: a method is named twice in methods")
        if self.severities is not None and self.severity is not None:
            raise ConfigError(f"{source}: give severity (one for every condition) or severities (a grid), not both")
        from tralign.datasets.conditions import CLEAN_NAMES, _canonical

        # now, not when the data sets load: `tralign run --check` passed `conditions: [nigth]`, and the run
        # failed after the files before it had run, with an error that did not say which file
        try:
            if self.severities is not None:
                from tralign.evaluation.robustness import Grid  # pandas: only for a grid

                Grid.of(self.conditions, self._severities(), self.condition_seed)
            for name in self.conditions:
                if name not in CLEAN_NAMES:
                    _canonical(name)
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None

    def _severities(self) -> list[float]:
        return [float(s) for s in self.severities or []]

    def with_overrides(self, **overrides: Any) -> Experiment:
        """This experiment with the command-line options that were given (not None) replacing its own."""
        given = {k: v for k, v in overrides.items() if v is not None}
        if "limit" in given:
            given.setdefault("sample", None)
        elif "sample" in given:
            given.setdefault("limit", None)
        changed = replace(self, **given)
        changed.validate()
        return changed

    def execution(self, **settings: Any) -> ExecutionOptions:
        """How to run this experiment: its ``jobs``, ``threads`` and ``flush_seconds``, with
        ``settings`` (any other :class:`~tralign.evaluation.options.ExecutionOptions` field:
        ``dask``, ``cache_dir``, ``memory_bytes``...) that the command line gave."""
        own = ExecutionOptions(jobs=self.jobs, threads=self.threads, flush_seconds=self.flush_seconds)
        return own.with_settings(**settings)

    def build_methods(self, source: str | Path | None = None) -> dict[str, Any]:
        """Build every method once, so that a bad spec fails before any data set is read; the
        built methods, by spec, for :func:`~tralign.evaluation.runner.evaluate` to use as they are.
        ``source``: the experiment file, named in a bad spec's error (``tralign run a.yaml b.yaml``
        said "unknown method 'ncx'" without saying which file had it)."""
        from tralign.methods import make_method

        try:
            return {spec: make_method(spec) for spec in self.methods}
        except ConfigError as err:
            if source is None:
                raise
            raise ConfigError(f"{source}: {err}") from None

    def load(self) -> list[Dataset]:
        """The data sets, cut to ``limit``/``sample`` pairs and rendered under ``conditions``."""
        datasets = [self.open(spec) for spec in self.datasets]
        unique_names(datasets, [spec.path for spec in self.datasets])
        datasets = [self.subset(ds) for ds in datasets]
        if self.severities is not None:
            from tralign.evaluation.robustness import Grid, grid_dataset

            grid = Grid.of(self.conditions, self._severities(), self.condition_seed)
            return [grid_dataset(ds, grid) for ds in datasets]
        if self.conditions:
            from tralign.datasets.conditions import apply_conditions

            datasets = [
                apply_conditions(ds, self.conditions, severity=self.severity, seed=self.condition_seed) for ds in datasets
            ]
        return datasets

    @staticmethod
    def open(spec: DatasetSpec) -> Dataset:
        """One data set; a track protocol (``multi-experience``, ``sequence``...) loads the
        loader's own default pairs and attaches the track (before any ``limit`` cuts the pairs)."""
        from tralign.datasets.tracks import split_protocol, with_track

        protocol, track = split_protocol(spec.protocol)
        ds = open_dataset(spec.path, loader=spec.loader, **{**spec.options(), "protocol": protocol})
        return with_track(ds, track) if track else ds

    def subset(self, ds: Dataset) -> Dataset:
        if self.limit is not None:
            return replace(ds, pairs=ds.pairs[: self.limit])
        if self.sample is not None and self.sample < len(ds.pairs):
            keep = set(random.Random(self.seed).sample(range(len(ds.pairs)), self.sample))
            return replace(ds, pairs=[p for i, p in enumerate(ds.pairs) if i in keep])
        return ds

    def to_dict(self) -> dict[str, Any]:
        """The plain form, as written to a file and to ``meta.json`` (defaults left out)."""
        out: dict[str, Any] = {
            "datasets": [
                {
                    k: str(v) if isinstance(v, Path) else v
                    for k, v in asdict(s).items()
                    if v not in (None, False) and not (k == "image_bits" and v == 16)
                }
                for s in self.datasets
            ],
            "methods": list(self.methods),
            "out": str(self.out),
        }
        defaults = Experiment(datasets=[], methods=[], out=Path())
        for f in fields(self):
            if f.name not in out and getattr(self, f.name) != getattr(defaults, f.name):
                out[f.name] = getattr(self, f.name)
        return out

    def to_yaml(self) -> str:
        import yaml

        text: str = yaml.safe_dump(self.to_dict(), sort_keys=False)
        return text


def check_values(experiment: Experiment, source: str) -> None:
    """A ConfigError naming the key unless every value has the type and range it must have:
    a file's ``conditions: [[night]]`` or ``severity: abc`` must not reach the code."""
    from tralign.evaluation.executors import check_parallelism

    def fail(key: str, wanted: str, value: Any) -> None:
        raise ConfigError(f"{source}: {key} must be {wanted}, not {value!r}")

    for key in ("seed", "condition_seed"):
        value = getattr(experiment, key)
        if not isinstance(value, int) or isinstance(value, bool):
            fail(key, "a whole number", value)
    conditions = experiment.conditions
    if not isinstance(conditions, list) or not all(isinstance(c, str) for c in conditions):
        fail("conditions", "a list of condition names", conditions)
    if not all(isinstance(m, str) for m in experiment.methods):
        fail("methods", "a list of method specs", experiment.methods)
    severities = experiment.severities
    if severities is not None and (not isinstance(severities, list) or not all(_is_number(s) for s in severities)):
        # a scalar got through to meta.json, where every later summary of the folder tripped on it
        fail("severities", "a list of numbers in (0, 1]", severities)
    severity = experiment.severity
    if severity is not None and (not _is_number(severity) or not 0 <= severity <= 1):
        fail("severity", "a number from 0 to 1", severity)
    if not _is_number(experiment.flush_seconds) or not 0 <= experiment.flush_seconds < math.inf:
        fail("flush_seconds", "a finite number of seconds >= 0", experiment.flush_seconds)
    for spec in experiment.datasets:
        for key in ("loader", "protocol", "reference", "name"):
            if getattr(spec, key) is not None and not isinstance(getattr(spec, key), str):
                fail(f"datasets.{key}", "text", getattr(spec, key))
        if not isinstance(spec.include_uncertain, bool):
            fail("datasets.include_uncertain", "true or false", spec.include_uncertain)
        try:
            check_image_bits(spec.image_bits, "datasets.image_bits")
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None
    try:
        check_parallelism(experiment.jobs, experiment.threads)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)


def unique_names(datasets: list[Dataset], paths: list[Path]) -> None:
    """Two folders with the same name would share result keys: name them by path instead.
    (One folder on two tracks keeps its name: a track's rows have their own method labels.)"""
    folders: dict[str, set[str]] = {}
    for ds, path in zip(datasets, paths, strict=True):
        folders.setdefault(ds.name, set()).add(str(Path(path).resolve()))
    if any(len(f) > 1 for f in folders.values()):
        for ds, path in zip(datasets, paths, strict=True):
            ds.name = str(path)


_VARIABLE = re.compile(r"\$(\w+)|\$\{(\w+)\}")


def expand(text: str, where: str = "experiment") -> str:
    """``$VAR``/``${VAR}`` from the environment; ``TRALIGN_DATA`` defaults to where the tests look
    (:func:`tralign.datasets.public.data_root`: ../shared/data if it exists, else where ``tralign data get`` puts the sets)."""
    from tralign.datasets.public import data_root

    env = {"TRALIGN_DATA": str(data_root()), **os.environ}

    def value(match: re.Match[str]) -> str:
        name = match.group(1) or match.group(2)
        if name not in env:
            raise ConfigError(f"{where}: environment variable {name} is not set")
        return env[name]

    return _VARIABLE.sub(value, text)


def _reject_unknown(data: dict[str, Any], known: set[str], where: Any, prefix: str) -> None:
    for key in data:
        if key not in known:
            close = difflib.get_close_matches(str(key), sorted(known), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; known: {', '.join(sorted(known))}"
            raise ConfigError(f"{where(prefix + str(key))}: unknown key {prefix}{key!r}{hint}")


def _key_lines(text: str) -> dict[str, int]:
    """1-based line of each top-level key and of each data-set key (``datasets.protocol``), for messages."""
    import yaml

    try:
        root = yaml.compose(text)
    except yaml.YAMLError:
        return {}
    lines: dict[str, int] = {}
    if not isinstance(root, yaml.MappingNode):
        return lines
    for key, value in root.value:
        lines.setdefault(str(key.value), key.start_mark.line + 1)
        if key.value == "datasets" and isinstance(value, yaml.SequenceNode):
            for item in value.value:
                if isinstance(item, yaml.MappingNode):
                    for sub, _ in item.value:
                        lines.setdefault(f"datasets.{sub.value}", sub.start_mark.line + 1)
    return lines


def _duplicate_key(text: str) -> tuple[str, int, int] | None:
    """``(key, line, first line)`` of the first top-level or data-set key given twice, or None."""
    import yaml

    try:
        root = yaml.compose(text)
    except yaml.YAMLError:
        return None
    mappings = [root] if isinstance(root, yaml.MappingNode) else []
    for key, value in root.value if mappings else []:
        if key.value == "datasets" and isinstance(value, yaml.SequenceNode):
            mappings += [item for item in value.value if isinstance(item, yaml.MappingNode)]
    for mapping in mappings:
        seen: dict[str, int] = {}
        for key, _ in mapping.value:
            if not isinstance(key, yaml.ScalarNode):
                continue
            line = key.start_mark.line + 1
            if key.value in seen:
                prefix = "" if mapping is root else "datasets."
                return prefix + str(key.value), line, seen[key.value]
            seen[key.value] = line
    return None
