"""Files of a solved lap: racing_line.csv, racing_line.json (the demo's input), summary.json, plots."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .racing_line import SCHEMA

__all__ = ["write_outputs", "racing_line_json", "VIADUCT_SPANS", "VIADUCT_SPAN_M"]

VIADUCT_SPANS = 3
VIADUCT_SPAN_M = 40.0


def racing_line_json(result) -> dict:
    """The ``mphub.racing_line/1`` document of a :class:`~ocp.lap.LapResult`."""
    tr = result.track
    d = tr.at(result.racing_line.s_m)
    return {
        "schema": SCHEMA,
        "lap_time_s": float(result.lap_time_s),
        "status": result.status,
        "car": result.car_name,
        "car_params": {k: (v if np.isfinite(v) else None) for k, v in result.car.as_dict().items()},
        "track": {"name": tr.name, "x_m": d["x"].tolist(), "y_m": d["y"].tolist(),
                  "w_tr_right_m": d["w_right"].tolist(), "w_tr_left_m": d["w_left"].tolist()},
        "viaduct": {"s_start_m": tr.viaduct_start_s(VIADUCT_SPANS * VIADUCT_SPAN_M),
                    "n_spans": VIADUCT_SPANS, "span_m": VIADUCT_SPAN_M},
        "line": result.racing_line.json_line(),
    }


def _finite(obj):
    """JSON-safe copy: non-finite floats become None."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_outputs(result, out_dir, plots: bool = True, extra_summary: dict | None = None) -> dict[str, Path]:
    """Write ``racing_line.csv``, ``racing_line.json``, ``summary.json`` (with ``extra_summary``
    merged in) and (``plots``) the PNG plots into ``out_dir`` (created). Returns the paths by name."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"racing_line.csv": result.racing_line.to_csv(out / "racing_line.csv")}
    p = out / "racing_line.json"
    p.write_text(json.dumps(_finite(racing_line_json(result))))
    paths["racing_line.json"] = p
    p = out / "summary.json"
    p.write_text(json.dumps(_finite({**result.summary(), **(extra_summary or {})}), indent=2))
    paths["summary.json"] = p
    if plots:
        from .plots import plot_all
        paths.update(plot_all(result, out))
    return paths
