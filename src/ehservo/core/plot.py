"""matplotlib's ``pyplot`` on the headless ``Agg`` backend, for every figure of ehservo."""

from __future__ import annotations

__all__ = ["pyplot"]


def pyplot():
    """``matplotlib.pyplot`` with the ``Agg`` backend selected (unless one is already in use)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt
