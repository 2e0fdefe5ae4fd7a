"""MkDocs hook: result tables generated from committed run summaries, never typed by hand.

A page (or the README, through ``scripts/docs_tables.py``) holds a marker

    <!-- table: files=results/n500-stromovka.json | rows=star-brief=fastest, sift | columns=fail_rate,ms_per_pair -->

optionally followed by generated text and ``<!-- /table -->``; at build time the text after
the marker (up to the end marker, if any) becomes the table. Keys:

``files``    JSON written by ``tralign summary RUN --format json``, relative to docs/; with
             several files the metrics of each appear side by side, headed by ``names``
             (default: the file names).
``rows``     methods in the order wanted, each optionally ``method=label`` (a "use it for"
             column then appears); default: every method of the first file. A spec that holds
             ``=``, ``,`` or ``|`` itself goes in braces, optionally with the name to show:
             ``{fuse:members=a|b,weights=1|2 => fuse}=label``.
``columns``  summary keys: n, n_estimated, mean, median, rmse, std, fail_rate, coverage, ms_per_pair,
             aurc, fail_at_90, ece.
``group``    which summary group (default ``all``).
``names``    column-group titles for ``files``.
``bench``    JSON written by ``python benchmarks/run.py --json FILE``: adds its median ms per pair
             (one thread, raw images, the bundled pairs) and the ratio to its reference method.

A method missing from a file shows "–": the table never invents a number.

Speed benchmarks have their own marker, for the JSON that ``tralign bench NAME --json-dir``
writes (its ``rows`` and ``machine``):

    <!-- bench-table: file=results/bench-grief.json | columns=features,variant,ms_per_pair -->
    ...
    <!-- /bench-table -->

``columns`` (default: every key of the first row) picks the row keys; a line naming the
machine and its load average before and after follows the table.

Paired comparisons have theirs, for the JSON that ``tralign compare RUN --format json`` writes
(one row per compared method and group: failure rates, their paired difference and its
cluster-bootstrap interval, the median difference and its interval, the verdict):

    <!-- compare-table: files=results/a.json,results/b.json -->
    ...
    <!-- /compare-table -->

The robustness benchmark has its own marker, for the JSON that ``tralign robustness summary RUN
--json FILE`` writes (and for ``tralign robustness parameters --json FILE``):

    <!-- robustness-table: files=results/robustness-michigan.json | view=cells | value=fail_rate -->
    ...
    <!-- /robustness-table -->

``view=ratio``: a row per data set and method: clean and mean grid fail %, the robustness ratio,
its interval and the ratio per condition. ``view=cells``: a row per (data set,) method and
condition, a column per severity (clean first) holding ``value`` (``fail_rate``, ``median``,
``aurc``), with its interval unless ``ci=no``. ``view=parameters``: the physical meaning of each
severity. ``methods`` picks and orders methods (``{spec}`` in braces if it holds ``,``, ``=`` or
``|``); ``names`` heads the data sets (default: the data set named in each file).
"""

from __future__ import annotations

import json
import logging
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

# a warning under mkdocs's logger fails `mkdocs build --strict`
log = logging.getLogger("mkdocs.hooks.tralign")

DOCS = Path(__file__).resolve().parent
# The generated body (optional) runs to the end marker, never across the next table's marker.
MARKER = re.compile(r"^<!-- table: (?P<spec>[^\n]*?) -->\n(?:(?P<body>(?:(?!<!-- table:).)*?)<!-- /table -->\n?)?", re.S | re.M)
HEADERS = {
    "n": "N",
    "n_estimated": "est.",
    "mean": "mean px",
    "median": "median px",
    "rmse": "RMSE px",
    "std": "std px",
    "fail_rate": "fail % (>35 px)",
    "fail_rate_ci": "fail % 95% CI",
    "coverage": "coverage %",
    "ms_per_pair": "ms/pair",
    "aurc": "AURC %",
    "fail_at_90": "fail % at 90 % coverage",
    "ece": "ECE",
}
DEFAULT_COLUMNS = ["n", "n_estimated", "mean", "median", "rmse", "fail_rate", "coverage", "ms_per_pair"]


BENCH_MARKER = re.compile(
    r"^<!-- bench-table: (?P<spec>[^\n]*?) -->\n(?:(?P<body>(?:(?!<!-- bench-table:).)*?)<!-- /bench-table -->\n?)?", re.S | re.M
)


COMPARE_MARKER = re.compile(
    r"^<!-- compare-table: (?P<spec>[^\n]*?) -->\n(?:(?P<body>(?:(?!<!-- compare-table:).)*?)<!-- /compare-table -->\n?)?",
    re.S | re.M,
)


ROBUSTNESS_MARKER = re.compile(
    r"^<!-- robustness-table: (?P<spec>[^\n]*?) -->\n"
    r"(?:(?P<body>(?:(?!<!-- robustness-table:).)*?)<!-- /robustness-table -->\n?)?",
    re.S | re.M,
)


class TableError(ValueError):
    pass


def _split_top(text: str, sep: str) -> list[str]:
    """``text`` split at ``sep`` outside braces (a method spec in braces may hold ``sep``)."""
    parts, depth, current = [], 0, []
    for char in text:
        depth += (char == "{") - (char == "}")
        if char == sep and depth == 0:
            parts.append("".join(current))
            current = []
        else:
            current.append(char)
    parts.append("".join(current))
    return parts


def parse_rows(text: str) -> list[tuple[str, str, str | None]]:
    """``(method, shown name, label or None)`` for each item of a ``rows=`` value."""
    rows = []
    for item in filter(None, (p.strip() for p in _split_top(text, ","))):
        if item.startswith("{"):
            end = item.find("}")
            if end < 0:
                raise TableError(f"row {item!r}: unclosed brace")
            method, _, shown = (p.strip() for p in item[1:end].partition("=>"))
            rest = item[end + 1 :].strip()
            label = rest[1:].strip() if rest.startswith("=") else None
            rows.append((method, shown or method, label))
        else:
            method, sep, label = (p.strip() for p in item.partition("="))
            rows.append((method, method, label if sep else None))
    return rows


def parse_spec(spec: str) -> dict[str, str]:
    out = {}
    for item in filter(None, (p.strip() for p in _split_top(spec, "|"))):
        key, sep, value = item.partition("=")
        if not sep:
            raise TableError(f"table marker item {item!r} is not key=value")
        out[key.strip()] = value.strip()
    unknown = set(out) - {"files", "rows", "columns", "group", "names", "bench"}
    if unknown or "files" not in out:
        raise TableError(f"table marker {spec!r}: needs files=...; unknown keys: {sorted(unknown)}")
    return out


def _cell(key: str, value: Any) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "–"
    if key == "aurc":  # areas of a few hundredths of a percent are common: keep two decimals
        return f"{100 * value:.2f}"
    if key in ("fail_rate", "coverage", "fail_at_90"):
        return f"{100 * value:.1f}"
    if key in ("n", "n_estimated"):
        return str(int(value))
    if key == "ms_per_pair":
        return f"{value:.0f}"
    if key == "ece":
        return f"{value:.3f}"
    return f"{value:.1f}"


def _ci_cell(row: dict[str, Any]) -> str:
    """The failure rate's interval of a summary made with ``--ci`` (``tralign summary --ci``)."""
    low, high = row.get("fail_rate_lo"), row.get("fail_rate_hi")
    if low is None or high is None or low != low or high != high:
        return "–"
    return f"[{100 * low:.1f}, {100 * high:.1f}]"


def render(spec_text: str, docs: Path = DOCS) -> str:
    spec = parse_spec(spec_text)
    files = [f.strip() for f in spec["files"].split(",")]
    names = [n.strip() for n in spec["names"].split(",")] if "names" in spec else [Path(f).stem for f in files]
    if len(names) != len(files):
        raise TableError(f"table marker {spec_text!r}: {len(files)} files but {len(names)} names")
    group = spec.get("group", "all")
    columns = [c.strip() for c in spec.get("columns", ",".join(DEFAULT_COLUMNS)).split(",")]
    for column in columns:
        if column not in HEADERS:
            raise TableError(f"table marker {spec_text!r}: unknown column {column!r} (known: {', '.join(HEADERS)})")
    summaries = []
    for name in files:
        path = docs / name
        try:
            rows = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise TableError(f"{path}: cannot read the run summary ({err})") from None
        summaries.append({r["method"]: r for r in rows if r.get("group", "all") == group})
    wanted = parse_rows(spec["rows"]) if "rows" in spec else [(m, m, None) for m in summaries[0]]
    bench: dict[str, Any] = {}
    if "bench" in spec:
        try:
            bench = json.loads((docs / spec["bench"]).read_text())
        except (OSError, ValueError) as err:
            raise TableError(f"{docs / spec['bench']}: cannot read the benchmark ({err})") from None
    labelled = any(label is not None for _, _, label in wanted)
    head = ["method"] + (["use it for"] if labelled else [])
    for name in names:
        head += [HEADERS[c] if len(files) == 1 else f"{name} {HEADERS[c]}" for c in columns]
    if bench:
        head += ["benchmark ms/pair", f"× {bench['reference']}"]
    lines = [
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] * (1 + labelled) + ["---:"] * (len(head) - 1 - labelled)) + "|",
    ]
    for method, shown, label in wanted:
        # a pipe inside a spec (fuse members) would end the Markdown cell
        cells = [f"`{shown}`".replace("|", "\\|")] + ([label or ""] if labelled else [])
        for summary in summaries:
            row = summary.get(method, {})
            cells += [_ci_cell(row) if c == "fail_rate_ci" else _cell(c, row.get(c)) for c in columns]
        if bench:
            times = bench["median_ms_per_pair"]
            ms, ref = times.get(method, times.get(shown)), times.get(bench["reference"])
            cells += [_cell("mean", ms), f"{ms / ref:.2f}" if ms is not None and ref else "–"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _bench_cell(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.2f}"
    if isinstance(value, list):
        return ", ".join(_bench_cell(v) for v in value)
    return "–" if value is None or value == "" else str(value)


def render_bench(spec: str, docs: Path = DOCS) -> str:
    """The Markdown table (and machine line) of one ``bench-table`` marker."""
    options = {}
    for item in filter(None, (p.strip() for p in spec.split("|"))):
        key, sep, value = item.partition("=")
        if not sep or key.strip() not in ("file", "columns"):
            raise TableError(f"bench-table marker item {item!r}: expected file=... or columns=...")
        options[key.strip()] = value.strip()
    if "file" not in options:
        raise TableError(f"bench-table marker {spec!r}: needs file=...")
    try:
        result = json.loads((docs / options["file"]).read_text())
        rows = result["rows"]
    except (OSError, ValueError, KeyError) as err:
        raise TableError(f"{docs / options['file']}: not a benchmark result ({err})") from None
    columns = [c.strip() for c in options["columns"].split(",")] if "columns" in options else list(rows[0])
    missing = [c for c in columns if all(c not in row for row in rows)]
    if missing:
        raise TableError(f"{options['file']}: no column {', '.join(missing)}; it has {', '.join(rows[0])}")
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_bench_cell(row.get(c)) for c in columns) + " |" for row in rows]
    machine = result.get("machine", {})
    if machine:
        load = ", ".join(f"{x:.1f}" for x in machine.get("load_average", []))
        after = ", ".join(f"{x:.1f}" for x in machine.get("load_average_after", []))
        lines += [
            "",
            f"Machine: {machine.get('cpu', '?')}, {machine.get('cores', '?')} cores, load average {load} before / "
            f"{after} after; {machine.get('date', '?')}.",
        ]
    return "\n".join(lines) + "\n\n"


def _interval(low: Any, high: Any, scale: float, digits: int) -> str:
    if low is None or high is None:
        return "–"
    return f"[{scale * low:+.{digits}f}, {scale * high:+.{digits}f}]"


def render_compare(spec: str, docs: Path = DOCS) -> str:
    """The Markdown table of one ``compare-table`` marker (``files=`` paired-comparison JSON;
    ``names=`` labels each file's rows in the first column instead of their data set)."""
    items = {}
    for item in filter(None, (p.strip() for p in spec.split("|"))):
        key, sep, value = (p.strip() for p in item.partition("="))
        items[key] = value
        if not sep or key not in ("files", "names"):
            raise TableError(f"compare-table marker {spec!r}: expected files=... [| names=...]")
    if "files" not in items:
        raise TableError(f"compare-table marker {spec!r}: expected files=...")
    files = [f.strip() for f in items["files"].split(",")]
    names = [n.strip() for n in items["names"].split(",")] if "names" in items else [None] * len(files)
    if len(names) != len(files):
        raise TableError(f"compare-table marker {spec!r}: {len(files)} files but {len(names)} names")
    lines = [
        "| data set | baseline | method | pairs | fail % baseline | fail % method | Δ fail % [95% CI] | "
        "Δ median px [95% CI] | intervals over | verdict |",
        "|---|---|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for name, shown in zip(files, names, strict=True):
        try:
            rows = json.loads((docs / name).read_text())
            for r in rows:
                fail_d = "–" if r.get("fail_diff") is None else f"{100 * r['fail_diff']:+.1f}"
                median_d = "–" if r.get("median_diff") is None else f"{r['median_diff']:+.1f}"
                cells = [
                    (shown or r["dataset"]) + ("" if r.get("group", "all") == "all" else f" ({r['group']})"),
                    f"`{r['baseline']}`",
                    f"`{r['method']}`",
                    str(r["n"]),
                    _cell("fail_rate", r.get("fail_baseline")),
                    _cell("fail_rate", r.get("fail_method")),
                    f"{fail_d} {_interval(r.get('fail_diff_lo'), r.get('fail_diff_hi'), 100, 1)}",
                    f"{median_d} {_interval(r.get('median_diff_lo'), r.get('median_diff_hi'), 1, 1)}",
                    str(r.get("ci_clusters", "")),
                    str(r.get("verdict", "")).replace("|", "\\|"),
                ]
                lines.append("| " + " | ".join(cells) + " |")
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise TableError(f"{docs / name}: not a comparison written by tralign compare --format json ({err})") from None
    return "\n".join(lines) + "\n\n"


#: a line that opens a marker of one of the four kinds, however it is spelt
LOOSE_MARKER = re.compile(r"^<!--\s*(?P<kind>table|bench-table|compare-table|robustness-table)\s*:.*$", re.M)
STRICT_MARKER = re.compile(r"<!-- (?:table|bench-table|compare-table|robustness-table): [^\n]*? -->")


def _check_markers(markdown: str) -> None:
    """A TableError naming the line of a marker the patterns would pass over without a word
    (``<!--table: ...-->``, a marker whose ``-->`` is missing or not at the end of its line)."""
    for match in LOOSE_MARKER.finditer(markdown):
        if not STRICT_MARKER.fullmatch(match.group(0)):
            kind = match.group("kind")
            raise TableError(
                f"line {markdown.count(chr(10), 0, match.start()) + 1}: malformed {kind} marker {match.group(0)!r}: "
                f"expected '<!-- {kind}: key=value | ... -->' alone on its line"
            )


def _at_line(markdown: str, kind: str, spec: str, render_one: Any) -> str:
    """``render_one(spec)``, its TableError prefixed with the marker's line in ``markdown``."""
    try:
        return str(render_one(spec))
    except TableError as err:
        start = markdown.find(f"<!-- {kind}: {spec} -->")
        raise TableError(f"line {markdown.count(chr(10), 0, start) + 1}: {err}") from None


def replace_tables(markdown: str, docs: Path = DOCS, keep_end_marker: bool = False) -> str:
    """Every marker followed by its generated table (and the end marker when ``keep_end_marker``).
    A marker that cannot be rendered, or is malformed, raises a TableError naming its line."""
    _check_markers(markdown)
    original = markdown

    def table(match: re.Match[str]) -> str:
        generated = _at_line(original, "table", match.group("spec"), lambda spec: render(spec, docs))
        end = "<!-- /table -->\n" if keep_end_marker or match.group("body") is not None else ""
        return f"<!-- table: {match.group('spec')} -->\n{generated}{end}"

    def bench_table(match: re.Match[str]) -> str:
        generated = _at_line(original, "bench-table", match.group("spec"), lambda spec: render_bench(spec, docs))
        end = "<!-- /bench-table -->\n" if keep_end_marker or match.group("body") is not None else ""
        return f"<!-- bench-table: {match.group('spec')} -->\n{generated}{end}"

    def robustness_table(match: re.Match[str]) -> str:
        generated = _at_line(original, "robustness-table", match.group("spec"), lambda spec: render_robustness(spec, docs))
        end = "<!-- /robustness-table -->\n" if keep_end_marker or match.group("body") is not None else ""
        return f"<!-- robustness-table: {match.group('spec')} -->\n{generated}{end}"

    markdown = ROBUSTNESS_MARKER.sub(robustness_table, markdown)

    def compare_table(match: re.Match[str]) -> str:
        generated = _at_line(original, "compare-table", match.group("spec"), lambda spec: render_compare(spec, docs))
        end = "<!-- /compare-table -->\n" if keep_end_marker or match.group("body") is not None else ""
        return f"<!-- compare-table: {match.group('spec')} -->\n{generated}{end}"

    return COMPARE_MARKER.sub(compare_table, BENCH_MARKER.sub(bench_table, MARKER.sub(table, markdown)))


# --- the robustness benchmark ---------------------------------------------------------------

_VIEWS = ("ratio", "cells", "parameters")
_VALUES = {"fail_rate": ("fail %", 100.0, 1), "median": ("median px", 1.0, 1), "aurc": ("AURC %", 100.0, 2)}


def _number(value: Any, scale: float = 1.0, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "–"
    return f"{scale * float(value):.{digits}f}"


def _robustness_options(spec: str) -> dict[str, str]:
    options = {}
    for item in filter(None, (p.strip() for p in _split_top(spec, "|"))):
        key, sep, value = item.partition("=")
        if not sep or key.strip() not in ("files", "view", "value", "ci", "methods", "names"):
            raise TableError(f"robustness-table marker item {item!r}: expected files, view, value, ci, methods or names")
        options[key.strip()] = value.strip()
    if "files" not in options or options.get("view", "cells") not in _VIEWS:
        raise TableError(f"robustness-table marker {spec!r}: needs files=... and view= one of {', '.join(_VIEWS)}")
    return options


def _load_json(docs: Path, name: str, kind: str) -> dict[str, Any]:
    try:
        data = json.loads((docs / name).read_text())
    except (OSError, ValueError) as err:
        raise TableError(f"{docs / name}: cannot read ({err})") from None
    if not isinstance(data, dict) or data.get("kind") != kind:
        raise TableError(f"{docs / name}: not a {kind} file")
    return data


def _parameters_table(data: dict[str, Any]) -> str:
    rows = data["rows"]
    severities = list(rows[0]["values"]) if rows else []
    lines = ["| condition | quantity | unit | " + " | ".join(f"s = {s}" for s in severities) + " |"]
    lines.append("|---|---|---|" + "---:|" * len(severities))
    for row in rows:
        values = [f"{row['values'][s]:.3g}" if abs(row["values"][s]) < 1000 else f"{row['values'][s]:.0f}" for s in severities]
        lines.append(f"| {row['condition']} | {row['quantity']} | {row['unit']} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def _ratio_rows(name: str, data: dict[str, Any], methods: list[tuple[str, str, str | None]]) -> list[str]:
    ratios = {r["method"]: r for r in data["ratios"]}
    conditions = list(dict.fromkeys(c["condition"] for c in data["cells"] if c["condition"] != "clean"))
    out = []
    for method, shown, _ in methods or [(m, m, None) for m in ratios]:
        r = ratios.get(method, {})
        ci = f"[{_number(r.get('ratio_lo'), 1, 2)}, {_number(r.get('ratio_hi'), 1, 2)}]" if r.get("ratio_lo") is not None else "–"
        cells = [
            name,
            f"`{shown}`".replace("|", "\\|"),
            _number(r.get("clean_fail_rate"), 100),
            _number(r.get("grid_fail_rate"), 100),
        ]
        cells += [_number(r.get("ratio"), 1, 2) + (" (smoothed)" if r.get("smoothed") else ""), ci]
        cells += [_number(r.get(f"ratio_{c}"), 1, 2) for c in conditions]
        out.append("| " + " | ".join(cells) + " |")
    return out


def _cell_rows(name: str, data: dict[str, Any], methods: list[tuple[str, str, str | None]], value: str, ci: bool) -> list[str]:
    _, scale, digits = _VALUES[value]
    cells: dict[tuple[str, str, float], dict[str, Any]] = {
        (c["method"], c["condition"], float(c["severity"])): c for c in data["cells"]
    }
    conditions = list(dict.fromkeys(c["condition"] for c in data["cells"] if c["condition"] != "clean"))
    severities = sorted({float(c["severity"]) for c in data["cells"] if c["condition"] != "clean"})
    out = []
    for method, shown, _ in methods or [(m, m, None) for m in dict.fromkeys(c["method"] for c in data["cells"])]:
        clean = cells.get((method, "clean", 0.0), {})
        for condition in conditions:
            row = [name, f"`{shown}`".replace("|", "\\|"), condition]
            for cell in [clean, *(cells.get((method, condition, s), {}) for s in severities)]:
                text = _number(cell.get(value), scale, digits)
                if ci and cell.get(f"{value}_lo") is not None:
                    text += (
                        f" [{_number(cell.get(f'{value}_lo'), scale, digits)}, {_number(cell.get(f'{value}_hi'), scale, digits)}]"
                    )
                row.append(text)
            out.append("| " + " | ".join(row) + " |")
    return out


def render_robustness(spec: str, docs: Path = DOCS) -> str:
    """The Markdown table of one ``robustness-table`` marker (see the module docstring)."""
    options = _robustness_options(spec)
    view = options.get("view", "cells")
    files = [f.strip() for f in options["files"].split(",")]
    if view == "parameters":
        return _parameters_table(_load_json(docs, files[0], "tralign-condition-parameters")) + "\n"
    loaded = [_load_json(docs, f, "tralign-robustness") for f in files]
    names = [n.strip() for n in options["names"].split(",")] if "names" in options else [", ".join(d["datasets"]) for d in loaded]
    if len(names) != len(files):
        raise TableError(f"robustness-table marker {spec!r}: {len(files)} files but {len(names)} names")
    methods = parse_rows(options["methods"]) if "methods" in options else []
    if view == "ratio":
        conditions = list(dict.fromkeys(c["condition"] for c in loaded[0]["cells"] if c["condition"] != "clean"))
        head = [
            "set",
            "method",
            "clean fail %",
            "grid fail %",
            "robustness ratio",
            "95 % CI",
            *(f"ratio {c}" for c in conditions),
        ]
        body = [line for name, data in zip(names, loaded, strict=True) for line in _ratio_rows(name, data, methods)]
    else:
        value = options.get("value", "fail_rate")
        if value not in _VALUES:
            raise TableError(f"robustness-table marker {spec!r}: value must be one of {', '.join(_VALUES)}")
        ci = options.get("ci", "yes") != "no" and value != "aurc"
        severities = sorted({float(c["severity"]) for c in loaded[0]["cells"] if c["condition"] != "clean"})
        label = _VALUES[value][0]
        head = ["set", "method", "condition", f"clean {label}", *(f"s = {s:g} {label}" for s in severities)]
        body = [line for name, data in zip(names, loaded, strict=True) for line in _cell_rows(name, data, methods, value, ci)]
    lines = [
        "| " + " | ".join(head) + " |",
        "|---|---|" + ("---|" if view == "cells" else "") + "---:|" * (len(head) - 2 - (view == "cells")),
    ]
    return "\n".join(lines + body) + "\n\n"


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    from mkdocs.exceptions import PluginError

    try:
        return replace_tables(markdown)
    except TableError as err:  # a clean build error naming the page, not a traceback
        raise PluginError(f"{page.file.src_path}: {err}") from None


# --- dead links ----------------------------------------------------------------------------
# mkdocs reports a link to a file that ``exclude_docs`` removes (results/*.json) only at INFO,
# which --strict lets through: the built site is checked instead, every relative link of every page.


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.targets: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if value and ((tag == "a" and name == "href") or (tag in ("img", "script") and name == "src")):
                self.targets.append(value)


def dead_links(site: Path) -> list[str]:
    """``page: link`` for every relative link in the built ``site`` whose target is not there."""
    dead = []
    for page in sorted(site.rglob("*.html")):
        parser = _Links()
        parser.feed(page.read_text(encoding="utf-8", errors="replace"))
        for link in parser.targets:
            parts = urlsplit(link)
            if parts.scheme or parts.netloc or not parts.path or parts.path.startswith("/"):
                continue  # another site, an anchor on this page, or a path only the server resolves
            target = (page.parent / unquote(parts.path)).resolve()
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                dead.append(f"{page.relative_to(site).as_posix()}: {link}")
    return dead


def on_post_build(config: Any) -> None:
    for line in dead_links(Path(config["site_dir"])):
        log.warning(f"dead link in the built site: {line}")
