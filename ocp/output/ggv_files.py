"""The files of a car's g-g-V envelope (:class:`ocp.solver.ggv.GGV`): ``ggv.json``, ``ggv.csv`` and
``ggv.png``."""
from __future__ import annotations

import json
from pathlib import Path

from mphub_sym.atomic import atomic_write_text

from ..solver.ggv import GGV, SCHEMA
from .plots import write_ggv_plot

__all__ = ["write_ggv"]


def write_ggv(ggv: GGV, out_dir, plots: bool = True) -> dict:
    """Write ``ggv.json`` (schema :data:`SCHEMA`), ``ggv.csv`` (one row per speed and lateral
    point, a header line first) and (``plots``) ``ggv.png`` into ``out_dir``, each file whole
    (:func:`mphub_sym.atomic.atomic_write_text`). Returns ``{name: path}``."""
    out = Path(out_dir)
    paths = {"ggv.json": atomic_write_text(out / "ggv.json", json.dumps(ggv.as_dict(), indent=1)),
             "ggv.csv": atomic_write_text(out / "ggv.csv", ggv.csv_text())}
    if plots:
        paths["ggv.png"] = write_ggv_plot(ggv, out / "ggv.png", ggv.g_mps2)
    return paths
