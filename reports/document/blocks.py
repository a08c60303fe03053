"""The report document's building blocks, and its two renderings: ``report.md`` and
``report.html`` (the sentences' Markdown rendered; figures linked from ``figures/``, or
embedded when the page must stand alone)."""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from markdown_it import MarkdownIt


@dataclass
class Report:
    folder: Path
    sections: list[tuple[str, list[Any]]] = field(default_factory=list)

    def add(self, title: str, *items: Any) -> None:
        self.sections.append((title, list(items)))


@dataclass
class Figure:
    path: Path
    caption: str


@dataclass
class TableBlock:
    frame: pd.DataFrame
    name: str
    caption: str
    inline: bool = True  # False: written to tables/ and linked, not printed (long tables)


def markdown_table(frame: pd.DataFrame) -> str:
    header = "| " + " | ".join(str(c) for c in frame.columns) + " |"
    rule = "| " + " | ".join("---" for _ in frame.columns) + " |"
    body = [
        "| " + " | ".join(_cell(v) for v in row) + " |" for row in frame.itertuples(index=False)
    ]
    return "\n".join([header, rule, *body])


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value).replace("|", "/")


_MARKDOWN = MarkdownIt("commonmark", {"html": False})


def _inline(text: str) -> str:
    """One paragraph of the report's Markdown (bold, code, links) as HTML, raw HTML
    escaped: the sentences read the same in report.md and report.html."""
    return str(_MARKDOWN.renderInline(text))


LONG_TABLE = 12  # rows shown before a table collapses (the whole one stays in tables/)
SHOWN_ROWS = 8
_STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:auto;padding:0 12px}"
    "nav ul{columns:2;font-size:14px}"
    # a wide table scrolls inside itself, never the page
    "table{border-collapse:collapse;font-size:12px;display:block;overflow-x:auto;"
    "max-width:100%}"
    "td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}"
    "pre{white-space:pre-wrap;overflow-wrap:anywhere;font-size:12px}"
    "summary{cursor:pointer;color:#135}"
)


def anchor(title: str) -> str:
    """A heading's anchor as GitHub makes it (lowercase, punctuation dropped, spaces to
    hyphens), so the table of contents links in report.md and report.html alike."""
    kept = "".join(ch for ch in title.lower() if ch.isalnum() or ch in " -_")
    return kept.replace(" ", "-")


def write_document(report: Report, spec: dict[str, Any], self_contained: bool = False) -> Path:
    """Write ``report.md``, ``report.html`` and ``tables/`` of ``report``; returns report.md.

    Both open with a table of contents linking every section; the configuration sits in
    a collapsed block at the end, and a table longer than ``LONG_TABLE`` rows shows its
    first ``SHOWN_ROWS`` with the rest collapsed and a link to its CSV. ``report.html``
    links its figures (the folder holds them once); ``self_contained`` embeds them, for a
    page sent on its own."""
    folder = report.folder
    (folder / "tables").mkdir(parents=True, exist_ok=True)
    name = str(spec.get("name", folder.name))
    titles = [title for title, _ in report.sections] + ["Configuration"]
    md = [f"# Report: {name}", ""] + [f"- [{t}](#{anchor(t)})" for t in titles] + [""]
    body_html = [
        f"<h1>Report: {html.escape(name)}</h1><nav><ul>"
        + "".join(f'<li><a href="#{anchor(t)}">{html.escape(t)}</a></li>' for t in titles)
        + "</ul></nav>"
    ]
    for title, items in report.sections:
        md += [f"## {title}", ""]
        body_html.append(f'<h2 id="{anchor(title)}">{html.escape(title)}</h2>')
        for item in items:
            if isinstance(item, Figure):
                md_lines, page = _figure(item, folder, self_contained)
            elif isinstance(item, TableBlock):
                md_lines, page = _table(item, folder)
            else:
                md_lines, page = [str(item), ""], f"<p>{_inline(str(item))}</p>"
            md += md_lines
            body_html.append(page)
    config = json.dumps(spec, indent=2)
    md += ["## Configuration", "", "<details><summary>The campaign as resolved</summary>", ""]
    md += ["```json", config, "```", "", "</details>", ""]
    body_html.append(
        f'<h2 id="{anchor("Configuration")}">Configuration</h2><details><summary>The '
        f"campaign as resolved</summary><pre>{html.escape(config)}</pre></details>"
    )
    path = folder / "report.md"
    path.write_text("\n".join(md), encoding="utf-8")
    (folder / "report.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width'>"
        f"<title>Report: {html.escape(name)}</title>"
        f"<style>{_STYLE}</style></head><body>{''.join(body_html)}</body></html>",
        encoding="utf-8",
    )
    return path


def _figure(item: Figure, folder: Path, self_contained: bool) -> tuple[list[str], str]:
    rel = item.path.relative_to(folder)
    md = [f"![{item.caption}]({rel})", "", f"*{item.caption}*", ""]
    if self_contained:
        src = "data:image/png;base64," + base64.b64encode(item.path.read_bytes()).decode()
    else:
        src = html.escape(rel.as_posix())
    page = f'<figure><img src="{src}"><figcaption>{_inline(item.caption)}</figcaption></figure>'
    return md, page


def _table(item: TableBlock, folder: Path) -> tuple[list[str], str]:
    """A table's Markdown and HTML (written whole to ``tables/``): a link only when it is
    not inline, its first rows and the rest collapsed when it is long."""
    item.frame.to_csv(folder / "tables" / f"{item.name}.csv", index=False)
    text = markdown_table(item.frame)
    (folder / "tables" / f"{item.name}.md").write_text(text + "\n", encoding="utf-8")
    link = f"tables/{item.name}.csv"
    caption = _inline(item.caption)
    if not item.inline:
        md = [f"*{item.caption}* Full table: [{link}]({link}).", ""]
        return md, f'<p><em>{caption}</em> <a href="{link}">{link}</a></p>'
    rows = len(item.frame)
    if rows <= LONG_TABLE:
        md = [f"*{item.caption}*", "", text, ""]
        return md, f"<p><em>{caption}</em></p>" + item.frame.to_html(index=False, na_rep="-")
    head, rest = item.frame.head(SHOWN_ROWS), item.frame.iloc[SHOWN_ROWS:]
    more = f"{len(rest)} more rows"
    md = [f"*{item.caption}*", "", markdown_table(head), ""]
    md += [f"<details><summary>{more}</summary>", "", markdown_table(rest), "", "</details>", ""]
    md += [f"The whole table: [{link}]({link}).", ""]
    page = (
        f"<p><em>{caption}</em></p>"
        + head.to_html(index=False, na_rep="-")
        + f'<details><summary>{more} (also in <a href="{link}">{link}</a>)</summary>'
        + rest.to_html(index=False, na_rep="-")
        + "</details>"
    )
    return md, page
