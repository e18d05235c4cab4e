"""Atomic output folders: every command's results appear complete or not at all.

Every ehservo command that writes files (``simulate``, ``tune``, ``reproduce``)
goes through :func:`atomic_output`::

    with atomic_output(out, generator="ehservo simulate") as tmp:
        ...write every file into tmp...
    # here ``out`` holds exactly those files

The rules:

* the files are written into a private sibling folder ``.<name>.partial-XXXX``
  next to ``out``; nothing under ``out`` changes while they are written;
* when the block ends normally a marker file (:data:`MARKER`, JSON naming the
  generator, the ehservo version and the time) is written into it and the
  folder is moved into place with ``os.replace``: an old ``out`` is first
  renamed aside, then removed, and SIGINT is held back from the first
  rename to that removal, so ``out`` is never missing or mixed and no
  renamed-aside folder is left behind;
* a move that fails (not because another run finished first) puts the old
  ``out`` back and raises its error;
* ``out`` may be absent, an empty folder, or a folder whose marker says the
  same generator wrote it; anything else (a user's folder, a file, a symlink,
  the current directory or one of its parents, ``''``) is refused with one
  line before anything runs (:func:`check_output_dir`);
* on any exception, Ctrl-C included, the partial folder is removed and
  ``out`` is left exactly as it was;
* two concurrent runs on one ``out`` each build their own partial folder:
  the last to finish wins, and ``out`` always holds one run's files.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["MARKER", "OutputFolderError", "atomic_output", "check_output_dir", "marker_generator"]

#: name of the marker file inside every folder an ehservo command wrote
MARKER = ".ehservo-output"


class OutputFolderError(ValueError):
    """The output folder may not be (re)written (one line, names the option)."""


def marker_generator(folder: str | Path, marker: str = MARKER) -> str | None:
    """The generator recorded in ``folder``'s marker, ``None`` if there is no readable marker."""
    path = Path(folder) / marker
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    gen = data.get("generator") if isinstance(data, dict) else None
    return gen if isinstance(gen, str) else None


def check_output_dir(out: str | Path, *, generator: str, option: str = "--out",
                     marker: str = MARKER) -> Path:
    """Check that ``out`` may be (re)written by ``generator``; return it as an absolute path.

    Raises
    ------
    OutputFolderError
        If ``out`` is empty text, the current directory or one of its parents,
        a symlink, a file, or a non-empty folder that ``generator`` did not
        write (no marker, or another command's marker).
    """
    if str(out).strip() == "":
        raise OutputFolderError(f"{option}: must name a folder (got '')")
    path = Path(out)
    absolute = Path(os.path.abspath(path))
    cwd = Path(os.getcwd())
    if absolute == cwd or absolute in cwd.parents:
        raise OutputFolderError(f"{option}: {out} is the current directory or one of its parents; "
                                f"name a new folder")
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise OutputFolderError(f"{option}: {out} exists and is not a folder; choose another {option}")
    if path.is_dir() and any(path.iterdir()):
        found = marker_generator(path, marker)
        if found is None:
            raise OutputFolderError(
                f"{option}: {out} exists and was not written by {generator} (no {marker} marker); "
                f"choose another {option} or remove it")
        if found != generator:
            raise OutputFolderError(f"{option}: {out} holds the output of {found!r}, not {generator!r}; "
                                    f"choose another {option}")
    return absolute


@contextmanager
def _sigint_held() -> Iterator[None]:
    """Hold SIGINT back (delivered at exit) while the folder is swapped; main thread only."""
    main = threading.current_thread() is threading.main_thread()
    if main and hasattr(signal, "pthread_sigmask"):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    else:  # pragma: no cover - other platforms / threads
        yield


def _swap_into_place(tmp: Path, dest: Path, generator: str, option: str, marker: str) -> None:
    """Move ``tmp`` to ``dest``, replacing a previous output of ``generator``."""
    parent = dest.parent
    for _ in range(20):  # another run may put its folder in place between our two renames
        check_output_dir(dest, generator=generator, option=option, marker=marker)
        old = None
        with _sigint_held():  # held until the old folder is gone: a Ctrl-C at the end leaves no .old-
            if dest.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=parent))
                os.rmdir(old)
                try:
                    os.replace(dest, old)
                except FileNotFoundError:  # a concurrent run moved it first
                    old = None
            try:
                os.replace(tmp, dest)
            except OSError:
                if old is not None and not dest.exists():
                    os.replace(old, dest)  # put the previous output back: the move itself failed
                    raise
                if dest.exists():  # a concurrent run finished first: try again over its folder
                    if old is not None:
                        shutil.rmtree(old, ignore_errors=True)
                    continue
                raise
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        return
    raise OutputFolderError(f"{option}: {dest} keeps changing under concurrent runs; try again")


@contextmanager
def atomic_output(out: str | Path, *, generator: str, option: str = "--out",
                  marker: str = MARKER) -> Iterator[Path]:
    """Build an output folder in a partial sibling and move it into place at the end.

    Parameters
    ----------
    out : str or Path
        The output folder (checked at entry by :func:`check_output_dir`).
    generator : str
        Who writes it, e.g. ``"ehservo simulate"``; recorded in the marker and
        required of an existing ``out``.
    option : str
        The option that named ``out``, for error messages.
    marker : str
        Name of the marker file.

    Yields
    ------
    Path
        The partial folder to write into.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_output(root / "run", generator="doc") as tmp:
    ...     _ = (tmp / "a.txt").write_text("1")
    >>> sorted(p.name for p in (root / "run").iterdir())
    ['.ehservo-output', 'a.txt']
    >>> sorted(p.name for p in root.iterdir())   # no partial folder left
    ['run']
    """
    from ehservo import __version__

    dest = check_output_dir(out, generator=generator, option=option, marker=marker)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.partial-", dir=dest.parent))
    try:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes it private; an output folder is an ordinary one
        yield tmp
        created = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
        (tmp / marker).write_text(json.dumps({"generator": generator, "ehservo": __version__,
                                              "created": created}) + "\n", encoding="utf-8")
        _swap_into_place(tmp, dest, generator, option, marker)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
