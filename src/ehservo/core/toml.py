"""One TOML reader for every ehservo input file; its errors name the file.

``read_toml(path)`` returns the parsed document or raises ``ValueError``
starting with the file name; :func:`table` fetches a sub-table and names
``file [table]`` when it is not a table.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Mapping

__all__ = ["read_toml", "read_text", "parse_toml", "table", "where"]


def where(path: str | Path, *parts: str) -> str:
    """``'file [table.sub]'``: how errors name a place in a file.

    Examples
    --------
    >>> where("a.toml", "case", "fig8a")
    'a.toml [case.fig8a]'
    >>> where("a.toml")
    'a.toml'
    """
    inner = ".".join(p for p in parts if p)
    return f"{path} [{inner}]" if inner else str(path)


def read_text(path: str | Path) -> str:
    """The UTF-8 text of ``path`` (a byte-order mark dropped); ``ValueError`` ``"<path>: cannot read: ..."``
    otherwise."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: cannot read: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def parse_toml(text: str, source: str | Path) -> dict[str, Any]:
    """Parse TOML ``text``; ``ValueError`` ``"<source>: not valid TOML: ..."`` in one line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML: {' '.join(str(exc).split())}") from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse the TOML file ``path``.

    Raises
    ------
    ValueError
        ``"<path>: cannot read: ..."`` (missing, a folder, no permission, not
        UTF-8) or ``"<path>: not valid TOML: ..."``, in one line.
    """
    return parse_toml(read_text(path), path)


def table(data: Mapping[str, Any], name: str, path: str | Path, *, required: bool = False
          ) -> dict[str, Any] | None:
    """``data[name]`` as a table, ``None`` when absent (unless ``required``).

    Examples
    --------
    >>> table({"plant": {"mt": 30.0}}, "plant", "p.toml")
    {'mt': 30.0}
    >>> table({"plant": 3}, "plant", "p.toml")
    Traceback (most recent call last):
    ...
    ValueError: p.toml [plant]: must be a table (got 3)
    """
    if name not in data:
        if required:
            raise ValueError(f"{path}: missing table [{name}]")
        return None
    value = data[name]
    if not isinstance(value, Mapping):
        raise ValueError(f"{where(path, name)}: must be a table (got {value!r})")
    return dict(value)
