"""matplotlib on the headless ``Agg`` backend, for every figure of ehservo."""

from __future__ import annotations

__all__ = ["figure", "pyplot"]


def pyplot():
    """``matplotlib.pyplot`` with the ``Agg`` backend selected (unless one is already in use)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def figure(**kwargs):
    """A new ``matplotlib.figure.Figure`` drawn by ``Agg``, without ``pyplot``.

    The same figure as ``pyplot.figure(**kwargs)`` on the Agg backend, but it is
    not registered with pyplot (no global list of open figures to close, freed
    when dropped) and importing it skips pyplot and its backend selection,
    which keeps figure worker processes light (``ehservo.study.output``).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig
