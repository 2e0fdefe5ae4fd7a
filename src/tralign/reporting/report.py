"""A run's report: one self-contained HTML page plus Markdown and LaTeX versions of its tables.

``build_report(run_dir, out_dir)`` writes

* ``index.html``: metadata (command lines, versions, git commit, data-set checksums), the
  tables (sortable by clicking a header) and every figure embedded as a PNG data URI, so
  the file can be mailed or archived alone;
* ``tables.md`` and ``tables.tex``: the same tables for a README or a paper;
* ``figures/*.png`` and ``figures/*.svg``.

Every string that comes from the user or the data (method specs, tags, paths, reasons) is
escaped with ``html.escape`` (HTML) or :func:`latex_escape` (LaTeX) before it is written.
Errors are absolute errors of shifts ``x_live - x_map`` in px; no-estimate pairs are failures.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tralign.errors import TralignError
from tralign.evaluation import stats
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, summarize
from tralign.evaluation.runner import load_results
from tralign.evaluation.store import RunStore
from tralign.reporting import confidence_figures, figures

Formatter = Callable[[Any], str]


# --- tables ------------------------------------------------------------------------------


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA


def fmt_px(value: Any) -> str:
    return "–" if _missing(value) else f"{float(value):.1f}"


def fmt_pct(value: Any) -> str:
    return "–" if _missing(value) else f"{100 * float(value):.1f}"


def fmt_int(value: Any) -> str:
    return "–" if _missing(value) else str(int(value))


def fmt_2(value: Any) -> str:
    return "–" if _missing(value) else f"{float(value):.2f}"


def fmt_p(value: Any) -> str:
    if _missing(value):
        return "–"
    value = float(value)
    return f"{value:.2g}" if value < 0.001 else f"{value:.3f}"


def fmt_text(value: Any) -> str:
    return "–" if _missing(value) else str(value)


def fmt_w(value: Any) -> str:
    return "–" if _missing(value) else f"{float(value):g}"


@dataclass
class Table:
    """A titled table; cells keep their raw values (for sorting) and a formatter per column."""

    title: str
    frame: pd.DataFrame
    formats: dict[str, Formatter] = field(default_factory=dict)
    note: str = ""
    collapsed: bool = False
    ident: str = ""

    def cell(self, column: str, value: Any) -> str:
        return self.formats.get(column, _default_format)(value)

    def rows(self) -> list[list[tuple[str, Any]]]:
        return [[(self.cell(c, v), v) for c, v in zip(self.frame.columns, row)] for row in self.frame.itertuples(index=False)]


def _default_format(value: Any) -> str:
    if _missing(value):
        return "–"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.1f}"
    return str(value)


def _numeric(value: Any) -> float | None:
    if _missing(value) or isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    return None


def table_html(table: Table) -> str:
    esc = html.escape
    head = "".join(f"<th>{esc(str(c))}</th>" for c in table.frame.columns)
    body = []
    for row in table.rows():
        cells = []
        for text, raw in row:
            num = _numeric(raw)
            attr = f' data-v="{num!r}" class="num"' if num is not None else ""
            cells.append(f"<td{attr}>{esc(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    note = f'<p class="note">{esc(table.note)}</p>' if table.note else ""
    inner = f'<table class="sortable"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table>'
    ident = f' id="{esc(table.ident)}"' if table.ident else ""
    if table.collapsed:
        return (f'<details{ident}><summary>{esc(table.title)} ({len(table.frame)} rows)</summary>{note}'
                f'<div class="scroll">{inner}</div></details>')
    return f'<section{ident}><h3>{esc(table.title)}</h3>{note}<div class="scroll">{inner}</div></section>'


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table_markdown(table: Table) -> str:
    cols = list(table.frame.columns)
    rows = table.rows()
    numeric = [any(_numeric(r[i][1]) is not None for r in rows) for i in range(len(cols))]
    lines = [f"### {table.title}", ""]
    if table.note:
        lines += [table.note, ""]
    lines.append("| " + " | ".join(_md_cell(str(c)) for c in cols) + " |")
    lines.append("|" + "|".join("---:" if n else "---" for n in numeric) + "|")
    lines += ["| " + " | ".join(_md_cell(text) for text, _ in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "<": r"\textless{}", ">": r"\textgreater{}",
}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def table_latex(table: Table) -> str:
    cols = list(table.frame.columns)
    rows = table.rows()
    numeric = [any(_numeric(r[i][1]) is not None for r in rows) for i in range(len(cols))]
    spec = "".join("r" if n else "l" for n in numeric)
    lines = [
        "\\begin{table}[ht]", "\\centering", "\\small",
        f"\\caption{{{latex_escape(table.title)}}}",
        f"\\begin{{tabular}}{{{spec}}}", "\\hline",
        " & ".join(latex_escape(str(c)) for c in cols) + " \\\\", "\\hline",
    ]
    lines += [" & ".join(latex_escape(text) for text, _ in row) + " \\\\" for row in rows]
    lines += ["\\hline", "\\end{tabular}", "\\end{table}"]
    return "\n".join(lines) + "\n"


# --- content -----------------------------------------------------------------------------

SUMMARY_FORMATS: dict[str, Formatter] = {
    "n": fmt_int, "n_estimated": fmt_int, "mean": fmt_px, "median": fmt_px, "rmse": fmt_px, "std": fmt_px,
    "fail_rate": fmt_pct, "coverage": fmt_pct, "ms_per_pair": lambda v: "–" if _missing(v) else f"{float(v):.0f}",
    "n_input_errors": fmt_int,
}
SUMMARY_NAMES = {
    "n": "N", "n_estimated": "est.", "mean": "mean px", "median": "median px", "rmse": "RMSE px", "std": "std px",
    "fail_rate": "fail %", "coverage": "coverage %", "ms_per_pair": "ms/pair", "n_input_errors": "input errors",
}


def _renamed(frame: pd.DataFrame, names: dict[str, str], formats: dict[str, Formatter]) -> tuple[pd.DataFrame, dict[str, Formatter]]:
    return frame.rename(columns=names), {names.get(k, k): v for k, v in formats.items()}


def summary_tables(results: pd.DataFrame, by: str | None, threshold: float) -> list[Table]:
    out = []
    summary = summarize(results, by=by, threshold=threshold)
    if by is not None:
        summary = summary[summary["group"] != "all"]
    for dataset, frame in summary.groupby("dataset", sort=False):
        if frame.empty:
            continue
        if by is not None and frame["group"].nunique() < 2:
            continue  # one value only: the same as the overall table
        frame = frame.drop(columns=["dataset"] + (["group"] if by is None else []))
        if by is not None:
            frame = frame.rename(columns={"group": by})
        shown, fmts = _renamed(frame, {**SUMMARY_NAMES, "fail_rate": f"fail % (>{threshold:g} px)"},
                               {**SUMMARY_FORMATS})
        title = f"{dataset}: summary" if by is None else f"{dataset}: by {by}"
        out.append(Table(title, shown.reset_index(drop=True), fmts, collapsed=by is not None and len(shown) > 40,
                         ident=f"{dataset}-{by or 'summary'}"))
    return out


def thesis_tables(results: pd.DataFrame, by: str, threshold: float) -> list[Table]:
    out = []
    for dataset, frame in results.groupby("dataset", sort=False):
        if frame[by].astype(str).nunique() > 8:
            continue  # a wide table with a dozen columns is unreadable; the long form covers it
        wide = stats.thesis_table(frame, by=by, threshold=threshold)
        if wide.empty:
            continue
        wide = wide.drop(columns=["dataset"])
        if wide.shape[1] == 4:  # one group only, identical to All
            wide = wide.drop(columns=[wide.columns[2]])

        def fmt_for(row_stat: str) -> Formatter:
            return {"N": fmt_int, "Skew": fmt_2, "Kurtosis": fmt_2}.get(row_stat, fmt_px)

        # formats depend on the row (N vs mean...): pre-format the value columns to text
        cells = wide.copy().astype(object)
        for col in wide.columns[2:]:
            cells[col] = [fmt_for(s)(v) for s, v in zip(wide["statistic"], wide[col])]
        out.append(Table(f"{dataset}: thesis layout by {by} (|error| px over pairs with an estimate; "
                         f"Kurtosis is excess kurtosis; Fail % at {threshold:g} px)", cells.reset_index(drop=True),
                         ident=f"{dataset}-thesis"))
    return out


def distribution_tables(results: pd.DataFrame, by: str | None) -> list[Table]:
    dist = stats.distribution_table(results, by=by)
    out = []
    for dataset, frame in dist.groupby("dataset", sort=False):
        if frame.loc[frame["group"] != "all", "group"].nunique() < 2:
            frame = frame[frame["group"] == "all"]  # one group only: its rows would repeat "all"
        frame = frame.drop(columns=["dataset"]).rename(columns={"n_estimated": "est.", "kurtosis": "excess kurtosis"})
        out.append(Table(f"{dataset}: distribution shape of |error| (population moments)", frame.reset_index(drop=True),
                         {"est.": fmt_int, "skew": fmt_2, "excess kurtosis": fmt_2},
                         note="Normality is called plausible when |skew| < 0.5 and |excess kurtosis| < 1 (thesis §5.4 rule "
                              "of thumb).", collapsed=len(frame) > 40, ident=f"{dataset}-shape"))
    return out


PAIRED_COLUMNS = {
    "group": "group", "baseline": "baseline", "method": "method", "n": "n (both)", "only_baseline": "only baseline",
    "only_method": "only method", "neither": "neither", "median_baseline": "median baseline px",
    "median_method": "median method px", "w": "W", "p": "p", "p_holm": "p (Holm)", "effect": "rank-biserial r",
    "t": "t", "p_t": "p (t-test)", "diff_verdict": "normality of differences",
}


def paired_tables(rows: Sequence[stats.PairedResult], alternative: str, how: str) -> list[Table]:
    frame = stats.paired_frame(rows)
    out = []
    alt_words = {
        "method-smaller": "h1: the method's errors are smaller than the baseline's",
        "less": "h1: the method's errors are smaller than the baseline's",
        "method-larger": "h1: the method's errors are larger than the baseline's",
        "greater": "h1: the method's errors are larger than the baseline's",
        "two-sided": "h1: the errors differ",
    }[alternative]
    for dataset, sub in frame.groupby("dataset", sort=False):
        shown = sub[list(PAIRED_COLUMNS)].rename(columns=PAIRED_COLUMNS).reset_index(drop=True)
        fmts = {"median baseline px": fmt_px, "median method px": fmt_px, "W": fmt_w, "p": fmt_p, "p (Holm)": fmt_p,
                "rank-biserial r": fmt_2, "t": fmt_2, "p (t-test)": fmt_p}
        out.append(Table(
            f"{dataset}: paired comparison ({how})", shown, fmts,
            note=(f"One-sided Wilcoxon signed-rank test on the pairs where both methods have an estimate ({alt_words}; "
                  "W = sum of ranks of positive differences method − baseline for a one-sided test). "
                  "The paired t-test is run only where the differences look normal. Holm correction across all rows of "
                  "the report's comparison. Rank-biserial r < 0: the method's errors are smaller."),
            ident=f"{dataset}-paired"))
    return out


def kpi_tables(results: pd.DataFrame, threshold: float) -> list[Table]:
    kpis = stats.sequence_kpis(results, threshold)
    out = []
    for dataset, frame in kpis.groupby("dataset", sort=False):
        frame = frame.drop(columns=["dataset"])
        names = {"traversals": "traversals", "max_run": "longest failure run",
                 "mean_longest_run": "mean longest run"}
        names.update({c: f"% traversals with run ≥ {c.rsplit('_', 1)[1]}" for c in frame.columns if c.startswith("share_run_ge_")})
        fmts: dict[str, Formatter] = {"traversals": fmt_int, "longest failure run": fmt_int, "mean longest run": fmt_2}
        fmts.update({v: fmt_pct for k, v in names.items() if k.startswith("share_run_ge_")})
        out.append(Table(f"{dataset}: consecutive failures per traversal", frame.rename(columns=names).reset_index(drop=True),
                         fmts, note=f"A failure is no estimate or |error| > {threshold:g} px; a run is consecutive failures "
                                    "along a traversal in position order (the robot gets lost after a few in a row).",
                         ident=f"{dataset}-kpi"))
    return out


def metadata_html(run_dir: Path, meta: dict[str, Any]) -> str:
    esc = html.escape
    parts = [f"<p>Run folder: <code>{esc(str(run_dir))}</code>; created {esc(str(meta.get('created', '?')))}.</p>"]
    rows = []
    for name, info in meta.get("datasets", {}).items():
        problems = info.get("problems") or []
        rows.append(
            f"<tr><td>{esc(str(name))}</td><td><code>{esc(str(info.get('root', '')))}</code></td>"
            f"<td>{esc(str(info.get('loader', '')))}</td><td>{esc(json.dumps(info.get('options', {})))}</td>"
            f"<td class=\"num\">{esc(str(info.get('pairs', '')))}</td><td><code>{esc(str(info.get('sha256', '')))}</code></td>"
            f"<td>{esc('; '.join(map(str, problems))) or 'none'}</td></tr>")
    if rows:
        parts.append("<h3>Data sets</h3><div class=\"scroll\"><table><thead><tr><th>name</th><th>root</th><th>loader</th>"
                     "<th>options</th><th>pairs</th><th>sha256</th><th>problems</th></tr></thead><tbody>"
                     + "".join(rows) + "</tbody></table></div>")
    inv = []
    for item in meta.get("invocations", []):
        versions = ", ".join(f"{k} {v}" for k, v in (item.get("versions") or {}).items())
        inv.append(f"<li><code>{esc(str(item.get('command', '')))}</code><br>started {esc(str(item.get('started', '')))}, "
                   f"git {esc(str(item.get('git_commit')))}, threads {esc(str(item.get('threads', '')))}, "
                   f"host {esc(str(item.get('host', '')))}<br><span class=\"small\">{esc(versions)}</span></li>")
    if inv:
        parts.append("<h3>Invocations</h3><ul>" + "".join(inv) + "</ul>")
    methods = meta.get("methods", {})
    if methods:
        parts.append("<details><summary>Method configurations</summary><pre>" + esc(json.dumps(methods, indent=1))
                     + "</pre></details>")
    return "\n".join(parts)


# --- figures -----------------------------------------------------------------------------


@dataclass
class FigureItem:
    title: str
    stem: str
    caption: str = ""


def _find_pair(meta: dict[str, Any], dataset: str, pair_id: str) -> Any:
    from tralign.datasets import open_dataset

    info = meta.get("datasets", {}).get(dataset)
    if not info:
        raise TralignError(f"data set {dataset!r} is not described in the run's meta.json")
    ds = open_dataset(info["root"], loader=info.get("loader"), **(info.get("options") or {}))
    for pair in ds.pairs:
        if pair.id == pair_id:
            return pair
    raise TralignError(f"pair {pair_id!r} not found in {info['root']}")


def match_view(meta: dict[str, Any], row: pd.Series, stem: Path) -> FigureItem | str:
    """Re-run the row's method on its pair and draw the matches; a string says why not."""
    import tralign

    try:
        pair = _find_pair(meta, str(row["dataset"]), str(row["pair_id"]))
        aligner = tralign.get_method(str(row["method"]))
        map_img, live_img = pair.load(color=aligner.color)
        map_prep, live_prep = aligner.prepare(map_img), aligner.prepare(live_img)
        est = aligner.compare(map_prep, live_prep)
    except Exception as err:  # a report must not die because one image moved
        return f"match view of {row['method']} on {row['dataset']} {row['pair_id']} not drawn: {err}"
    if "match_idx" not in est.info or not hasattr(map_prep, "xy"):
        return f"{row['method']} is not a feature matcher: no match view"
    changed = ""
    stored_cfg = meta.get("methods", {}).get(str(row["method"]))
    if stored_cfg is not None and json.loads(json.dumps(aligner.config(), default=str)) != stored_cfg:
        changed = " (the method's configuration changed since the run: re-computed with the current one)"
    title = f"{row['method']} on {row['dataset']} {row['pair_id']}"
    fig = figures.match_view_figure(map_img, live_img, map_prep.xy, live_prep.xy, est, gt=pair.gt_shift, title=title)
    figures.save(fig, stem)
    stored = row.get("estimate")
    caption = f"Stored estimate {fmt_px(stored)} px, gt {fmt_px(pair.gt_shift)} px{changed}."
    return FigureItem(title, stem.name, caption)


def _peaks_transforms() -> tuple[Callable[[np.ndarray, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]] | None, str]:
    """The thesis's curve transforms (spline, Gaussian, top-hat, top-hat + Gaussian) from
    ``tralign.nn.peaks``; without that module only the raw curve is drawn, and the note says so."""
    try:
        from tralign.nn.peaks import PEAK_TRANSFORMS, transform_curve
    except ImportError as err:
        return None, f"curve transforms unavailable ({err}): only the raw curve is drawn"

    def run(shifts: np.ndarray, sim: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {name: transform_curve(shifts, sim, name) for name in PEAK_TRANSFORMS if name != "none"}

    return run, ""


def similarity_view(meta: dict[str, Any], row: pd.Series, stem: Path) -> FigureItem | str:
    import tralign

    try:
        pair = _find_pair(meta, str(row["dataset"]), str(row["pair_id"]))
        aligner = tralign.get_method(str(row["method"]))
        map_img, live_img = pair.load(color=aligner.color)
        est = aligner.align(map_img, live_img)
    except Exception as err:
        return f"similarity curve of {row['method']} on {row['pair_id']} not drawn: {err}"
    if est.curve is None:
        return ""
    transform, note = _peaks_transforms()
    shifts, sim = est.curve
    extra = transform(shifts, sim) if transform else {}
    title = f"{row['method']} on {row['dataset']} {row['pair_id']}"
    fig = figures.similarity_curve_figure(shifts, sim, extra, gt=pair.gt_shift, estimate=est.shift, title=title, note=note)
    figures.save(fig, stem)
    return FigureItem(title, stem.name, note)


def _pick_pairs(results: pd.DataFrame, method: str, dataset: str) -> list[pd.Series]:
    """A typical success (median error among successes) and the worst failure with an estimate."""
    frame = stats.scored(results[(results["dataset"] == dataset) & (results["method"] == method)])
    ok = frame[frame["status"] == "ok"].sort_values("abs_error")
    if ok.empty:
        return []
    picks = [ok.iloc[len(ok) // 2]]
    if len(ok) > 1 and ok.iloc[-1]["pair_id"] != picks[0]["pair_id"]:
        picks.append(ok.iloc[-1])
    return picks


# --- the page ----------------------------------------------------------------------------

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1200px;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}h3{font-size:1.05em;margin:1.2em 0 .4em}
table{border-collapse:collapse;font-size:.85em;margin:.3em 0 1em}th,td{border:1px solid #ddd;padding:.25em .5em;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums}th{background:#f3f3f3;cursor:pointer;user-select:none;position:sticky;top:0}
th.asc::after{content:" \\25B2"}th.desc::after{content:" \\25BC"}tr:nth-child(even) td{background:#fafafa}
.scroll{overflow-x:auto}.note{color:#555;font-size:.85em;margin:.2em 0}.small{color:#666;font-size:.8em}
figure{display:inline-block;margin:.5em;vertical-align:top;max-width:100%}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.85em;color:#444;max-width:640px}code{font-size:.9em}details{margin:.5em 0}summary{cursor:pointer}
"""

# Sort on header click: numeric cells carry their raw value in data-v. window.onerror
# records script errors on <body> so a headless browser test can see them in the DOM.
JS = """
window.addEventListener('error',function(e){document.body.setAttribute('data-js-error',String(e.message));});
function sortTable(th){
  var table=th.closest('table'),tbody=table.tBodies[0],idx=Array.prototype.indexOf.call(th.parentNode.children,th);
  var asc=!th.classList.contains('asc');
  Array.prototype.forEach.call(th.parentNode.children,function(h){h.classList.remove('asc','desc');});
  th.classList.add(asc?'asc':'desc');
  var rows=Array.prototype.slice.call(tbody.rows);
  function key(r){var c=r.cells[idx];if(!c)return '';var v=c.getAttribute('data-v');return v===null?c.textContent:parseFloat(v);}
  rows.sort(function(a,b){var x=key(a),y=key(b);
    if(typeof x==='number'&&typeof y==='number')return asc?x-y:y-x;
    if(typeof x==='number')return -1;if(typeof y==='number')return 1;
    return asc?String(x).localeCompare(String(y)):String(y).localeCompare(String(x));});
  rows.forEach(function(r){tbody.appendChild(r);});
}
document.querySelectorAll('table.sortable th').forEach(function(th){th.addEventListener('click',function(){sortTable(th);});});
document.body.setAttribute('data-report-ready','1');
"""


@dataclass
class ReportContent:
    run_dir: Path
    meta: dict[str, Any]
    sections: list[tuple[str, list[Table]]]
    figures: list[tuple[str, list[FigureItem]]]
    notes: list[str]


def _figure_html(out_dir: Path, item: FigureItem) -> str:
    png = (out_dir / "figures" / f"{item.stem}.png").read_bytes()
    data = base64.b64encode(png).decode("ascii")
    esc = html.escape
    return (f'<figure><img alt="{esc(item.title)}" src="data:image/png;base64,{data}">'
            f'<figcaption><b>{esc(item.title)}</b>. {esc(item.caption)} '
            f'<a href="figures/{esc(item.stem)}.svg">SVG</a></figcaption></figure>')


def render_html(content: ReportContent, out_dir: Path) -> str:
    esc = html.escape
    toc = "".join(f'<li><a href="#s{i}">{esc(title)}</a></li>' for i, (title, _) in enumerate(content.sections))
    body = [f"<h1>tralign report: {esc(content.run_dir.name)}</h1>",
            f"<p class=\"small\">Generated {esc(datetime.now(timezone.utc).isoformat(timespec='seconds'))}. "
            "Errors are |estimate − gt| of shifts x_live − x_map in px; a pair without an estimate is a failure and "
            "has no error.</p>",
            f"<ul>{toc}<li><a href=\"#figures\">Figures</a></li><li><a href=\"#meta\">Run metadata</a></li></ul>"]
    if content.notes:
        body.append("<ul class=\"note\">" + "".join(f"<li>{esc(n)}</li>" for n in content.notes) + "</ul>")
    for i, (title, tables) in enumerate(content.sections):
        body.append(f'<h2 id="s{i}">{esc(title)}</h2>')
        body.extend(table_html(t) for t in tables)
    body.append('<h2 id="figures">Figures</h2>')
    for title, items in content.figures:
        if items:
            body.append(f"<h3>{esc(title)}</h3>" + "".join(_figure_html(out_dir, it) for it in items))
    body.append('<h2 id="meta">Run metadata</h2>' + metadata_html(content.run_dir, content.meta))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>tralign report: {esc(content.run_dir.name)}</title>"
            f"<meta name=\"viewport\" content=\"width=device-width,initial-scale=1\"><style>{CSS}</style></head>"
            f"<body>{''.join(body)}<script>{JS}</script></body></html>\n")


def render_markdown(content: ReportContent) -> str:
    lines = [f"# tralign report: {content.run_dir.name}", ""]
    for title, tables in content.sections:
        lines += [f"## {title}", ""]
        lines += [table_markdown(t) for t in tables]
    return "\n".join(lines)


def render_latex(content: ReportContent) -> str:
    lines = [f"% tralign report tables for {latex_escape(content.run_dir.name)}; \\input{{}} into a document", ""]
    for title, tables in content.sections:
        lines += [f"% --- {title}", *[table_latex(t) for t in tables]]
    return "\n".join(lines)


def build_report(
    run_dir: str | Path,
    out_dir: str | Path | None = None,
    baselines: Sequence[str] = (),
    methods: Sequence[str] = (),
    alternative: str = "method-smaller",
    select: str = "mean",
    threshold: float = DEFAULT_THRESHOLD,
    by: Sequence[str] = ("condition", "sequence", "position", "tag"),
    match_views: bool = True,
) -> Path:
    """Write the report of ``run_dir`` into ``out_dir`` (default ``run_dir/report``); return index.html's path.

    Paired tests: with ``baselines`` (and optionally ``methods``), the best baseline by
    ``select`` against the best of ``methods`` (all other methods when not given), the
    thesis's "best proposed vs best reference". Without, the best method of each data set
    against every other method, testing whether the others have larger errors.
    """
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / "report"
    results = load_results(run_dir)
    if results.empty:
        raise TralignError(f"{run_dir}: the run has no results yet")
    meta = RunStore(run_dir).read_meta()
    (out / "figures").mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    all_methods = list(dict.fromkeys(results["method"]))

    sections: list[tuple[str, list[Table]]] = [("Summary", summary_tables(results, None, threshold))]
    sections.append(("Thesis layout by condition", thesis_tables(results, "condition", threshold)))
    breakdowns: list[Table] = []
    for key in by:
        breakdowns += summary_tables(results, key, threshold)
    sections.append(("Breakdowns", breakdowns))
    sections.append(("Distribution shape", distribution_tables(results, "condition")))

    if baselines:
        proposed = list(methods) or [m for m in all_methods if m not in baselines]
        rows = stats.compare_methods(results, list(baselines), proposed, by="condition", alternative=alternative,
                                     select=select, best_method_only=True, threshold=threshold)
        how = f"best of {', '.join(proposed)} vs best of {', '.join(baselines)} by {select}"
        alt = alternative
    else:
        alt = "method-larger"
        rows = []
        for dataset, frame in results.groupby("dataset", sort=False):
            ms = list(dict.fromkeys(frame["method"]))
            if len(ms) < 2:
                continue
            rows += stats.compare_methods(frame, ms, ms, by=None, alternative=alt, select=select, threshold=threshold)
        for row, adj in zip(rows, stats.holm([r.p for r in rows])):
            row.p_holm = adj
        how = f"best method by {select} (baseline) vs each other method"
    if rows:
        sections.append(("Paired tests", paired_tables(rows, alt, how)))
    sections.append(("Consecutive failures", kpi_tables(results, threshold)))
    sections = [(t, tabs) for t, tabs in sections if tabs]

    figs: list[tuple[str, list[FigureItem]]] = []
    fig_dir = out / "figures"
    for dataset in dict.fromkeys(results["dataset"]):
        items = []
        slug = _slug(str(dataset))
        for name, make, caption in (
            ("threshold", figures.threshold_curve_figure, "Failure rate vs error threshold; failures include no-estimate pairs."),
            ("cdf", figures.error_cdf_figure, "Share of pairs with |error| ≤ x; curves end at the method's coverage."),
            ("box", figures.condition_box_figure, "|error| per condition, pairs with an estimate."),
            ("positions", figures.position_figure, "Which places are hard: failure rate per position."),
            ("risk-coverage", confidence_figures.risk_coverage_figure, "Failure rate among the pairs kept when the least "
             "confident are dropped (no estimate = failure and least confident); AURC in the legend."),
        ):
            subset = results[results["dataset"] == dataset]
            if name == "positions" and pd.to_numeric(subset["position"], errors="coerce").isna().all():
                continue  # the data set does not say where along the path its pairs are
            if name == "risk-coverage" and ("confidence" not in subset or pd.to_numeric(subset["confidence"], errors="coerce").isna().all()):
                continue  # no method of this run reports a confidence
            stem = fig_dir / f"{slug}-{name}"
            kwargs = {"threshold": threshold} if name != "box" else {}
            try:
                figures.save(make(results, dataset, **kwargs), stem)
            except Exception as err:  # one odd figure must not cost the whole report
                notes.append(f"{dataset}: {name} figure not drawn ({type(err).__name__}: {err})")
                continue
            items.append(FigureItem(f"{dataset}: {name}", stem.name, caption))
        figs.append((str(dataset), items))
    if match_views:
        views: list[FigureItem] = []
        # the match view needs matches: the best feature matcher, which need not be the best method
        matchers = [m for m in all_methods if "Feature" in str((meta.get("methods", {}).get(m) or {}).get("class", "Feature"))]
        best = stats.select_best(results, matchers, select, threshold) if matchers else {}
        for dataset, method in best.items():
            for k, row in enumerate(_pick_pairs(results, method, dataset)):
                item = match_view(meta, row, fig_dir / f"{_slug(dataset)}-match-{k}")
                if isinstance(item, str):
                    notes.append(item)
                else:
                    views.append(item)
        figs.append(("Match views (best feature matcher per data set: a typical pair and its worst one)", views))
        curves: list[FigureItem] = []
        for method in all_methods:
            cls = (meta.get("methods", {}).get(method) or {}).get("class")
            if cls == "FeatureAligner":
                continue
            for dataset in dict.fromkeys(results["dataset"]):
                picks = _pick_pairs(results, method, str(dataset))
                if picks:
                    item = similarity_view(meta, picks[0], fig_dir / f"{_slug(str(dataset))}-m{all_methods.index(method)}-curve")
                    if isinstance(item, FigureItem):
                        curves.append(item)
                    elif item:
                        notes.append(item)
        figs.append(("Similarity curves", curves))

    content = ReportContent(run_dir, meta, sections, figs, notes)
    (out / "index.html").write_text(render_html(content, out), encoding="utf-8")
    (out / "tables.md").write_text(render_markdown(content), encoding="utf-8")
    (out / "tables.tex").write_text(render_latex(content), encoding="utf-8")
    return out / "index.html"


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)[:60] or "x"
