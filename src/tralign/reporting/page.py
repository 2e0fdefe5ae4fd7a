"""A report's page: the HTML (Jinja2 template ``templates/report.html.j2``, autoescaped), and the
Markdown and LaTeX versions of its tables.

Every string from the user or the data arrives escaped for its target: tables by the renderers of
:mod:`tralign.reporting.tables`, everything else by Jinja2 (HTML) or here (Markdown, LaTeX).
"""

from __future__ import annotations

import base64
import functools
import json
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from tralign.evaluation.metrics import RANKING_RULE
from tralign.reporting.tables import Table, latex_escape, markdown_escape, table_html, table_latex, table_markdown
from tralign.reporting.views import FigureItem


@dataclass
class ReportContent:
    run_dir: Path
    meta: dict[str, Any]
    sections: list[tuple[str, list[Table]]]
    figures: list[tuple[str, list[FigureItem]]]
    notes: list[str]
    #: "what this run shows": one plain-text paragraph per data set (:mod:`tralign.reporting.conclusion`)
    conclusion: list[str] = field(default_factory=list)


@functools.lru_cache(maxsize=1)
def _template() -> Any:
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("tralign.reporting", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    return env.get_template("report.html.j2")


def prepare_html() -> None:
    """Import Jinja2 and compile the page's template now (once per process), e.g. while the
    figure worker is still drawing, rather than in :func:`render_html` after it."""
    _template()


def page_tables(sections: list[tuple[str, list[Table]]]) -> list[dict[str, Any]]:
    """The page's sections of tables, each table as HTML (:func:`table_html` escapes it)."""
    return [{"title": t, "tables": [table_html(x) for x in tabs]} for t, tabs in sections]


def render_html(content: ReportContent, out_dir: Path, tables: list[dict[str, Any]] | None = None) -> str:
    """The page from ``templates/report.html.j2``; Jinja2 autoescapes every value, the tables
    arrive escaped by :func:`table_html` (or as :func:`page_tables` of the content's sections)."""
    meta = content.meta
    datasets = [
        {
            "name": name,
            "root": info.get("root", ""),
            "loader": info.get("loader", ""),
            "options": json.dumps(info.get("options", {})),
            "pairs": info.get("pairs", ""),
            "sha256": info.get("sha256", ""),
            "problems": "; ".join(map(str, info.get("problems") or [])) or "none",
        }
        for name, info in meta.get("datasets", {}).items()
    ]
    invocations = [
        {
            "command": i.get("command", ""),
            "started": i.get("started", ""),
            "git_commit": i.get("git_commit"),
            "threads": i.get("threads", ""),
            "host": i.get("host", ""),
            "versions": ", ".join(f"{k} {v}" for k, v in (i.get("versions") or {}).items()),
        }
        for i in meta.get("invocations", [])
    ]
    figs = [
        {
            "title": title,
            "figs": [
                {
                    "title": it.title,
                    "stem": it.stem,
                    "caption": it.caption,
                    "data": base64.b64encode((out_dir / "figures" / f"{it.stem}.png").read_bytes()).decode("ascii"),
                }
                for it in items
            ],
        }
        for title, items in content.figures
    ]
    return _template().render(
        run_name=content.run_dir.name,
        run_dir=str(content.run_dir),
        meta={"created": meta.get("created", "?")},
        generated=datetime.now(UTC).isoformat(timespec="seconds"),
        ranking=f"Ranking: {RANKING_RULE}.",
        notes=content.notes,
        conclusion=content.conclusion,
        sections=tables if tables is not None else page_tables(content.sections),
        figures=figs,
        datasets=datasets,
        invocations=invocations,
        methods=json.dumps(meta.get("methods", {}), indent=1) if meta.get("methods") else "",
    )


def render_markdown(content: ReportContent) -> str:
    lines = [f"# tralign report: {markdown_escape(content.run_dir.name)}", ""]
    if content.conclusion:
        lines += ["## What this run shows", "", *[f"{_md_text(p)}\n" for p in content.conclusion]]
    lines += [f"Ranking: {markdown_escape(RANKING_RULE)}.", ""]
    for title, tables in content.sections:
        lines += [f"## {markdown_escape(title)}", ""]
        lines += [table_markdown(t) for t in tables]
    return "\n".join(lines)


def render_latex(content: ReportContent) -> str:
    lines = [f"% tralign report tables for {latex_escape(content.run_dir.name)}; \\input{{}} into a document", ""]
    # one line each (a newline would end the comment), escaped as the tables are
    lines += [f"% {latex_escape(' '.join(p.split()))}" for p in content.conclusion]
    for title, tables in content.sections:
        lines += [f"% --- {title}", *[table_latex(t) for t in tables]]
    return "\n".join(lines)


def _md_text(text: str) -> str:
    """Plain text safe in Markdown: characters that would start markup are escaped, and ``<``
    and ``&`` become entities (not every Markdown renderer takes ``\\<`` as a plain ``<``)."""
    escaped = text.replace("&", "&amp;").replace("<", "&lt;")
    return "".join("\\" + ch if ch in "\\`*_[]>|#" else ch for ch in escaped)
