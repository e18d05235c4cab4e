"""Atomic output folders: every command's results appear complete or not at all.

Every ehservo command that writes a folder (``simulate``, ``tune``, ``identify``,
``robustness``, ``reproduce``) goes through :func:`atomic_output`::

    with atomic_output(out, generator="ehservo simulate") as tmp:
        ...write every file into tmp...
    # here ``out`` holds exactly those files

The rules:

* the files are written into a private sibling folder ``.<name>.partial-<pid>-XXXX``
  next to ``out`` (``<pid>``: the writing process; a name longer than 100
  characters is shortened with a hash); nothing under ``out`` changes while
  they are written;
* a partial (or ``.old-``) sibling whose owner process is gone (a run killed by
  SIGKILL or a power cut) is removed by the next run on the same ``out``
  (:func:`remove_stale`); a live process's partial folder is never touched;
* when the block ends normally a marker file (:data:`MARKER`, JSON naming the
  generator, the ehservo version and the time) is written into it and the
  folder is moved into place with ``os.replace``: an old ``out`` is first
  renamed aside, then removed, and SIGINT/SIGTERM are held back from the first
  rename to that removal, so ``out`` is never missing or mixed and no
  renamed-aside folder is left behind;
* a move that fails (not because another run finished first) puts the old
  ``out`` back and raises its error;
* ``out`` may be absent, an empty folder, or a folder whose marker says the
  same generator wrote it; anything else (a user's folder, a file, a symlink,
  the current directory or one of its parents, ``''``, a path under a file) is
  refused with one line before anything runs (:func:`check_output_dir`);
  missing parent folders are created;
* on any exception, Ctrl-C included, the partial folder is removed and
  ``out`` is left exactly as it was;
* two concurrent runs on one ``out`` each build their own partial folder:
  the last to finish wins, and ``out`` always holds one run's files.

A command that writes one *file* (``excite``) follows the same rules through
:func:`atomic_file`: the file is built as ``.<name>.partial-<pid>-XXXX`` beside
it and moved into place with one ``os.replace``; its mark is its first line,
``# written by <generator> ...`` (:func:`file_mark`; CSV readers of ehservo skip
leading ``#`` lines), and an existing file without that line is refused
(:func:`check_output_file`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["MARKER", "OutputFolderError", "atomic_output", "atomic_file", "check_output_dir",
           "check_output_file", "file_mark", "marker_generator", "remove_stale", "partial_prefix"]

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


#: longest output name used whole inside a partial sibling's name (a file name holds 255 bytes)
_NAME_KEEP = 100


def partial_prefix(dest: Path, kind: str = "partial") -> str:
    """``.<name>.<kind>-`` for the siblings of ``dest``; a long name is cut and hashed (< 255 bytes)."""
    name = dest.name
    raw = name.encode("utf-8", "surrogateescape")  # a name of non-UTF-8 bytes holds surrogates (os.fsdecode)
    if len(raw) > _NAME_KEEP:
        digest = hashlib.sha1(raw).hexdigest()[:10]
        name = raw[:80].decode("utf-8", "ignore") + "~" + digest
    return f".{name}.{kind}-"


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    except OSError:  # pragma: no cover
        return True
    return True


def remove_stale(dest: str | Path) -> list[Path]:
    """Remove the partial and ``.old-`` siblings of ``dest`` whose owner process is gone.

    The owner's PID is part of the sibling's name (``.<name>.partial-<pid>-XXXX``);
    a sibling whose owner is alive (this process included) is left alone.
    Returns the paths removed.
    """
    dest = Path(os.path.abspath(dest))
    removed = []
    prefixes = [partial_prefix(dest, kind) for kind in ("partial", "old")]
    try:
        entries = list(os.scandir(dest.parent))
    except OSError:
        return removed
    for entry in entries:
        prefix = next((p for p in prefixes if entry.name.startswith(p)), None)
        if prefix is None:
            continue
        pid_text = entry.name[len(prefix):].split("-", 1)[0]
        if not pid_text.isdigit() or _pid_alive(int(pid_text)) or int(pid_text) == os.getpid():
            continue
        path = Path(entry.path)
        if entry.is_dir(follow_symlinks=False):
            shutil.rmtree(path, ignore_errors=True)
        else:
            with _suppress_oserror():
                path.unlink()
        removed.append(path)
    return removed


@contextmanager
def _suppress_oserror() -> Iterator[None]:
    try:
        yield
    except OSError:
        pass


def _check_parents(out: str | Path, absolute: Path, option: str) -> None:
    """Refuse an output whose folder cannot be made: under an existing file (``afile/sub``), or in a
    folder where nothing can be created (no permission, ``/proc/x/y``, a read-only disk: probed
    with an empty folder made and removed at once, SIGINT and SIGTERM held in between)."""
    for parent in absolute.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise OutputFolderError(f"{option}: {out}: {parent} is a file, not a folder; "
                                        f"choose another {option}")
            problem = None
            if not os.access(parent, os.W_OK | os.X_OK):
                problem = "no permission to write"
            else:  # root may write anywhere by its permissions: ask the file system itself
                try:
                    with _sigint_held():
                        os.rmdir(tempfile.mkdtemp(prefix=".ehservo-probe-", dir=parent))
                except OSError as exc:
                    problem = exc.strerror or str(exc)
            if problem is not None:
                raise OutputFolderError(f"{option}: {out}: cannot create anything in {parent} "
                                        f"({problem}); choose another {option}")
            return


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
    _check_parents(out, absolute, option)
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
    """Hold SIGINT and SIGTERM back (delivered at exit) while the folder is swapped; main thread only."""
    main = threading.current_thread() is threading.main_thread()
    if main and hasattr(signal, "pthread_sigmask"):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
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
                old = Path(tempfile.mkdtemp(prefix=f"{partial_prefix(dest, 'old')}{os.getpid()}-", dir=parent))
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
    remove_stale(dest)
    tmp = Path(tempfile.mkdtemp(prefix=f"{partial_prefix(dest)}{os.getpid()}-", dir=dest.parent))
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


# --------------------------------------------------------------------------- single files
def file_mark(generator: str) -> str:
    """The first line of a file ``generator`` writes: ``# written by <generator> <version>``
    (a caller may append ``: what it holds``)."""
    from ehservo import __version__

    return f"# written by {generator} {__version__}"


def _file_generator(path: Path) -> str | None:
    """The generator named on ``path``'s first line (``# written by NAME VERSION``), else None."""
    try:
        with open(path, "rb") as handle:
            first = handle.readline(512).decode("utf-8", "replace").lstrip("\ufeff").strip()
    except OSError:
        return None
    head = "# written by "
    if not first.startswith(head):
        return None
    words = first[len(head):].split(":", 1)[0].rsplit(" ", 1)  # "NAME VERSION[: anything]"
    return words[0] if len(words) == 2 else None


def check_output_file(out: str | Path, *, generator: str, option: str = "--out") -> Path:
    """Check that the file ``out`` may be (re)written by ``generator``; return it as an absolute path.

    Raises
    ------
    OutputFolderError
        If ``out`` is empty text, names a folder (or ends with ``/``), lies
        under an existing file, is a symlink, or is a non-empty file whose first
        line is not ``generator``'s mark (:func:`file_mark`).
    """
    text = str(out)
    if text.strip() == "":
        raise OutputFolderError(f"{option}: must name a file (got '')")
    path = Path(out)
    absolute = Path(os.path.abspath(path))
    if text.endswith(("/", os.sep)) or path.is_dir():
        raise OutputFolderError(f"{option}: {out} is a folder; name a file, e.g. {path / 'cmd.csv'}")
    _check_parents(out, absolute, option)
    if path.is_symlink():
        raise OutputFolderError(f"{option}: {out} is a symlink; choose another {option}")
    if path.exists() and path.stat().st_size > 0:
        found = _file_generator(path)
        if found is None:
            raise OutputFolderError(f"{option}: {out} exists and was not written by {generator} "
                                    f"(its first line is not '# written by {generator} ...'); "
                                    f"choose another {option} or remove it")
        if found != generator:
            raise OutputFolderError(f"{option}: {out} was written by {found!r}, not {generator!r}; "
                                    f"choose another {option}")
    return absolute


@contextmanager
def atomic_file(out: str | Path, *, generator: str, option: str = "--out") -> Iterator[Path]:
    """Build one output file beside ``out`` and move it into place at the end.

    The caller writes the file at the yielded path, starting with the line
    :func:`file_mark` ``(generator)``; an existing ``out`` is replaced only if
    it carries that mark (checked at entry and again just before the move).
    On any exception the partial file is removed and ``out`` is untouched.
    Concurrent writers each build their own partial file; the last move wins.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_file(root / "a" / "cmd.csv", generator="doc") as tmp:
    ...     _ = tmp.write_text(file_mark("doc") + "\\nt,r\\n")
    >>> sorted(p.name for p in (root / "a").iterdir())
    ['cmd.csv']
    """
    dest = check_output_file(out, generator=generator, option=option)
    dest.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(dest)
    fd, name = tempfile.mkstemp(prefix=f"{partial_prefix(dest)}{os.getpid()}-", dir=dest.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes it private; an output file is an ordinary one
        yield tmp
        if _file_generator(tmp) != generator:
            raise RuntimeError(f"atomic_file: {tmp} does not start with {file_mark(generator)!r}")
        check_output_file(dest, generator=generator, option=option)
        with _sigint_held():
            os.replace(tmp, dest)
    except BaseException:
        with _suppress_oserror():
            tmp.unlink()
        raise
