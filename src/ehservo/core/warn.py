"""The one place where ehservo prints warnings: one line ``warning: ...`` on stderr.

Library code and commands call :func:`warn` for input that is accepted but
probably not what the user meant (a load on a plant that ignores it, a step
after the end of the run, tuned gains worse than the defaults ...). Errors are
exceptions, never warnings.
"""

from __future__ import annotations

import sys

__all__ = ["warn"]


def warn(message: str) -> str:
    """Print ``warning: <message>`` as one line on stderr; returns the line printed.

    Whitespace (including newlines) inside ``message`` is collapsed so the
    warning always takes exactly one line.

    Examples
    --------
    >>> import contextlib, io
    >>> buf = io.StringIO()
    >>> with contextlib.redirect_stderr(buf):
    ...     _ = warn("a step at 12 s\\nafter the end")
    >>> buf.getvalue()
    'warning: a step at 12 s after the end\\n'
    """
    line = "warning: " + " ".join(str(message).split())
    stream = sys.stderr
    stream.write(line + "\n")
    stream.flush()
    return line
