"""One CSV row reader for ehservo's input files (references, rig records).

:func:`read_rows` reads a CSV file as text rows: a UTF-8 byte-order mark (as
spreadsheet programs write) is dropped, and leading comment lines starting
with ``#`` are skipped, e.g. the ``# written by ehservo excite ...`` mark of
an ``excite`` output (``core/atomic.py``). The first row returned is the
header.
"""

from __future__ import annotations

import csv
from pathlib import Path

__all__ = ["read_rows"]


def read_rows(path: str | Path) -> list[list[str]]:
    """The rows of ``path`` after any leading ``#`` comment lines (BOM removed).

    Raises ``OSError`` or ``UnicodeDecodeError`` as ``open`` does.

    Examples
    --------
    >>> import tempfile, os
    >>> fd, name = tempfile.mkstemp(suffix=".csv"); os.close(fd)
    >>> _ = open(name, "w", encoding="utf-8-sig").write("# a mark\\nt [s],r [m]\\n0,1\\n")
    >>> read_rows(name)
    [['t [s]', 'r [m]'], ['0', '1']]
    """
    with open(path, newline="", encoding="utf-8-sig") as handle:
        lines = handle.readlines()
    start = 0
    while start < len(lines) and lines[start].lstrip().startswith("#"):
        start += 1
    return list(csv.reader(lines[start:]))
