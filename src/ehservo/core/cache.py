"""A compiled-code cache that can never run stale kernels.

numba keys each on-disk cache entry on its own function's source file. The
loop inlines plants, controllers and estimators from many files, so an edit to,
say, ``control/smc.py`` would leave the cached loop of ``sim/_kernels.py``
untouched and running the old law. ehservo therefore points numba's cache at a
folder named by a hash of *every* module that holds compiled code
(``@njit``): any edit to any kernel source gives a new, empty folder, and the
loop is compiled afresh.

The folder is ``$EHSERVO_CACHE_DIR/numba-<hash>``, by default
``$XDG_CACHE_HOME/ehservo`` (``~/.cache/ehservo``); a ``NUMBA_CACHE_DIR`` set by
the user is kept as the parent folder. ``configure()`` runs when ``ehservo`` is
imported (it reads the sources, about 1 ms, and imports nothing heavy).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

__all__ = ["kernel_sources", "source_hash", "cache_dir", "configure"]

_PACKAGE = Path(__file__).resolve().parent.parent


def kernel_sources(root: Path = _PACKAGE) -> list[Path]:
    """The package's modules that hold compiled functions, sorted."""
    return sorted(p for p in root.rglob("*.py") if "@njit" in p.read_text(encoding="utf-8"))


def source_hash(paths: list[Path] | None = None, root: Path = _PACKAGE) -> str:
    """A short hash of the kernel sources (their relative paths and contents)."""
    digest = hashlib.sha256()
    for path in kernel_sources(root) if paths is None else paths:
        digest.update(str(path.relative_to(root)).encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir(environ: os._Environ | dict | None = None) -> Path:
    """The cache folder for the current kernel sources."""
    env = os.environ if environ is None else environ
    parent = env.get("EHSERVO_CACHE_DIR") or env.get("NUMBA_CACHE_DIR")
    if not parent:
        base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        parent = str(Path(base) / "ehservo")
    return Path(parent) / f"numba-{source_hash()}"


def configure() -> Path:
    """Point numba's cache at ``cache_dir()`` (before or after numba is imported)."""
    folder = cache_dir()
    os.environ.setdefault("EHSERVO_CACHE_DIR", str(folder.parent))
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    numba = sys.modules.get("numba")
    if numba is not None:  # already imported: its config has read the old value
        numba.config.CACHE_DIR = str(folder)
    return folder
