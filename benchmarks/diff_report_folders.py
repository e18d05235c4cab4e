"""Byte-compare two ``ehservo reproduce`` folders, apart from the fields that record the run.

Every file (CSVs, PNGs, TOML, JSON, Markdown, HTML) must be present in both and equal byte for
byte after the run's own fields are blanked in the text files: time stamps (``created``, ISO
dates), wall times (``elapsed_s``, "simulated in X s", "Simulated in X s") and the ``--out``
folder of the command line. Prints each differing or missing file and its first differing
line; exit status 1 if any, 0 if the folders agree.

Usage::

    python benchmarks/diff_report_folders.py OLD_DIR NEW_DIR
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

#: the run's own fields, blanked before the comparison
_RUN_FIELDS = [
    (re.compile(rb"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\+00:00)?"), b"<time>"),
    (re.compile(rb'"elapsed_s": [0-9.e+-]+'), b'"elapsed_s": <s>'),
    (re.compile(rb"([Ss]imulated in) [0-9.]+ s"), rb"\1 <s> s"),
    (re.compile(rb"(reproduce[^\n\"<]*--out) \S+?(?=[\s\"<]|&quot;)"), rb"\1 <out>"),
]
_TEXT = {".md", ".html", ".json", ".toml", ""}


def normalised(path: Path) -> bytes:
    """The file's bytes, the run's own fields blanked in text files."""
    data = path.read_bytes()
    if path.suffix in _TEXT:
        for pattern, repl in _RUN_FIELDS:
            data = pattern.sub(repl, data)
    return data


def differences(old: Path, new: Path) -> list[str]:
    """One line per file that differs or exists on one side only."""
    files = {p.relative_to(old) for p in old.rglob("*") if p.is_file()}
    files |= {p.relative_to(new) for p in new.rglob("*") if p.is_file()}
    out = []
    for rel in sorted(files):
        a, b = old / rel, new / rel
        if not a.is_file() or not b.is_file():
            out.append(f"{rel}: only in {'new' if b.is_file() else 'old'}")
            continue
        x, y = normalised(a), normalised(b)
        if x != y:
            lines = zip(x.splitlines(), y.splitlines())
            first = next((i for i, (p, q) in enumerate(lines) if p != q), None)
            out.append(f"{rel}: differs" + (f" (line {first + 1})" if first is not None else " (length)"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    args = ap.parse_args()
    diffs = differences(args.old, args.new)
    for line in diffs:
        print(line)
    count = sum(1 for p in args.old.rglob("*") if p.is_file())
    print(f"{len(diffs)} file(s) differ of {count}" if diffs else f"all {count} files agree")
    sys.exit(1 if diffs else 0)


if __name__ == "__main__":
    main()
