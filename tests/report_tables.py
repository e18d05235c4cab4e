"""The tables of a report folder (report.md, report.html, report.json) for the tests: peak |u| in every one."""

from __future__ import annotations

import html as _html
import json
import re
from pathlib import Path

#: the header (or, in the paper layout, the row label) of the peak command
PEAK = "Peak |u| (V)"


def md_tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    """(header, rows) of every pipe table of a Markdown text, the escaped pipes unescaped."""
    out, block = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
            continue
        if block:
            rows = [[c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", r)[1:-1]]
                    for r in [block[0], *block[2:]]]
            out.append((rows[0], rows[1:]))
            block = []
    return out


def html_tables(page: str) -> list[tuple[list[str], list[list[str]]]]:
    out = []
    for t in re.findall(r"<table>(.*?)</table>", page, flags=re.S):
        header = [_html.unescape(h) for h in re.findall(r"<th>(.*?)</th>", t, flags=re.S)]
        rows = [[_html.unescape(c) for c in re.findall(r"<td>(.*?)</td>", tr, flags=re.S)]
                for tr in re.findall(r"<tr>(.*?)</tr>", t.split("</thead>", 1)[-1], flags=re.S)]
        out.append((header, rows))
    return out


def peak_column(header: list[str], rows: list[list[str]]) -> list[str] | None:
    """The peak-command cells of a table: its ``Peak |u|`` column(s), or its ``Peak |u| (V)`` row (paper layout)."""
    cols = [i for i, h in enumerate(header) if "Peak |u|" in h]
    if cols:
        return [r[i] for r in rows for i in cols]
    for r in rows:
        if r and r[0] == PEAK:
            return r[2:]
    return None


def assert_every_table_shows_the_peak_command(root: Path) -> int:
    """Every table of report.md, report.html and report.json (and the robust tables) has a peak |u| column
    (or row) with at least one number; returns the number of tables."""
    rep = json.loads((root / "report.json").read_text())
    md = md_tables((root / "report.md").read_text())
    page = html_tables((root / "report.html").read_text())
    data = [(t["header"], t["rows"]) for t in rep["tables"] + rep.get("robust_tables", [])]
    assert len(md) == len(page) == len(data), (len(md), len(page), len(data))
    for source, tables in (("report.md", md), ("report.html", page), ("report.json", data)):
        for header, rows in tables:
            cells = peak_column(header, rows)
            assert cells is not None, f"{source}: table {header[:3]} has no peak |u| column"
            assert any(re.fullmatch(r"\d+(\.\d+)?(e[+-]\d+)?", c) for c in cells), (source, header[:3], cells)
    return len(md)
