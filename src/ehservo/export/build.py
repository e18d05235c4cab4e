"""Compiling the exported C: the compiler, its flags, shared libraries for tests and FMUs."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Sequence

__all__ = ["CFLAGS", "CompilerMissing", "find_compiler", "compile_shared"]

#: the flags of every build: C99, warnings as errors, no FMA contraction (bitwise equal to numba)
CFLAGS = ("-std=c99", "-Wall", "-Werror", "-ffp-contract=off", "-O2")


class CompilerMissing(RuntimeError):
    """No C compiler on this machine (the message says what to install)."""


def find_compiler() -> str:
    """The C compiler: ``$CC``, else ``gcc``, else ``cc``; ``CompilerMissing`` if none is found."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["gcc", "cc"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise CompilerMissing(
        f"no C compiler found ({' or '.join(candidates)} on PATH); install gcc "
        "(Debian/Ubuntu: apt-get install gcc; Fedora: dnf install gcc; macOS: xcode-select --install) "
        "or set CC")


def compile_shared(sources: Sequence[Path], out: Path, *, include: Sequence[Path] = (),
                   defines: Sequence[str] = (), cc: str | None = None) -> Path:
    """Compile ``sources`` into the shared library ``out`` (``-fPIC -shared``, libm only)."""
    cc = cc or find_compiler()
    cmd = [cc, *CFLAGS, "-fPIC", "-shared", *(f"-I{p}" for p in include), *(f"-D{d}" for d in defines),
           "-o", str(out), *map(str, sources), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {out.name} failed: {' '.join(cmd)}\n{proc.stderr.strip()}")
    return out
