"""pandas as an optional extra: the ``to_pandas()`` of ehservo's result objects.

``SimulationResult``, ``BatchResult`` and the robustness ``StudyResult`` offer
``to_pandas()`` (as python-control's responses do). pandas is not a dependency
of ehservo: :func:`require_pandas` imports it or raises an ``ImportError`` that
names the extra to install (``pip install 'ehservo[pandas]'``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["require_pandas"]


def require_pandas(what: str) -> Any:
    """The ``pandas`` module; ``ImportError`` naming ``what`` and the extra when it is missing."""
    try:
        import pandas
    except ImportError:
        raise ImportError(f"{what}.to_pandas() needs pandas, an optional extra of ehservo: "
                          f"pip install 'ehservo[pandas]' (or pip install pandas)") from None
    return pandas
