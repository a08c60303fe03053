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


def write_document(report: Report, spec: dict[str, Any], self_contained: bool = False) -> Path:
    """Write ``report.md``, ``report.html`` and ``tables/`` of ``report``; returns report.md.

    ``report.html`` links its figures (the folder holds them once); ``self_contained``
    embeds them, for a page sent on its own."""
    folder = report.folder
    (folder / "tables").mkdir(parents=True, exist_ok=True)
    md = [f"# Report: {spec.get('name', folder.name)}", ""]
    body_html = [f"<h1>Report: {html.escape(str(spec.get('name', folder.name)))}</h1>"]
    for title, items in report.sections:
        md += [f"## {title}", ""]
        body_html.append(f"<h2>{html.escape(title)}</h2>")
        for item in items:
            if isinstance(item, Figure):
                rel = item.path.relative_to(folder)
                md += [f"![{item.caption}]({rel})", "", f"*{item.caption}*", ""]
                if self_contained:
                    src = (
                        "data:image/png;base64," + base64.b64encode(item.path.read_bytes()).decode()
                    )
                else:
                    src = html.escape(rel.as_posix())
                body_html.append(
                    f'<figure><img src="{src}">'
                    f"<figcaption>{_inline(item.caption)}</figcaption></figure>"
                )
            elif isinstance(item, TableBlock):
                item.frame.to_csv(folder / "tables" / f"{item.name}.csv", index=False)
                text = markdown_table(item.frame)
                (folder / "tables" / f"{item.name}.md").write_text(text + "\n", encoding="utf-8")
                if not item.inline:
                    link = f"tables/{item.name}.csv"
                    md += [f"*{item.caption}* Full table: [{link}]({link}).", ""]
                    body_html.append(
                        f'<p><em>{_inline(item.caption)}</em> <a href="{link}">{link}</a></p>'
                    )
                    continue
                md += [f"*{item.caption}*", "", text, ""]
                body_html.append(
                    f"<p><em>{_inline(item.caption)}</em></p>"
                    + item.frame.to_html(index=False, na_rep="-")
                )
            else:
                md += [str(item), ""]
                body_html.append(f"<p>{_inline(str(item))}</p>")
    md += ["## Configuration", "", "```json", json.dumps(spec, indent=2), "```", ""]
    body_html.append(f"<h2>Configuration</h2><pre>{html.escape(json.dumps(spec, indent=2))}</pre>")
    path = folder / "report.md"
    path.write_text("\n".join(md), encoding="utf-8")
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "table{border-collapse:collapse;font-size:12px}"
        "td,th{border:1px solid #ccc;padding:2px 6px}img{max-width:100%}"
    )
    (folder / "report.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>report</title>"
        f"<style>{style}</style></head><body>{''.join(body_html)}</body></html>",
        encoding="utf-8",
    )
    return path
