"""Compare two ``ehservo reproduce`` reports number by number (issue 13: "keep the numbers").

Walks both ``report.json`` trees side by side: every number must agree within a
relative tolerance (default 1e-12; ``abs(a - b) <= rel * max(|a|, |b|)``, so an
exact zero must stay zero), every string, boolean and ``null`` must be equal,
and both trees must have the same keys and list lengths. Keys that record the
run rather than the study (``created``, ``elapsed_s``, ``command``, ``scenarios``,
``tuned``: time stamps, wall time, paths of the output and the input files) are
skipped at the top level; ``--ignore KEY`` skips more, ``--no-default-ignore``
compares them too.

Usage::

    python benchmarks/compare_report.py BASE_DIR NEW_DIR [--rel 1e-12] [--ignore KEY ...]

Prints every difference (up to ``--limit``) with its JSON path and exits with
status 1 if there is any, 0 if the reports agree, 2 on a missing or unreadable file.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Iterable

#: top-level keys of report.json that describe the run, not its results
DEFAULT_IGNORE: tuple[str, ...] = ("created", "elapsed_s", "command", "scenarios", "tuned")


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def compare_trees(base: Any, new: Any, *, rel: float = 1e-12, path: str = "$",
                  ignore: Iterable[str] = ()) -> list[str]:
    """Differences between two JSON trees, one line each (empty: they agree).

    ``ignore`` names keys of the top-level object that are not compared.

    Examples
    --------
    >>> compare_trees({"a": [1.0, "x"]}, {"a": [1.0 + 1e-15, "x"]})
    []
    >>> compare_trees({"a": [1.0, "x"]}, {"a": [1.001, "y"]})
    ['$.a[0]: 1.0 != 1.001 (relative 0.000999)', "$.a[1]: 'x' != 'y'"]
    """
    skip = set(ignore)
    if isinstance(base, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(base) | set(new), key=str):
            if key in skip:
                continue
            where = f"{path}.{key}"
            if key not in new:
                out.append(f"{where}: missing in the new report")
            elif key not in base:
                out.append(f"{where}: not in the base report")
            else:
                out += compare_trees(base[key], new[key], rel=rel, path=where)
        return out
    if isinstance(base, list) and isinstance(new, list):
        if len(base) != len(new):
            return [f"{path}: {len(base)} items != {len(new)} items"]
        out = []
        for i, (a, b) in enumerate(zip(base, new)):
            out += compare_trees(a, b, rel=rel, path=f"{path}[{i}]")
        return out
    if _number(base) and _number(new):
        a, b = float(base), float(new)
        if a == b or (math.isfinite(a) and math.isfinite(b) and abs(a - b) <= rel * max(abs(a), abs(b))):
            return []
        scale = max(abs(a), abs(b))
        return [f"{path}: {base!r} != {new!r} (relative {abs(a - b) / scale:.3g})"]
    if type(base) is not type(new) or base != new:
        return [f"{path}: {base!r} != {new!r}"]
    return []


def compare_reports(base_dir: str | Path, new_dir: str | Path, *, rel: float = 1e-12,
                    ignore: Iterable[str] = DEFAULT_IGNORE) -> list[str]:
    """Differences between ``BASE_DIR/report.json`` and ``NEW_DIR/report.json``."""
    trees = [json.loads((Path(d) / "report.json").read_text(encoding="utf-8")) for d in (base_dir, new_dir)]
    return compare_trees(*trees, rel=rel, ignore=ignore)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("base", type=Path, help="folder of the base report (holding report.json)")
    parser.add_argument("new", type=Path, help="folder of the new report")
    parser.add_argument("--rel", type=float, default=1e-12, help="relative tolerance of numbers")
    parser.add_argument("--ignore", action="append", default=[], help="top-level key to skip (repeatable)")
    parser.add_argument("--no-default-ignore", action="store_true",
                        help=f"also compare {', '.join(DEFAULT_IGNORE)}")
    parser.add_argument("--limit", type=int, default=50, help="differences to print at most")
    args = parser.parse_args(argv)
    ignore = [*([] if args.no_default_ignore else DEFAULT_IGNORE), *args.ignore]
    try:
        diffs = compare_reports(args.base, args.new, rel=args.rel, ignore=ignore)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for line in diffs[: args.limit]:
        print(line)
    if len(diffs) > args.limit:
        print(f"... and {len(diffs) - args.limit} more")
    print(f"{len(diffs)} difference(s) between {args.base / 'report.json'} and {args.new / 'report.json'} "
          f"(relative tolerance {args.rel:g}; skipped: {', '.join(ignore) or 'none'})")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
