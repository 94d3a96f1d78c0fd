"""matplotlib for the plots that every command writes to files: the Agg backend (no display), one
figure format."""
from __future__ import annotations

from pathlib import Path

__all__ = ["pyplot", "save_png"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (unless a backend was already chosen), imported
    on first use so that the modules that plot load without matplotlib."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def save_png(fig, path) -> Path:
    """Write ``fig`` as a PNG (110 dpi, tight) to ``path``, close it and return the path."""
    fig.savefig(path, dpi=110, bbox_inches="tight")
    pyplot().close(fig)
    return Path(path)
