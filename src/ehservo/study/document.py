"""A tiny document model rendered both to Markdown and to self-contained HTML.

An image (and an interactive figure given as a file) is named when it is added and
read when the HTML is rendered (:meth:`Document.render_html` embeds it), so a
document can be built and its Markdown written while its figures are still being
drawn.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Sequence

from ehservo.study.tables import TableData

__all__ = ["Document"]


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _md_table(t: TableData) -> str:
    lines = ["| " + " | ".join(_md_escape(h) for h in t.header) + " |",
             "|" + "|".join("---" for _ in t.header) + "|"]
    lines += ["| " + " | ".join(_md_escape(c) for c in row) + " |" for row in t.rows]
    return "\n".join(lines)


def _html_table(t: TableData) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in t.rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


class _Image:
    """An image of the HTML, read from ``root / rel`` when the page is rendered."""

    def __init__(self, rel: str, caption: str) -> None:
        self.rel, self.caption = rel, caption

    def html(self, root: Path) -> str:
        data = base64.b64encode((root / self.rel).read_bytes()).decode("ascii")
        return (f'<figure><img alt="{html.escape(self.caption)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{html.escape(self.caption)}</figcaption></figure>")


class _Fragment:
    """An HTML fragment of the page read from ``path`` when the page is rendered, in a ``<figure>``."""

    def __init__(self, path: Path, caption: str) -> None:
        self.path, self.caption = path, caption

    def html(self, root: Path) -> str:
        return f"<figure>{self.path.read_text(encoding='utf-8')}<figcaption>{html.escape(self.caption)}</figcaption></figure>"


class Document:
    """A tiny document model rendered both to Markdown and to self-contained HTML (images read
    at :meth:`render_html`)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.md: list[str] = []
        self.html: list[str | _Image | _Fragment] = []
        self.plotly = False  # an interactive figure was added: the page carries plotly.js once

    def heading(self, level: int, text: str, anchor: str = "") -> None:
        self.md.append(f"{'#' * level} {text}")
        aid = f' id="{html.escape(anchor)}"' if anchor else ""
        self.html.append(f"<h{level}{aid}>{html.escape(text)}</h{level}>")

    def para(self, text: str) -> None:
        self.md.append(text)
        self.html.append(f"<p>{html.escape(text)}</p>")

    def code(self, text: str) -> None:
        self.md.append(f"```\n{text}\n```")
        self.html.append(f"<pre>{html.escape(text)}</pre>")

    def bullets(self, items: Sequence[str]) -> None:
        if not items:
            return
        self.md.append("\n".join(f"* {i}" for i in items))
        self.html.append("<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in items) + "</ul>")

    def table(self, t: TableData, level: int = 3) -> None:
        self.heading(level, t.title, t.id)
        self.md.append(_md_table(t))
        self.html.append(_html_table(t))
        if t.note:
            self.md.append(f"*{t.note}*")
            self.html.append(f'<p class="note">{html.escape(t.note)}</p>')

    def image(self, rel: str, caption: str) -> None:
        self.md.append(f"![{caption}]({rel})")
        self.html.append(_Image(rel, caption))

    def interactive(self, level: int, text: str, anchor: str, figures: Sequence[tuple[str, str | Path]]) -> None:
        """A section of interactive figures, ``(caption, fragment)`` each
        (``ehservo.core.interactive.figure_html``; a ``Path``: the file that will hold it when the
        HTML is rendered): in the HTML; the Markdown names the page."""
        if not figures:
            return
        self.plotly = True
        self.md.append(f"{'#' * level} {text}")
        self.md.append(f"*{len(figures)} interactive figure(s) in report.html (zoom, hover); the static ones follow.*")
        aid = f' id="{html.escape(anchor)}"' if anchor else ""
        self.html.append(f"<h{level}{aid}>{html.escape(text)}</h{level}>")
        self.html += [_Fragment(fragment, caption) if isinstance(fragment, Path)
                      else f"<figure>{fragment}<figcaption>{html.escape(caption)}</figcaption></figure>"
                      for caption, fragment in figures]

    def render_md(self) -> str:
        return "\n\n".join(self.md) + "\n"

    def render_html(self, title: str) -> str:
        style = ("body{font-family:sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}"
                 "table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}"
                 "th,td{border:1px solid #bbb;padding:3px 7px;text-align:right}"
                 "th{background:#eee}th:first-child,th:nth-child(2),td:first-child,td:nth-child(2){text-align:left}"
                 "img{max-width:100%}figure{margin:1em 0}figcaption{font-size:0.85em;color:#555}"
                 "pre{background:#f6f6f6;padding:0.6em;overflow-x:auto}.note{font-size:0.85em;color:#555}")
        script = ""
        if self.plotly:
            from ehservo.core.interactive import plotly_script

            script = plotly_script()
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(title)}</title><style>{style}</style>{script}</head><body>\n"
                + "\n".join(p if isinstance(p, str) else p.html(self.root) for p in self.html)
                + "\n</body></html>\n")
